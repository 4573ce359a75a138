"""The thrust-authority decision (onboard.control.authority, onboard.health) and the allocation
that keeps yaw before the collective (onboard.control.mixer.allocate_yaw_first).

Golden numbers by hand from Table 3.1: a healthy motor makes at most K (0.1 - 0.06) = 4.8 N,
the 1.4 kg vehicle weighs 1.4 x 9.81 = 13.734 N (qball_common.constants.G_M_S2).
"""

from __future__ import annotations

import math

import pytest

from onboard.control.authority import authority_loss, thrust_authority
from onboard.control.mixer import MotorLimits, allocate_fast, allocate_yaw_first, torques_fast
from onboard.core import Autopilot
from onboard.params import ParamStore
from onboard.state import Result
from qball_common.ids import MODES

H = 4.8  # N, a healthy motor's most
W = 1.4 * 9.81  # N
ARM, C, D0, DMAX = 0.2, 1.0, 0.06, 0.1


def test_level_thrust_is_four_times_the_weakest_motor_and_yaw_free_the_pairs() -> None:
    a = thrust_authority((0.72, 1.0, 1.0, 1.0), 1.4, H)
    assert a.level_n == pytest.approx(4 * 0.72 * 4.8)  # 13.824 N
    assert a.yaw_free_n == pytest.approx(2 * 0.72 * 4.8 + 2 * 4.8)  # F1 = F3 = h1, F2 = F4 = h2
    assert a.weight_n == pytest.approx(W)
    assert a.weakest == 1
    assert a.margin == pytest.approx(13.824 / W - 1.0)
    b = thrust_authority((1.0, 0.9, 1.0, 0.6), 1.7, H)
    assert b.weakest == 4 and b.level_n == pytest.approx(4 * 0.6 * 4.8)
    assert b.yaw_free_n == pytest.approx(2 * 4.8 + 2 * 0.6 * 4.8)


@pytest.mark.parametrize("bad", [(1.0, 1.0, 1.0), (1.1, 1.0, 1.0, 1.0), (-0.1, 1, 1, 1)])
def test_bad_effectiveness_is_refused(bad: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="eff4"):
        thrust_authority(bad, 1.4, H)


def test_bad_mass_is_refused() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        thrust_authority((1, 1, 1, 1), 0.0, H)
    with pytest.raises(ValueError, match="mass_kg"):
        thrust_authority((1, 1, 1, 1), 1.4, math.nan)


def _eff_for_margin(margin: float) -> float:
    """The effectiveness of motor 1 that gives ``margin`` (4 e H = (1 + margin) W)."""
    return (1.0 + margin) * W / (4.0 * H)


@pytest.mark.parametrize(("margin", "lost"), [(0.099, True), (0.101, False), (0.1 - 1e-9, True),
                                              (0.35, False), (-0.2, True)])
def test_both_sides_of_the_margin(margin: float, lost: bool) -> None:
    a = thrust_authority((_eff_for_margin(margin), 1.0, 1.0, 1.0), 1.4, H)
    why = authority_loss(a, 0.1)
    assert (why is not None) is lost


def test_the_margin_itself_is_not_a_loss() -> None:
    a = thrust_authority((1.0, 1.0, 1.0, 1.0), 1.4, H)
    assert authority_loss(a, a.margin) is None
    assert authority_loss(a, a.margin + 1e-12) is not None


def test_the_reason_says_what_is_weak_and_what_it_had_to_reach() -> None:
    # short of the weight: the weight is the number
    a = thrust_authority((0.70, 1.0, 1.0, 1.0), 1.4, H)
    assert authority_loss(a, 0.1) == "motor 1 at 70 %, max thrust 13.4 N < 13.7 N weight"
    # above the weight, below the margin: the weight with the margin
    b = thrust_authority((1.0, 1.0, 0.75, 1.0), 1.4, H)
    assert authority_loss(b, 0.1) == ("motor 3 at 75 %, max thrust 14.4 N < 15.1 N "
                                      "(weight + 10 %)")
    # all four within a point: a collective loss
    c = thrust_authority((0.74, 0.745, 0.74, 0.748), 1.4, H)
    assert authority_loss(c, 0.1) == ("all motors at 74 %, max thrust 14.2 N < 15.1 N "
                                      "(weight + 10 %)")
    d = thrust_authority((0.74, 0.76, 0.74, 0.74), 1.4, H)  # two points apart: one motor
    reason = authority_loss(d, 0.1)
    assert reason is not None and reason.startswith("motor 1 at 74 %")


