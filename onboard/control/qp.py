"""QP solvers behind one interface: min 0.5 x'Hx + f'x  s.t.  A x <= b.

Every solver is an :class:`onboard.control.types.QpSolver`, chosen by name with
:func:`make_solver`:

* ``"hildreth"`` - Hildreth's procedure on the dual, Eq. (B.15)-(B.21): coordinate descent
  on lambda >= 0 with the dual matrix P = A H^-1 A' and H^-1 precomputed, warm-started from
  the previous multipliers, with a *relative* stopping rule (largest multiplier change below
  ``rel_tol`` times the largest multiplier) and an iteration cap reported as ``"max_iter"``.
* ``"osqp"`` - OSQP set up once per (H, A), then ``update(q, u)`` + warm start; eps 1e-9 and
  solution polishing on (OSQP's default tolerances leave percent-level errors here).
* ``"daqp"`` - the DAQP dual active-set solver, workspace set up once per (H, A) and
  warm-started from the previous active set.
* ``"closed-form"`` - exact, only for problems whose every constraint row involves x_0 alone
  (plus, optionally, one slack variable as last decision variable): the scalar-input,
  first-move-only MPC. See :class:`ClosedFormSolver` for the proof.

A solver caches its factorisations for the (H, A) it last saw: the same array objects (or
equal contents) reuse them, so per step only f and b change.

Failure policy (all solvers): the status is ``"infeasible"`` or ``"error"`` and ``du`` is the
*unconstrained* minimiser -H^-1 f (zeros if that is not finite); it is never NaN. The
controller then applies its hard-bound fallback (``IntegralMpc`` clips the first move into the
hard u/du interval). ``"max_iter"`` returns the best iterate.

The solvers live in ``qp_hildreth``, ``qp_libs`` (OSQP, DAQP) and ``qp_closed_form``, over
``qp_base``; this module names them.

``solve_time_s`` is measured with ``time.perf_counter``: it is reported, never used for logic.
"""

from __future__ import annotations

from onboard.control.qp_base import _Factored, all_finite
from onboard.control.qp_closed_form import ClosedFormSolver
from onboard.control.qp_hildreth import HildrethSolver
from onboard.control.qp_libs import DaqpSolver, OsqpSolver
from onboard.control.types import QpSolver
from qball_common.constants import SOLVERS, SolverName

__all__ = [
    "SOLVER_NAMES", "ClosedFormSolver", "DaqpSolver", "HildrethSolver", "OsqpSolver",
    "_Factored", "all_finite", "make_solver",
]

SOLVER_NAMES: tuple[SolverName, ...] = tuple(s for s in SOLVERS if s != "auto")  # the real ones


def make_solver(name: str) -> QpSolver:
    """A fresh solver by name, one of :data:`SOLVER_NAMES`."""
    if name == "hildreth":
        return HildrethSolver()
    if name == "osqp":
        return OsqpSolver()
    if name == "daqp":
        return DaqpSolver()
    if name == "closed-form":
        return ClosedFormSolver()
    raise ValueError(f"unknown solver {name!r}; choose one of {SOLVER_NAMES}")
