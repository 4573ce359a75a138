"""onboard takes vehicle data only from its emulator (issue 7): the configured address and the
emulator's ids (sysid 1, compid 25). A stranger sending valid HIL_SENSOR frames to onboard's
vehicle-link port, or the emulator's address with other ids, feeds nothing into the loop; each
stranger datagram (unparsed) and each foreign frame is counted and a STATUSTEXT names the
sender (at most one per second)."""

from __future__ import annotations

import socket
import time

import pytest

from onboard.params import ParamStore
from onboard.process import OnboardProcess, parse_args
from qball_common.ids import SIM_COMPID, VEHICLE_SYSID
from qball_common.link import free_udp_port, mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)


def _hil_sensor(t_us: int, sysid: int = VEHICLE_SYSID, compid: int = SIM_COMPID,
                gyro: float = 0.0) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = mavlink.MAVLink_hil_sensor_message(t_us, 0.0, 0.0, -9.81, gyro, gyro, gyro, 0.2, 0.0,
                                             0.4, 1013.0, 0.0, 0.0, 20.0, 0x1FFF, 0)
    return bytes(msg.pack(mav))


def _wait_drain(proc: OnboardProcess, timeout_s: float = 1.0) -> bool:
    end = time.monotonic() + timeout_s
    got = False
    while time.monotonic() < end:
        if proc.sim.wait(0.05):
            got = proc._drain_sim() or got
            if got:
                return True
    return got


def test_only_the_emulator_feeds_the_loop() -> None:
    emu = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    emu.bind(("127.0.0.1", 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    opts = parse_args(["--sim-link", f"udpout:127.0.0.1:{emu.getsockname()[1]}",
                       "--gcs-link", f"udpout:127.0.0.1:{free_udp_port()}"])
    proc = OnboardProcess(opts, ParamStore())
    try:
        proc.sim.open()
        port = proc.sim.local_port
        dest = ("127.0.0.1", port)
        # the emulator's frame is taken
        emu.sendto(_hil_sensor(10_000), dest)
        assert _wait_drain(proc)
        assert proc._frame_usec == 10_000
        # 30 from another address (one frame, or three in a datagram), 20 from the emulator's
        # address under foreign ids: none is taken, all are counted
        for i in range(30):
            data = _hil_sensor(20_000 + i, gyro=5.0)
            stranger.sendto(data if i % 2 else data * 3, dest)
        for i in range(20):
            emu.sendto(_hil_sensor(40_000 + i, sysid=42 if i % 2 else 1,
                                   compid=SIM_COMPID if i % 2 else 190, gyro=5.0), dest)
        assert not _wait_drain(proc, 0.5)
        assert proc._frame_usec == 10_000
        assert proc._latest_gyro.tolist() == [0.0, 0.0, 0.0]
        # a stranger's datagram is refused unparsed (one count each), a foreign frame each
        assert proc.sim.stats.rejected_foreign == 30 + 20
        notes = [t for _, t in proc.core.events.pending
                 if t.startswith("refused vehicle data from")]
        assert notes == [f"refused vehicle data from 127.0.0.1:{stranger.getsockname()[1]}"]
        # the emulator still flies it afterwards
        emu.sendto(_hil_sensor(20_000), dest)
        assert _wait_drain(proc)
        assert proc._frame_usec == 20_000
    finally:
        proc.sim.close()
        emu.close()
        stranger.close()
