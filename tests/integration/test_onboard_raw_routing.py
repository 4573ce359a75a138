"""onboard's fast emulator path: frames split without the parser, forwarded byte for byte.

One emulator datagram (truth, a frame with a broken CRC, an unknown id, mocap, battery,
HIL_SENSOR) goes into a real :class:`OnboardProcess` over loopback sockets; the sensors reach
the tick inputs, the bad frames are counted, and the ground gets the good non-sensor frames
unchanged, batched in one datagram.
"""

from __future__ import annotations

import socket
from typing import Any

import numpy as np
import pytest

from onboard.params import ParamStore
from onboard.process import OnboardProcess, parse_args
from qball_common.link import free_udp_port, mavlink

# a stalled-read test reads in 8 ms windows of wall time: run apart (tools/run_tests.py)
pytestmark = pytest.mark.realtime


def _sock(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(2.0)
    return s


def _close(proc: OnboardProcess, *socks: socket.socket) -> None:
    proc.sim.close()
    for g in proc.gcs:
        g.close()
    for s in socks:
        s.close()


def test_raw_split_forwards_bytes_counts_bad_and_feeds_sensors() -> None:
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    sim, gcs = _sock(sim_port), _sock(gcs_port)
    proc = OnboardProcess(parse_args(["--sim-link", f"udpout:127.0.0.1:{sim_port}",
                                      "--gcs-link", f"udpout:127.0.0.1:{gcs_port}"]),
                          ParamStore())
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    try:
        proc.sim.open()
        for g in proc.gcs:
            g.open()
        proc._poller()  # corks the ground links, as the loops do
        truth = bytes(mavlink.MAVLink_hil_state_quaternion_message(
            20_000, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))
        lpos = bytearray(mavlink.MAVLink_local_position_ned_message(
            20, 0.1, 0.2, -0.8, 0, 0, 0).pack(mav))
        lpos[14] ^= 0x40  # broken CRC: dropped and counted
        att = bytes(mavlink.MAVLink_attitude_message(20, 0.01, 0.02, 0.03, 0, 0, 0).pack(mav))
        unknown = bytearray(att)
        unknown[7:10] = (0xABCDEF).to_bytes(3, "little")  # no such message id
        mocap = bytes(mavlink.MAVLink_att_pos_mocap_message(
            15_000, [1.0, 0.0, 0.0, 0.0], 0.3, -0.2, -0.8, [float("nan")] + [0.0] * 20).pack(mav))
        volts = [4100, 4000, 3900] + [65535] * 7
        batt = bytes(mavlink.MAVLink_battery_status_message(
            0, 0, 3, 32767, volts, 100, 50, -1, 90, 0, 1, [0, 0, 0, 0], 0, 0).pack(mav))
        text = bytes(mavlink.MAVLink_statustext_message(4, b"SIM: fault applied", 0, 0).pack(mav))
        sensor = bytes(mavlink.MAVLink_hil_sensor_message(
            20_000, 0.1, 0.2, -9.81, 0.01, -0.02, 0.03, 0.2, 0, 0.4, 1013.0, 0, 0.5, 20.0,
            0x1FFF, 0).pack(mav))
        sim.sendto(truth + bytes(lpos) + att + bytes(unknown) + mocap + batt + text + sensor,
                   ("127.0.0.1", proc.sim.local_port))
        proc.sim.wait(2.0)
        before = proc.sim.stats.bad_frames
        assert proc._drain() is True
        assert proc.sim.stats.bad_frames - before == 2
        assert proc._frame_usec == 20_000
        assert proc._inputs.accel_m_s2 is not None
        np.testing.assert_allclose(proc._inputs.accel_m_s2, [0.1, 0.2, -9.81], rtol=1e-6)
        np.testing.assert_allclose(proc._latest_gyro, [0.01, -0.02, 0.03], rtol=1e-6)
        (t_s, pos, q), = proc._inputs.mocap
        assert t_s == 0.015
        np.testing.assert_allclose(pos, [0.3, -0.2, -0.8], rtol=1e-6)
        np.testing.assert_array_equal(q, [1.0, 0.0, 0.0, 0.0])
        b = proc._inputs.battery  # cells 4.1 + 4.0 + 3.9 V, 1 A, 50 mAh used, 90 % left
        assert b is not None and abs(b.voltage_v - 12.0) < 1e-9
        assert (b.current_a, b.consumed_mah, b.remaining_pct, b.cells_mv) == (
            1.0, 50.0, 90, (4100, 4000, 3900))
        proc._flush_ground()
        data, _ = gcs.recvfrom(65535)
        assert data == truth + att + text  # one datagram, each frame unchanged
        gcs.settimeout(0.1)
        try:
            extra = gcs.recvfrom(65535)[0]
        except TimeoutError:
            extra = b""
        assert extra == b""
    finally:
        _close(proc, sim, gcs)


def test_odd_datagram_takes_the_parser_and_big_batches_split() -> None:
    from onboard.process import GROUND_DATAGRAM_BYTES

    sim_port, gcs_port = free_udp_port(), free_udp_port()
    sim, gcs = _sock(sim_port), _sock(gcs_port)
    proc = OnboardProcess(parse_args(["--sim-link", f"udpout:127.0.0.1:{sim_port}",
                                      "--gcs-link", f"udpout:127.0.0.1:{gcs_port}"]),
                          ParamStore())
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    try:
        proc.sim.open()
        for g in proc.gcs:
            g.open()
        proc._poller()
        att = bytes(mavlink.MAVLink_attitude_message(20, 0.01, 0.02, 0.03, 0, 0, 0).pack(mav))
        # A trailing stray byte: not a clean run of frames, so the full parser decodes it
        sim.sendto(att + b"\x07", ("127.0.0.1", proc.sim.local_port))
        proc.sim.wait(2.0)
        assert proc._drain() is False
        proc._flush_ground()
        assert gcs.recvfrom(65535)[0] == att
        # 40 status texts in one datagram: forwarded in datagrams of at most 1400 bytes
        texts = [bytes(mavlink.MAVLink_statustext_message(
            4, f"SIM: event number {i:02d} of forty".encode(), 0, 0).pack(mav)) for i in range(40)]
        sim.sendto(b"".join(texts), ("127.0.0.1", proc.sim.local_port))
        proc.sim.wait(2.0)
        proc._drain()
        proc._flush_ground()
        got: list[bytes] = []
        gcs.settimeout(0.5)
        while len(b"".join(got)) < len(b"".join(texts)):
            got.append(gcs.recvfrom(65535)[0])
        assert b"".join(got) == b"".join(texts)
        assert len(got) == -(-len(b"".join(texts)) // (GROUND_DATAGRAM_BYTES // len(texts[0])
                                                       * len(texts[0])))
        assert max(len(d) for d in got) <= GROUND_DATAGRAM_BYTES
    finally:
        _close(proc, sim, gcs)


