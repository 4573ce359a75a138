"""Helpers for the ``gcs`` end-to-end tests (real stack on loopback, CLI as a subprocess).

Imported by the other test_gcs_* modules. ``Stack`` starts ``python -m sim_vehicle``
(lockstep) and ``python -m onboard`` with one ``--gcs-link`` per named ground port, all ports
free at run time; ``close()`` ends both children (SIGTERM, then SIGKILL) and is always called
from a ``finally``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.client import GroundClient
from groundstation.launch import end_processes
from qball_common.link import UdpLink, free_udp_port

PY = sys.executable
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


class Stack:
    """sim-vehicle + onboard on free loopback ports; ``gcs_ports[name]`` per ground link."""

    def __init__(self, names: tuple[str, ...], speed: float | None = None, seed: int = 1,
                 stock: tuple[str, ...] = ()) -> None:
        """``stock``: names of ``names`` that are stock ground links (``--stock-gcs-link``:
        no emulator truth on them)."""
        self.sim_port = free_udp_port()
        self.gcs_ports = {n: free_udp_port() for n in names}
        self.log_dir = Path(tempfile.mkdtemp(prefix="gcs-e2e-"))
        self.procs: list[subprocess.Popen[bytes]] = []
        self._argv = (
            [PY, "-m", "sim_vehicle", "--link", f"udpin:127.0.0.1:{self.sim_port}", "--lockstep",
             "--seed", str(seed), *(["--speed", repr(speed)] if speed else [])],
            [PY, "-m", "onboard", "--sim-link", f"udpout:127.0.0.1:{self.sim_port}", "--lockstep",
             *[a for n, p in self.gcs_ports.items()
               for a in ("--stock-gcs-link" if n in stock else "--gcs-link",
                         f"udpout:127.0.0.1:{p}")]],
        )

    def start(self) -> Stack:
        for name, argv in zip(("sim", "onboard"), self._argv, strict=True):
            with open(self.log_dir / f"{name}.log", "wb") as f:
                self.procs.append(subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT,
                                                   stdin=subprocess.DEVNULL, env=ENV))
        return self

    def alive(self) -> bool:
        return all(p.poll() is None for p in self.procs)

    def logs(self) -> str:
        return "\n".join(p.read_text(errors="replace")[-2000:]
                         for p in sorted(self.log_dir.glob("*.log")))

    def close(self) -> None:
        end_processes(self.procs)

    def endpoint(self, name: str) -> str:
        return f"udpin:127.0.0.1:{self.gcs_ports[name]}"


def gcs(link: str | None, *args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    """Run ``python -m groundstation [--link LINK] ARGS`` to completion."""
    argv = [PY, "-m", "groundstation", *(["--link", link] if link else []), *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, env=ENV,
                          stdin=subprocess.DEVNULL)


def observer(stack: Stack, name: str, heartbeat: bool = False) -> GroundClient:
    """An in-process client on ground link ``name``; by default it sends no heartbeat, so it
    does not keep the autopilot's ground-link failsafe quiet."""
    link = UdpLink(stack.endpoint(name), 255, 190).open()
    return GroundClient(link, timeout_s=0.5, retries=6,
                        heartbeat_period_s=1.0 if heartbeat else 0.0)


# The autopilot disarms when the emulator's frames stop for FS_SIM_TMO_S (0.5 s, wall clock).
# On the shared 2-core test machine a loaded lockstep emulator has stalled that long, so the
# end-to-end tests give it more slack (a parameter, as a user would).
SIM_TIMEOUT_S = 3.0


def relax_sim_timeout(client: GroundClient) -> None:
    """Set FS_SIM_TMO_S = SIM_TIMEOUT_S on the autopilot (verified by its echo)."""
    assert client.param_set("FS_SIM_TMO_S", SIM_TIMEOUT_S) == SIM_TIMEOUT_S


def pump_until(client: GroundClient, pred: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """Pump ``client`` until ``pred()`` is truthy; AssertionError naming ``what`` otherwise."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        client.pump(0.05)
        v = pred()
        if v:
            return v
    raise AssertionError(f"{what}: not within {timeout_s} s")


def text_of(msg: Any) -> str:
    t = msg.text
    return (t.decode(errors="replace") if isinstance(t, bytes) else str(t)).rstrip("\x00")


def test_stack_close_ends_both_children() -> None:
    """The helper every gcs end-to-end test relies on: a started stack answers, and ``close()``
    leaves no child running."""
    stack = Stack(("a",))
    client = None
    try:
        stack.start()
        client = observer(stack, "a")
        hb = client.wait_heartbeat(10.0)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    finally:
        if client is not None:
            client.link.close()
        stack.close()
    assert [p.poll() is not None for p in stack.procs] == [True, True]
