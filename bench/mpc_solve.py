"""Same closed-loop QP sequence through every solver, side by side (not a timed test).

Run: .venv/bin/python bench/mpc_solve.py [--steps N] [--repeat N]

For each configuration the integral MPC flies a square-wave set-point on the reduced north
model (Eq. 3.9) with 2 mm measurement noise, recording every QP (H, f, A, b; A x <= b). Each
solver then solves the recorded sequence in order (warm starts as in flight).

Reference: a cold DAQP solve of each QP (an exact active-set method), checked two ways, and
the script exits 1 if either check fails:

- its KKT residuals (``bench/qp_kkt.py``, plain numpy on H, f, A, b, DAQP's x and the
  multipliers it returns in ``info["lam"]``): primal feasibility max(A x - b, 0),
  stationarity |H x + f + A' lam|, dual feasibility max(-lam, 0), complementarity
  |lam_i (A x - b)_i|, each relative to the problem's scale, all <= ``KKT_TOL``;
- an independent second solver: OSQP called directly (not the project's wrapper) at
  eps 1e-12 with polishing, whose x must agree with DAQP's within ``X_TOL`` (max |dx|
  relative to max(1, |x|)).

Timing (microseconds per solve): the headline figures are raw percentiles, p50, p99 and max,
over every QP of ONE pass (the first, a fresh solver over the whole sequence, as in flight):
preemption, garbage collection and cold caches stay in. Beside them, clearly named, "p99
min-of-N": the sequence is solved in ``--repeat`` passes with fresh solvers, each QP keeps
its fastest pass, and the p99 is taken over those minima (what the code costs when nothing
else interferes; it is not what a control loop sees). Also: mean/max iterations, max error
of du against the reference, not-optimal count, and the one-pass median as a ratio to OSQP.
A second table times the whole ``IntegralMpc.update`` per axis (QP set-up, solve, move,
observer) the same way.

Targets (issue 3): the default solver (closed form for the thesis configuration) <= 20 us
median and <= 50 us p99 per solve (one pass), >= 3x faster than OSQP at equal or better
accuracy.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable
from typing import Any, TypeVar

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from qp_kkt import kkt_residuals  # noqa: E402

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


KKT_TOL = 1e-9  # worst relative KKT residual of a reference solution
X_TOL = 1e-8  # max |x_daqp - x_osqp| / max(1, |x_daqp|) of the second-solver cross-check


def _osqp_tight(H, f, A, b):
    """x of OSQP called directly at eps 1e-12 with polishing (the independent cross-check)."""
    m = osqp.OSQP()
    m.setup(sp.triu(sp.csc_matrix(H), format="csc"), f, sp.csc_matrix(A),
            np.full(b.shape, -np.inf), b, eps_abs=1e-12, eps_rel=1e-12, max_iter=200_000,
            polishing=True, polish_refine_iter=10, verbose=False)
    return np.asarray(m.solve().x, dtype=float)


def reference(qps):
    """Cold DAQP solution of each QP, and its check: (solutions, worst residuals, failures).

    The check of each solution: its KKT residuals (with DAQP's multipliers) and its distance
    to an independent OSQP solve; ``failures`` counts the QPs that fail either or whose DAQP
    exit flag is not 1 (optimal).
    """
    out = []
    worst = dict(primal=0.0, stationarity=0.0, dual=0.0, complementarity=0.0, dx=0.0)
    failures = 0
    for H, f, A, b in qps:
        x, _, flag, info = daqp.solve(H, f, A, b, np.full(b.shape, -1e30), primal_tol=1e-12)
        x = np.array(x)
        r = kkt_residuals(H, f, A, b, x, np.asarray(info["lam"], dtype=float))
        dx = float(np.max(np.abs(x - _quiet(_osqp_tight, H, f, A, b)))) / max(
            1.0, float(np.max(np.abs(x))))
        for k, v in (("primal", r.primal_rel), ("stationarity", r.stationarity_rel),
                     ("dual", r.dual_rel), ("complementarity", r.complementarity_rel),
                     ("dx", dx)):
            worst[k] = max(worst[k], v)
        failures += flag != 1 or r.worst_rel > KKT_TOL or dx > X_TOL
        out.append(x)
    return out, worst, failures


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


def _pcts(one_pass_us, fastest_us, repeat):
    return dict(med=float(np.median(one_pass_us)), p99=float(np.percentile(one_pass_us, 99)),
                max=float(np.max(one_pass_us)),
                p99_min=float(np.percentile(fastest_us, 99)) if repeat > 1 else math.nan)


def run(name, qps, ref, repeat=1):
    """``repeat`` passes, each a fresh solver over the whole sequence.

    Headline: every QP's time in the first pass. ``p99_min``: p99 of each QP's fastest pass.
    """
    passes = []
    for i in range(repeat):
        solver = make_solver(name)
        times, iters, errs, bad = [], [], [], 0
        for (H, f, A, b), xr in zip(qps, ref, strict=True):
            t0 = time.perf_counter()
            sol = solver.solve(H, f, A, b)
            times.append(time.perf_counter() - t0)
            if i == 0:
                iters.append(sol.iterations)
                bad += sol.status != "optimal"
                errs.append(float(np.max(np.abs(sol.du - xr))))
        if i == 0:
            first = dict(it=np.mean(iters), itmax=int(np.max(iters)), err=max(errs), bad=bad)
        passes.append(np.array(times) * 1e6)
    return {**_pcts(passes[0], np.min(passes, axis=0), repeat), **first}


def _us(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5,
                    help="passes per solver: the headline figures are the first pass's; the "
                         "'p99 min-of-N' column keeps each QP's fastest of the N passes")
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
    n = args.repeat
    print(f"## One QP solve (the recorded closed-loop sequence; p50/p99/max over every QP of "
          f"one pass; p99 min-of-{n}: each QP's fastest of {n} passes)\n")
    print(f"| configuration | solver | p50 us | p99 us | max us | p99 min-of-{n} us | mean it |"
          " max it | max err | not optimal | p50 / OSQP |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    checks = []
    met = True
    for title, cfg, lim, names in configs:
        steps = args.slow_steps if title.endswith("soft y") and "full" in title else args.steps
        qps = record(cfg, lim, steps)
        ref, worst, failures = reference(qps)
        checks.append((title, len(qps), worst, failures))
        rows = {nm: _quiet(run, nm, qps, ref, 1 if steps == args.slow_steps else n)
                for nm in names}
        osqp_med = rows["osqp"]["med"]
        for nm, r in rows.items():
            print(f"| {title} | {nm} | {r['med']:.1f} | {r['p99']:.1f} | {r['max']:.1f} | "
                  f"{_us(r['p99_min'])} | {r['it']:.1f} | {r['itmax']} | {r['err']:.1e} | "
                  f"{r['bad']} | {r['med'] / osqp_med:.2f} |", flush=True)
        if title.startswith("thesis: "):
            cf, os_ = rows["closed-form"], rows["osqp"]
            met = cf["med"] <= 20 and cf["p99"] <= 50 and os_["med"] / cf["med"] >= 3 \
                and cf["err"] <= os_["err"]
            print(f"| {title} | issue 3 target | {'met' if met else 'NOT met'} (one pass): "
                  f"closed form p50 {cf['med']:.1f} us, p99 {cf['p99']:.1f} us, "
                  f"{os_['med'] / cf['med']:.1f}x faster than OSQP | | | | | | | | |")
    print(f"\n## Reference check (cold DAQP; relative KKT residuals with DAQP's multipliers, "
          f"need <= {KKT_TOL:g}; independent OSQP eps 1e-12, need max |dx| / max(1, |x|) "
          f"<= {X_TOL:g})\n")
    print("| configuration | QPs | primal | stationarity | dual | complementarity | "
          "x vs OSQP | failed QPs |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    failed = 0
    for title, nqp, w, fails in checks:
        failed += fails
        print(f"| {title} | {nqp} | {w['primal']:.1e} | {w['stationarity']:.1e} | "
              f"{w['dual']:.1e} | {w['complementarity']:.1e} | {w['dx']:.1e} | {fails} |")
    print(f"\n## Whole IntegralMpc.update per axis (thesis configuration, first move; one "
          f"pass; p99 min-of-{n})\n")
    print(f"| solver | p50 us | p99 us | max us | p99 min-of-{n} us | p50 / OSQP |")
    print("|---|---:|---:|---:|---:|---:|")
    cfg0, lim0 = configs[0][1], configs[0][2]
    ups = {}
    for nm in ("closed-form", "daqp", "hildreth", "osqp"):
        passes = [_quiet(update_times, cfg0, lim0, nm, args.steps) for _ in range(n)]
        ups[nm] = _pcts(passes[0], np.min(passes, axis=0), n)
    for nm, r in ups.items():
        print(f"| {nm} | {r['med']:.1f} | {r['p99']:.1f} | {r['max']:.1f} | {_us(r['p99_min'])} |"
              f" {r['med'] / ups['osqp']['med']:.2f} |")
    print(f"\nload average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; reference check "
          f"{'PASSED' if failed == 0 else f'FAILED on {failed} QPs'}; issue 3 target "
          f"{'met' if met else 'NOT met'}")
    if failed:
        sys.exit(1)


if __name__ == "__main__":
    main()
