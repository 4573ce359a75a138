"""Link failsafes on a fake wall clock, in process (``Now(vehicle_s, wall_s)``), and live
parameter changes within the du bound.

The wall clock runs 10x slower or 10x faster than vehicle time here, so each timeout is
shown to be counted on the clock the contract names (DESIGN section 2, "Two clocks").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from loop import Loop, duties, ground

from onboard.core import Now, TickInputs
from qball_common.link import mavlink
from sim_vehicle.types import ActuatorCommand

HB = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
STRANGER_HB = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, 8, 0, 0, 4, 3)


Texts = list[tuple[float, float, str]]


def frames(lp: Loop, n: int, wall: Callable[[float], float],
           every: Callable[[float, float], list[Any]] | None = None) -> Texts:
    """``n`` frames with ``Now(t, wall(t))``; ``every(t, wall)`` adds ground messages."""
    texts = []
    for _ in range(n):
        f = lp.sim.sensors()
        t = f.t_s
        w = wall(t)
        mocap = [] if f.mocap is None else [(f.mocap.capture_t_s, np.array(f.mocap.pos_ned_m),
                                             np.array(f.mocap.quat))]
        msgs = lp.pending + (every(t, w) if every else [])
        lp.pending = []
        out = lp.ap.tick(Now(t, w), TickInputs(gyro_rad_s=np.array(f.imu.gyro_frd_rad_s),
                                               mocap=mocap, battery_v=f.battery.voltage_v,
                                               ground=msgs))
        for m in out.to_ground:
            if m.get_type() == "STATUSTEXT":
                texts.append((t, w, m.text if isinstance(m.text, str) else m.text.decode()))
        lp.sim.step(ActuatorCommand(duties(out), out.servo, out.armed))
    return texts


def _sp(n: float, e: float, alt: float) -> Any:
    return ground(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, n, e, -alt, 0, 0, 0, 0, 0, 0, 0, 0))


def _airborne(wall: Callable[[float], float]) -> Loop:
    lp = Loop()
    lp.arm_and_takeoff(0.8)
    frames(lp, 700, wall)
    lp.set_mode("GUIDED")
    return lp


def test_setpoint_loss_counts_wall_seconds_not_vehicle_seconds() -> None:
    slow = lambda t: t / 10.0  # noqa: E731 - wall runs 10x slower: 1 wall s = 10 vehicle s
    lp = _airborne(slow)
    last: list[float] = []

    def stream(t: float, w: float) -> list[Any]:
        if not last or w - last[-1] >= 0.1 - 1e-9:  # 10 Hz wall
            last.append(w)
            return [_sp(0.0, 0.0, 0.8)]
        return []

    texts = frames(lp, 600, slow, stream)  # 6 vehicle s = 0.6 wall s of stream
    assert not [x for x in texts if "failsafe" in x[2]]
    stop_w = last[-1]
    texts = frames(lp, 1200, slow)  # 12 vehicle s = 1.2 wall s without set-points
    fs = [x for x in texts if "setpoint stream lost" in x[2]]
    assert fs, texts
    t_fs, w_fs, _ = fs[0]
    assert 1.0 < w_fs - stop_w <= 1.0 + 0.0011  # one frame is 1 ms of wall here
    assert t_fs - stop_w * 10 > 9.9  # ~10 vehicle s: the vehicle clock did not decide
    assert lp.ap.mode == 5  # LOITER


def test_ground_loss_5_wall_s_foreign_sysid_does_not_count() -> None:
    fast = lambda t: 10.0 * t  # noqa: E731 - wall runs 10x faster: a frame is 0.1 wall s
    lp = _airborne(fast)
    sent: list[float] = []

    def beats(ours: bool) -> Callable[[float, float], list[Any]]:
        def f(t: float, w: float) -> list[Any]:
            # every frame: 10 Hz wall from a stranger that is no ground station (a GCS one
            # is admitted unless GCS_STRICT)
            out = [ground(STRANGER_HB, sysid=200)]
            if ours and (not sent or w - sent[-1] >= 1.0 - 1e-9):
                sent.append(w)
                out.append(ground(HB))
            return out
        return f

    texts = frames(lp, 100, fast, beats(True))  # 10 wall s with our heartbeats: no failsafe
    assert not [x for x in texts if "ground link lost" in x[2]]
    stop_w = sent[-1]
    texts = frames(lp, 100, fast, beats(False))
    fs = [x for x in texts if "ground link lost" in x[2]]
    assert fs
    assert 5.0 < fs[0][1] - stop_w <= 5.0 + 0.1 + 1e-9
    assert lp.ap.mode == 9  # LAND


def test_live_horizon_change_moves_command_within_du_bound() -> None:
    lp = Loop()
    lp.arm_and_takeoff(0.8)
    lp.run(7.0)
    lp.send(_sp(0.5, 0.0, 0.8))
    lp.send(_sp(0.5, 0.0, 0.8))  # the second within 0.5 s starts the stream
    u: list[float] = []
    for k in range(300):
        if k == 100:  # mid-manoeuvre: horizons, weight and bound change at once
            for name, v in (("MPC_NP_XY", 40), ("MPC_NC_XY", 3), ("MPC_RW_XY", 100)):
                lp.send(ground(mavlink.MAVLink_param_set_message(1, 1, name.encode(), v, 9)))
        if k % 40 == 0:
            lp.send(_sp(0.5, 0.0, 0.8))
        lp.run(0.01)
        u.append(lp.ap.stack.u["north"])
    du = np.abs(np.diff(u))
    assert lp.ap.params["MPC_NP_XY"] == 40
    assert du.max() <= 0.06 + 1e-9  # MPC_DU_XY_MAX (thesis: d sin in (-0.06, 0.06) per step)
    # The rebuild itself is no bump: the move at the change no larger than the manoeuvre's.
    assert du[98:104].max() <= du[:98].max() + 1e-9, (du[98:104], du[:98].max())
    assert du[:98].max() > 1e-3  # the manoeuvre was under way
    assert np.abs(np.array(u)).max() <= 0.03 + 1e-9  # MPC_U_XY_MAX


def test_a_retried_command_gets_the_first_answer_even_after_the_state_moved_on():
    """MAVLink retries (confirmation > 0) are idempotent: same command, same result."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from loop import Loop, ground

    from qball_common.link import mavlink as m

    L = Loop()
    L.run(0.5)
    L.send(ground(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                 1, 0, 0, 0, 0, 0, 0)))
    take = [0, 0, 0, float("nan"), 0, 0, 0.3]
    L.send(ground(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_NAV_TAKEOFF, 0, *take)))
    L.run(6.0)  # the 0.3 m ramp ends after ~2 s
    assert L.ap.state.ramp is None and L.ap.flying
    L.send(ground(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_NAV_TAKEOFF, 1, *take)))
    L.run(0.02)
    # a fresh take-off in flight is refused ...
    L.send(ground(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_NAV_TAKEOFF, 0,
                                                 *take[:6], 0.5)))
    L.run(0.02)
    results = [a.result for a in L.acks if a.command == m.MAV_CMD_NAV_TAKEOFF]
    # ... but the retry of the accepted one is answered ACCEPTED again
    assert results == [m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_ACCEPTED,
                       m.MAV_RESULT_TEMPORARILY_REJECTED]
