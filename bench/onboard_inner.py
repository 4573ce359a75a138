"""Per-call cost of the onboard inner loop: attitude LQR + allocation, and the estimator.

Old (the numpy-per-tick versions as of commit eb2626d/184a57f, copied below as the reference)
against new (``onboard.control.attitude``, ``onboard.control.mixer``, ``onboard.estimator``)
side by side in one run, on the same random inputs, interleaved in blocks so machine load
hits both alike. Prints us/call median and p99 and the old/new ratio, and the largest output
difference between the two. Not a test.

Run: .venv/bin/python bench/onboard_inner.py [--n 20000]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import time
from collections.abc import Callable

import numpy as np

from onboard.control.attitude import AttitudeController
from onboard.control.mixer import (  # _as_vec4: the argument check is not timed
    Allocation,
    _as_vec4,
    allocate,
    thrust_from_duty,
    torques_from_thrusts,
    u_from_thrust_torque,
    unmix,
)
from onboard.estimator import Estimator, position_filter
from qball_common.frames import euler_from_quat, quat_from_euler

# ----------------------------------------------------------------------------- reference (old)


def _old_max_scale(base: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    s = 1.0
    for bi, di, li, hi_i in zip(base, d, lo, hi, strict=True):
        if di > 1e-15:
            s = min(s, max(0.0, (hi_i - bi) / di))
        elif di < -1e-15:
            s = min(s, max(0.0, (li - bi) / di))
    return s


def old_allocate(thrust_n, torque_frd_n_m, arm_m=0.2, c=1.0, k_motor_n=120.0, deadband=0.06,
                 duty_max=0.1, effectiveness=None) -> Allocation:
    """Verbatim copy of the numpy ``allocate`` before the float rewrite."""
    if not np.isfinite(thrust_n):
        raise ValueError(f"thrust_n must be finite, got {thrust_n}")
    tau = np.asarray(torque_frd_n_m, dtype=float).reshape(-1)
    if tau.shape != (3,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"torque_frd_n_m must be 3 finite values, got {torque_frd_n_m}")
    eff = np.ones(4) if effectiveness is None else _as_vec4(effectiveness, "effectiveness")
    if np.any(eff < 0.0) or np.any(eff > 1.0):
        raise ValueError(f"effectiveness must be in [0, 1], got {eff.tolist()}")
    f_hi = eff * k_motor_n * (duty_max - deadband)
    f_lo = np.zeros(4)
    u = u_from_thrust_torque(thrust_n, tau, arm_m, c)
    d_rp = unmix(np.array([0.0, u[1], u[2], 0.0]))
    d_yaw = unmix(np.array([0.0, 0.0, 0.0, u[3]]))
    rp_scale = 1.0
    for i, j in itertools.product(range(4), range(4)):
        gap = d_rp[j] - d_rp[i]
        if gap > 1e-15:
            rp_scale = min(rp_scale, max(0.0, (f_hi[j] - f_lo[i]) / gap))
    rp = rp_scale * d_rp
    t_lo = float(np.max(f_lo - rp))
    t_hi = float(np.min(f_hi - rp))
    t_req = 0.25 * float(thrust_n)
    t = min(max(t_req, t_lo), t_hi) if t_lo <= t_hi else t_lo
    base = t + rp
    yaw_scale = _old_max_scale(base, d_yaw, f_lo, f_hi)
    f = np.clip(base + yaw_scale * d_yaw, f_lo, f_hi)
    duty = np.full(4, deadband)
    live = eff > 0.0
    duty[live] = deadband + f[live] / (eff[live] * k_motor_n)
    duty = np.clip(duty, deadband, duty_max)
    saturated = bool(rp_scale < 1.0 - 1e-12 or yaw_scale < 1.0 - 1e-12 or abs(t - t_req) > 1e-12)
    return Allocation(thrust_n=f, duty=duty, saturated=saturated, rp_scale=float(rp_scale),
                      yaw_scale=float(yaw_scale), thrust_total_n=float(np.sum(f)),
                      torque_frd_n_m=torques_from_thrusts(f, arm_m, c))


@dataclasses.dataclass(frozen=True, slots=True)
class _OldMotorCommand:
    duty: np.ndarray
    thrust_n: np.ndarray
    saturated: bool
    torque_frd_n_m: np.ndarray


class OldAttitude:
    """The numpy ``AttitudeController.update`` before the float rewrite (same gains)."""

    def __init__(self, new: AttitudeController) -> None:
        self.config = new.config
        self._K = new.gains
        self._lag = math.exp(-self.config.w_motor_rad_s * self.config.dt_s)
        self._eff = np.ones(4)
        self._thrust_hat = np.zeros(4)

    def set_effectiveness(self, eff4) -> None:
        e = np.asarray(eff4, dtype=float).reshape(-1)
        if e.shape != (4,) or not np.all(np.isfinite(e)) or np.any(e < 0) or np.any(e > 1):
            raise ValueError(f"eff4 must be 4 values in [0, 1], got {eff4}")
        self._eff = e.copy()

    def reset(self, thrust_n) -> None:
        self._thrust_hat = np.asarray(thrust_n, dtype=float).reshape(-1).copy()

    def update(self, euler_rad, rates_rad_s, cmd_euler_rad, thrust_n) -> _OldMotorCommand:
        cfg = self.config
        ang = np.asarray(euler_rad, dtype=float).reshape(-1)
        rat = np.asarray(rates_rad_s, dtype=float).reshape(-1)
        cmd = np.asarray(cmd_euler_rad, dtype=float).reshape(-1)
        for name, v in (("euler_rad", ang), ("rates_rad_s", rat), ("cmd_euler_rad", cmd)):
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 3 finite values, got {v.tolist()}")
        if not (math.isfinite(thrust_n) and thrust_n >= 0):
            raise ValueError(f"thrust_n must be finite and >= 0, got {thrust_n}")
        tau_hat = torques_from_thrusts(self._thrust_hat, cfg.arm_m, cfg.c)
        tau_cmd = np.empty(3)
        for i in range(3):
            e_ang = (ang[i] - cmd[i] + math.pi) % (2.0 * math.pi) - math.pi
            tau_cmd[i] = -(self._K[i] @ np.array([e_ang, rat[i], tau_hat[i]]))
        alloc = old_allocate(thrust_n, tau_cmd, arm_m=cfg.arm_m, c=cfg.c, k_motor_n=cfg.k_motor_n,
                             deadband=cfg.deadband, duty_max=cfg.duty_max, effectiveness=self._eff)
        f_ss = self._eff * thrust_from_duty(alloc.duty, cfg.k_motor_n, cfg.deadband, cfg.duty_max)
        self._thrust_hat = self._lag * self._thrust_hat + (1.0 - self._lag) * f_ss
        return _OldMotorCommand(alloc.duty, alloc.thrust_n, alloc.saturated, alloc.torque_frd_n_m)


class OldEstimator:
    """The numpy ``Estimator`` before the float rewrite."""

    def __init__(self, dt_s: float, att_gain: float = 0.2, pos_noise_m: float = 0.001,
                 accel_noise_m_s2: float = 2.0) -> None:
        self.dt_s = dt_s
        self.att_gain = att_gain
        self._A, self._K = position_filter(dt_s, pos_noise_m, accel_noise_m_s2)
        self._x = np.zeros((3, 2))
        self._euler = np.zeros(3)
        self._rates = np.zeros(3)
        self._have_mocap = False
        self._last_mocap_s = -math.inf
        self._t_s = 0.0

    def predict(self, t_s, gyro_rad_s) -> None:
        self._t_s = t_s
        self._rates = np.asarray(gyro_rad_s, dtype=float)
        roll, pitch, _ = self._euler
        p, q, r = self._rates
        cr, sr = math.cos(roll), math.sin(roll)
        cp = max(math.cos(pitch), 1e-3)
        tp = math.tan(pitch)
        self._euler += self.dt_s * np.array(
            [p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp])
        self._x = self._x @ self._A.T

    def correct_mocap(self, t_s, pos_ned_m, quat) -> None:
        pos = np.asarray(pos_ned_m, dtype=float)
        euler = np.array(euler_from_quat(np.asarray(quat, dtype=float)))
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(euler))):
            return
        if not self._have_mocap:
            self._x[:, 0] = pos
            self._x[:, 1] = 0.0
            self._euler = euler
            self._have_mocap = True
        else:
            innov = pos - self._x[:, 0]
            self._x += np.outer(innov, self._K)
            d = euler - self._euler
            d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
            self._euler += self.att_gain * d
        self._last_mocap_s = t_s

    def estimate(self) -> tuple[np.ndarray, ...]:
        return (self._x[:, 0].copy(), self._x[:, 1].copy(), self._euler.copy(),
                self._rates.copy())


# ----------------------------------------------------------------------------- timing


def _percall_us(fn: Callable[[int], object], n: int, out: list[float], k0: int) -> None:
    clock = time.perf_counter_ns
    for k in range(k0, k0 + n):
        t0 = clock()
        fn(k)
        out.append((clock() - t0) * 1e-3)


def _race(old: Callable[[int], object], new: Callable[[int], object], n: int,
          block: int = 500) -> tuple[list[float], list[float]]:
    """Per-call times (us) of old and new, interleaved in blocks of ``block`` calls."""
    to: list[float] = []
    tn: list[float] = []
    for k0 in range(0, 200, 100):  # warm-up
        _percall_us(old, 100, [], k0)
        _percall_us(new, 100, [], k0)
    for k0 in range(0, n, block):
        _percall_us(old, block, to, k0)
        _percall_us(new, block, tn, k0)
    return to, tn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per row and variant")
    n = ap.parse_args().n
    rng = np.random.default_rng(0)
    m = 1024  # input ring, realistic and some saturating
    eul = [rng.normal(0.0, [0.05, 0.05, 0.5]) for _ in range(m)]
    rat = [rng.normal(0.0, 0.3, 3) for _ in range(m)]
    cmd = [(float(a), float(b), 0.0) for a, b in rng.normal(0.0, 0.08, (m, 2))]
    thr = [float(x) for x in rng.uniform(8.0, 19.0, m)]
    tau = [rng.normal(0.0, [0.15, 0.15, 0.05]) for _ in range(m)]
    gyro = [rng.normal(0.0, 0.2, 3) for _ in range(m)]
    pos = [rng.normal([0.0, 0.0, -1.0], 0.01) for _ in range(m)]
    quat = [np.array(quat_from_euler(*e)) for e in eul]
    eff = np.array([1.0, 0.9, 1.0, 1.0])

    new_att = AttitudeController()
    old_att = OldAttitude(new_att)
    for a in (new_att, old_att):
        a.set_effectiveness(eff)
        a.reset(np.full(4, 3.43))
    new_est, old_est = Estimator(0.01), OldEstimator(0.01)

    def att(ctl: AttitudeController | OldAttitude) -> Callable[[int], object]:
        return lambda k: ctl.update(eul[k & 1023], rat[k & 1023], cmd[k & 1023], thr[k & 1023])

    def alloc(fn: Callable[..., Allocation]) -> Callable[[int], object]:
        return lambda k: fn(thr[k & 1023], tau[k & 1023], effectiveness=eff)

    def est(e: Estimator | OldEstimator) -> Callable[[int], object]:
        def f(k: int) -> None:
            i = k & 1023
            e.predict(k * 0.01, gyro[i])
            e.correct_mocap(k * 0.01, pos[i], quat[i])
        return f

    def estimate(e: Estimator | OldEstimator) -> Callable[[int], object]:
        return lambda k: e.estimate()

    # same outputs? (fresh controllers, one pass over the ring)
    a1, a0 = AttitudeController(), OldAttitude(new_att)
    d_att = 0.0
    for k in range(m):
        r1 = a1.update(eul[k], rat[k], cmd[k], thr[k])
        r0 = a0.update(eul[k], rat[k], cmd[k], thr[k])
        d_att = max(d_att, float(np.max(np.abs(r1.duty - r0.duty))),
                    float(np.max(np.abs(r1.torque_frd_n_m - r0.torque_frd_n_m))))
    d_alloc = max(float(np.max(np.abs(allocate(thr[k], tau[k] * 8).thrust_n
                                      - old_allocate(thr[k], tau[k] * 8).thrust_n)))
                  for k in range(m))
    e1, e0 = Estimator(0.01), OldEstimator(0.01)
    for k in range(m):
        est(e1)(k)
        est(e0)(k)
    s1 = e1.estimate()
    d_est = max(float(np.max(np.abs(x - y))) for x, y in zip(
        (s1.pos_ned_m, s1.vel_ned_m_s, s1.euler_rad, s1.rates_rad_s), e0.estimate(), strict=True))

    rows = [
        ("AttitudeController.update", _race(att(old_att), att(new_att), n), d_att),
        ("allocate (public, eff given)", _race(alloc(old_allocate), alloc(allocate), n), d_alloc),
        ("Estimator predict+correct", _race(est(old_est), est(new_est), n), d_est),
        ("Estimator.estimate", _race(estimate(old_est), estimate(new_est), n), 0.0),
    ]
    print(f"n = {n} calls per variant, us/call (perf_counter_ns per call)")
    hdr = (f"{'call':<30}{'old med':>9}{'old p99':>9}{'new med':>9}{'new p99':>9}"
           f"{'x med':>7}{'x p99':>7}{'max |diff|':>12}")
    print(hdr)
    print("-" * len(hdr))
    tot = np.zeros(4)
    for name, (to, tn), diff in rows:
        om, o99 = np.percentile(to, [50, 99])
        nm, n99 = np.percentile(tn, [50, 99])
        if not name.startswith("allocate"):  # update already includes its allocation
            tot += (om, o99, nm, n99)
        print(f"{name:<30}{om:>9.2f}{o99:>9.2f}{nm:>9.2f}{n99:>9.2f}"
              f"{om / nm:>7.1f}{o99 / n99:>7.1f}{diff:>12.1e}")
    print(f"{'inner tick (update+est+estim.)':<30}{tot[0]:>9.2f}{tot[1]:>9.2f}{tot[2]:>9.2f}"
          f"{tot[3]:>9.2f}{tot[0] / tot[2]:>7.1f}{tot[1] / tot[3]:>7.1f}")
    print("(the tick row sums medians and sums p99s, an upper bound on the p99 of the sum)")


if __name__ == "__main__":
    main()