# ---------------------------------------------------------------- the yaw-first allocation
def _lim(eff: tuple[float, float, float, float]) -> MotorLimits:
    return MotorLimits.build(eff, 120.0, D0, DMAX)


def test_yaw_first_keeps_the_yaw_that_thrust_first_loses_with_a_motor_at_its_bound() -> None:
    # motor 1 at 72 %: at the weight the weak pair (1, 3) sits at its bound; a yaw torque that
    # needs motors 1 and 3 up (yaw_frd = c (F2 + F4 - F1 - F3) < 0) has no headroom left
    lim = _lim((0.72, 1.0, 1.0, 1.0))
    tau_yaw, level = -0.2, 4 * 0.72 * 4.8  # the collective asked: the most it has level
    f, _, sat, _, yaw = allocate_fast(level, 0.0, 0.0, tau_yaw, ARM, C, D0, DMAX, lim)
    assert sat and yaw < 1e-9  # thrust first: the yaw is given up
    f2, duty, sat2, rp, yaw2 = allocate_yaw_first(level, 0.0, 0.0, tau_yaw, ARM, C, D0, DMAX,
                                                  lim)
    assert sat2 and rp == 1.0 and yaw2 == pytest.approx(1.0)
    assert torques_fast(f2, ARM, C)[2] == pytest.approx(tau_yaw)
    assert sum(f) == pytest.approx(level)
    assert sum(f2) == pytest.approx(level - abs(tau_yaw) / C)  # the yaw costs |tau| / c
    assert all(0.0 <= x <= h + 1e-12 for x, h in zip(f2, lim.f_hi_n, strict=True))
    assert all(D0 <= d <= DMAX for d in duty)


def test_yaw_first_equals_thrust_first_when_everything_fits() -> None:
    lim = _lim((1.0, 0.9, 1.0, 1.0))
    args = (W, 0.05, -0.03, 0.02, ARM, C, D0, DMAX, lim)
    a, b = allocate_fast(*args), allocate_yaw_first(*args)
    assert not a[2] and not b[2]
    assert a[0] == pytest.approx(b[0], abs=1e-12) and a[1] == pytest.approx(b[1], abs=1e-12)


def test_yaw_first_scales_a_yaw_that_does_not_fit_and_keeps_every_motor_in_range() -> None:
    lim = _lim((0.5, 1.0, 1.0, 1.0))
    f, _, sat, rp, yaw = allocate_yaw_first(W, 0.1, 0.0, 12.0, ARM, C, D0, DMAX, lim)
    assert sat and rp == 1.0 and 0.0 < yaw < 1.0
    assert all(-1e-12 <= x <= h + 1e-12 for x, h in zip(f, lim.f_hi_n, strict=True))
    tr, tp, ty = torques_fast(f, ARM, C)
    assert tr == pytest.approx(0.1) and ty == pytest.approx(12.0 * yaw)
    # the binding pair (motor 2 up, motor 1 down): motor 2 at its most, motor 1 at 0
    assert yaw == pytest.approx((4.8 - 0.25) / 6.0)  # (h2 - p2 + p1) / (y2 - y1), u3 = 0.5
    assert f[1] == pytest.approx(4.8) and f[0] == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------- the policy (onboard.health)
def _ap(**params: float) -> Autopilot:
    ap = Autopilot(ParamStore({"MDL_PAYLOAD_KG": 0.0, **params}))
    ap.state.armed = ap.state.flying = True
    return ap


def test_health_says_it_once_in_flight_and_not_otherwise() -> None:
    ap = _ap()
    ap.health.motor_eff = (_eff_for_margin(0.099), 1.0, 1.0, 1.0)
    assert ap.health.authority(0.05) is None  # on the floor (MIN_ALT_M 0.1): not judged
    why = ap.health.authority(0.8)
    assert why is not None and why.startswith("motor 1 at 79 %")
    assert ap.state.authority_lost == why and ap.stack.lift_headroom_n is not None
    assert ap.stack.lift_headroom_n == pytest.approx(4 * _eff_for_margin(0.099) * H - W)
    assert ap.health.authority(0.8) is None  # once per flight
    ok = _ap()
    ok.health.motor_eff = (_eff_for_margin(0.101), 1.0, 1.0, 1.0)
    assert ok.health.authority(0.8) is None and ok.state.authority_lost is None
    off = _ap(AUTH_EN=0)
    off.health.motor_eff = (0.5, 1.0, 1.0, 1.0)
    assert off.health.authority(0.8) is None and off.state.authority_lost is None
    ground = _ap()
    ground.state.flying = False
    ground.health.motor_eff = (0.5, 1.0, 1.0, 1.0)
    assert ground.health.authority(0.8) is None


