"""GroundClient against the fake vehicle over loopback: command retries, params, missions."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from test_client_fakes import DROP, FakeVehicle  # noqa: E402

from groundstation.client import (  # noqa: E402
    ClientTimeout,
    CommandRefused,
    GroundClient,
    ParamError,
)
from groundstation.missions import MissionItem  # noqa: E402
from qball_common.link import UdpLink, free_udp_port, mavlink  # noqa: E402

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


@pytest.fixture()
def rig() -> Iterator[tuple[GroundClient, FakeVehicle]]:
    port = free_udp_port()
    fake = FakeVehicle(port)
    link = UdpLink(f"udpin:127.0.0.1:{port}", 255, 190)
    link.open()
    fake.start()
    try:
        client = GroundClient(link, timeout_s=0.25, retries=3)
        client.wait_heartbeat(2.0)
        yield client, fake
    finally:
        fake.stop()
        link.close()


def test_command_acked_after_second_try_then_denied_then_silence(rig) -> None:
    client, fake = rig
    fake.command_script[ARM] = [DROP, mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED]
    assert client.command_long(ARM, [1]) == mavlink.MAV_RESULT_ACCEPTED
    confs = [c for cmd, c, _comp, _p in fake.commands if cmd == ARM]
    assert confs == [0, 1]  # the retry carried confirmation + 1
    assert fake.armed is True

    with pytest.raises(CommandRefused, match="DENIED") as info:
        client.arm(True)
    assert info.value.result == mavlink.MAV_RESULT_DENIED

    fake.command_script[ARM] = [DROP] * 10
    fake.commands.clear()
    t0 = time.monotonic()
    with pytest.raises(ClientTimeout, match="no COMMAND_ACK for COMPONENT_ARM_DISARM"):
        client.command_long(ARM, [0])
    elapsed = time.monotonic() - t0
    assert [c for _cmd, c, _comp, _p in fake.commands] == [0, 1, 2, 3]
    assert 0.9 <= elapsed < 1.6  # 4 attempts x 0.25 s


def test_set_mode_sends_custom_mode_flags(rig) -> None:
    client, fake = rig
    client.set_mode("guided")
    cmd, _conf, _comp, params = fake.commands[-1]
    assert cmd == mavlink.MAV_CMD_DO_SET_MODE
    assert params[0] == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert params[1] == 4
    client.spin(0.3)
    assert client.heartbeat().custom_mode == 4
    with pytest.raises(ValueError, match="unknown"):
        client.set_mode("ACRO")


def test_param_list_re_requests_a_lost_value_by_index(rig) -> None:
    client, fake = rig
    fake.drop_param_indices = {7, 13}
    params = client.param_list()
    assert params == fake.params[1]
    assert list(params) == [f"P{i:02d}" for i in range(20)]  # index order
    by_index = sorted(idx for comp, _name, idx in fake.param_reads if idx >= 0)
    assert by_index == [7, 13]


def test_param_list_of_the_emulator_component(rig) -> None:
    client, fake = rig
    params = client.param_list(component=25)
    assert params["SIM_FLT_MASK"] == 0.0
    assert len(params) == 7


def test_param_get_set_verify_and_rejection(rig) -> None:
    client, fake = rig
    assert client.param_get("P03") == pytest.approx(0.75)
    assert client.param_set("P03", 2.5) == pytest.approx(2.5)
    assert fake.params[1]["P03"] == pytest.approx(2.5)
    fake.reject_params = {"P04"}
    with pytest.raises(ParamError, match="P04 not set: vehicle kept 1"):
        client.param_set("P04", 9.0)
    with pytest.raises(ClientTimeout, match="NOPE"):
        client.param_get("NOPE")


def _square() -> list[MissionItem]:
    items = [MissionItem(0, 1, 22, current=1, z=-0.8)]
    for n, e in ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)):
        items.append(MissionItem(len(items), 1, 16, param1=10.0, x=n, y=e, z=-0.8))
    items.append(MissionItem(len(items), 2, 211, param1=1.0, param2=0.0))
    items.append(MissionItem(len(items), 1, 21))
    return items


def test_mission_round_trip_with_dropped_requests(rig) -> None:
    client, fake = rig
    fake.drop_request_seqs = {2}  # the vehicle's request for item 2 is lost once
    fake.ignore_download_seqs = {3}  # our request for item 3 is lost once
    items = _square()
    assert client.mission_upload(items) == len(items)
    assert fake.mission_requests_sent.count(2) == 1  # re-requested after the drop
    assert len(fake.mission) == len(items)
    assert fake.mission[1].x == 10000  # 1.0 m * 1e4 (local frame int32)
    back = client.mission_download()
    assert back == items
    assert fake.download_requests.count(3) == 2  # we re-requested item 3
    end = time.monotonic() + 1.0
    while not fake.mission_acks and time.monotonic() < end:  # the ACK is in flight
        time.sleep(0.01)
    assert fake.mission_acks[-1] == mavlink.MAV_MISSION_ACCEPTED
    client.mission_clear()
    assert client.mission_download() == []


def test_listeners_see_every_message(rig) -> None:
    client, _fake = rig
    seen: list[str] = []
    client.add_listener(lambda msg, t_ns: seen.append(msg.get_type()))
    before = client.state.messages
    client.spin(0.3)
    assert len(seen) == client.state.messages - before
    assert "LOCAL_POSITION_NED" in seen and "HEARTBEAT" in seen


def test_wait_heartbeat_times_out_without_vehicle() -> None:
    with UdpLink(f"udpin:127.0.0.1:{free_udp_port()}", 255, 190) as link:
        client = GroundClient(link)
        t0 = time.monotonic()
        with pytest.raises(ClientTimeout, match="no HEARTBEAT from vehicle 1/1"):
            client.wait_heartbeat(0.3)
        assert time.monotonic() - t0 < 0.6


def test_a_backlog_is_read_in_batches_with_the_heartbeat_between_them(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A ground that fell behind (starved of CPU) must keep its heartbeat going: one pump reads
    at most POLL_DATAGRAMS datagrams, and the periodic tasks run between pumps. (A cap of 16
    here, so the backlog fits any socket buffer; the shipped cap is 256.)"""
    import groundstation.client as gc

    assert gc.POLL_DATAGRAMS == 256
    monkeypatch.setattr(gc, "POLL_DATAGRAMS", 16)
    port = free_udp_port()
    with UdpLink(f"udpin:127.0.0.1:{port}", 255, 190) as link:
        sent = 3 * 16 + 10
        beats: list[float] = []
        with UdpLink(f"udpout:127.0.0.1:{port}", 1, 1) as vehicle:
            for _ in range(sent):  # the backlog, before the ground reads any of it
                vehicle.send(mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3))
            time.sleep(0.05)
            clock = iter(float(i) for i in range(1000))  # each call: a second later
            client = GroundClient(link, clock=lambda: next(clock), heartbeat_period_s=0)
            client.add_periodic("beat", 1.0, lambda: beats.append(0.0))
            sizes = [len(client.pump(0.0)) for _ in range(5)]
    assert sizes == [16] * 3 + [10, 0]
    assert len(beats) >= 5  # at least one run of the periodic task per pump
