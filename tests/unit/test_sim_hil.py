"""The HIL codec pieces without sockets: fast encoder/decoder vs pymavlink, control sanitising."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.generator.mavcrc import x25crc_slow

from qball_common.constants import DUTY_MAX
from qball_common.link import mavlink
from sim_vehicle.hil import FastEncoder, fast_actuator, frame_fields, mcrf4xx, sanitize_controls
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand


def test_mcrf4xx_matches_pymavlink_crc() -> None:
    rng = np.random.default_rng(5)
    for n in (1, 2, 17, 255, 300):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert mcrf4xx(data) == x25crc_slow(data).crc


def test_fast_encoder_is_byte_identical_to_pymavlink() -> None:
    sim = Simulator(VehicleParams.load(), seed=2, pos_ned_m=(0.3, -0.2, -0.8),
                    hover_motors=True)
    mine = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    enc = FastEncoder(mine)
    kinds = set()
    for _ in range(25):
        sim.step(ActuatorCommand((0.095, 0.0948, 0.0951, 0.0946)))
        for cls, args in frame_fields(sim, sim.sensors()):
            a = enc.encode(cls, args)
            b = bytes(cls(*args).pack(ref))
            ref.seq = (ref.seq + 1) % 256
            assert a == b, cls.msgname
            kinds.add(cls.msgname)
    text = (mavlink.MAVLink_statustext_message, (4, b"SIM: payload released t=30.10", 0, 0))
    assert enc.encode(*text) == bytes(text[0](*text[1]).pack(ref))
    assert kinds == {"HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE",
                     "ATT_POS_MOCAP", "BATTERY_STATUS", "NAMED_VALUE_FLOAT", "HIL_SENSOR"}
    # Every message decodes back with pymavlink
    dec = mavlink.MAVLink(None)
    sim.step(ActuatorCommand())
    buf = b"".join(enc.encode(c, a) for c, a in frame_fields(sim, sim.sensors()))
    msgs = dec.parse_buffer(buf)
    assert msgs is not None and msgs[-1].get_type() == "HIL_SENSOR"
    assert msgs[-1].time_usec == 260_000


def test_fast_actuator_decoder() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ctl = [0.9, 0.8, 0.0, 1.0, -1.0] + [0.0] * 11
    raw = bytes(mavlink.MAVLink_hil_actuator_controls_message(123_450_000, ctl, 128, 1)
                .pack(mav))
    got = fast_actuator(raw)
    assert got is not None
    assert got.time_usec == 123_450_000 and got.mode == 128
    assert got.controls[:5] == pytest.approx([0.9, 0.8, 0.0, 1.0, -1.0], abs=1e-7)
    bad = bytearray(raw)
    bad[-2] ^= 0x01
    assert fast_actuator(bytes(bad)) is None
    assert fast_actuator(raw[:-1]) is None
    hb = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav))
    assert fast_actuator(hb) is None
    assert fast_actuator(raw + raw) is None  # two frames: left to the full parser


def test_sanitize_controls_clamps_and_rejects() -> None:
    cmd, n = sanitize_controls([0.886, 0.6, 0.7, 1.0, 1.0] + [0.0] * 11, 128)
    assert cmd is not None and n == 0
    assert cmd.duty == pytest.approx((0.0886, 0.06, 0.07, 0.1))
    assert cmd.armed and cmd.servo == 1.0
    cmd, n = sanitize_controls([2.0, -1.0, 0.7, 0.7, -5.0] + [0.0] * 11, 0)
    assert cmd is not None and n == 3
    assert cmd.duty == pytest.approx((0.1, 0.0, 0.07, 0.07)) and cmd.servo == -1.0
    assert not cmd.armed
    for bad in (math.nan, math.inf, -math.inf):
        cmd, _ = sanitize_controls([0.7, 0.7, bad, 0.7, 1.0] + [0.0] * 11, 128)
        assert cmd is None
    assert sanitize_controls([0.7, 0.7], 128) == (None, 0)


def test_unchecked_command_is_the_checked_one() -> None:
    duty = (0.0886, 0.07, 0.1, 0.0)
    assert ActuatorCommand.unchecked(duty, -0.5, True) == ActuatorCommand(duty, -0.5, True)
    cmd, clamped = sanitize_controls([0.886, 1.5, -0.2, 0.7, -3.0] + [0.0] * 11, 128)
    assert clamped == 3
    duty = (0.886 * DUTY_MAX, 1.0 * DUTY_MAX, 0.0 * DUTY_MAX, 0.7 * DUTY_MAX)
    assert cmd == ActuatorCommand(duty, -1.0, True)
    with pytest.raises(AttributeError):  # still frozen
        cmd.servo = 0.0  # type: ignore[misc]