def test_the_margin_parameter_and_the_ground_notice_count() -> None:
    ap = _ap(AUTH_MARGIN=0.3)  # a healthy vehicle has 4 x 4.8 / 13.73 - 1 = 39.8 %
    assert ap.health.authority(0.8) is None
    ap.stack.effectiveness = 0.9  # FTC_EFF: 17.3 N level, 25.8 %
    why = ap.health.authority(0.8)
    assert why == "all motors at 90 %, max thrust 17.3 N < 17.9 N (weight + 30 %)"
    heavy = _ap(MDL_MASS_KG=1.8)  # 17.65 N weight: 8.8 % margin, healthy motors
    assert heavy.health.authority(0.8) == ("all motors at 100 %, max thrust 19.2 N < 19.4 N "
                                           "(weight + 10 %)")


def test_descent_mode_refusals_and_a_new_arm() -> None:
    ap = _ap(LAND_RATE_MS=0.5, AUTH_DSC_MS=0.2)
    ap.state.ref_alt_m = 0.8
    ap.state.mode = MODES["AUTO"]
    ap.modes.controlled_descent("motor 1 at 50 %, max thrust 9.6 N < 13.7 N weight")
    ap.state.authority_lost = "x"
    s = ap.state
    assert s.mode == MODES["LAND"] and s.ramp == (0.0, 0.2)  # the smaller of the two rates
    assert ap.stack.attitude.yaw_first
    assert s.ref_alt_m == 0.0  # from the altitude it has (the estimate: on the floor here)
    texts = [t for _, t in ap.events.pending]
    assert texts[0] == ("authority lost: motor 1 at 50 %, max thrust 9.6 N < 13.7 N weight: "
                        "descending")
    assert ap.modes.set_mode(MODES["GUIDED"], "command") is Result.DENIED
    assert ap.modes.set_mode(MODES["LAND"], "command") is Result.ACCEPTED  # already in it
    assert ap.modes.takeoff(0.8) is Result.DENIED
    s.flying = False  # on the floor, still armed: take-off still refused
    assert ap.modes.takeoff(0.8) is Result.DENIED
    assert "takeoff refused: authority lost, disarm and arm again" in [
        t for _, t in ap.events.pending]
    assert ap.modes.set_mode(MODES["GUIDED"], "command") is Result.ACCEPTED  # on the ground


def test_accommodating_a_loss_rescales_the_modelled_thrusts_and_the_ratios() -> None:
    from onboard.control.thrust_ratio import ThrustRatioMonitor

    m = ThrustRatioMonitor(120.0, 15.0, D0, 0.01, warmup_s=0.0)
    for _ in range(200):  # 2 s at a hover duty: the modelled thrusts settle at K (d - d0)
        m.propagate((0.0886,) * 4)
    assert m.update(2.0, -9.81, True) is None
    before, r = m.motor_thrusts_n, m.r_fast
    m.set_effectiveness((0.5, 1.0, 1.0, 1.0))
    after = m.motor_thrusts_n
    assert after[0] == pytest.approx(0.5 * before[0]) and after[1:] == before[1:]
    assert m.r_fast == pytest.approx(r * sum(before) / sum(after))
    assert m.r_base == pytest.approx(m.r_fast)


def test_the_fault_estimator_keeps_its_baseline_through_an_accommodation() -> None:
    from onboard.control.fault_estimator import MotorFaultEstimator

    est = MotorFaultEstimator((0.03, 0.04, 0.03), ARM, C, 0.01, warmup_s=0.5)
    t_hover = 1.4 * 9.81 / 4.0

    def feed(n: int, model: tuple[float, ...], t0: float) -> list[object]:
        return [est.update(t0 + 0.01 * k, (0.0, 0.0, 0.0), -9.81, 1.4, model, True)
                for k in range(n)]

    assert not any(feed(100, (t_hover,) * 4, 0.0))
    assert est.e_base == pytest.approx([1.0] * 4)
    est.accommodate((0.8, 1.0, 1.0, 1.0))
    assert est.e_base == pytest.approx([1.25, 1.0, 1.0, 1.0])  # in the new model's units
    eff = est.effectiveness
    assert eff is not None and eff[0] == pytest.approx(1.25)
    # the model now says 0.8 of motor 1's thrust, the motor makes what it made: no change
    assert not any(feed(100, (0.8 * t_hover, t_hover, t_hover, t_hover), 1.0))
    with pytest.raises(ValueError, match="scale4"):
        est.accommodate((0.0, 1.0, 1.0, 1.0))
