"""Default tuning of the baseline controllers (PID, GS-PID, LQR tracker) for the thesis
vehicle (Table 3.1: m 1.4 kg; payload 0.3 kg, section 4.3.3).

PID gains: pole placement on the double integrator y'' = b u of Eq. (3.9)-(3.11)
(b = g for north/east with u = sin of tilt, b = 1/m for alt with u = Lift N). With the
derivative on the measurement the closed loop is s^3 + b kd s^2 + b kp s + b ki; a triple
pole at -p gives::

    kd = 3 p / b,   kp = 3 p^2 / b,   ki = p^3 / b.

The PI zero at -ki/kp = -p/3 would overshoot ~13 % (p = 1.5); a set-point weight beta = 0.5
on the P term moves it to -2p/3 and leaves ~1 %. With p = 1.5 rad/s (north/east, a decade
below the ~10 rad/s attitude loop) and p = 2 rad/s (alt) a 1 m step settles to 2 % in ~2.9 s
and ~2.4 s on the reduced model at ts 0.05 s (computed in /tests/closed_loop/
test_baselines_step.py with an independent plant).

Bounds: north/east |u| <= sin(15 deg) (the flight envelope of section 3.2); alt Lift in
(-12, +4) N as the thesis's Phase I MPC, so the baselines fly under the same actuator limits.

LQR weights (Bryson-like, tuned on the same step): north/east Q = diag(10, 4, 10), R = 100;
alt Q = diag(10, 4, 10), R = 0.25. The integral state charges during the saturated rise, so
the tracker overshoots ~20 % on a 1 m step and settles in ~5 s; a take-off overshoot is what
the thesis reports of its baselines, too.
"""

from __future__ import annotations

import math

from onboard.control.lqr import LqrTrackerConfig
from onboard.control.pid import PidConfig
from onboard.control.types import Axis
from qball_common.constants import G_M_S2

MASS_KG = 1.4  # Table 3.1
PAYLOAD_KG = 0.3  # section 4.3.3 (design default)
TILT_MAX_RAD = math.radians(15.0)  # envelope, section 3.2
SIN_TILT_MAX = math.sin(TILT_MAX_RAD)
LIFT_MIN_N = -12.0  # Phase I bounds, DESIGN.md section 4
LIFT_MAX_N = 4.0
POLE_XY_RAD_S = 1.5
POLE_ALT_RAD_S = 2.0


def _bounds(axis: Axis) -> tuple[float, float]:
    if axis == "alt":
        return LIFT_MIN_N, LIFT_MAX_N
    if axis in ("north", "east"):
        return -SIN_TILT_MAX, SIN_TILT_MAX
    raise ValueError(f"unknown axis {axis!r}")


def pid_pole_placement(
    axis: Axis,
    pole_rad_s: float,
    mass_kg: float = MASS_KG,
    ts_s: float = 0.05,
    u_trim: float = 0.0,
    setpoint_weight: float = 0.5,
) -> PidConfig:
    """PID with a triple closed-loop pole at ``-pole_rad_s`` on y'' = b u (see module doc).

    Parameters
    ----------
    axis : {"north", "east", "alt"}
    pole_rad_s : float
        p (rad/s), > 0.
    mass_kg : float
        Mass the gains are designed for (kg); alt only.
    ts_s : float
        Sample time (s).
    u_trim : float
        Feed-forward (input units), e.g. the payload weight in N for alt.
    setpoint_weight : float
        beta on the set-point in the P term.
    """
    if not (math.isfinite(pole_rad_s) and pole_rad_s > 0):
        raise ValueError(f"pole_rad_s must be > 0, got {pole_rad_s}")
    if not (math.isfinite(mass_kg) and mass_kg > 0):
        raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
    b = 1.0 / mass_kg if axis == "alt" else G_M_S2
    u_min, u_max = _bounds(axis)
    p = pole_rad_s
    return PidConfig(
        kp=3 * p * p / b,
        ki=p**3 / b,
        kd=3 * p / b,
        ts_s=ts_s,
        u_min=u_min,
        u_max=u_max,
        deriv_tau_s=0.05,
        anti_windup="back_calculation",
        kb=p,
        setpoint_weight=setpoint_weight,
        u_trim=u_trim,
    )


def default_pid_config(axis: Axis, mass_kg: float = MASS_KG, ts_s: float = 0.05) -> PidConfig:
    """The single-PID baseline of one axis (module doc for the design)."""
    pole = POLE_ALT_RAD_S if axis == "alt" else POLE_XY_RAD_S
    return pid_pole_placement(axis, pole, mass_kg, ts_s)


def default_gs_pid_configs(
    axis: Axis,
    mass_kg: float = MASS_KG,
    payload_kg: float = PAYLOAD_KG,
    ts_s: float = 0.05,
) -> dict[float, PidConfig]:
    """Schedule {mass_kg: PidConfig} for :class:`~onboard.control.pid.GainScheduledPid`.

    Two points: empty (``mass_kg``) and with payload (``mass_kg + payload_kg``). At each point
    the gains are the pole placement for that mass; on alt the loaded point also carries the
    payload weight ``payload_kg * g`` (N) as trim, because Lift is referenced to the nominal
    mass (Lift = 4T - m g with m = ``mass_kg``): at release the trim steps out instead of
    having to be unwound by the integrator (the 73 % -> 13.6 % of Fig. 4.22-4.23).
    """
    if payload_kg < 0:
        raise ValueError(f"payload_kg must be >= 0, got {payload_kg}")
    pole = POLE_ALT_RAD_S if axis == "alt" else POLE_XY_RAD_S
    loaded = mass_kg + payload_kg
    trim = payload_kg * G_M_S2 if axis == "alt" else 0.0
    return {
        mass_kg: pid_pole_placement(axis, pole, mass_kg, ts_s),
        loaded: pid_pole_placement(axis, pole, loaded, ts_s, u_trim=trim),
    }


def default_lqr_config(axis: Axis, ts_s: float = 0.05) -> LqrTrackerConfig:
    """The App. A tracker's weights for one axis (module doc)."""
    u_min, u_max = _bounds(axis)
    r = 0.25 if axis == "alt" else 100.0
    return LqrTrackerConfig(
        q_pos=10.0, q_vel=4.0, q_int=10.0, r=r, ts_s=ts_s, u_min=u_min, u_max=u_max
    )
