"""COMMAND_* into the rooms and back as one COMMAND_ACK, with pymavlink's codec and no socket;
and the MAVLink numbers the pure rooms carry, pinned to the dialect."""

from __future__ import annotations

import math
from typing import Any

from onboard_rooms import Rooms

from onboard.commands import FORCE_DISARM_MAGIC, Commands, decode_command
from onboard.mission_exec import ItemCommand
from onboard.state import Result, Severity
from qball_common.ids import MODES
from qball_common.link import mavlink

_GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _rx(msg: Any) -> Any:
    """``msg`` as received: packed and parsed, with its header."""
    return mavlink.MAVLink(None).parse_buffer(msg.pack(_GCS))[0]


def _long(cmd: int, *p: float, confirmation: int = 0) -> Any:
    params = list(p) + [0.0] * (7 - len(p))
    return _rx(mavlink.MAVLink_command_long_message(1, 1, cmd, confirmation, *params))


class _Payload:
    def __init__(self) -> None:
        self.grabs: list[bool] = []

    def gripper(self, grab: bool) -> None:
        self.grabs.append(grab)


def _commands(params: dict[str, float] | None = None) -> tuple[Rooms, Commands, _Payload]:
    r = Rooms(params=params)
    payload = _Payload()
    return r, Commands(r.state, r.params, r.events, r.modes, payload, sysid=1), payload


def test_pure_rooms_use_the_dialect_numbers() -> None:
    for prefix, enum in (("MAV_RESULT", Result), ("MAV_SEVERITY", Severity),
                         ("MAV_CMD", ItemCommand)):
        for name, value in enum.__members__.items():
            assert getattr(mavlink, f"{prefix}_{name}") == value, (prefix, name)


def test_decode_long_and_int() -> None:
    c = decode_command(_long(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5, confirmation=2))
    assert (c.command, c.params[6], c.src, c.kind, c.confirmation) == (
        mavlink.MAV_CMD_NAV_TAKEOFF, 1.5, (255, 190), "COMMAND_LONG", 2)
    i = decode_command(_rx(mavlink.MAVLink_command_int_message(
        1, 1, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 1, 4, 0, 0, 7, 8,
        -1.0)))
    assert i.params == (1.0, 4.0, 0.0, 0.0, 7, 8, -1.0) and i.kind == "COMMAND_INT"
    assert i.confirmation == 0  # COMMAND_INT has no retry counter
    nan = decode_command(_long(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan))
    assert nan.key == decode_command(_long(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan)).key


def test_arm_disarm_and_force() -> None:
    r, cmds, _ = _commands()
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert cmds.handle(_long(arm, 2.0), []).result == Result.DENIED
    ack = cmds.handle(_long(arm, 1.0), [])
    assert ack.result == Result.ACCEPTED and ack.command == arm and r.state.armed
    assert (ack.target_system, ack.target_component) == (255, 190)
    r.modes.takeoff(0.8)
    assert cmds.handle(_long(arm, 0.0), []).result == Result.DENIED
    assert cmds.handle(_long(arm, 0.0, FORCE_DISARM_MAGIC), []).result == Result.ACCEPTED
    assert not r.state.armed


def test_a_retry_gets_the_first_answer_without_running_again() -> None:
    r, cmds, _ = _commands()
    r.modes.arm()
    tk = mavlink.MAV_CMD_NAV_TAKEOFF
    assert cmds.handle(_long(tk, 0, 0, 0, 0, 0, 0, 0.8), []).result == Result.ACCEPTED
    r.state.ramp = None  # the climb ended: a new take-off now would be rejected
    again = cmds.handle(_long(tk, 0, 0, 0, 0, 0, 0, 0.8, confirmation=1), [])
    assert again.result == Result.ACCEPTED
    fresh = cmds.handle(_long(tk, 0, 0, 0, 0, 0, 0, 0.8), [])  # confirmation 0: a new command
    assert fresh.result == Result.TEMPORARILY_REJECTED


def test_mode_land_mission_gripper_servo() -> None:
    r, cmds, payload = _commands()
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert cmds.handle(_long(mavlink.MAV_CMD_DO_SET_MODE, 0, MODES["LOITER"]), []).result == \
        Result.UNSUPPORTED
    assert cmds.handle(_long(mavlink.MAV_CMD_DO_SET_MODE, custom, MODES["LOITER"]), []).result \
        == Result.ACCEPTED and r.state.mode == MODES["LOITER"]
    assert cmds.handle(_long(mavlink.MAV_CMD_NAV_LAND), []).result == Result.TEMPORARILY_REJECTED
    assert cmds.handle(_long(mavlink.MAV_CMD_MISSION_START), []).result == Result.DENIED
    assert cmds.handle(_long(mavlink.MAV_CMD_DO_GRIPPER, 1, 0.5), []).result == Result.DENIED
    assert cmds.handle(_long(mavlink.MAV_CMD_DO_GRIPPER, 1, 0.0), []).result == Result.ACCEPTED
    assert payload.grabs == [False]
    servo = mavlink.MAV_CMD_DO_SET_SERVO
    assert cmds.handle(_long(servo, 4, 1500), []).result == Result.DENIED  # not the payload's
    assert cmds.handle(_long(servo, 5, 2201), []).result == Result.DENIED
    assert cmds.handle(_long(servo, 5, 1750), []).result == Result.ACCEPTED
    assert r.state.servo == 0.5
    # REQUEST_MESSAGE: AUTOPILOT_VERSION answered (tests/closed_loop/test_stock_client_surface.py),
    # a message the autopilot never sends is not
    assert cmds.handle(_long(mavlink.MAV_CMD_REQUEST_MESSAGE, 148), []).result == \
        Result.ACCEPTED
    assert cmds.handle(_long(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999), []).result == \
        Result.UNSUPPORTED


def test_inject_failure_goes_to_the_emulator_only_when_enabled_and_armed() -> None:
    r, cmds, _ = _commands({"SYS_FAILURE_EN": 1})
    inj = mavlink.MAV_CMD_INJECT_FAILURE
    motor, off = mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OFF
    to_sim: list[Any] = []
    assert cmds.handle(_long(inj, motor, off, 2), to_sim).result == Result.DENIED  # disarmed
    r.modes.arm()
    assert cmds.handle(_long(inj, motor, off, 5), to_sim).result == Result.UNSUPPORTED
    assert cmds.handle(_long(inj, motor, off, 2), to_sim).result == Result.ACCEPTED
    assert len(to_sim) == 1 and to_sim[0].target_component == 25 and to_sim[0].param3 == 2.0
    assert r.texts()[-1] == "failure injected: motor 2 type 1"
