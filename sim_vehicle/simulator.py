"""The emulated Qball-X4: physics, motors, payload servo, battery, faults and HiQ sensors.

Pure (no I/O). One :class:`Simulator` is driven frame by frame::

    sim = Simulator(VehicleParams.load(), seed=1)
    frame = sim.sensors()          # t = 0
    sim.step(ActuatorCommand.hover(sim.params.hover_duty))
    frame = sim.sensors()          # t = 0.01 s

Every random number comes from the one ``np.random.Generator`` seeded at construction, drawn
in a fixed order each frame, so the same seed and command sequence give the same stream.
"""

from __future__ import annotations

import bisect
import collections
import math

import numpy as np

from sim_vehicle.dynamics import BodyConstants, rk4_step
from sim_vehicle.params import VehicleParams
from sim_vehicle.types import (
    ActuatorCommand,
    BaroSample,
    BatterySample,
    ImuSample,
    MocapSample,
    SensorFrame,
    SimEvent,
    Truth,
)

# LiPo open-circuit voltage per cell vs state of charge (typical discharge curve).
_OCV_SOC = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
_OCV_V = (3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.84, 3.92, 4.03, 4.20)
CELL_FULL_V = 4.20
_EPS_T = 1e-9
_N_NOISE = 16  # accel 3, gyro 3, mag 3, baro 1, mocap pos 3, mocap att 3


def cell_ocv_v(soc: float) -> float:
    """Open-circuit voltage of one LiPo cell (V) at state of charge ``soc`` in [0, 1].

    Linear between the table's points (``np.interp`` gives the same; this runs twice per
    frame, where numpy's call overhead on a scalar was 5 us).
    """
    soc = min(1.0, max(0.0, soc))
    i = bisect.bisect_right(_OCV_SOC, soc) - 1
    if i >= len(_OCV_SOC) - 1:
        return _OCV_V[-1]
    x0, y0 = _OCV_SOC[i], _OCV_V[i]
    return y0 + (soc - x0) * (_OCV_V[i + 1] - y0) / (_OCV_SOC[i + 1] - x0)


def baro_pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure (hPa) at altitude AMSL (m)."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


