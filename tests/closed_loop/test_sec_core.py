"""Security rules of the autopilot core: foreign sysids, SETUP_SIGNING, vehicle link loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
from loop import Loop, command, ground  # tests/closed_loop on sys.path (rootdir import)

from onboard.core import Now, TickInputs
from qball_common.ids import MODES
from qball_common.link import mavlink

FOREIGN_TRIALS = 200


def _foreign_messages(rng: np.random.Generator, n: int) -> list[object]:
    cmds = [
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0]),
        (mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, 0, 0, 0.8]),
        (mavlink.MAV_CMD_DO_SET_MODE, [mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES["GUIDED"]]),
        (mavlink.MAV_CMD_DO_GRIPPER, [1, 0.0]),
        (mavlink.MAV_CMD_NAV_LAND, []),
    ]
    out = []
    for i in range(n):
        sysid = int(rng.integers(1, 255))  # 1..254: every id but the ground's 255
        cmd, p = cmds[i % len(cmds)]
        p = list(p) + [0.0] * (7 - len(p))
        out.append(ground(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p), sysid=sysid))
    return out


def test_foreign_commands_refused_and_noted_once_per_second() -> None:
    lp = Loop()
    lp.run(0.5)
    rng = np.random.default_rng(11)
    msgs = _foreign_messages(rng, FOREIGN_TRIALS)
    for k in range(0, FOREIGN_TRIALS, 2):  # 2 per 10 ms tick over 1 s of vehicle time
        lp.send(msgs[k])
        lp.send(msgs[k + 1])
        lp.run(0.01)
    pset = ground(mavlink.MAVLink_param_set_message(1, 1, b"FS_GCS_TMO_S", 9.0,
                                                    mavlink.MAV_PARAM_TYPE_REAL32), sysid=42)
    lp.send(pset)
    lp.run(0.5)
    assert len(lp.acks) == FOREIGN_TRIALS
    assert all(a.result == mavlink.MAV_RESULT_DENIED for a in lp.acks)
    assert lp.ap.counters["foreign_commands"] == FOREIGN_TRIALS + 1
    assert not lp.ap.armed and lp.ap.mode == MODES["STABILIZE"]
    assert lp.ap.params["FS_GCS_TMO_S"] == 5.0
    notes = [e for e in lp.events if e.startswith("refused ")]
    assert 1 <= len(notes) <= 2  # 1.5 s of refusals, at most one note per second
    # the ground's own sysid still commands
    lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    lp.run(0.02)
    assert lp.acks[-1].result == mavlink.MAV_RESULT_ACCEPTED and lp.ap.armed


@pytest.mark.parametrize("strict, foreign_type", [
    (1, mavlink.MAV_TYPE_GCS),  # GCS_STRICT: only GCS_SYSID's heartbeats count
    (0, mavlink.MAV_TYPE_QUADROTOR),  # any station that says it is one; this one does not
])
def test_foreign_heartbeats_do_not_hold_off_the_ground_loss_failsafe(strict: int,
                                                                      foreign_type: int) -> None:
    lp = Loop({"FS_GCS_TMO_S": 1.0, "GCS_STRICT": strict})
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                           0, 0, 4, 3)
    foreign = mavlink.MAVLink_heartbeat_message(foreign_type, mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, 4, 3)
    lp.send(ground(hb))  # the real ground station, once, on the first tick
    t_last_gcs = lp.sim.t_s
    lp.arm_and_takeoff(0.8)
    fired_at = None
    for _ in range(60):  # 3 s, foreign heartbeats at 10 Hz
        lp.send(ground(foreign, sysid=254))
        lp.run(0.05)
        if fired_at is None and any("ground link lost" in e for e in lp.events):
            fired_at = lp.sim.t_s
    assert fired_at is not None, lp.events
    assert 1.0 <= fired_at - t_last_gcs <= 1.2
    assert lp.ap.mode == MODES["LAND"]


def _setup_signing(key: bytes, sysid: int = 255) -> object:
    return ground(mavlink.MAVLink_setup_signing_message(1, 1, list(key), 123456), sysid=sysid)


def test_setup_signing_refused_while_armed_accepted_disarmed() -> None:
    rng = np.random.default_rng(5)
    key = rng.bytes(32)
    lp = Loop()
    lp.run(0.5)
    lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    lp.run(0.02)
    assert lp.ap.armed
    lp.send(_setup_signing(key))
    lp.run(0.02)
    assert lp.ap.ground.signing_request is None
    assert lp.ap.counters["setup_signing_refused"] == 1
    assert "signing setup refused: armed" in lp.events
    lp.send(_setup_signing(key, sysid=7))  # foreign, even disarmed later: refused
    lp.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    lp.run(0.02)
    assert not lp.ap.armed and lp.ap.ground.signing_request is None
    lp.send(_setup_signing(key))
    lp.run(0.02)
    assert lp.ap.ground.signing_request == (key, 123456)
    texts = [m for m in lp.out_msgs if m.get_type() == "STATUSTEXT"]
    blob = b"".join(m.text.encode() if isinstance(m.text, str) else m.text for m in texts)
    assert key not in blob and key.hex().encode() not in blob.lower()
    assert "signing key updated" in lp.events


def test_arming_is_refused_while_the_vehicle_link_is_lost() -> None:
    """Real time, the emulator gone: vehicle time stands with its frames, so the position
    estimate never ages; arming must wait for frames again (the wall-clock link watch)."""
    lp = Loop()
    lp.run(1.0)
    ap = lp.ap
    assert not ap.armed and ap.modes.arm_check()[1] is None  # frames coming: arming allowed
    t_last = lp.sim.t_s - 0.01
    for k in range(1, 40):  # 0.78 s of housekeeping ticks, no frames: lost after 0.5 s
        ap.tick(Now(t_last, t_last + 0.02 * k), TickInputs())
    inputs = TickInputs()
    inputs.ground.append(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    out = ap.tick(Now(t_last, t_last + 0.8), inputs)
    acks = [m for m in out.to_ground if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
    texts = [str(m.text) for m in out.to_ground if m.get_type() == "STATUSTEXT"]
    assert any("arm refused: vehicle link lost" in t for t in texts), texts
    assert not ap.armed
    lp.run(0.5)  # frames again: the link is back, and arming with it
    assert ap.modes.arm_check()[1] is None


def test_telemetry_streams_go_on_with_a_new_emulator() -> None:
    """An emulator started again counts vehicle time from 0: the streams are due at once, not
    when the new clock reaches the old one (2 s here; an hour after an hour's flight)."""
    from sim_vehicle.params import VehicleParams
    from sim_vehicle.simulator import Simulator

    lp = Loop()
    lp.run(1.5)
    n0 = len(lp.out_msgs)
    lp.run(0.5)
    before = [m.get_type() for m in lp.out_msgs[n0:]]  # the last 0.5 s of the first emulator
    lp.sim = Simulator(VehicleParams.load(), seed=2)  # a new emulator: its time from 0
    n = len(lp.out_msgs)
    lp.run(0.5)
    after = [m.get_type() for m in lp.out_msgs[n:]]
    for name in ("LOCAL_POSITION_NED", "ATTITUDE", "SERVO_OUTPUT_RAW", "GLOBAL_POSITION_INT"):
        assert before.count(name) >= 5  # (20 Hz, 100 Hz and 10 Hz streams)
        assert after.count(name) >= before.count(name) - 1, (name, before.count(name),
                                                            after.count(name))


def test_vehicle_link_loss_reported_within_timeout_and_disarms() -> None:
    lp = Loop()
    lp.arm_and_takeoff(0.5)
    lp.run(2.0)
    ap = lp.ap
    assert ap.armed and ap.flying
    t_last = lp.sim.t_s - 0.01  # the last control tick's wall time (wall = vehicle time here)
    lost_at = None
    for k in range(1, 100):  # housekeeping ticks every 20 ms, no sensor frames
        wall = t_last + 0.02 * k
        out = ap.tick(Now(t_last, wall), TickInputs())
        texts = [m.text for m in out.to_ground if m.get_type() == "STATUSTEXT"]
        if any("vehicle link lost" in str(t) for t in texts):
            lost_at = wall
            assert not out.armed
            break
    assert lost_at is not None
    assert 0.5 <= lost_at - t_last <= 0.5 + 0.021
    assert not ap.armed
    hb = ap.telemetry.heartbeat()
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED == 0
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL
    duty = out.actuator_message(0, lockstep=True)
    assert duty.controls[:4] == [0.6, 0.6, 0.6, 0.6] and duty.mode & 128 == 0
