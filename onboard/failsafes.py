"""The failsafes as a rule table: a trigger (a measured signal against a parameter), the action,
and how a rule re-arms. ``FailsafeMonitor.check`` evaluates one phase of the table in order and
hands each transition to the core, which applies it before the next rule is evaluated.

Two phases (DESIGN section 2's two clocks): ``LINK`` rules run every tick on wall-clock ages,
``VEHICLE`` rules on control ticks from the estimate. Both act only armed and flying. The
vehicle-link watchdog (no emulator frame for ``FS_SIM_TMO_S``) is separate: it watches the link
whether or not the vehicle flies, and only a new frame clears it.

Pure: no MAVLink, no clock; the signals come in as numbers.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Mapping

from onboard.estimator import Estimate
from onboard.params import ParamStore
from onboard.state import Severity
from qball_common.ids import MODES


class Phase(enum.Enum):
    LINK = "link"  # wall clock, every tick
    VEHICLE = "vehicle"  # vehicle time, control ticks


class Action(enum.Enum):
    LOITER = "LOITER"  # hold where the vehicle is
    LAND = "LAND"
    LOITER_AT_FENCE = "LOITER at the fence"  # hold at the fence edge nearest the breach
    LEVEL = "attitude recovery"  # outer loops bypassed, the attitude loop levels the vehicle


ACTION_MODES = {Action.LOITER: MODES["LOITER"], Action.LAND: MODES["LAND"],
                Action.LOITER_AT_FENCE: MODES["LOITER"]}


class Rearm(enum.Enum):
    CLEAR = "clear"  # fires once, re-arms when the signal is back within its threshold
    NEVER = "never"  # fires once per process
    MODE = "mode"  # fires whenever tripped unless the action's mode is in effect
    HYSTERESIS = "hysteresis"  # fires once; clears (and says so) below clear_factor * clear_param


def fence_margin_m(params: ParamStore) -> float:
    """The fence's hysteresis (m): a breach re-arms only this far back inside; the recovery
    target is 1.5 margins inside. FENCE_MARGIN_M, at most a third of the fence's size."""
    return min(params["FENCE_MARGIN_M"], params["FENCE_XY_M"] / 3.0, params["FENCE_ALT_M"] / 3.0)


def fence_violation(north_m: float, east_m: float, alt_m: float, home: tuple[float, float],
                    params: ParamStore, always: bool = False) -> str | None:
    """Why a target (NED m, altitude m) is outside the fence box around ``home``, or None
    (also None with FENCE_ENABLE 0 unless ``always``)."""
    fence, ceiling = params["FENCE_XY_M"], params["FENCE_ALT_M"]
    if not (always or params.get_int("FENCE_ENABLE")):
        return None
    d = max(abs(north_m - home[0]), abs(east_m - home[1]))
    if d > fence:
        return f"{d:.1f} m from home > FENCE_XY_M {fence:g}"
    if alt_m > ceiling:
        return f"alt {alt_m:.1f} m > FENCE_ALT_M {ceiling:g}"
    if alt_m < 0.0:
        return f"alt {alt_m:.1f} m below the floor"
    return None


@dataclasses.dataclass(frozen=True, slots=True)
class Rule:
    """One failsafe. Trips when ``signal`` > ``threshold`` (``above``) or < it; a parameter
    ``enable`` (None: always on) gates it, and ``off_at_zero`` makes a threshold of 0 mean off.
    ``text`` is the STATUSTEXT (``{value}`` the signal), ``why`` the mode change's reason."""

    name: str
    phase: Phase
    signal: str
    threshold: str | None  # the parameter; None: the signal is a margin, tripping above 0
    action: Action
    rearm: Rearm
    text: str
    why: str = "failsafe"
    above: bool = True
    enable: str | None = None
    off_at_zero: bool = False
    severity: Severity = Severity.CRITICAL
    clear_param: str | None = None
    clear_factor: float = 1.0
    clear_text: str = ""
    clear_at: Callable[[ParamStore], float] | None = None  # HYSTERESIS: the clear level itself


