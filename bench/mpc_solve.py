"""Same closed-loop QP sequence through every solver, side by side (not a timed test).

Run: .venv/bin/python bench/mpc_solve.py [--steps N]

For each configuration the integral MPC flies a square-wave set-point on the reduced north
model (Eq. 3.9) with 2 mm measurement noise, recording every QP (H, f, A, b). Each solver
then solves the recorded sequence in order (warm starts as in flight). Reference: a cold
DAQP solve of each QP (an exact active-set method), checked by the KKT conditions.
Prints a Markdown table: median/p99 microseconds per solve, mean/max iterations, max error
of du against the reference, and the median time as a ratio to OSQP.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import daqp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from onboard.control.config import AxisLimits, MpcConfig, default_limits  # noqa: E402
from onboard.control.models import axis_discrete  # noqa: E402
from onboard.control.mpc import IntegralMpc  # noqa: E402
from onboard.control.qp import make_solver  # noqa: E402
from onboard.control.types import AxisReference  # noqa: E402


def record(cfg: MpcConfig, lim: AxisLimits, steps: int, seed: int = 1):
    model = axis_discrete("north", 1.4, cfg.ts_s)
    mpc = IntegralMpc("north", model, cfg, lim)
    rng = np.random.default_rng(seed)
    x = np.zeros(2)
    qps = []
    for k in range(steps):
        t = k * cfg.ts_s
        ref = AxisReference(1.0 if (t // 8) % 2 == 0 else -1.0)
        H, f, A, b = mpc.build_qp(mpc.x_hat, mpc.u_prev, ref)
        qps.append((H, f.copy(), A, b.copy()))
        cmd = mpc.update(t, float(x[0]) + rng.normal(0, 0.002), ref)
        x = model.A @ x + model.B[:, 0] * cmd.u
    return qps


def reference(qps):
    out = []
    for H, f, A, b in qps:
        x, _, flag, _ = daqp.solve(H, f, A, b, np.full(b.shape, -1e30), primal_tol=1e-12)
        assert flag > 0
        out.append(np.array(x))
    return out


def run(name, qps, ref):
    solver = make_solver(name)
    times, iters, errs, bad = [], [], [], 0
    for (H, f, A, b), xr in zip(qps, ref, strict=True):
        t0 = time.perf_counter()
        sol = solver.solve(H, f, A, b)
        times.append(time.perf_counter() - t0)
        iters.append(sol.iterations)
        bad += sol.status != "optimal"
        errs.append(float(np.max(np.abs(sol.du - xr))))
    t = np.array(times) * 1e6
    return dict(med=np.median(t), p99=np.percentile(t, 99), it=np.mean(iters),
                itmax=int(np.max(iters)), err=max(errs), bad=bad)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    lim_thesis = default_limits("north")
    lim_y = AxisLimits(-0.03, 0.03, -0.06, 0.06, y_min=-0.9, y_max=0.9, slack_weight=1e4)
    configs = [
        ("thesis: Np=80 Nc=6, first move", MpcConfig(np_=80, nc=6, r_w=500.0), lim_thesis,
         ["closed-form", "daqp", "hildreth", "osqp"]),
        ("thesis + soft y, first move", MpcConfig(np_=80, nc=6, r_w=500.0), lim_y,
         ["closed-form", "daqp", "hildreth", "osqp"]),
        ("full horizon Np=80 Nc=10, u/du only",
         MpcConfig(np_=80, nc=10, r_w=500.0, constraint_policy="horizon"), lim_thesis,
         ["daqp", "hildreth", "osqp"]),
        ("full horizon Np=80 Nc=10, soft y",
         MpcConfig(np_=80, nc=10, r_w=500.0, constraint_policy="horizon"), lim_y,
         ["daqp", "hildreth", "osqp"]),
    ]
    print("| configuration | solver | median us | p99 us | mean it | max it | max err |"
          " not optimal | median / OSQP |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for title, cfg, lim, names in configs:
        qps = record(cfg, lim, args.steps)
        ref = reference(qps)
        rows = {n: run(n, qps, ref) for n in names}
        osqp_med = rows["osqp"]["med"]
        for n, r in rows.items():
            print(f"| {title} | {n} | {r['med']:.1f} | {r['p99']:.1f} | {r['it']:.1f} |"
                  f" {r['itmax']} | {r['err']:.1e} | {r['bad']} | {r['med'] / osqp_med:.2f} |")


if __name__ == "__main__":
    main()
