"""Port lanes: processes picking free ports side by side never pick the same one."""

from __future__ import annotations

import socket

import pytest

from qball_common.link import LANE_PORTS, PORT_LANE_ENV, free_port, free_udp_port, port_lane


def test_ports_stay_in_their_lane(monkeypatch: pytest.MonkeyPatch) -> None:
    for k in (0, 1, 2):
        monkeypatch.setenv(PORT_LANE_ENV, f"{k}/3")
        udp = [free_udp_port() for _ in range(8)]
        tcp = [free_port(socket.SOCK_STREAM) for _ in range(8)]
        assert all(p % 3 == k and p in LANE_PORTS for p in udp + tcp), (k, udp, tcp)


def test_a_taken_port_is_never_given(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every port of a small lane but one is held: that one comes back, every time."""
    monkeypatch.setenv(PORT_LANE_ENV, "0/1600")  # 8 ports: 20800, 22400, ... 32000
    held: list[socket.socket] = []

    def hold(port: int) -> bool:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:  # taken by someone else: held all the same
            s.close()
            return False
        held.append(s)
        return True

    try:
        lane = [p for p in LANE_PORTS if p % 1600 == 0]
        free = [p for p in lane if hold(p)]
        assert free, "every port of the lane is taken on this machine"
        held.pop(0).close()  # free[0] is the one left free
        assert {free_port(socket.SOCK_STREAM) for _ in range(10)} == {free[0]}
        hold(free[0])
        with pytest.raises(OSError, match="no free port in lane 0/1600"):
            free_port(socket.SOCK_STREAM)
    finally:
        for s in held:
            s.close()


def test_no_lane_is_any_free_port(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PORT_LANE_ENV, raising=False)
    assert port_lane() is None
    # without a lane both parities come up (the kernel's choice is random): 40 odd-or-even
    # picks all alike would be a lane applied where none was asked
    assert len({free_udp_port() % 2 for _ in range(40)}) == 2


def test_port_is_free_and_bindable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(PORT_LANE_ENV, "1/2")
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # raises if it were taken


@pytest.mark.parametrize("bad", ["2/2", "-1/2", "1", "a/b", "0/0", "1/2/3"])
def test_malformed_lane_names_the_variable(bad: str) -> None:
    with pytest.raises(ValueError, match=PORT_LANE_ENV):
        port_lane(bad)


def test_lane_values() -> None:
    assert port_lane("0/2") == (0, 2)
    assert port_lane("1/2") == (1, 2)