FAILSAFES: tuple[Rule, ...] = (
    Rule("setpoint stream", Phase.LINK, "sp_age_s", "FS_SP_TMO_S", Action.LOITER, Rearm.CLEAR,
         "failsafe: setpoint stream lost -> LOITER", severity=Severity.WARNING),
    Rule("ground link", Phase.LINK, "gcs_age_s", "FS_GCS_TMO_S", Action.LAND, Rearm.MODE,
         "failsafe: ground link lost -> LAND", enable="FS_GCS_ENABLE"),
    Rule("tilt", Phase.VEHICLE, "tilt_rad", "FS_TILT_RAD", Action.LEVEL, Rearm.HYSTERESIS,
         "failsafe: tilt {value:.2f} rad -> attitude recovery",
         clear_param="ENV_TILT_RAD", clear_factor=0.5, clear_text="attitude recovered"),
    Rule("geofence", Phase.VEHICLE, "fence_excess_m", None, Action.LOITER_AT_FENCE,
         Rearm.HYSTERESIS, "failsafe: geofence -> LOITER", why="fence", enable="FENCE_ENABLE",
         clear_text="geofence: back inside", clear_at=lambda p: -fence_margin_m(p)),
    Rule("battery", Phase.VEHICLE, "battery_v", "FS_BATT_V", Action.LAND, Rearm.NEVER,
         "failsafe: battery {value:.2f} V -> LAND", why="battery", above=False,
         off_at_zero=True),
)


@dataclasses.dataclass(frozen=True, slots=True)
class Transition:
    """A rule fired (``cleared`` False) or cleared, with the signal's value then."""

    rule: Rule
    value: float
    cleared: bool = False

    @property
    def text(self) -> str:
        return self.rule.clear_text if self.cleared else self.rule.text.format(value=self.value)


def link_signals(
    wall_s: float, sp_age_from: float | None, gcs_heard_wall: float | None
) -> dict[str, float | None]:
    """Wall-clock ages (s): of the set-point stream (None unless one is flying the vehicle in
    GUIDED) and of the ground's last heartbeat (None before the first)."""
    return {
        "sp_age_s": None if sp_age_from is None else wall_s - sp_age_from,
        "gcs_age_s": None if gcs_heard_wall is None else wall_s - gcs_heard_wall,
    }


def vehicle_signals(
    est: Estimate, home: tuple[float, float], battery_v: float, params: ParamStore
) -> dict[str, float | None]:
    """Tilt (rad: the larger of |roll|, |pitch|), how far the vehicle is outside the fence box
    (m, > 0 outside) and the pack voltage (V, None when not finite)."""
    fence, ceiling = params["FENCE_XY_M"], params["FENCE_ALT_M"]
    n, e = est.pos_ned_m[0] - home[0], est.pos_ned_m[1] - home[1]
    excess = [abs(n) - fence, abs(e) - fence, est.alt_m - ceiling]
    return {
        "tilt_rad": max(abs(est.euler_rad[0]), abs(est.euler_rad[1])),
        "fence_excess_m": max((x for x in excess if not math.isnan(x)), default=-math.inf),
        "battery_v": battery_v if math.isfinite(battery_v) else None,
    }


