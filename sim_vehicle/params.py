"""Vehicle parameters (Table 3.1 and the emulator's own), loaded from TOML and validated.

The shipped file ``sim_vehicle/qball_x4.toml`` holds every value with its unit and source.
:meth:`VehicleParams.load` reads it (or a user file, whose keys override the shipped ones)
into a frozen :class:`VehicleParams`; a bad value raises :class:`ValueError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, G_M_S2, K_MOTOR_N

DEFAULT_PARAMS_PATH = Path(__file__).with_name("qball_x4.toml")

_DRAG_KEYS = ("k1_n_s_m", "k2_n_s_m", "k3_n_s_m", "k4_n_m_s_rad", "k5_n_m_s_rad", "k6_n_m_s_rad")


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleParams:
    """Every physical and sensor parameter of the emulated Qball-X4.

    Units are in the names. ``drag`` is (K1, K2, K3) in N s/m then (K4, K5, K6) in
    N m s/rad, Eq. (3.1)-(3.6). ``mass_kg`` is the body without payload (Table 3.1).
    The shipped TOML is the source; the defaults repeat it, the constants the autopilot also
    uses by name from ``qball_common.constants`` (a test checks that the TOML agrees).
    """

    mass_kg: float = 1.4
    ixx_kg_m2: float = 0.03
    iyy_kg_m2: float = 0.04
    izz_kg_m2: float = 0.03
    arm_m: float = 0.2
    yaw_coeff_c: float = 1.0
    g_m_s2: float = G_M_S2
    drag: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.001, 0.001, 0.001)
    k_motor_n: float = K_MOTOR_N
    w_motor_rad_s: float = 15.0
    pwm_deadband: float = DUTY_DEADBAND
    pwm_max: float = DUTY_MAX
    payload_kg: float = 0.3
    payload_arm_m: float = 0.1
    servo_s_per_60deg: float = 0.1
    servo_range_deg: float = 60.0
    servo_release_deg: float = 0.0
    batt_enabled: bool = True
    batt_packs: int = 2
    batt_cells: int = 3
    batt_capacity_mah: float = 2500.0
    batt_r_pack_ohm: float = 0.03
    batt_a_per_n: float = 1.2
    batt_idle_a: float = 0.5
    batt_soc_init: float = 1.0
    noise_enabled: bool = True
    accel_noise_m_s2: float = 0.02
    accel_bias_m_s2: float = 0.02
    gyro_noise_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.002
    mag_noise_gauss: float = 0.002
    baro_noise_hpa: float = 0.01
    mocap_pos_noise_m: float = 0.001
    mocap_att_noise_rad: float = 0.001
    mocap_rate_hz: float = 100.0
    mocap_latency_ms: float = 10.0
    mocap_drop_prob: float = 0.0
    mag_north_gauss: float = 0.179
    mag_east_gauss: float = -0.045
    mag_down_gauss: float = 0.507
    origin_lat_deg: float = 45.4973
    origin_lon_deg: float = -73.5790
    origin_alt_m: float = 50.0
    floor_contact_min_alt_m: float = 0.05
    frame_dt_s: float = 0.01
    substeps: int = 1

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "drag":
                if len(v) != 6:
                    raise ValueError(f"drag: expected 6 values K1..K6, got {len(v)}")
                for i, k in enumerate(v):
                    if not _finite(k) or k < 0:
                        raise ValueError(f"drag: K{i + 1} = {k!r} must be finite and >= 0")
                continue
            if f.type in ("bool",):
                if not isinstance(v, bool):
                    raise ValueError(f"{f.name}: {v!r} is not a boolean")
                continue
            if f.type in ("int",):
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ValueError(f"{f.name}: {v!r} is not an integer")
            elif isinstance(v, bool) or not _finite(v):
                raise ValueError(f"{f.name}: {v!r} is not a finite number")
        positive = (
            "mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "arm_m", "yaw_coeff_c", "g_m_s2",
            "k_motor_n", "w_motor_rad_s", "pwm_max", "servo_s_per_60deg", "servo_range_deg",
            "batt_packs", "batt_cells", "batt_capacity_mah", "mocap_rate_hz", "frame_dt_s",
            "substeps",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: {getattr(self, name)!r} must be > 0")
        non_negative = (
            "payload_kg", "payload_arm_m", "batt_r_pack_ohm", "batt_a_per_n", "batt_idle_a",
            "accel_noise_m_s2", "accel_bias_m_s2", "gyro_noise_rad_s", "gyro_bias_rad_s",
            "mag_noise_gauss", "baro_noise_hpa", "mocap_pos_noise_m", "mocap_att_noise_rad",
            "mocap_latency_ms", "floor_contact_min_alt_m",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: {getattr(self, name)!r} must be >= 0")
        if not 0 <= self.pwm_deadband < self.pwm_max:
            raise ValueError(f"pwm_deadband: {self.pwm_deadband!r} must be in [0, pwm_max)")
        if not 0 <= self.mocap_drop_prob <= 1:
            raise ValueError(f"mocap_drop_prob: {self.mocap_drop_prob!r} must be in [0, 1]")
        if not 0 <= self.batt_soc_init <= 1:
            raise ValueError(f"batt_soc_init: {self.batt_soc_init!r} must be in [0, 1]")
        if not -self.servo_range_deg < self.servo_release_deg < self.servo_range_deg:
            raise ValueError(
                f"servo_release_deg: {self.servo_release_deg!r} must lie strictly inside "
                f"+-servo_range_deg"
            )
        if not -89 <= self.origin_lat_deg <= 89:  # a tangent plane at a pole has no east
            raise ValueError(f"origin_lat_deg: {self.origin_lat_deg!r} outside -89..89")
        if not -180 <= self.origin_lon_deg <= 180:
            raise ValueError(f"origin_lon_deg: {self.origin_lon_deg!r} outside -180..180")

    # -- derived -------------------------------------------------------------------------
    @property
    def total_mass_kg(self) -> float:
        """Body plus payload (payload attached), kg."""
        return self.mass_kg + self.payload_kg

    @property
    def hover_duty(self) -> float:
        """PWM duty per motor that holds the vehicle *with its payload* in hover.

        Eq. (3.7) at steady state: 4 K_motor (duty - 0.06) = m g. With the Table 3.1 body
        alone (``payload_kg = 0``) this is 0.0886; see :meth:`hover_duty_for`.
        """
        return self.hover_duty_for(self.total_mass_kg)

    def hover_duty_for(self, total_mass_kg: float, effectiveness: float = 1.0) -> float:
        """Hover duty for a given total mass (kg) and motor effectiveness (0..1]."""
        return self.pwm_deadband + total_mass_kg * self.g_m_s2 / (
            4.0 * self.k_motor_n * effectiveness
        )

    @property
    def servo_rate_deg_s(self) -> float:
        """Servo horn slew rate, deg/s (60 deg per ``servo_s_per_60deg``)."""
        return 60.0 / self.servo_s_per_60deg

    # -- loading -------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path | None = None, **overrides: Any) -> VehicleParams:
        """Load the shipped TOML, then a user file (keys override), then ``overrides``.

        Parameters
        ----------
        path : str or Path, optional
            A user TOML with the same sections (or flat keys); values may be plain numbers
            or ``{ value = ..., unit = ..., source = ... }`` tables.
        **overrides
            Field values to set last (e.g. ``payload_kg=0.0``).

        Raises
        ------
        ValueError
            A key that is not a parameter, a value of the wrong type, or a value out of range;
            the message names the key.
        """
        values = _flatten(_read_toml(DEFAULT_PARAMS_PATH))
        if path is not None:
            values.update(_flatten(_read_toml(Path(path))))
        values.update(overrides)
        drag = list(cls.drag_default())
        kwargs: dict[str, Any] = {}
        names = {f.name: f for f in dataclasses.fields(cls)}
        for key, val in values.items():
            if key in _DRAG_KEYS:
                drag[_DRAG_KEYS.index(key)] = _number(key, val)
            elif key == "drag":
                kwargs["drag"] = tuple(_number(f"drag[{i}]", v) for i, v in enumerate(val))
            elif key in names:
                typ = names[key].type
                if typ == "bool":
                    if not isinstance(val, bool):
                        raise ValueError(f"{key}: {val!r} is not a boolean")
                    kwargs[key] = val
                elif typ == "int":
                    if isinstance(val, bool) or not isinstance(val, int):
                        raise ValueError(f"{key}: {val!r} is not an integer")
                    kwargs[key] = val
                else:
                    kwargs[key] = _number(key, val)
            else:
                raise ValueError(f"{key}: unknown vehicle parameter")
        kwargs.setdefault("drag", tuple(drag))
        return cls(**kwargs)

    @staticmethod
    def drag_default() -> tuple[float, ...]:
        return (0.0, 0.0, 0.0, 0.001, 0.001, 0.001)

    def replace(self, **changes: Any) -> VehicleParams:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def _number(key: str, val: Any) -> float:
    if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
        raise ValueError(f"{key}: {val!r} is not a finite number")
    return float(val)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ValueError(f"params file {str(path)!r} not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"params file {str(path)!r}: {exc}") from exc


def _flatten(doc: dict[str, Any]) -> dict[str, Any]:
    """Sections are only grouping: {section: {key: {value: v}}} -> {key: v}."""
    out: dict[str, Any] = {}
    for key, val in doc.items():
        if isinstance(val, dict) and "value" in val:
            out[key] = val["value"]
        elif isinstance(val, dict):
            for k2, v2 in val.items():
                if isinstance(v2, dict):
                    if "value" not in v2:
                        raise ValueError(f"{k2}: table without 'value'")
                    out[k2] = v2["value"]
                else:
                    out[k2] = v2
        else:
            out[key] = val
    return out
