"""Values the simulator takes and gives: actuator command, truth, sensor frame, events.

All frozen; vectors are float tuples (immutable). Frames: NED world, FRD body.
"""

from __future__ import annotations

import dataclasses
import math

from qball_common.constants import DUTY_DEADBAND

_set = object.__setattr__  # fields of a frozen dataclass, set once at construction
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # [w, x, y, z], body FRD -> NED


@dataclasses.dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """What the autopilot commands for one frame.

    Parameters
    ----------
    duty : (d1, d2, d3, d4)
        PWM duty of motors 1..4 (right, front, left, rear); the working range is 0.06..0.1.
        Values outside [0, 0.1] are legal here and clamped by the motor model, Eq. (3.7).
    servo : float
        Payload servo command -1..1; +1 holds, <= 0 slews toward the release angle.
    armed : bool
        Disarmed motors produce no thrust.
    """

    duty: tuple[float, float, float, float] = (DUTY_DEADBAND,) * 4
    servo: float = 1.0
    armed: bool = True

    def __post_init__(self) -> None:
        if len(self.duty) != 4:
            raise ValueError(f"duty: expected 4 motor duties, got {len(self.duty)}")
        for i, d in enumerate(self.duty):
            if not isinstance(d, int | float) or not math.isfinite(d):
                raise ValueError(f"duty: motor {i + 1} duty {d!r} is not a finite number")
        if not isinstance(self.servo, int | float) or not math.isfinite(self.servo):
            raise ValueError(f"servo: {self.servo!r} is not a finite number")

    @classmethod
    def unchecked(cls, duty: tuple[float, float, float, float], servo: float,
                  armed: bool) -> ActuatorCommand:
        """A command from values the caller has checked already (four finite float duties, a
        finite float servo): the same object, without ``__post_init__``'s checks (the
        emulator's actuator reader builds one per frame)."""
        cmd = object.__new__(cls)
        _set(cmd, "duty", duty)
        _set(cmd, "servo", servo)
        _set(cmd, "armed", armed)
        return cmd

    @classmethod
    def hover(cls, duty: float, servo: float = 1.0) -> ActuatorCommand:
        """All four motors at ``duty``."""
        return cls((duty, duty, duty, duty), servo, True)


@dataclasses.dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth at one instant.

    ``accel_ned_m_s2`` is the kinematic acceleration; ``motor_thrust_n`` the four thrusts;
    ``mass_kg`` the total mass now; ``on_ground`` True while resting on the floor.
    """

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    quat: Quat
    rates_frd_rad_s: Vec3
    accel_ned_m_s2: Vec3
    mass_kg: float
    payload_attached: bool
    motor_thrust_n: tuple[float, float, float, float]
    on_ground: bool
    servo_deg: float

    @property
    def alt_m(self) -> float:
        return -self.pos_ned_m[2]

    @property
    def euler_rad(self) -> Vec3:
        """(roll, pitch, yaw) NED, rad."""
        w, x, y, z = self.quat
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw


@dataclasses.dataclass(frozen=True, slots=True)
class ImuSample:
    """HiQ IMU: specific force body FRD m/s^2, rates FRD rad/s, magnetic field FRD gauss."""

    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3
    mag_frd_gauss: Vec3


@dataclasses.dataclass(frozen=True, slots=True)
class BaroSample:
    """Static pressure hPa, pressure altitude AMSL m, temperature degC."""

    pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float


@dataclasses.dataclass(frozen=True, slots=True)
class MocapSample:
    """OptiTrack sample: captured at ``capture_t_s`` (simulation time), delivered later."""

    capture_t_s: float
    pos_ned_m: Vec3
    quat: Quat


@dataclasses.dataclass(frozen=True, slots=True)
class BatterySample:
    """Pack terminal voltage V, current A, state of charge 0..1, consumed mAh, cell count."""

    voltage_v: float
    current_a: float
    soc: float
    consumed_mah: float
    cells: int


@dataclasses.dataclass(frozen=True, slots=True)
class SensorFrame:
    """Everything the vehicle reports for one frame at simulation time ``t_s``.

    ``mocap`` is None when the sample is dropped (or not due at this frame).
    """

    t_s: float
    time_usec: int
    imu: ImuSample
    baro: BaroSample
    mocap: MocapSample | None
    battery: BatterySample
    truth: Truth


@dataclasses.dataclass(frozen=True, slots=True)
class SimEvent:
    """Something that happened at simulation time ``t_s``: ``kind`` is one of
    ``"payload released"``, ``"floor contact"``, ``"fault applied"``, ``"motor off"``,
    ``"motor on"``, ``"ESC timeout"``, ``"param"``; ``text`` is for humans."""

    t_s: float
    kind: str
    text: str