def test_one_stalled_ground_read_does_not_lock_the_ground_out() -> None:
    # Real time reads a ground datagram only if the slowest recent one would end before the
    # control deadline. One read stalled for 20 ms (a preemption) once made that estimate
    # larger than a period; it decays only as datagrams are read, so none was read again: the
    # socket filled, the heartbeats stopped and the ground-loss failsafe landed the vehicle.
    import time

    sim_port, gcs_port = free_udp_port(), free_udp_port()
    sim, gcs = _sock(sim_port), _sock(gcs_port)
    proc = OnboardProcess(parse_args(["--sim-link", f"udpout:127.0.0.1:{sim_port}",
                                      "--gcs-link", f"udpout:127.0.0.1:{gcs_port}",
                                      "--realtime"]), ParamStore())
    ground = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    hb = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(ground))
    try:
        proc.sim.open()
        link = proc.gcs[0]
        link.open()
        real_poll = link.poll
        stalled = [False]

        def poll_once_stalled(max_datagrams: int = 1) -> list[Any]:
            if not stalled[0]:
                stalled[0] = True
                time.sleep(0.02)
            return real_poll(max_datagrams)

        link.poll = poll_once_stalled  # type: ignore[method-assign]
        read = 0
        for _ in range(10):  # ten periods of 10 ms, a heartbeat waiting in each
            gcs.sendto(hb, ("127.0.0.1", link.local_port))
            time.sleep(0.002)
            proc._ground_read = 0  # a new tick
            proc._drain_ground(stop_at_ns=time.monotonic_ns() + 8_000_000)
            read += len(proc._inputs.ground)
            proc._inputs.ground.clear()
        assert stalled[0]
        assert read >= 8, f"{read} of 10 heartbeats read after one stalled read"
    finally:
        _close(proc, sim, gcs)
