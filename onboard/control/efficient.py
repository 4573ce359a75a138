"""Efficient (Phase 0) MPC of one axis, thesis Eq. (2.1)-(2.23).

* step response S(i) of the internal model (non-augmented), Eq. (2.5);
* exponential reference trajectory r(k+i|k) = s(k+i) - exp(-i Ts/T_ref) (s(k) - y(k)),
  Eq. (2.1)-(2.4);
* coincidence points P_1 < ... < P_c, unevenly placed; Y = Y_f + Theta dU, Eq. (2.10)-(2.11);
* constrained least squares (2.22)-(2.23): min ||Theta dU - (R - Y_f)||^2 + r_w ||dU||^2
  s.t. u, du and y bounds, solved by the same QP solvers as the integral MPC;
* the free response Y_f from a plain observer on the non-augmented model, Eq. (2.42);
* optional decentralised integral add-on (Phase 0, Fig. 4.4): u = u_mpc + u_int with
  u_int(k) = u_int(k-1) + integral_gain * Ts * (s(k) - y(k)); the integrator is outside the
  QP (so it does not handle constraints, as the thesis notes), and it is frozen while the
  applied input would leave the hard u bounds (anti-windup). The MPC part and its observer
  see only u_mpc, so at a steady state both u_mpc and u_int are constant and the error is 0.

Without the add-on the formulation has no integral action, so a model error (e.g. the plant
10 % heavier than the model) leaves a steady offset (Fig. 4.3).
"""

from __future__ import annotations

import numpy as np

from onboard.control.config import AxisLimits, EfficientMpcConfig
from onboard.control.mpc import (
    LiveBounds,
    add_input_rows,
    check_axis_model,
    checked_measurement,
    resolve_solver_name,
)
from onboard.control.observer import kalman_gain_dare
from onboard.control.qp import all_finite, make_solver
from onboard.control.types import (
    Axis,
    AxisCommand,
    AxisReference,
    DiscreteModel,
    FloatArray,
    QpSolver,
    Solution,
)


def step_response(model: DiscreteModel, n: int) -> FloatArray:
    """S(0..n) of the SISO model to a unit step in u: S(i) = C sum_{j<i} A^j B, S(0) = 0."""
    A = np.asarray(model.A, dtype=float)
    B = np.asarray(model.B, dtype=float)
    C = np.asarray(model.C, dtype=float)
    S = np.zeros(n + 1)
    x = np.zeros(A.shape[0])
    for i in range(1, n + 1):
        x = A @ x + B[:, 0]
        S[i] = float(C[0] @ x)
    return S


def theta_matrix(S: FloatArray, points: tuple[int, ...] | FloatArray, hu: int) -> FloatArray:
    """Theta of Eq. (2.11): Theta[r, j] = S(P_r - j) for P_r - j >= 1, else 0."""
    pts = np.asarray(points, dtype=int)
    Th = np.zeros((pts.size, hu))
    for r, p in enumerate(pts):
        for j in range(hu):
            if p - j >= 1:
                Th[r, j] = S[p - j]
    return Th


