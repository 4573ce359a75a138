"""Integral-action MPC of one axis, thesis Eq. (2.24)-(2.37), observer Eq. (2.52).

Decision variable: dU = [du(k), ..., du(k+Nc-1)] (plus one slack v when the output bounds
are soft, Eq. 2.35). The QP is min 0.5 z'Hz + f'z s.t. A z <= b with (J of Eq. 2.33 halved)

    H = Phi'Phi + r_w I            f = -Phi'(Rs - F x)       (+ 0.5 slack_weight v^2)

Everything that does not change per step (F, Phi, H, the constraint matrix A and the affine
maps giving f and b from x, u_prev and the set-points) is built once; per step only f and b
are formed and the solver is called.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from onboard.control.config import AxisLimits, MpcConfig
from onboard.control.observer import augment, kalman_gain_dare
from onboard.control.qp import all_finite, make_solver
from onboard.control.types import (
    Axis,
    AxisCommand,
    AxisController,
    AxisControllerBase,
    AxisReference,
    DiscreteModel,
    FloatArray,
    QpSolver,
    Solution,
)


def prediction_matrices(
    A: FloatArray, B: FloatArray, C: FloatArray, np_: int, nc: int
) -> tuple[FloatArray, FloatArray]:
    """F and Phi of Eq. (2.31) for a single-input single-output (augmented) model.

    Returns
    -------
    F : ndarray (np_, n)
        Rows C A^i, i = 1..np_.
    Phi : ndarray (np_, nc)
        Phi[i, j] = C A^(i-j) B for i >= j (0-based), else 0.
    """
    n = A.shape[0]
    F = np.zeros((np_, n))
    markov = np.zeros(np_)  # C A^i B, i = 0..np_-1
    Ai = np.eye(n)
    for i in range(np_):
        markov[i] = (C @ Ai @ B).item()
        Ai = Ai @ A
        F[i] = (C @ Ai).ravel()
    Phi = np.zeros((np_, nc))
    for j in range(nc):
        Phi[j:, j] = markov[: np_ - j]
    return F, Phi


def resolve_solver_name(name: str, policy: str) -> str:
    """``"auto"``: the closed form for first-move constraints, DAQP for the horizon."""
    if name != "auto":
        return name
    return "closed-form" if policy == "first" else "daqp"


def _clip_move(u_prev: float, du: float, lim: AxisLimits) -> tuple[float, float]:
    """Apply hard bounds: du into [du_min, du_max], then u into [u_min, u_max] (u wins)."""
    du = min(max(du, lim.du_min), lim.du_max)
    u = min(max(u_prev + du, lim.u_min), lim.u_max)
    return u, u - u_prev


def check_axis_model(axis: str, model: DiscreteModel, ts_s: float, kind: str) -> None:
    """The constructor checks both MPCs share: a known axis, the model at the controller's
    sample time ``ts_s`` (s), single input and single output (``kind`` names the class)."""
    if axis not in ("north", "east", "alt"):
        raise ValueError(f"unknown axis {axis!r}")
    if abs(model.ts_s - ts_s) > 1e-12:
        raise ValueError(f"model.ts_s={model.ts_s} differs from config.ts_s={ts_s}")
    if np.shape(model.B)[1] != 1 or np.shape(model.C)[0] != 1:
        raise ValueError(f"{kind} is single-input single-output")


def checked_measurement(y_meas: float, ref: AxisReference) -> float:
    """``y_meas`` as a float; ValueError if it or ``ref.setpoint`` is not finite."""
    y = float(y_meas)
    if not math.isfinite(y):
        raise ValueError(f"y_meas must be finite, got {y_meas}")
    if not math.isfinite(float(ref.setpoint)):
        raise ValueError(f"ref.setpoint must be finite, got {ref.setpoint}")
    return y


def add_input_rows(
    lim: AxisLimits, nc: int, ku: int, add: Callable[[FloatArray, float, float], None]
) -> None:
    """The input rows of both MPCs' constraints, for the first ``ku`` of ``nc`` moves:
    amplitude u(k+i) = u_prev + C2 dU within [u_min, u_max] (M1, N1; Eq. 2.19), then the
    moves du(k+i) within [du_min, du_max] (M2, N2; Eq. 2.34). Infinite bounds give no row.
    ``add(row, c0, cu)`` takes ``row @ dU <= c0 + cu * u_prev``."""
    C2 = np.tril(np.ones((nc, nc)))
    for i in range(ku):  # amplitude
        if math.isfinite(lim.u_max):
            add(C2[i], lim.u_max, -1.0)
        if math.isfinite(lim.u_min):
            add(-C2[i], -lim.u_min, 1.0)
    for i in range(ku):  # moves
        e = np.zeros(nc)
        e[i] = 1.0
        if math.isfinite(lim.du_max):
            add(e, lim.du_max, 0.0)
        if math.isfinite(lim.du_min):
            add(-e, -lim.du_min, 0.0)


class LiveBounds(AxisControllerBase):
    """What both MPCs share: live bound and fault-notice changes (state kept) and the observer
    hand-over of a live rebuild.

    The host class provides ``_limits_nominal``, ``_effectiveness``, ``_relax``,
    ``_model_nominal``, ``_build_model(model)``, ``_build_constraints()`` and ``x_hat``.
    """

    x_hat: FloatArray
    _limits_nominal: AxisLimits
    _limits: AxisLimits
    _effectiveness: float
    _relax: bool
    _model_nominal: DiscreteModel

    def _build_model(self, model: DiscreteModel) -> None: ...  # pragma: no cover

    def _build_constraints(self) -> None: ...  # pragma: no cover

    def _init_bounds(self, model: DiscreteModel, limits: AxisLimits) -> None:
        """Nominal model and bounds, no fault notice (the constructors' common state)."""
        self._model_nominal = model
        self._limits_nominal = limits
        self._limits = limits
        self._effectiveness = 1.0
        self._relax = True

    def set_limits(self, limits: AxisLimits) -> None:
        """New bounds (state kept). Effectiveness relaxation, if any, is re-applied."""
        self._limits_nominal = limits
        self._apply_limits()

    def _apply_limits(self) -> None:
        lim = self._limits_nominal
        if self._relax and self._effectiveness != 1.0:
            lim = lim.scaled_du(1.0 / self._effectiveness)
        self._limits = lim
        self._build_constraints()

    def set_effectiveness(self, effectiveness: float, relax_du: bool = True) -> None:
        """Fault notice, section 4.4.2: B_m -> e B_m (nominal B); du bounds / e if relax_du."""
        e = float(effectiveness)
        if not (0.0 < e <= 1.0):
            raise ValueError(f"effectiveness must be in (0, 1], got {effectiveness}")
        self._effectiveness = e
        self._relax = relax_du
        nom = self._model_nominal
        self._model = dataclasses.replace(nom, B=np.asarray(nom.B, dtype=float) * e)
        self._build_model(self._model)
        self._apply_limits()

    @property
    def limits(self) -> AxisLimits:
        return self._limits

    def carry_observer(self, old: AxisController) -> None:
        """Keep the observer's estimate across a live rebuild of the same kind of controller.

        A rebuild from rest (dx_m = 0) dropped the estimated increments and bumped the vehicle
        (1-5 cm in altitude) on every parameter change, even a solver switch.
        """
        if (
            type(old) is type(self)
            and isinstance(old, LiveBounds)
            and np.shape(old.x_hat) == np.shape(self.x_hat)
        ):
            self.x_hat = np.array(old.x_hat, dtype=float)


class IntegralMpc(LiveBounds):
    """Integral-action MPC (centralised design) of one axis; an :class:`AxisController`.

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    model : DiscreteModel
        Plant model x_m(k+1) = A_m x_m + B_m u, y = C_m x_m at ``config.ts_s``.
    config : MpcConfig
    limits : AxisLimits

    Notes
    -----
    The observer is Eq. (2.52) on the augmented model (predictor form): the move at step k
    uses x_hat(k); afterwards x_hat(k+1) = A x_hat + B du + K (y(k) - C x_hat). K is the
    alpha-circle Kalman gain (DARE, Eq. 2.49-2.51).

    ``set_effectiveness(e, relax_du=True)`` scales B_m by e (relative to the nominal model)
    and divides the du bounds by e (section 4.4.2: "relaxes ... accordingly"), so a 10 % loss
    gives 11 % wider du bounds.

    ``predict_horizon`` (default True): fill ``AxisCommand.predicted`` on every step. A caller
    that wants the horizon only now and then (the autopilot's 5 Hz telemetry) sets it False and
    calls :meth:`predicted_horizon` when it needs the last step's prediction.
    """

    predict_horizon: bool = True

    def __init__(
        self, axis: Axis, model: DiscreteModel, config: MpcConfig, limits: AxisLimits
    ) -> None:
        check_axis_model(axis, model, config.ts_s, "IntegralMpc")
        self.axis = axis
        self.config = config
        self.ts_s = config.ts_s
        self._init_bounds(model, limits)
        self._model = model
        self._build_model(model)
        A, _, C = self._aug
        n = A.shape[0]
        self.K = kalman_gain_dare(
            A, C, config.observer_q * np.eye(n), np.array([[config.observer_r]]),
            config.observer_alpha,
        )
        self._build_constraints()
        self.set_solver(config.solver)
        self.last_solution: Solution | None = None
        self._last_step: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        self.reset(0.0, 0.0)

    # ----------------------------------------------------------------- setup
    def _build_model(self, model: DiscreteModel) -> None:
        A, B, C = augment(model)  # Eq. (2.28)
        self._aug = (A, B, C)
        cfg = self.config
        F, Phi = prediction_matrices(A, B, C, cfg.np_, cfg.nc)  # Eq. (2.31)
        self.F, self.Phi = F, Phi
        self._PhiT = np.ascontiguousarray(Phi.T)
        self._PhiT_F = Phi.T @ F
        self._PhiT_1 = Phi.sum(axis=0)
        self._Hu = Phi.T @ Phi + cfg.r_w * np.eye(cfg.nc)  # Eq. (2.33)
        # velocity recovery from the position increment (see estimate in update)
        Am = np.asarray(model.A, dtype=float)
        Bm = np.asarray(model.B, dtype=float)
        self._Am_inv = np.linalg.inv(Am)
        self._AinvB0 = float((self._Am_inv @ Bm)[0, 0])
        I_minus = np.eye(Am.shape[0]) - self._Am_inv
        self._vel_row = I_minus[0]
        self._vel_r = (float(I_minus[0, 0]), float(I_minus[0, 1]) if I_minus.shape[1] > 1 else 0.0)
        self._obs_M: FloatArray | None = None  # built with K, see _observer_matrix

    _QP_FIELDS = ("_nz", "_soft", "_y_rows", "H", "A_qp", "_b0", "_bu", "_Bx", "_f_x", "_f_r",
                  "_f_1", "_Mf", "_Mb")

    def _build_constraints(self) -> None:
        """The QP of the configured bounds and, when the output bounds are hard, its soft twin.

        Hard output bounds (Eq. 2.37) can be infeasible (the output already outside its band, or
        not reachable within one move): then the step is re-solved with the same bounds made soft
        (Eq. 2.35), which keeps u and du within their hard bounds and moves y back toward its
        band as fast as they allow. That is the documented fallback for ``"infeasible"``.
        """
        self._soft_twin: dict[str, object] | None = None
        if self._limits.has_output_bounds and not self._limits.y_soft:
            self._assemble(force_soft=True)
            self._soft_twin = {k: getattr(self, k) for k in self._QP_FIELDS}
        self._assemble(force_soft=False)

    def _assemble(self, force_soft: bool) -> None:
        """Rows of A z <= b with b = b0 + bu * u_prev + Bx @ x (Eq. 2.37), finite rows only."""
        cfg, lim = self.config, self._limits
        nc, np_ = cfg.nc, cfg.np_
        first = cfg.constraint_policy == "first"
        ku = 1 if first else nc
        ky = 1 if first else np_
        soft = lim.has_output_bounds and (lim.y_soft or force_soft)
        nz = nc + (1 if soft else 0)
        n = self._aug[0].shape[0]
        rows: list[FloatArray] = []
        b0: list[float] = []
        bu: list[float] = []
        bx: list[FloatArray] = []
        zero_x = np.zeros(n)

        def add(row: FloatArray, c0: float, cu: float, cx: FloatArray) -> None:
            r = np.zeros(nz)
            r[:nc] = row
            rows.append(r)
            b0.append(c0)
            bu.append(cu)
            bx.append(cx)

        # M1, N1: amplitude, u(k+i) = u_prev + C2 dU; M2, N2: moves, Eq. (2.34)
        add_input_rows(lim, nc, ku, lambda row, c0, cu: add(row, c0, cu, zero_x))
        self._y_rows: list[int] = []
        for i in range(ky):  # M3, N3: outputs (thesis N3 repeats Y^min: a typo, Y^max here)
            if lim.y_max is not None:
                self._y_rows.append(len(rows))
                add(self.Phi[i], lim.y_max, 0.0, -self.F[i])
                if soft:
                    rows[-1][-1] = -1.0  # Eq. (2.35): y <= y_max + v
            if lim.y_min is not None:
                self._y_rows.append(len(rows))
                add(-self.Phi[i], -lim.y_min, 0.0, self.F[i])
                if soft:
                    rows[-1][-1] = -1.0  # y >= y_min - v
        self._nz = nz
        self._soft = soft
        H = np.zeros((nz, nz))
        H[:nc, :nc] = self._Hu
        if soft:
            H[-1, -1] = lim.slack_weight
        self.H = H
        m = len(rows)
        self.A_qp = np.array(rows).reshape(m, nz)
        self._b0 = np.array(b0)
        self._bu = np.array(bu)
        self._Bx = np.array(bx).reshape(m, n)
        self._f_x = np.zeros((nz, n))
        self._f_x[:nc] = self._PhiT_F
        self._f_r = np.zeros((nz, np_))
        self._f_r[:nc] = -self._PhiT
        self._f_1 = np.zeros(nz)
        self._f_1[:nc] = -self._PhiT_1
        # Per step, f and b are each one mat-vec on v = [x, setpoint, u_prev, 1]:
        # f = f_x x + f_1 r (constant set-point) and b = b0 + bu u_prev + Bx x (Eq. 2.33, 2.37)
        self._Mf = np.hstack([self._f_x, self._f_1[:, None], np.zeros((nz, 2))])
        self._Mb = np.hstack([self._Bx, np.zeros((m, 1)), self._bu[:, None], self._b0[:, None]])

    # ------------------------------------------------------------ live changes
    def set_solver(self, name: str) -> None:
        """Switch the QP solver by name (state kept). "auto" as in :class:`MpcConfig`."""
        resolved = resolve_solver_name(name, self.config.constraint_policy)
        solver = make_solver(resolved)
        if resolved == "closed-form" and self.config.constraint_policy != "first":
            raise ValueError("closed-form solver needs constraint_policy='first'")
        self.solver: QpSolver = solver
        self.solver_name = resolved
        self._twin_solver: QpSolver = make_solver(resolved)  # own set-up for the soft twin

    def note_input_offset(self, offset: float) -> None:
        """The achieved input is ``offset`` above the model's (see ``AxisController``).

        In the velocity form the observer holds the state increments dx_m(k) = x_m(k) - x_m(k-1);
        an achieved input (the lag state, last in x_m) ``offset`` above what the model believes,
        decaying with no new move, adds (A_m - I) [0, .., offset] to them. Without a lag state
        (``MPC_LAG_*_S`` 0) the input acts at once and there is nothing to add.
        """
        Am = np.asarray(self._model.A, dtype=float)
        n = Am.shape[0]
        if n < 3 or not math.isfinite(offset):
            return
        x = np.zeros(n)
        x[-1] = offset
        self.x_hat[:n] = self.x_hat[:n] + (Am - np.eye(n)) @ x

    # ------------------------------------------------------------------ step
    def reset(self, y_meas: float, u_prev: float) -> None:
        """Observer at rest at ``y_meas`` (dx_m = 0), last input ``u_prev``."""
        n = self._aug[0].shape[0]
        self.x_hat = np.zeros(n)
        self.x_hat[-1] = float(y_meas)
        self.u_prev = float(u_prev)

    def setpoints(self, ref: AxisReference) -> FloatArray | None:
        """Set-points over k+1..k+Np from ``ref.trajectory`` (last value held), or None."""
        if ref.trajectory is None:
            return None
        tr = np.asarray(ref.trajectory, dtype=float).reshape(-1)
        np_ = self.config.np_
        if tr.size == 0:
            return None
        if tr.size >= np_:
            return tr[:np_]
        return np.concatenate([tr, np.full(np_ - tr.size, tr[-1])])

    def build_qp(
        self, x_aug: FloatArray, u_prev: float, ref: AxisReference
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The QP (H, f, A, b) of Eq. (2.33)/(2.37) for state ``x_aug`` and input ``u_prev``.

        H and A are the controller's cached arrays (do not modify them); f and b are new.
        """
        n = self._aug[0].shape[0]
        v = np.empty(n + 3)
        v[:n] = x_aug
        v[n + 1] = u_prev
        v[n + 2] = 1.0
        if ref.trajectory is None:
            v[n] = ref.setpoint
            return self.H, self._Mf @ v, self.A_qp, self._Mb @ v
        rs = self.setpoints(ref)
        v[n] = 0.0
        f = self._Mf @ v
        if rs is None:
            f += self._f_1 * float(ref.setpoint)
        else:
            f += self._f_r @ rs
        return self.H, f, self.A_qp, self._Mb @ v

    def _observer_matrix(self) -> FloatArray:
        """[A | B | K] of Eq. (2.52), so x_hat(k+1) = M [x_hat; du; y - C x_hat] is one mat-vec."""
        Aa, Ba, _ = self._aug
        M = np.hstack([Aa, Ba[:, :1], self.K[:, :1]])
        self._obs_M = M
        self._obs_src = (Aa, self.K)
        return M

    def predicted_horizon(self) -> FloatArray | None:
        """Predicted outputs y(k+1..k+Np) = F x_hat(k) + Phi dU of the last step (Eq. 2.30),
        or None before the first step. Equal to that step's ``AxisCommand.predicted``."""
        if self._last_step is None:
            return None
        F, Phi, x, dU = self._last_step
        return F @ x + Phi @ dU

    def update(self, t_s: float, y_meas: float, ref: AxisReference) -> AxisCommand:
        """One MPC step: solve, apply the first move within the hard bounds, update observer."""
        y = checked_measurement(y_meas, ref)
        x = self.x_hat
        u_prev = self.u_prev
        H, f, A, b = self.build_qp(x, u_prev, ref)
        sol = self.solver.solve(H, f, A, b)
        if sol.status == "infeasible" and self._soft_twin is not None:
            hard = {k: getattr(self, k) for k in self._QP_FIELDS}
            for k, v in self._soft_twin.items():
                setattr(self, k, v)
            try:
                H2, f2, A2, b2 = self.build_qp(x, u_prev, ref)
                soft = self._twin_solver.solve(H2, f2, A2, b2)
            finally:
                for k, v in hard.items():
                    setattr(self, k, v)
            if soft.status == "optimal":
                # Still "infeasible" (the hard bounds could not be met); du from the soft twin.
                sol = Solution(soft.du[: self.config.nc], "infeasible",
                               sol.iterations + soft.iterations,
                               sol.solve_time_s + soft.solve_time_s, soft.active_set)
        self.last_solution = sol
        z = sol.du
        if not all_finite(z):
            z = np.zeros_like(z)
        # fallback on failure: the unconstrained first move clipped into the hard interval
        lim = self._limits
        du = min(max(float(z[0]), lim.du_min), lim.du_max)
        u = min(max(u_prev + du, lim.u_min), lim.u_max)
        du = u - u_prev
        dU = z[: self.config.nc]
        self._last_step = (self.F, self.Phi, x, dU)
        predicted = self.F @ x + self.Phi @ dU if self.predict_horizon else None
        # estimate [position, velocity] from x_hat(k) = [dx_m(k); y(k)]
        xl = x.tolist()
        pos = xl[-1]
        r0, r1 = self._vel_r
        vel = (xl[0] - self._AinvB0 * u_prev - r0 * pos) / r1 if r1 else 0.0
        # Eq. (2.52): observer with the applied move, x_hat(k+1) = A x + B du + K (y - C x),
        # C = [0 ... 0 1] (Eq. 2.28)
        M = self._obs_M
        if M is None or self._obs_src[0] is not self._aug[0] or self._obs_src[1] is not self.K:
            M = self._observer_matrix()
        n = len(xl)
        w = np.empty(n + 2)
        w[:n] = x
        w[n] = du
        w[n + 1] = y - pos
        self.x_hat = M @ w
        self.u_prev = u
        return AxisCommand(u=u, du=du, solution=sol, predicted=predicted, estimate=(pos, vel))
