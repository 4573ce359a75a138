"""The mode state machine: arming, the flight modes (ArduCopter's numbers: 0 STABILIZE, 3 AUTO,
4 GUIDED, 5 LOITER, 6 RTL, 9 LAND), take-off, landing and disarming.

Pure: each transition returns a ``Result`` (MAV_RESULT's numbers), the command edge
(``onboard.commands``) turns it into a COMMAND_ACK. The failsafes that switch modes are a rule
table of their own (``onboard.failsafes``).
"""

from __future__ import annotations

import dataclasses
import math

from onboard.control_stack import ControlStack
from onboard.estimator import Estimate, Estimator
from onboard.failsafes import VehicleLinkWatch, fence_violation
from onboard.guidance import Guidance
from onboard.mission_exec import MissionExec
from onboard.params import ParamStore
from onboard.state import Events, FlightState, Result, Severity, Target, travel
from qball_common.ids import MODE_NAMES, MODES


class Modes:
    """Arming and mode changes on the shared ``FlightState``."""

    def __init__(
        self,
        state: FlightState,
        params: ParamStore,
        events: Events,
        estimator: Estimator,
        guidance: Guidance,
        stack: ControlStack,
        mission: MissionExec,
        link: VehicleLinkWatch | None = None,
    ) -> None:
        self.state = state
        self.params = params
        self.events = events
        self.estimator = estimator
        self.guidance = guidance
        self.stack = stack
        self.mission = mission
        self.link = link  # the emulator's frames (wall clock): arming needs them coming
        # the descent rate (m/s) at the first tick below 0.05 m after the authority was lost
        self.touchdown_m_s: float | None = None

    def arm_check(self) -> tuple[Result, str | None]:
        """What arming requires (and SYS_STATUS PREARM_CHECK reports): ACCEPTED, or the result
        and the reason."""
        if self.link is not None and self.link.lost:  # (vehicle time stands without frames)
            return Result.TEMPORARILY_REJECTED, "vehicle link lost"
        est = self.estimator.estimate()
        if not est.valid or est.mocap_age_s > 0.5:
            return Result.TEMPORARILY_REJECTED, "no position estimate"
        if est.alt_m > 0.1:
            return Result.DENIED, f"not on the ground (alt {est.alt_m:.2f} m)"
        return Result.ACCEPTED, None

    def arm(self) -> Result:
        """Arm on the ground with a fresh position estimate; home is where it stands."""
        s = self.state
        if s.armed:
            return Result.ACCEPTED
        result, why = self.arm_check()
        if why is not None:
            self.events.note(Severity.WARNING, f"arm refused: {why}")
            return result
        est = self.estimator.estimate()
        s.armed = True
        s.flying = False
        s.authority_lost = None  # a new arm: a new flight may try again
        s.home = (float(est.pos_ned_m[0]), float(est.pos_ned_m[1]))
        s.target = Target(s.home[0], s.home[1], 0.0)
        s.yaw_sp_rad = 0.0
        self.events.note(Severity.INFO, "armed")
        return Result.ACCEPTED

    def disarm(self, force: bool) -> Result:
        """Disarm on the ground; in flight only with ``force`` (the MAVLink magic number)."""
        if not self.state.armed:
            return Result.ACCEPTED
        if self.state.flying and not force:
            self.events.note(Severity.WARNING, "disarm refused: in flight")
            return Result.DENIED
        self.do_disarm("command")
        return Result.ACCEPTED

    def do_disarm(self, why: str) -> None:
        s = self.state
        s.armed = False
        s.flying = False
        s.ramp = None
        self.stack.stop()
        self.events.note(Severity.INFO, f"disarmed ({why})")

    def set_mode(self, mode: int, why: str, keep_target: bool = False) -> Result:
        """Change mode; LOITER/GUIDED/LAND hold here unless ``keep_target`` (a mission's end)."""
        s = self.state
        if mode not in MODE_NAMES:
            return Result.DENIED
        if mode == s.mode:
            return Result.ACCEPTED
        if s.authority_lost is not None and s.flying:
            self.events.note(Severity.WARNING,
                             f"mode {MODE_NAMES[mode]} refused: authority lost, landing")
            return Result.DENIED
        est = self.estimator.estimate()
        if mode == MODES["AUTO"]:
            if not self.mission.has_items():
                self.events.note(Severity.WARNING, "AUTO refused: no mission")
                return Result.DENIED
            if not s.armed:
                self.events.note(Severity.WARNING, "AUTO refused: arm first")
                return Result.TEMPORARILY_REJECTED
            self.mission.begin()
        elif mode == MODES["STABILIZE"]:
            if s.flying:
                return Result.DENIED  # no pilot sticks: STABILIZE only on the ground
        elif mode in (MODES["LOITER"], MODES["GUIDED"]):
            if s.flying and not keep_target:
                self.guidance.hold_here(est)
            self.guidance.reset_stream()
        elif mode == MODES["LAND"]:
            if s.flying:
                self.guidance.hold_here(est)
                s.ramp = (0.0, self.params["LAND_RATE_MS"])
        elif mode == MODES["RTL"]:
            if s.flying:
                s.target = Target(s.home[0], s.home[1], s.ref_alt_m)
        s.mode = mode
        self.events.note(Severity.INFO, f"mode {MODE_NAMES[mode]} ({why})")
        return Result.ACCEPTED

    def start_mission(self) -> Result:
        """MISSION_START: AUTO from the first item; in AUTO already (a mission that ended with
        its landing, say), the mission starts again from its first item."""
        s = self.state
        if s.mode != MODES["AUTO"]:
            return self.set_mode(MODES["AUTO"], "command")
        if not self.mission.has_items():  # (in AUTO already: set_mode would just say yes)
            self.events.note(Severity.WARNING, "mission start refused: no mission")
            return Result.DENIED
        if not s.armed:
            self.events.note(Severity.WARNING, "mission start refused: arm first")
            return Result.TEMPORARILY_REJECTED
        if s.authority_lost is not None and s.flying:
            self.events.note(Severity.WARNING, "mission start refused: authority lost, landing")
            return Result.DENIED
        self.mission.begin()
        self.events.note(Severity.INFO, "mission started again from its first item")
        return Result.ACCEPTED

    def land(self) -> Result:
        """NAV_LAND: LAND from here (armed only)."""
        if not self.state.armed:
            return Result.TEMPORARILY_REJECTED
        return self.set_mode(MODES["LAND"], "command")

    def takeoff(self, alt_m: float) -> Result:
        """NAV_TAKEOFF to ``alt_m`` (m) at TKOFF_RATE_MS; a retry of the same one is accepted."""
        s = self.state
        if not math.isfinite(alt_m) or not 0.1 <= alt_m <= self.params["FENCE_ALT_M"]:
            self.events.note(Severity.WARNING, f"takeoff {alt_m:g} m refused: outside 0.1.."
                             f"FENCE_ALT_M {self.params['FENCE_ALT_M']:g}")
            return Result.DENIED
        if not s.armed:
            self.events.note(Severity.WARNING, "takeoff refused: arm first")
            return Result.TEMPORARILY_REJECTED
        if s.authority_lost is not None:
            self.events.note(Severity.WARNING,
                             "takeoff refused: authority lost, disarm and arm again")
            return Result.DENIED
        if s.flying:
            if s.ramp is not None and abs(s.ramp[0] - alt_m) < 1e-6:
                return Result.ACCEPTED  # a retry of the same take-off
            return Result.TEMPORARILY_REJECTED
        if s.mode not in (MODES["GUIDED"], MODES["AUTO"]):
            s.mode = MODES["GUIDED"]
            self.events.note(Severity.INFO, "mode GUIDED (takeoff)")
        self.start_flight()
        s.ramp = (alt_m, self.params["TKOFF_RATE_MS"])
        self.events.note(Severity.INFO, f"takeoff to {alt_m:.2f} m t={s.vehicle_s:.2f}")
        return Result.ACCEPTED

    def reposition(self, goal: tuple[float, float, float], yaw_rad: float | None,
                   speed_m_s: float | None, change_mode: bool) -> Result:
        """DO_REPOSITION (MAVSDK's goto_location): fly to ``goal`` (north, east, alt m) in
        GUIDED and hold there; ``change_mode`` (p2 bit 0) switches to GUIDED first. A single
        command, not a stream: no stream rule, no set-point-loss failsafe."""
        s = self.state
        if not (s.armed and s.flying):
            self.events.note(Severity.WARNING, "reposition refused: take off first")
            return Result.TEMPORARILY_REJECTED
        if s.mode != MODES["GUIDED"] and not change_mode:
            self.events.note(Severity.WARNING, f"reposition refused: {MODE_NAMES[s.mode]}, "
                             "needs GUIDED (or p2 bit 0)")
            return Result.DENIED
        why = fence_violation(goal[0], goal[1], goal[2], s.home, self.params, always=True)
        if why is None and goal[2] < 0.1:
            why = f"alt {goal[2]:.2f} m below 0.1"
        if why is not None:
            self.events.note(Severity.WARNING, f"reposition refused: outside fence ({why})")
            return Result.DENIED
        if speed_m_s is not None and speed_m_s > self.params["MIS_SPEED_MAX_MS"]:
            self.events.note(Severity.WARNING, f"reposition refused: {speed_m_s:g} m/s > "
                             f"MIS_SPEED_MAX_MS {self.params['MIS_SPEED_MAX_MS']:g}")
            return Result.DENIED
        if s.mode != MODES["GUIDED"]:
            self.set_mode(MODES["GUIDED"], "reposition")
        self.guidance.reset_stream()
        tg = s.target
        speed = speed_m_s if speed_m_s is not None else s.speed_m_s
        s.target = travel((tg.north_m, tg.east_m, s.ref_alt_m), goal, speed, yaw_rad)
        s.ramp = None
        self.events.note(Severity.INFO, f"reposition to {goal[0]:.2f} {goal[1]:.2f} "
                         f"{goal[2]:.2f} m")
        return Result.ACCEPTED

    def change_speed(self, speed_m_s: float) -> Result:
        """DO_CHANGE_SPEED (command): the speed of repositions and of the waypoints after it
        (a mission start resets it); -1 keeps it, a speed beyond MIS_SPEED_MAX_MS is refused."""
        if speed_m_s == -1:
            return Result.ACCEPTED
        top = self.params["MIS_SPEED_MAX_MS"]
        if not (math.isfinite(speed_m_s) and 0.0 < speed_m_s <= top):
            self.events.note(Severity.WARNING, f"speed {speed_m_s:g} m/s refused: outside "
                             f"(0, MIS_SPEED_MAX_MS {top:g}]")
            return Result.DENIED
        self.state.speed_m_s = speed_m_s
        self.events.note(Severity.INFO, f"speed {speed_m_s:.2f} m/s")
        return Result.ACCEPTED

    def set_home(self, north_m: float, east_m: float) -> Result:
        """DO_SET_HOME: home (RTL's goal and the fence's centre) moves to (north, east) on the
        floor; refused when the vehicle would then be outside the fence."""
        s = self.state
        est = self.estimator.estimate()
        if s.armed and est.valid:
            why = fence_violation(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]),
                                  max(0.0, est.alt_m), (north_m, east_m), self.params)
            if why is not None:
                self.events.note(Severity.WARNING, f"home refused: vehicle outside its fence "
                                 f"({why})")
                return Result.DENIED
        s.home = (north_m, east_m)
        self.events.note(Severity.INFO, f"home set to {north_m:.2f} {east_m:.2f} m")
        return Result.ACCEPTED

    def rtl_step(self, est: Estimate) -> None:
        """RTL: once over home (within max(WP_RADIUS_M, 0.1 m)), land there."""
        s = self.state
        if s.mode != MODES["RTL"] or not s.flying or s.ramp is not None:
            return
        radius = max(self.params["WP_RADIUS_M"], 0.1)
        if math.hypot(float(est.pos_ned_m[0]) - s.home[0],
                      float(est.pos_ned_m[1]) - s.home[1]) < radius:
            s.target = Target(s.home[0], s.home[1], s.ref_alt_m)
            s.ramp = (0.0, self.params["LAND_RATE_MS"])
            self.events.note(Severity.INFO, "RTL: over home, landing")

    def start_flight(self) -> None:
        """Lift-off from where the vehicle is: reference at its altitude, controllers fresh."""
        s = self.state
        est = self.estimator.estimate()
        s.flying = True
        self.touchdown_m_s = None
        s.ref_alt_m = max(0.0, est.alt_m)
        s.target = Target(float(est.pos_ned_m[0]), float(est.pos_ned_m[1]), s.ref_alt_m)
        self.stack.start(est, s.vehicle_s)

    def controlled_descent(self, why: str) -> None:
        """The thrust authority is lost (``why``, onboard.health): say so once, LAND from here
        at AUTH_DSC_MS at most (from the altitude it has, not back up to the reference), the
        allocation keeping yaw before the collective; no other mode and no take-off until a
        new arm."""
        s = self.state
        self.touchdown_m_s = None
        self.events.note(Severity.CRITICAL, f"authority lost: {why}: descending")
        est = self.estimator.estimate()
        self.guidance.hold_here(est)
        s.ref_alt_m = max(0.0, min(s.ref_alt_m, est.alt_m))
        s.target = dataclasses.replace(s.target, alt_m=s.ref_alt_m)
        s.ramp = (0.0, min(self.params["LAND_RATE_MS"], self.params["AUTH_DSC_MS"]))
        self.stack.attitude.yaw_first = True
        if s.mode != MODES["LAND"]:
            s.mode = MODES["LAND"]
            self.events.note(Severity.INFO, "mode LAND (authority lost)")

    def landed(self, est: Estimate) -> bool:
        """Landing complete (near the floor with the reference at the floor; or, the authority
        lost, on the floor, level and coming down no faster than AUTH_TD_MS, wherever the
        reference is): disarm, True. A harder or tilted touchdown is left to the crash watch."""
        s = self.state
        ramp = s.ramp
        level = max(abs(float(est.euler_rad[0])), abs(float(est.euler_rad[1]))) <= \
            self.params["FS_TILT_RAD"]
        if s.authority_lost is not None and est.alt_m < 0.05 and self.touchdown_m_s is None:
            # the descent rate as it reaches the floor (NED: down is +z), kept: after an impact
            # the estimate's velocity decays within a few ticks
            self.touchdown_m_s = float(est.vel_ned_m_s[2])
        soft = self.touchdown_m_s is not None and self.touchdown_m_s <= self.params["AUTH_TD_MS"]
        down = ramp is not None and ramp[0] == 0.0 and s.ref_alt_m <= 0.0
        lost_down = s.authority_lost is not None and level and soft
        if not ((down or lost_down) and est.alt_m < 0.05):
            return False
        s.flying = False
        s.ramp = None
        self.events.note(Severity.INFO, "landed")
        self.do_disarm("landed")
        if s.mode == MODES["AUTO"]:
            self.mission.advance()
        return True
