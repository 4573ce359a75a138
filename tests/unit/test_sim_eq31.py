"""A 5 s small-angle open-loop run against an independent integration of Eq. (3.1)-(3.8).

The reference below integrates the thesis's equations in the thesis's own frame (x north,
y west, z up; Euler angles phi, theta, psi as states) with scipy's adaptive RK45, and shares
no code with the simulator. Agreement to 5 mm (of ~0.6 m travelled) and 0.2 mrad over 5 s with
angles below ~0.012 rad:
the remaining difference is the small-angle kinematics (Euler rates = body rates) and the
gyroscopic term, both second order in the angles.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

M, IX, IY, IZ, L, C, KM, WM, G = 1.4, 0.03, 0.04, 0.03, 0.2, 1.0, 120.0, 15.0, 9.81
DRAG = (0.01, 0.02, 0.03, 0.001, 0.002, 0.003)
DT = 0.01
N = 500


def duties(k: int) -> tuple[float, float, float, float]:
    """Hover plus small zero-mean cosines on the roll, pitch and yaw channels."""
    t = k * DT
    h = 0.06 + M * G / (4 * KM)
    r = 0.0001 * math.cos(2 * math.pi * t / 1.0)
    p = 0.0001 * math.cos(2 * math.pi * t / 1.3)
    y = 0.00001 * math.cos(2 * math.pi * t / 0.9)
    return (h - r - y, h + p + y, h + r - y, h - p + y)


def thesis_rhs(_t: float, s: np.ndarray, u_pwm: np.ndarray) -> np.ndarray:
    x, y, z, xd, yd, zd, phi, th, psi, phid, thd, psid, f1, f2, f3, f4 = s
    u1 = f1 + f2 + f3 + f4  # Eq. (3.8)
    u2 = -f2 + f4
    u3 = -f1 + f3
    u4 = f1 - f2 + f3 - f4
    k1, k2, k3, k4, k5, k6 = DRAG
    sps, cps, sph, cph, sth, cth = (math.sin(psi), math.cos(psi), math.sin(phi), math.cos(phi),
                                    math.sin(th), math.cos(th))
    xdd = ((sps * sph + cps * sth * cph) * u1 - k1 * xd) / M  # (3.1)
    ydd = ((sps * sth * cph - cps * sph) * u1 - k2 * yd) / M  # (3.2)
    zdd = (cph * cth * u1 - k3 * zd) / M - G  # (3.3)
    phidd = (u3 * L - k4 * phid) / IX  # (3.4), I_x
    thdd = (u2 * L - k5 * thd) / IY  # (3.5)
    psidd = (u4 * C - k6 * psid) / IZ  # (3.6)
    fdot = WM * (KM * u_pwm - np.array([f1, f2, f3, f4]))  # (3.7)
    return np.array([xd, yd, zd, xdd, ydd, zdd, phid, thd, psid, phidd, thdd, psidd, *fdot])


def test_open_loop_5_s_agrees_with_eq_3_1_to_3_6() -> None:
    params = VehicleParams.load(noise_enabled=False, batt_enabled=False, payload_kg=0.0,
                                drag=DRAG)
    f_hover = M * G / 4
    sim = Simulator(params, seed=0, pos_ned_m=(0.0, 0.0, -1.0), hover_motors=True)
    s = np.array([0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, f_hover, f_hover, f_hover, f_hover])
    max_angle = 0.0
    for k in range(N):
        d = duties(k)
        sim.step(ActuatorCommand(d))
        u = np.array([max(0.0, x - 0.06) for x in d])
        sol = solve_ivp(thesis_rhs, (0.0, DT), s, args=(u,), rtol=1e-10, atol=1e-12)
        s = sol.y[:, -1]
        max_angle = max(max_angle, *(abs(a) for a in sim.truth.euler_rad))
    roll, pitch, yaw = sim.truth.euler_rad
    n, e, dn = sim.truth.pos_ned_m
    # thesis -> NED: x = north, y = -east, z = -down; phi = roll, theta = -pitch, psi = -yaw
    assert 0.005 < max_angle < 0.08  # excited, and small
    assert abs(n - s[0]) < 5e-3
    assert abs(e - (-s[1])) < 5e-3
    assert abs(dn - (-s[2])) < 1e-4
    assert abs(roll - s[6]) < 2e-4
    assert abs(pitch - (-s[7])) < 2e-4
    assert abs(yaw - (-s[8])) < 2e-4
    assert max(abs(n), abs(e)) > 0.3  # the run did move sideways (0.6 m): 5 mm is < 1 %