class EfficientMpc(LiveBounds):
    """Efficient MPC with coincidence points; an :class:`AxisController`.

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    model : DiscreteModel
        Internal model at ``config.ts_s``.
    config : EfficientMpcConfig
    limits : AxisLimits
        With policy "first", the output bound applies to y(k+1|k); with "horizon", to every
        coincidence point (Eq. 2.21).

    Notes
    -----
    ``predict_horizon`` (default True): fill ``AxisCommand.predicted`` on every step; when
    False, :meth:`predicted_horizon` gives the last step's prediction on demand.
    """

    predict_horizon: bool = True

    def __init__(
        self, axis: Axis, model: DiscreteModel, config: EfficientMpcConfig, limits: AxisLimits
    ) -> None:
        check_axis_model(axis, model, config.ts_s, "EfficientMpc")
        self.axis = axis
        self.config = config
        self.ts_s = config.ts_s
        self._init_bounds(model, limits)
        n = np.shape(model.A)[0]
        self.K = kalman_gain_dare(
            np.asarray(model.A), np.asarray(model.C), config.observer_q * np.eye(n),
            np.array([[config.observer_r]]), config.observer_alpha,
        )
        self._build_model(model)
        self.set_solver(config.solver)
        self.last_solution: Solution | None = None
        self._last_step: tuple[FloatArray, FloatArray, FloatArray, FloatArray, float,
                               FloatArray] | None = None
        self.reset(0.0, 0.0)

    def _build_model(self, model: DiscreteModel) -> None:
        cfg = self.config
        self._A = np.asarray(model.A, dtype=float)
        self._B = np.asarray(model.B, dtype=float)[:, 0]
        self._C = np.asarray(model.C, dtype=float)[0]
        hp = cfg.horizon
        self.S = step_response(model, hp)
        pts = np.asarray(cfg.coincidence_points, dtype=int)
        self._pts = pts
        self.Theta = theta_matrix(self.S, cfg.coincidence_points, cfg.hu)  # Eq. (2.11)
        self.Theta_all = theta_matrix(self.S, tuple(range(1, hp + 1)), cfg.hu)
        n = self._A.shape[0]
        Fe = np.zeros((hp + 1, n))  # C A^i, i = 0..hp: free response of the state
        Ai = np.eye(n)
        for i in range(hp + 1):
            Fe[i] = self._C @ Ai
            Ai = Ai @ self._A
        self._Fe_all = Fe[1:]
        self._Fe_pts = Fe[pts]
        self._S_pts = self.S[pts]
        self._decay = np.exp(-pts * cfg.ts_s / cfg.t_ref_s)  # Eq. (2.1)
        self._Hq = self.Theta.T @ self.Theta + cfg.r_w * np.eye(cfg.hu)
        self._build_constraints()

    def _build_constraints(self) -> None:
        cfg, lim = self.config, self._limits
        hu = cfg.hu
        first = cfg.constraint_policy == "first"
        ku = 1 if first else hu
        soft = lim.has_output_bounds and lim.y_soft
        nz = hu + (1 if soft else 0)
        n = self._A.shape[0]
        rows: list[FloatArray] = []
        b0: list[float] = []
        bu: list[float] = []
        bx: list[FloatArray] = []
        zx = np.zeros(n)

        def add(row: FloatArray, c0: float, cu: float, cx: FloatArray, slack: bool) -> None:
            r = np.zeros(nz)
            r[:hu] = row
            if slack:
                r[-1] = -1.0
            rows.append(r)
            b0.append(c0)
            bu.append(cu)
            bx.append(cx)

        # (2.19): amplitude, then W dU <= w: moves
        add_input_rows(lim, hu, ku, lambda row, c0, cu: add(row, c0, cu, zx, False))
        # (2.21): outputs, y = C A^P x + S(P) u_prev + Theta dU
        if first:
            yrows = theta_matrix(self.S, (1,), hu)
            yfx = self._Fe_all[:1]
            yfu = self.S[1:2]
        else:
            yrows, yfx, yfu = self.Theta, self._Fe_pts, self._S_pts
        for i in range(yrows.shape[0]):
            if lim.y_max is not None:
                add(yrows[i], lim.y_max, -yfu[i], -yfx[i], soft)
            if lim.y_min is not None:
                add(-yrows[i], -lim.y_min, yfu[i], yfx[i], soft)
        H = np.zeros((nz, nz))
        H[:hu, :hu] = self._Hq
        if soft:
            H[-1, -1] = lim.slack_weight
        self.H = H
        m = len(rows)
        self.A_qp = np.array(rows).reshape(m, nz)
        self._b0 = np.array(b0)
        self._bu = np.array(bu)
        self._Bx = np.array(bx).reshape(m, n)
        self._nz = nz

    # ------------------------------------------------------------ live changes
    def set_solver(self, name: str) -> None:
        """Switch the QP solver by name (state kept)."""
        resolved = resolve_solver_name(name, self.config.constraint_policy)
        if resolved == "closed-form" and self.config.constraint_policy != "first":
            raise ValueError("closed-form solver needs constraint_policy='first'")
        self.solver: QpSolver = make_solver(resolved)
        self.solver_name = resolved

    # ------------------------------------------------------------------ step
    def reset(self, y_meas: float, u_prev: float) -> None:
        """State at rest at ``y_meas``; input ``u_prev`` (all of it held by the MPC part)."""
        self.x_hat = np.zeros(self._A.shape[0])
        self.x_hat[0] = float(y_meas)
        self.u_prev = float(u_prev)  # the MPC part of the input
        self.u_int = 0.0  # the decentralised integral part
        self.u_applied = float(u_prev)

    def _setpoints(self, ref: AxisReference, idx: FloatArray) -> FloatArray:
        s = float(ref.setpoint)
        if ref.trajectory is None or np.size(ref.trajectory) == 0:
            return np.full(idx.shape, s)
        tr = np.asarray(ref.trajectory, dtype=float).reshape(-1)
        return tr[np.minimum(idx - 1, tr.size - 1)]

    def build_qp(
        self, x_hat: FloatArray, u_prev: float, y_meas: float, ref: AxisReference
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The constrained least-squares QP (2.22)-(2.23) as (H, f, A, b)."""
        yf = self._Fe_pts @ x_hat + self._S_pts * u_prev  # free response, Eq. (2.5)
        eps = float(ref.setpoint) - y_meas  # Eq. (2.2)
        r = self._setpoints(ref, self._pts) - self._decay * eps  # Eq. (2.4)
        f = np.zeros(self._nz)
        f[: self.config.hu] = -self.Theta.T @ (r - yf)
        b = self._b0 + self._bu * u_prev + self._Bx @ x_hat
        return self.H, f, self.A_qp, b

    def predicted_horizon(self) -> FloatArray | None:
        """Predicted outputs of the last step over the horizon, Eq. (2.5) plus Theta dU, or
        None before the first step. Equal to that step's ``AxisCommand.predicted``."""
        if self._last_step is None:
            return None
        Fe, S, Th, x, u_prev, dU = self._last_step
        return Fe @ x + S[1:] * u_prev + Th @ dU

    def update(self, t_s: float, y_meas: float, ref: AxisReference) -> AxisCommand:
        """One step: QP for the moves, apply the first within the hard bounds, observer."""
        y = checked_measurement(y_meas, ref)
        lim = self._limits
        x = self.x_hat
        H, f, A, b = self.build_qp(x, self.u_prev, y, ref)
        sol = self.solver.solve(H, f, A, b)
        self.last_solution = sol
        z = sol.du if all_finite(sol.du) else np.zeros(self._nz)
        du_mpc = min(max(float(z[0]), lim.du_min), lim.du_max)
        u_mpc = min(max(self.u_prev + du_mpc, lim.u_min), lim.u_max)
        if self.config.integral_gain > 0.0:
            u_int_new = self.u_int + self.config.integral_gain * self.ts_s * (
                float(ref.setpoint) - y
            )
            if lim.u_min < u_mpc + u_int_new < lim.u_max:  # anti-windup: freeze on a bound
                self.u_int = u_int_new
        u_applied_prev = self.u_applied
        u = min(max(u_mpc + self.u_int, lim.u_min), lim.u_max)
        dU = z[: self.config.hu]
        self._last_step = (self._Fe_all, self.S, self.Theta_all, x, self.u_prev, dU)
        predicted = self.predicted_horizon() if self.predict_horizon else None
        est = (float(x[0]), float(x[1]) if x.size > 1 else 0.0)
        # Eq. (2.42): predictor-form observer driven by the MPC's own input; the decentralised
        # integral part is outside the MPC (seen by it as a disturbance)
        innov = y - float(self._C @ x)
        self.x_hat = self._A @ x + self._B * u_mpc + self.K[:, 0] * innov
        self.u_prev = u_mpc
        self.u_applied = u
        du = u - u_applied_prev
        return AxisCommand(u=u, du=du, solution=sol, predicted=predicted, estimate=est)
