"""The one table of parameters the vehicle serves: names, order, bounds, units, descriptions.

The autopilot (component 1) serves :data:`AUTOPILOT` in this order over the PARAM protocol
(``onboard.params`` stores and validates the values); the emulator (component 25, behind the
autopilot's router) serves :data:`SIMULATOR` (``sim_vehicle.sim_params`` adds how each one
reads and writes the simulator; its defaults are the simulator's own state). The ground
station never imports either program: ``gcs param list --describe`` reads the units and
descriptions from here.

Names are at most 16 characters (MAVLink ``param_id``). On the wire an ``integer`` parameter
is ``MAV_PARAM_TYPE_INT32`` with its plain value in the float field, the others
``MAV_PARAM_TYPE_REAL32``; enumerations are small integers named in
:data:`qball_common.constants.ENUMS` and in their description. ``unit`` is one of
:data:`UNITS`; ``""`` is a unitless value (a count, a flag, an enumeration, a ratio, a sine).
Pure: imports only ``dataclasses``, ``math`` and ``qball_common.constants``.
"""

from __future__ import annotations

import dataclasses
import math

from qball_common.constants import CONTROLLERS, SOLVERS
from qball_common.ids import AUTOPILOT_COMPID, SIM_COMPID

# Every unit a parameter may have, written as the names in the code write them (DESIGN: units in
# names): "" = unitless.
UNITS = frozenset({"", "s", "ms", "m", "m/s", "kg", "N", "N m/(rad s)", "rad", "rad/s", "V",
                   "Hz", "deg"})


