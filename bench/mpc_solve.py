"""Same closed-loop QP sequence through every solver, side by side (not a timed test).

Run: .venv/bin/python bench/mpc_solve.py [--steps N]

For each configuration the integral MPC flies a square-wave set-point on the reduced north
model (Eq. 3.9) with 2 mm measurement noise, recording every QP (H, f, A, b). Each solver
then solves the recorded sequence in order (warm starts as in flight). Reference: a cold
DAQP solve of each QP (an exact active-set method), checked by the KKT conditions.
Prints a Markdown table: median/p99 microseconds per solve, mean/max iterations, max error
of du against the reference, and the median time as a ratio to OSQP. A second table times the
whole ``IntegralMpc.update`` per axis (QP set-up, solve, move, observer) for each solver.

Each QP (and each update) is timed in ``--repeat`` passes with fresh solvers and its fastest
pass is kept: the distribution over the sequence stays, a preempted sample does not.

Targets (issue 3): the default solver (closed form for the thesis configuration) <= 20 us
median and <= 50 us p99 per solve, >= 3x faster than OSQP at equal or better accuracy.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Callable
from typing import Any, TypeVar

import daqp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from onboard.control.config import (  # noqa: E402
    AxisLimits,
    MpcConfig,
    SolverName,
    default_limits,
)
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


_R = TypeVar("_R")


def _quiet(fn: Callable[..., _R], *args: Any) -> _R:
    """Run ``fn`` with fd 1 on /dev/null (OSQP's C code prints "Polishing not needed")."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "wb") as null:
        os.dup2(null.fileno(), 1)
        try:
            return fn(*args)
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def update_times(cfg: MpcConfig, lim: AxisLimits, solver: SolverName, steps: int, seed: int = 1):
    """Microseconds per IntegralMpc.update in the same closed loop as ``record``."""
    model = axis_discrete("north", 1.4, cfg.ts_s)
    mpc = IntegralMpc("north", model, dataclasses.replace(cfg, solver=solver), lim)
    mpc.predict_horizon = False  # as the autopilot runs it (horizon on demand at 5 Hz)
    rng = np.random.default_rng(seed)
    x = np.zeros(2)
    times = []
    for k in range(steps):
        t = k * cfg.ts_s
        ref = AxisReference(1.0 if (t // 8) % 2 == 0 else -1.0)
        y = float(x[0]) + rng.normal(0, 0.002)
        t0 = time.perf_counter()
        cmd = mpc.update(t, y, ref)
        times.append(time.perf_counter() - t0)
        x = model.A @ x + model.B[:, 0] * cmd.u
    return np.array(times[1:]) * 1e6


def run(name, qps, ref, repeat=1):
    """Each pass a fresh solver over the whole sequence; a QP's time is its fastest pass."""
    best = np.full(len(qps), np.inf)
    for _ in range(repeat):
        solver = make_solver(name)
        times, iters, errs, bad = [], [], [], 0
        for (H, f, A, b), xr in zip(qps, ref, strict=True):
            t0 = time.perf_counter()
            sol = solver.solve(H, f, A, b)
            times.append(time.perf_counter() - t0)
            iters.append(sol.iterations)
            bad += sol.status != "optimal"
            errs.append(float(np.max(np.abs(sol.du - xr))))
        best = np.minimum(best, times)
    t = best * 1e6
    return dict(med=np.median(t), p99=np.percentile(t, 99), it=np.mean(iters),
                itmax=int(np.max(iters)), err=max(errs), bad=bad)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5,
                    help="passes per solver; each QP's time is its fastest pass (filters out "
                         "preemption on a shared machine)")
    ap.add_argument("--slow-steps", type=int, default=60,
                    help="steps for the full-horizon soft-y row (Hildreth/OSQP take ms per QP)")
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
    print("## One QP solve (the recorded closed-loop sequence)\n")
    print("| configuration | solver | median us | p99 us | mean it | max it | max err |"
          " not optimal | median / OSQP |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for title, cfg, lim, names in configs:
        steps = args.slow_steps if title.endswith("soft y") and "full" in title else args.steps
        qps = record(cfg, lim, steps)
        ref = reference(qps)
        rows = {n: _quiet(run, n, qps, ref, 1 if steps == args.slow_steps else args.repeat)
                for n in names}
        osqp_med = rows["osqp"]["med"]
        for n, r in rows.items():
            print(f"| {title} | {n} | {r['med']:.1f} | {r['p99']:.1f} | {r['it']:.1f} |"
                  f" {r['itmax']} | {r['err']:.1e} | {r['bad']} | {r['med'] / osqp_med:.2f} |",
                  flush=True)
        if title.startswith("thesis: "):
            cf, os_ = rows["closed-form"], rows["osqp"]
            ok = cf["med"] <= 20 and cf["p99"] <= 50 and os_["med"] / cf["med"] >= 3 \
                and cf["err"] <= os_["err"]
            print(f"| {title} | issue 3 target | {'met' if ok else 'NOT met'}: closed form "
                  f"{os_['med'] / cf['med']:.1f}x faster than OSQP | | | | | | |")
    print("\n## Whole IntegralMpc.update per axis (thesis configuration, first move)\n")
    print("| solver | median us | p99 us | median / OSQP |")
    print("|---|---:|---:|---:|")
    cfg0, lim0 = configs[0][1], configs[0][2]
    ups = {n: np.min([_quiet(update_times, cfg0, lim0, n, args.steps) for _ in range(args.repeat)],
                     axis=0) for n in ("closed-form", "daqp", "hildreth", "osqp")}
    for n, t in ups.items():
        print(f"| {n} | {np.median(t):.1f} | {np.percentile(t, 99):.1f} |"
              f" {np.median(t) / np.median(ups['osqp']):.2f} |")


if __name__ == "__main__":
    main()
