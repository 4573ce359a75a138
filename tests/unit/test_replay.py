"""Replay: byte-identical payloads, recorded pace, filters, bad arguments."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.recorder import McapRecorder
from groundstation.replay import ReplayError, replay
from qball_common.link import UdpLink, free_udp_port, mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

DT_S = 0.02


def _record(path: Path, n: int) -> list[bytes]:
    """Record n messages DT_S apart in log time; return the original wire frames."""
    rng = np.random.default_rng(11)
    frames = []
    with McapRecorder(path) as rec:
        for i in range(n):
            comp = 25 if i % 2 else 1
            mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=comp)
            mav.seq = (7 * i) % 256
            if i % 3 == 0:
                m = mavlink.MAVLink_named_value_float_message(i, b"QP_US", float(rng.normal()))
            else:
                m = mavlink.MAVLink_local_position_ned_message(
                    i, *rng.normal(size=3), math.nan, 0.0, float(rng.normal()))
            frame = m.pack(mav)
            frames.append(frame)
            rx = mavlink.MAVLink(None).parse_buffer(frame)[0]
            rec.record(rx, 1_000_000_000 + int(i * DT_S * 1e9))
    return frames


def _listen(port: int, n: int, out: list[tuple[float, bytes]], timeout_s: float) -> None:
    with UdpLink(f"udpin:127.0.0.1:{port}", 255, 190) as link:
        link_ready.set()
        end = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < end:
            if link.wait(0.05):
                for d in link.recv_datagrams():
                    out.append((time.monotonic(), d))


link_ready = threading.Event()


def _run(path: Path, n: int, **kw) -> tuple[dict, list[tuple[float, bytes]]]:
    port = free_udp_port()
    got: list[tuple[float, bytes]] = []
    link_ready.clear()
    th = threading.Thread(target=_listen, args=(port, n, got, 10.0))
    th.start()
    try:
        assert link_ready.wait(5)
        res = replay(path, f"udpout:127.0.0.1:{port}", **kw)
    finally:
        th.join(15)
    return res, got


def test_replay_byte_identical_and_paced(tmp_path: Path) -> None:
    p = tmp_path / "r.mcap"
    frames = _record(p, 60)
    res, got = _run(p, 60, rate=1.0)
    assert res["sent"] == 60 and res["bad"] == 0
    assert [d for _t, d in got] == frames  # header, payload and CRC identical
    t = np.array([a for a, _d in got])
    dev = np.abs((t - t[0]) - np.arange(60) * DT_S)
    # Paced: unpaced, the 60 frames would leave within ~1 ms and frame k would be k x 20 ms
    # early. The bounds leave room for a loaded machine (measured here: p95 0.1-1 ms quiet,
    # up to 13 ms with both cores busy), so they test the pacing, not the machine.
    assert np.percentile(dev, 95) < 0.03 and dev.max() < 0.08, dev.max()
    assert res["wall_s"] == pytest.approx(59 * DT_S, abs=0.1)


def test_rate_zero_filter_and_offset(tmp_path: Path) -> None:
    p = tmp_path / "r.mcap"
    frames = _record(p, 60)
    t0 = time.monotonic()
    res, got = _run(p, 30, rate=0, topics=["/mavlink/1/25/*"])
    assert time.monotonic() - t0 < 2.0
    assert res["sent"] == 30 and [d for _t, d in got] == frames[1::2]
    res, got = _run(p, 35, rate=0, start_offset_s=0.5)  # skips log times < 0.5 s: first 25
    assert res["sent"] == 35 and [d for _t, d in got] == frames[25:]
    res, got = _run(p, 120, rate=0, loop=True, max_loops=2)
    assert res["loops"] == 2 and len(got) == 120


def test_bad_arguments(tmp_path: Path) -> None:
    p = tmp_path / "r.mcap"
    _record(p, 3)
    with pytest.raises(ReplayError, match="rate must be >= 0"):
        replay(p, "udpout:127.0.0.1:9", rate=-1)
    with pytest.raises(ValueError, match="unknown scheme"):
        replay(p, "tcp:127.0.0.1:9")