class FailsafeMonitor:
    """The latches of the rule table; ``active(name)`` is whether a rule holds now."""

    def __init__(self, rules: tuple[Rule, ...] = FAILSAFES) -> None:
        self.rules = rules
        self._latched = {r.name: False for r in rules}

    def active(self, name: str) -> bool:
        return self._latched[name]

    def check(
        self,
        phase: Phase,
        signals: Mapping[str, float | None],
        params: ParamStore,
        mode: Callable[[], int],
        apply: Callable[[Transition], None],
    ) -> None:
        """The rules of ``phase`` in table order, each transition applied before the next rule
        is evaluated (an action may change the mode the next rule looks at)."""
        for rule in self.rules:
            if rule.phase is phase:
                t = self.evaluate(rule, signals[rule.signal], params, mode())
                if t is not None:
                    apply(t)

    def evaluate(
        self, rule: Rule, value: float | None, params: ParamStore, mode: int
    ) -> Transition | None:
        """One rule against its signal ``value`` (None: not measured now) in flight ``mode``."""
        if rule.enable is not None and not params.get_int(rule.enable):
            return None  # switched off: its latch is left as it was
        latched = self._latched[rule.name]
        if rule.rearm is Rearm.HYSTERESIS and latched:
            if rule.clear_at is not None:
                clear = rule.clear_at(params)
            else:
                assert rule.clear_param is not None
                clear = rule.clear_factor * params[rule.clear_param]
            if value is None or not value < clear:
                return None
            self._latched[rule.name] = False
            return Transition(rule, value, cleared=True)
        limit = 0.0 if rule.threshold is None else params[rule.threshold]
        if (
            value is None
            or (rule.off_at_zero and not limit > 0)
            or not (value > limit if rule.above else value < limit)
        ):
            if rule.rearm is Rearm.CLEAR:
                self._latched[rule.name] = False
            return None
        if rule.rearm is Rearm.MODE:
            return None if mode == ACTION_MODES.get(rule.action) else Transition(rule, value)
        if latched:
            return None
        self._latched[rule.name] = True
        return Transition(rule, value)


CRASH_FLOOR_M = 0.15  # "on the floor": below this altitude (a fallen vehicle bounces a little)


@dataclasses.dataclass(slots=True)
class CrashWatch:
    """A crash: flying, on the floor, with the tilt beyond FS_TILT_RAD or (once airborne) the
    altitude error beyond CRASH_ALT_ERR_M, for CRASH_TMO_S of vehicle time. ``update``
    returns the reason once it has lasted that long (the core then disarms), else None.
    A take-off too heavy to leave the floor is not one: its take-off time-out handles it."""

    since_s: float | None = None
    airborne: bool = False  # has been above twice the floor height since the take-off

    def reset(self) -> None:
        self.since_s, self.airborne = None, False

    def update(self, t_s: float, tilt_rad: float, alt_m: float, ref_alt_m: float,
               params: ParamStore) -> str | None:
        self.airborne = self.airborne or alt_m > 2.0 * CRASH_FLOOR_M
        alt_err = ref_alt_m - alt_m
        tilted = tilt_rad > params["FS_TILT_RAD"]
        low = self.airborne and alt_err > params["CRASH_ALT_ERR_M"]
        if not (alt_m < CRASH_FLOOR_M and (tilted or low)):
            self.since_s = None
            return None
        if self.since_s is None:
            self.since_s = t_s
        if t_s - self.since_s < params["CRASH_TMO_S"]:
            return None
        self.since_s = None
        return (f"tilt {tilt_rad:.2f} rad" if tilted else f"alt error {alt_err:.2f} m") + \
            f" on the floor t={t_s:.2f}"


@dataclasses.dataclass(slots=True)
class VehicleLinkWatch:
    """No emulator frame for ``FS_SIM_TMO_S`` of wall time: the vehicle link is lost until the
    next frame."""

    last_frame_wall: float | None = None
    lost: bool = False

    def seen(self, wall_s: float) -> None:
        """A re-sent frame (lockstep, no tick): the link is alive, the loss stands until a tick."""
        self.last_frame_wall = wall_s

    def frame(self, wall_s: float) -> bool:
        """A new frame (a control tick); True when it ends a loss."""
        self.last_frame_wall = wall_s
        restored, self.lost = self.lost, False
        return restored

    def expired(self, wall_s: float, timeout_s: float) -> bool:
        """True once, when the link has just been lost."""
        last = self.last_frame_wall
        if last is None or self.lost or not wall_s - last > timeout_s:
            return False
        self.lost = True
        return True