@dataclasses.dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: name, default, inclusive bounds, unit, description, integer-valued or not.

    ``default`` is NaN for the emulator's parameters (their value is the simulator's state,
    loaded from ``sim_vehicle/qball_x4.toml``).
    """

    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    integer: bool = False

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r}: 1..16 ASCII characters")
        if self.unit not in UNITS:
            raise ValueError(f"parameter {self.name}: unit {self.unit!r} not one of {UNITS}")
        if not self.description.strip():
            raise ValueError(f"parameter {self.name}: no description")
        if not self.min <= self.max:
            raise ValueError(f"parameter {self.name}: min {self.min} above max {self.max}")
        if not math.isnan(self.default) and not self.min <= self.default <= self.max:
            raise ValueError(
                f"parameter {self.name}: default {self.default} outside [{self.min}, {self.max}]"
            )


_P = ParamSpec
_INF = math.inf
_NONE = math.nan  # the emulator's: its default is the simulator's state

AUTOPILOT: tuple[ParamSpec, ...] = (
    # controller choice (live)
    _P("CTRL_TYPE", 0, 0, len(CONTROLLERS) - 1, "",
       "outer loop: " + ", ".join(f"{i} {c}" for i, c in enumerate(CONTROLLERS)), True),
    _P("MPC_SOLVER", 0, 0, len(SOLVERS) - 1, "",
       "QP solver: " + ", ".join(f"{i} {s}" for i, s in enumerate(SOLVERS))
       + " (auto: closed form for first-move constraints, DAQP for the horizon)", True),
    _P("MPC_CON_POL", 0, 0, 1, "",
       "constraints on 0 the first move (thesis) or 1 the whole horizon", True),
    _P("MPC_TS_S", 0.05, 0.01, 0.2, "s", "MPC sample time (Table 4.1)"),
    _P("MPC_NP_XY", 80, 2, 200, "", "prediction horizon north/east, steps (Table 4.1: 80)",
       True),
    _P("MPC_NC_XY", 6, 1, 20, "", "control horizon north/east, steps", True),
    _P("MPC_NP_ALT", 40, 2, 200, "", "prediction horizon altitude, steps", True),
    _P("MPC_NC_ALT", 4, 1, 20, "", "control horizon altitude, steps", True),
    _P("MPC_RW_XY", 500.0, 0.0, 1e6, "", "move weight r_w north/east (Eq. 2.33)"),
    _P("MPC_RW_ALT", 0.02, 0.0, 1e6, "", "move weight r_w altitude (Eq. 2.33)"),
    _P("MPC_U_XY_MAX", 0.03, 0.001, 0.5, "",
       "bound on the north/east input sin(tilt) (section 4.2.2)"),
    _P("MPC_DU_XY_MAX", 0.06, 0.0005, 1.0, "", "bound on the change of sin(tilt) per MPC step"),
    _P("MPC_LIFT_MIN", -12.0, -40.0, 0.0, "N", "lower bound on Lift = 4T - mg"),
    _P("MPC_LIFT_MAX", 4.0, 0.0, 40.0, "N", "upper bound on Lift = 4T - mg"),
    _P("MPC_DLIFT_MAX", 0.0, 0.0, 100.0, "N",
       "bound on the change of Lift per MPC step, 0 = none (thesis)"),
    _P("MPC_ALT_YCON", 0, 0, 2, "", "altitude output constraint: 0 off, 1 soft, 2 hard", True),
    _P("MPC_ALT_YBAND", 0.05, 0.001, 10.0, "m", "altitude output band around the set-point"),
    _P("MPC_XY_YCON", 0, 0, 2, "", "north/east output constraint: 0 off, 1 soft, 2 hard", True),
    _P("MPC_XY_YBAND", 0.5, 0.001, 100.0, "m", "north/east output band around the set-point"),
    _P("MPC_LAG_XY_S", 0.1, 0.0, 2.0, "s", "inner-loop lag in the north/east model (0 = thesis)"),
    _P("MPC_LAG_ALT_S", 0.067, 0.0, 2.0, "s",
       "motor lag in the altitude model (1/w_motor; 0 = thesis)"),
    _P("MPC_OBS_A_XY", 0.7, 0.05, 0.999, "",
       "north/east observer poles inside this radius (Eq. 2.49-2.51)"),
    _P("MPC_OBS_A_ALT", 0.9, 0.05, 0.999, "", "altitude observer poles inside this radius"),
    _P("EMPC_TREF_S", 5.0, 0.01, 50.0, "s",
       "efficient MPC altitude reference time constant (Table 4.1)"),
    _P("EMPC_TREF_XY_S", 1.0, 0.01, 50.0, "s",
       "efficient MPC north/east reference time constant (the thesis flew x/y on PID)"),
    _P("EMPC_KI", 0.0, 0.0, 100.0, "", "efficient MPC decentralised integral gain (0 = off)"),
    _P("ATT_KI", 1.0, 0.0, 100.0, "N m/(rad s)", "attitude loop integral gain (0 = pure LQR)"),
    # model
    _P("MDL_MASS_KG", 1.4, 0.1, 20.0, "kg", "model mass (Table 3.1)"),
    _P("MDL_PAYLOAD_KG", 0.3, 0.0, 5.0, "kg", "payload mass carried at start"),
    _P("MDL_PLD_UPD", 0, 0, 1, "", "1: the model mass follows the payload state", True),
    _P("MDL_MASS_EST", 1, 0, 1, "",
       "1: the model mass follows a thrust/weight step the IMU measures (onboard.health)", True),
    # trajectory
    _P("TKOFF_RATE_MS", 0.16, 0.01, 2.0, "m/s", "take-off climb rate (thesis: 0.8 m in 5 s)"),
    _P("LAND_RATE_MS", 0.3, 0.05, 2.0, "m/s", "landing descent rate"),
    _P("WP_RADIUS_M", 0.05, 0.005, 5.0, "m", "waypoint acceptance radius"),
    _P("MIS_TKOFF_TMO_S", 15.0, 1.0, 600.0, "s",
       "mission take-off: abort to LOITER if not within WP_RADIUS_M this long after the climb"),
    # fault tolerance
    _P("FTC_EFF", 1.0, 0.05, 1.0, "", "fault notice: actuator effectiveness now (section 4.4)"),
    _P("FTC_RELAX", 1, 0, 1, "", "1: relax the du bounds on a fault notice", True),
    _P("FTC_EST_EN", 0, 0, 1, "",
       "1: motor faults found, isolated and accommodated onboard from the IMU", True),
    _P("SYS_FAILURE_EN", 0, 0, 1, "", "1: allow MAV_CMD_INJECT_FAILURE (as PX4)", True),
    # failsafes
    _P("FS_SP_TMO_S", 1.0, 0.1, 60.0, "s", "GUIDED set-point stream loss timeout (wall clock)"),
    _P("FS_GCS_TMO_S", 5.0, 0.5, 600.0, "s", "ground heartbeat loss timeout (wall clock)"),
    _P("FS_GCS_ENABLE", 1, 0, 1, "", "1: ground-loss failsafe -> LAND", True),
    _P("FS_SIM_TMO_S", 0.5, 0.05, 60.0, "s", "vehicle (emulator) link loss timeout (wall clock)"),
    _P("FS_TILT_RAD", 0.35, 0.05, 1.5, "rad", "tilt beyond which attitude recovery takes over"),
    _P("FS_BATT_V", 10.5, 0.0, 30.0, "V", "low battery voltage -> LAND (0 = off)"),
    _P("FENCE_ENABLE", 1, 0, 1, "", "1: box geofence -> LOITER at the fence", True),
    _P("FENCE_XY_M", 5.0, 0.5, 1000.0, "m", "fence half-width north/east around home"),
    _P("FENCE_ALT_M", 3.0, 0.3, 1000.0, "m", "fence ceiling"),
    _P("GCS_SYSID", 255, 1, 255, "", "the ground sysid allowed to command", True),
    _P("TELEM_RATE_HZ", 20, 1, 100, "Hz", "telemetry rate (vehicle time)", True),
    _P("TELEM_CTL_HZ", 20, 1, 500, "Hz", "SERVO_OUTPUT_RAW and TICK_US rate (vehicle time)",
       True),
    _P("ENV_TILT_RAD", 0.2618, 0.01, 1.5, "rad", "flight envelope |roll|, |pitch| (15 deg)"),
    # ground stations and ground-side safety (issue 12)
    _P("FENCE_MARGIN_M", 0.5, 0.05, 100.0, "m",
       "fence hysteresis: a breach re-arms this far inside; held 1.5x inside (at most fence/3)"),
    _P("GCS_STRICT", 0, 0, 1, "",
       "1: only GCS_SYSID commands; 0: also any sender of a GCS heartbeat (type 6)", True),
    _P("CRASH_TMO_S", 0.5, 0.05, 10.0, "s",
       "crash: on the floor with the tilt or altitude error out of bounds this long -> disarm"),
    _P("CRASH_ALT_ERR_M", 0.3, 0.05, 10.0, "m",
       "crash: altitude error (reference - estimate) bound on the floor, once airborne"),
    # the global frame: where the mocap origin (local NED 0, 0, 0, the floor) is on WGS84;
    # defaults: the emulator's lab origin (sim_vehicle/qball_x4.toml)
    _P("ORIGIN_LAT_DEG", 45.4973, -89.0, 89.0, "deg", "latitude of the local origin (WGS84)"),
    _P("ORIGIN_LON_DEG", -73.579, -180.0, 180.0, "deg", "longitude of the local origin (WGS84)"),
    _P("ORIGIN_ALT_M", 50.0, -500.0, 9000.0, "m", "altitude AMSL of the local origin"),
    _P("MIS_SPEED_MAX_MS", 2.0, 0.05, 10.0, "m/s",
       "fastest DO_CHANGE_SPEED / DO_REPOSITION speed accepted"),
    # a fault beyond the thrust authority (onboard.health, onboard/control/authority.py)
    _P("AUTH_EN", 1, 0, 1, "",
       "1: a fault beyond the thrust authority -> controlled descent, land, disarm", True),
    _P("AUTH_MARGIN", 0.1, 0.0, 1.0, "",
       "authority lost below this margin: 4 min(motor max thrust) / weight - 1"),
    _P("AUTH_DSC_MS", 0.3, 0.05, 1.0, "m/s", "controlled descent rate bound"),
    _P("AUTH_TD_MS", 1.0, 0.1, 5.0, "m/s",
       "authority lost: a level touchdown up to this descent rate is a landing"),
)

SIMULATOR: tuple[ParamSpec, ...] = (
    *(_P(f"SIM_MOT{i + 1}_EFF", _NONE, 0.0, 1.0, "",
         f"motor {i + 1} effectiveness (fault), applied now") for i in range(4)),
    _P("SIM_FLT_T_S", _NONE, -1.0, 1e6, "s", "scheduled fault time, simulation time (-1 = none)"),
    _P("SIM_FLT_EFF", _NONE, 0.0, 1.0, "", "effectiveness applied at SIM_FLT_T_S"),
    _P("SIM_FLT_MASK", _NONE, 1.0, 15.0, "", "motors of the scheduled fault, bit 0 = motor 1",
       True),
    _P("SIM_PAYLOAD_KG", _NONE, 0.0, 1.0, "kg", "payload mass while attached"),
    _P("SIM_BATT_EN", _NONE, 0.0, 1.0, "", "1: motor effectiveness follows battery voltage",
       True),
    _P("SIM_NOISE_EN", _NONE, 0.0, 1.0, "", "1: sensor noise and bias", True),
    _P("SIM_MASS_KG", _NONE, 0.5, 5.0, "kg", "body mass without payload (model-error scenario)"),
    _P("SIM_MOCAP_LAT_MS", _NONE, 0.0, 500.0, "ms", "mocap latency (rounded to frames)"),
    _P("SIM_MOCAP_DROP", _NONE, 0.0, 1.0, "", "mocap dropout probability per sample"),
    _P("SIM_HOLD", _NONE, 0.0, 1.0, "",
       "lockstep: 1 = time held at the current frame (start with --hold), 0 = run", True),
    _P("SIM_HOLD_AT_S", _NONE, -1.0, 1e6, "s",
       "lockstep: hold time once it reaches this simulation time (-1 = never): a flight ends "
       "there however far behind the ground is"),
    # Campaigns disperse the motors around Table 3.1 (Eq. 3.7): gain and bandwidth of the plant.
    _P("SIM_KMOT_N", _NONE, 10.0, 1000.0, "N",
       "motor gain K_motor: thrust per unit duty above the dead band (Eq. 3.7)"),
    _P("SIM_WMOT_RAD_S", _NONE, 1.0, 1000.0, "rad/s", "motor bandwidth w_motor (Eq. 3.7)"),
)

# What each component serves, by component id (the PARAM protocol's target_component).
BY_COMPONENT: dict[int, dict[str, ParamSpec]] = {
    AUTOPILOT_COMPID: {s.name: s for s in AUTOPILOT},
    SIM_COMPID: {s.name: s for s in SIMULATOR},
}