class Simulator:
    """The vehicle, advanced one frame per :meth:`step`.

    Parameters
    ----------
    params : VehicleParams, optional
        Defaults to the shipped TOML.
    seed : int
        Seed of the one random generator (noise, biases, mocap dropouts).
    pos_ned_m : (n, e, d), optional
        Initial position, m; ``d >= 0`` starts resting on the floor (default origin).
    hover_motors : bool
        Start with each motor already at the thrust that balances the weight (for tests that
        start in the air).
    """

    def __init__(self, params: VehicleParams | None = None, seed: int = 0, *,
                 pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
                 hover_motors: bool = False) -> None:
        self.params = params if params is not None else VehicleParams.load()
        self.rng = np.random.default_rng(seed)
        p = self.params
        self.frame = 0
        self.hold = False  # lockstep hold (SIM_HOLD): the HIL server does not step while set
        self.hold_at_s: float | None = None  # SIM_HOLD_AT_S: hold once time reaches it
        self.payload_attached = p.payload_kg > 0
        self._payload_kg = p.payload_kg
        mass = p.mass_kg + (self._payload_kg if self.payload_attached else 0.0)
        f0 = mass * p.g_m_s2 / 4.0 if hover_motors else 0.0
        n = math.sqrt(sum(c * c for c in quat))
        if not math.isfinite(n) or n == 0:
            raise ValueError(f"quat: {quat!r} is not a rotation")
        self._s = [*map(float, pos_ned_m), *map(float, vel_ned_m_s),
                   *(c / n for c in quat), 0.0, 0.0, 0.0, f0, f0, f0, f0]
        self.on_ground = self._s[2] >= 0.0
        if self.on_ground:
            self._s[2] = 0.0
            self._s[3:6] = [0.0, 0.0, 0.0]
        self._max_alt_since_contact = 0.0 if self.on_ground else -self._s[2]
        self._servo_deg = p.servo_range_deg  # horn at +1: holding
        self._eff = [1.0, 1.0, 1.0, 1.0]
        self._motor_off = [False] * 4
        self._fault_t_s: float | None = None
        self._fault_eff = 0.9
        self._fault_mask = 15
        self._soc = p.batt_soc_init
        self._consumed_mah = 0.0
        self._current_a = p.batt_idle_a
        self._events: list[SimEvent] = []
        self._last_cmd = ActuatorCommand()
        # Biases: drawn once, always (so noise on/off does not shift the stream).
        b = self.rng.standard_normal(6)
        self._accel_bias = tuple(float(v) * p.accel_bias_m_s2 for v in b[:3])
        self._gyro_bias = tuple(float(v) * p.gyro_bias_rad_s for v in b[3:])
        self._mocap_hist: collections.deque[tuple[float, tuple[float, ...]]] = collections.deque()
        self._constants = self._make_constants()
        self._sensors = self._make_sensors()

    # -- read-outs ------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulation time, s (frame count times the frame period)."""
        return self.frame * self.params.frame_dt_s

    @property
    def time_usec(self) -> int:
        """Simulation time in integer microseconds (what HIL_SENSOR carries)."""
        return round(self.frame * self.params.frame_dt_s * 1e6)

    @property
    def mass_kg(self) -> float:
        """Total mass now, kg."""
        return self._constants.mass_kg

    @property
    def motor_effectiveness(self) -> tuple[float, float, float, float]:
        """Fault effectiveness of motors 1..4 (0 for a motor switched off)."""
        e, off = self._eff, self._motor_off
        return (0.0 if off[0] else e[0], 0.0 if off[1] else e[1], 0.0 if off[2] else e[2],
                0.0 if off[3] else e[3])

    @property
    def battery_factor(self) -> float:
        """Thrust scale from the battery: terminal voltage / full-pack voltage (1 if off)."""
        if not self.params.batt_enabled:
            return 1.0
        return self._battery_voltage(self._current_a) / (self.params.batt_cells * CELL_FULL_V)

    @property
    def scheduled_fault(self) -> tuple[float, float, int] | None:
        """(time s, effectiveness, motor mask) of the pending fault, or None."""
        if self._fault_t_s is None:
            return None
        return self._fault_t_s, self._fault_eff, self._fault_mask

    @property
    def truth(self) -> Truth:
        return self._sensors.truth

    def sensors(self) -> SensorFrame:
        """The sensor frame at the current time (computed once per frame)."""
        return self._sensors

    def pop_events(self) -> list[SimEvent]:
        """Events since the last call, oldest first."""
        out, self._events = self._events, []
        return out

    def emit_event(self, kind: str, text: str) -> None:
        """Record an event raised outside the physics (e.g. the process's ESC timeout)."""
        self._events.append(SimEvent(self.t_s, kind, text))

    # -- setters --------------------------------------------------------------------------
    def set_params(self, params: VehicleParams) -> None:
        """Replace the parameters (body mass, noise, battery, mocap...) from the next step.

        The frame period cannot change in flight (it would break lockstep timing).
        """
        if params.frame_dt_s != self.params.frame_dt_s:
            raise ValueError("frame_dt_s: cannot change the frame period of a running simulator")
        if self.payload_attached:
            self._payload_kg = params.payload_kg
            if params.payload_kg <= 0:
                self.payload_attached = False
        self.params = params
        self._constants = self._make_constants()

    def set_motor_effectiveness(self, motor: int, effectiveness: float) -> None:
        """Effectiveness of motor ``motor`` (1..4, 0 = all) in [0, 1], from the next step."""
        if not (isinstance(effectiveness, int | float) and 0.0 <= effectiveness <= 1.0):
            raise ValueError(f"effectiveness: {effectiveness!r} outside [0, 1]")
        for i in self._motors(motor):
            self._eff[i] = float(effectiveness)
        mask = 15 if motor == 0 else 1 << (motor - 1)
        self.emit_event("fault applied", f"fault applied t={self.t_s:.2f} mask={mask} "
                        f"eff={effectiveness:.3f}")

    def set_motor_off(self, motor: int, off: bool = True) -> None:
        """Switch motor ``motor`` (1..4, 0 = all) off (INJECT_FAILURE OFF) or back on (OK).

        Back on also restores full effectiveness (the failure is removed).
        """
        for i in self._motors(motor):
            self._motor_off[i] = off
            if not off:
                self._eff[i] = 1.0
        mask = 15 if motor == 0 else 1 << (motor - 1)
        self.emit_event("motor off" if off else "motor on",
                        (f"fault applied t={self.t_s:.2f} mask={mask} eff=0 (off)" if off
                         else f"motor {motor or 'all'} on t={self.t_s:.2f}"))

    def schedule_fault(self, t_s: float, effectiveness: float, mask: int = 15) -> None:
        """At simulation time ``t_s`` set the motors in ``mask`` (bit 0 = motor 1) to
        ``effectiveness``. A time already past applies at the next step."""
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: {t_s!r} is not finite")
        if not 0.0 <= effectiveness <= 1.0:
            raise ValueError(f"effectiveness: {effectiveness!r} outside [0, 1]")
        if not (isinstance(mask, int) and 1 <= mask <= 15):
            raise ValueError(f"mask: {mask!r} must be a motor bitmask 1..15")
        self._fault_t_s, self._fault_eff, self._fault_mask = float(t_s), float(effectiveness), mask

    def clear_scheduled_fault(self) -> None:
        self._fault_t_s = None

    @property
    def fault_effectiveness(self) -> tuple[float, float, float, float]:
        """Effectiveness of motors 1..4 set by faults (ignoring motors switched off)."""
        return self._eff[0], self._eff[1], self._eff[2], self._eff[3]

    @property
    def fault_plan(self) -> tuple[float, int]:
        """(effectiveness, mask) that the next scheduled fault applies."""
        return self._fault_eff, self._fault_mask

    def set_fault_plan(self, effectiveness: float | None = None, mask: int | None = None) -> None:
        """Change what a scheduled fault applies (SIM_FLT_EFF, SIM_FLT_MASK) without timing it."""
        if effectiveness is not None:
            if not 0.0 <= effectiveness <= 1.0:
                raise ValueError(f"effectiveness: {effectiveness!r} outside [0, 1]")
            self._fault_eff = float(effectiveness)
        if mask is not None:
            if not (isinstance(mask, int) and 1 <= mask <= 15):
                raise ValueError(f"mask: {mask!r} must be a motor bitmask 1..15")
            self._fault_mask = mask

    # -- the step -------------------------------------------------------------------------
    def step(self, cmd: ActuatorCommand) -> None:
        """Advance exactly one frame period with ``cmd`` held constant (zero-order hold)."""
        p = self.params
        dt = p.frame_dt_s
        t0 = self.t_s
        self._last_cmd = cmd
        if self._fault_t_s is not None and t0 >= self._fault_t_s - _EPS_T:
            for i in range(4):
                if self._fault_mask & (1 << i):
                    self._eff[i] = self._fault_eff
            self.emit_event("fault applied", f"fault applied t={t0:.2f} mask={self._fault_mask} "
                            f"eff={self._fault_eff:.3f}")
            self._fault_t_s = None
        # Eq. (3.7): u = max(0, clamp(duty, 0, 0.1) - 0.06), thrust target K_motor eff u.
        scale = p.k_motor_n * self.battery_factor if cmd.armed else 0.0
        e1, e2, e3, e4 = self.motor_effectiveness
        d1, d2, d3, d4 = cmd.duty
        top, band = p.pwm_max, p.pwm_deadband
        tgt = (scale * e1 * max(0.0, min(max(d1, 0.0), top) - band),
               scale * e2 * max(0.0, min(max(d2, 0.0), top) - band),
               scale * e3 * max(0.0, min(max(d3, 0.0), top) - band),
               scale * e4 * max(0.0, min(max(d4, 0.0), top) - band))
        h = dt / p.substeps
        s = self._s
        k = self._constants
        for _ in range(p.substeps):
            s = rk4_step(s, tgt, k, h, self.on_ground)
            self._ground_contact(s, k)
        self._s = s
        self._update_battery(dt)
        self._update_servo(cmd.servo, dt)
        self.frame += 1
        self._sensors = self._make_sensors()

    # -- pieces ---------------------------------------------------------------------------
    def _motors(self, motor: int) -> range:
        if not (isinstance(motor, int) and 0 <= motor <= 4):
            raise ValueError(f"motor: {motor!r} must be 1..4 (0 = all)")
        return range(4) if motor == 0 else range(motor - 1, motor)

    def _make_constants(self) -> BodyConstants:
        p = self.params
        mp = self._payload_kg if self.payload_attached else 0.0
        extra = mp * p.payload_arm_m**2  # point mass under the CG adds m d^2 to I_x, I_y
        return BodyConstants(p.mass_kg + mp, p.ixx_kg_m2 + extra, p.iyy_kg_m2 + extra,
                             p.izz_kg_m2, p.arm_m, p.yaw_coeff_c, p.g_m_s2, p.drag,
                             p.w_motor_rad_s)

    def _ground_contact(self, s: list[float], k: BodyConstants) -> None:
        """Floor at z_ned = 0: rest on it, lift off only when thrust exceeds weight."""
        thrust = s[13] + s[14] + s[15] + s[16]
        if self.on_ground:
            qx, qy = s[7], s[8]
            up = thrust * (1.0 - 2.0 * (qx * qx + qy * qy))
            if up > k.mass_kg * k.g_m_s2:
                self.on_ground = False
                self._max_alt_since_contact = 0.0
            return
        alt = -s[2]
        if alt > self._max_alt_since_contact:
            self._max_alt_since_contact = alt
        if s[2] > 0.0:
            # Touch-down: stop on the floor, level, keeping the heading.
            qw, qz = s[6], s[9]
            yaw = math.atan2(2 * (qw * qz + s[7] * s[8]), 1 - 2 * (s[8] * s[8] + qz * qz))
            s[2] = 0.0
            s[3:6] = [0.0, 0.0, 0.0]
            s[6:10] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            s[10:13] = [0.0, 0.0, 0.0]
            self.on_ground = True
            if self._max_alt_since_contact > self.params.floor_contact_min_alt_m:
                t_c = self.t_s + self.params.frame_dt_s
                self.emit_event("floor contact", f"floor contact t={t_c:.2f} after "
                                f"{self._max_alt_since_contact:.2f} m")
            self._max_alt_since_contact = 0.0

    def _battery_voltage(self, current_a: float) -> float:
        p = self.params
        return p.batt_cells * cell_ocv_v(self._soc) - current_a * p.batt_r_pack_ohm / p.batt_packs

    def _update_battery(self, dt: float) -> None:
        p = self.params
        thrust = self._s[13] + self._s[14] + self._s[15] + self._s[16]
        self._current_a = p.batt_idle_a + p.batt_a_per_n * thrust
        used_mah = self._current_a * dt / 3.6
        self._consumed_mah += used_mah
        self._soc = max(0.0, self._soc - used_mah / (p.batt_capacity_mah * p.batt_packs))

    def _update_servo(self, servo_cmd: float, dt: float) -> None:
        p = self.params
        target = max(-1.0, min(1.0, servo_cmd)) * p.servo_range_deg
        step = p.servo_rate_deg_s * dt  # 0.1 s per 60 deg
        ang = self._servo_deg
        ang = min(target, ang + step) if target > ang else max(target, ang - step)
        self._servo_deg = ang
        if self.payload_attached and ang <= p.servo_release_deg + 1e-9:
            self.payload_attached = False
            self._constants = self._make_constants()
            self.emit_event("payload released", f"payload released t={self.t_s + dt:.2f}")

    def _truth(self) -> Truth:
        s = self._s
        k = self._constants
        qw, qx, qy, qz = s[6], s[7], s[8], s[9]
        if self.on_ground:
            acc = (0.0, 0.0, 0.0)
        else:
            thrust = s[13] + s[14] + s[15] + s[16]
            d = k.drag
            m = k.mass_kg
            acc = ((-thrust * 2 * (qx * qz + qw * qy) - d[0] * s[3]) / m,
                   (-thrust * 2 * (qy * qz - qw * qx) - d[1] * s[4]) / m,
                   (-thrust * (1 - 2 * (qx * qx + qy * qy)) - d[2] * s[5]) / m + k.g_m_s2)
        return Truth(self.t_s, (s[0], s[1], s[2]), (s[3], s[4], s[5]), (qw, qx, qy, qz),
                     (s[10], s[11], s[12]), acc, k.mass_kg, self.payload_attached,
                     (s[13], s[14], s[15], s[16]), self.on_ground, self._servo_deg)

    def _make_sensors(self) -> SensorFrame:
        p = self.params
        truth = self._truth()
        noise = self.rng.standard_normal(_N_NOISE)
        drop = self.rng.random()
        nf = 1.0 if p.noise_enabled else 0.0
        qw, qx, qy, qz = truth.quat
        # Body <- NED is R^T: rows of R^T are columns of R.
        r = ((1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy + qw * qz), 2 * (qx * qz - qw * qy)),
             (2 * (qx * qy - qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz + qw * qx)),
             (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)))
        g = p.g_m_s2
        an, ae, ad = truth.accel_ned_m_s2
        sf = (an, ae, ad - g)  # specific force = a - g (NED)
        ab, gb = self._accel_bias, self._gyro_bias
        nz = noise.tolist()  # 16 Python floats at once (the same values float() gives)
        an_, gn_, mn_ = p.accel_noise_m_s2, p.gyro_noise_rad_s, p.mag_noise_gauss
        r0, r1, r2 = r
        s0, s1, s2 = sf
        accel = (r0[0] * s0 + r0[1] * s1 + r0[2] * s2 + nf * (ab[0] + an_ * nz[0]),
                 r1[0] * s0 + r1[1] * s1 + r1[2] * s2 + nf * (ab[1] + an_ * nz[1]),
                 r2[0] * s0 + r2[1] * s1 + r2[2] * s2 + nf * (ab[2] + an_ * nz[2]))
        w = truth.rates_frd_rad_s
        gyro = (w[0] + nf * (gb[0] + gn_ * nz[3]), w[1] + nf * (gb[1] + gn_ * nz[4]),
                w[2] + nf * (gb[2] + gn_ * nz[5]))
        m0, m1, m2 = p.mag_north_gauss, p.mag_east_gauss, p.mag_down_gauss
        mag = (r0[0] * m0 + r0[1] * m1 + r0[2] * m2 + nf * mn_ * nz[6],
               r1[0] * m0 + r1[1] * m1 + r1[2] * m2 + nf * mn_ * nz[7],
               r2[0] * m0 + r2[1] * m1 + r2[2] * m2 + nf * mn_ * nz[8])
        alt_amsl = p.origin_alt_m + truth.alt_m
        pres = baro_pressure_hpa(alt_amsl) + nf * p.baro_noise_hpa * nz[9]
        baro = BaroSample(pres, 44330.77 * (1.0 - (pres / 1013.25) ** 0.190263), 20.0)
        mocap = self._mocap(truth, nz[10:16], drop, nf)
        v = self._battery_voltage(self._current_a)
        soc = self._soc
        batt = BatterySample(v, self._current_a, soc, self._consumed_mah, p.batt_cells)
        return SensorFrame(
            truth.t_s, self.time_usec,
            ImuSample((accel[0], accel[1], accel[2]), (gyro[0], gyro[1], gyro[2]),
                      (mag[0], mag[1], mag[2])),
            baro, mocap, batt, truth,
        )

    def _mocap(self, truth: Truth, noise: list[float], drop: float, nf: float
               ) -> MocapSample | None:
        p = self.params
        dt = p.frame_dt_s
        lat_frames = round(p.mocap_latency_ms / 1000.0 / dt)
        hist = self._mocap_hist
        hist.append((truth.t_s, truth.pos_ned_m + truth.quat))
        while len(hist) > lat_frames + 1:
            hist.popleft()
        # 100 Hz camera: a sample is due at frames where a camera tick falls.
        k = self.frame
        due = k == 0 or math.floor(k * dt * p.mocap_rate_hz + 1e-9) > math.floor(
            (k - 1) * dt * p.mocap_rate_hz + 1e-9)
        if not due or drop < p.mocap_drop_prob:
            return None
        t_cap, v = hist[0]
        pn = nf * p.mocap_pos_noise_m
        pos = (v[0] + pn * noise[0], v[1] + pn * noise[1], v[2] + pn * noise[2])
        # Small attitude error: q (x) [1, d/2].
        an = nf * p.mocap_att_noise_rad * 0.5
        dx, dy, dz = an * noise[3], an * noise[4], an * noise[5]
        w, x, y, z = v[3], v[4], v[5], v[6]
        qn = (w - x * dx - y * dy - z * dz, x + w * dx + y * dz - z * dy,
              y + w * dy + z * dx - x * dz, z + w * dz + x * dy - y * dx)
        nq = math.sqrt(sum(c * c for c in qn))
        return MocapSample(t_cap, pos, (qn[0] / nq, qn[1] / nq, qn[2] / nq, qn[3] / nq))

