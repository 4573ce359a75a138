"""Port lanes: processes picking free ports side by side never pick the same one."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import qball_common.link as link
from qball_common.link import (
    LANE_PORTS,
    PORT_LANE_ENV,
    free_port,
    free_udp_port,
    port_lane,
    worker_lane,
)

ROOT = Path(__file__).resolve().parents[2]


def _small_lane(k: int) -> str:
    """Lane ``k`` of the finest split (128 ports), inside this worker's own lane if it has one
    (so a test holding or picking every port of it never touches another worker's ports)."""
    outer = os.environ.get(PORT_LANE_ENV)
    n = port_lane(outer)[1] if outer else 1  # type: ignore[index]
    return worker_lane(k, link._MAX_LANES // n, outer)


@pytest.fixture(autouse=True)
def _fresh_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(link, "_recent", [])  # what this process handed out: per test


def test_ports_stay_in_their_lane(monkeypatch: pytest.MonkeyPatch) -> None:
    for k in (0, 1, 2):
        monkeypatch.setenv(PORT_LANE_ENV, f"{k}/3")
        udp = [free_udp_port() for _ in range(8)]
        tcp = [free_port(socket.SOCK_STREAM) for _ in range(8)]
        assert all(p % 3 == k and p in LANE_PORTS for p in udp + tcp), (k, udp, tcp)


def test_two_picks_before_either_is_bound_differ(monkeypatch: pytest.MonkeyPatch) -> None:
    """A caller takes two ports, then its children bind them: never the same one twice, and
    a lane of the finest split still has ports after the memory is full."""
    monkeypatch.setenv(PORT_LANE_ENV, _small_lane(5))  # 128 ports: repeats would come up
    picks = [free_udp_port() for _ in range(64)]
    assert len(set(picks)) == 64
    for _ in range(3):  # never one of the 64 handed out just before it (the memory's size)
        port = free_udp_port()
        assert port not in picks[-64:], (port, picks.index(port), len(picks))
        picks.append(port)


def test_a_taken_port_is_never_given(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every port of a lane but one is held: that one comes back; then none is left."""
    lane_s = _small_lane(0)
    monkeypatch.setenv(PORT_LANE_ENV, lane_s)  # 128 ports
    k, n = port_lane(lane_s)  # type: ignore[misc]
    held: list[socket.socket] = []

    def hold(port: int) -> bool:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:  # taken by someone else (then not among the free ones)
            s.close()
            return False
        held.append(s)
        return True

    try:
        lane = [p for p in LANE_PORTS if p % n == k]
        free = [p for p in lane if hold(p)]
        assert free, "every port of the lane is taken on this machine"
        held.pop(0).close()  # free[0] is the one left free
        assert free_port(socket.SOCK_STREAM) == free[0]
        link._recent.clear()  # another process: it may have the same one
        assert free_port(socket.SOCK_STREAM) == free[0]
        with pytest.raises(OSError, match=f"no free port in lane {k}/{n}"):
            free_port(socket.SOCK_STREAM)  # free[0] was just handed out here
    finally:
        for s in held:
            s.close()


def test_no_lane_is_any_free_port(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PORT_LANE_ENV, raising=False)
    assert port_lane() is None
    # without a lane both parities come up (the kernel's choice is random): 40 odd-or-even
    # picks all alike would be a lane applied where none was asked
    assert len({free_udp_port() % 2 for _ in range(40)}) == 2


def test_a_port_of_the_lane_is_bindable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(PORT_LANE_ENV, "1/2")
    port = free_udp_port()
    assert port % 2 == 1 and port in LANE_PORTS
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # raises if it were taken


def test_an_error_other_than_in_use_is_raised_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(PORT_LANE_ENV, "0/2")
    with pytest.raises(OSError) as err:
        free_port(socket.SOCK_DGRAM, host="192.0.2.1")  # not an address of this machine
    assert "no free port" not in str(err.value)


@pytest.mark.parametrize("bad", ["2/2", "-1/2", "1", "a/b", "0/0", "1/2/3", "0/177"])
def test_malformed_lane_names_the_variable(bad: str) -> None:
    with pytest.raises(ValueError, match=PORT_LANE_ENV):
        port_lane(bad)


def test_lane_values() -> None:
    assert port_lane("0/2") == (0, 2)
    assert port_lane("1/176") == (1, 176)


def test_worker_lanes_are_disjoint_wrap_and_nest() -> None:
    assert [worker_lane(i, 2) for i in range(2)] == ["0/2", "1/2"]
    assert worker_lane(5, 2) == "1/2"  # a replacement worker (gw5 of 2) gets a valid lane
    # a session given lane 1/3: its two workers' lanes are inside it and apart from each other
    inner = [worker_lane(i, 2, "1/3") for i in range(2)]
    assert inner == ["1/6", "4/6"]
    assert all(int(lane.split("/")[0]) % 3 == 1 for lane in inner)
    with pytest.raises(ValueError, match=PORT_LANE_ENV):  # too fine a split: said at once
        worker_lane(0, 100, "1/2")


def test_each_xdist_worker_gets_its_lane(tmp_path: Path) -> None:
    """tests/conftest.py gives each worker its own lane (a session of 2 workers here)."""
    # a session of its own: none of this one's lane or xdist worker identity
    env = {k: v for k, v in os.environ.items()
           if k != PORT_LANE_ENV and not k.startswith("PYTEST_XDIST")}
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "-n", "2", "tests/unit/probes/probe_lane.py"],
                         env={**env, "QBALL_LANE_PROBE_OUT": str(tmp_path)}, cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    lanes = {p.name: p.read_text() for p in tmp_path.iterdir()}
    assert lanes == {"gw0": "0/2", "gw1": "1/2"}
