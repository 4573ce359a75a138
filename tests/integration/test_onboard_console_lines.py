"""The ``onboard`` process says at start what it runs and at exit why it stopped (issue 15)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from qball_common.link import free_udp_port

PY = sys.executable
ENV = dict(os.environ, PYTHONUNBUFFERED="1")
START = re.compile(
    r"^onboard: (?P<mode>lockstep|real time), vehicle (?P<sim>\S+)(?: \(from port \d+\))?, "
    r"ground (?P<gcs>.+); controller (?P<ctrl>\S+), (?P<qp>[^;]+); loop (?P<rate>\S+) Hz, "
    r"outer (?P<outer>\S+) Hz \(MPC_TS_S (?P<ts>\S+) s\)$")
EXIT = re.compile(
    r"^onboard: stopped \((?P<why>[^)]+)\) after (?P<ticks>\d+) control ticks, "
    r"(?P<wall>[\d.]+) s wall, vehicle t=(?P<vt>[\d.]+) s; (?P<timing>.+)$")


def _lines(err: str) -> tuple[re.Match[str], re.Match[str]]:
    lines = err.strip().splitlines()
    starts = [m for m in map(START.match, lines) if m]
    exits = [m for m in map(EXIT.match, lines) if m]
    assert len(starts) == 1 and len(exits) == 1, err
    assert lines[-1] == exits[0].group(0), "the exit line is the last thing printed"
    return starts[0], exits[0]


def test_lockstep_with_the_emulator_start_and_exit_lines() -> None:
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    sim = subprocess.Popen([PY, "-m", "sim_vehicle", "--link", f"udpin:127.0.0.1:{sim_port}"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    try:
        onb = subprocess.run(
            [PY, "-m", "onboard", "--sim-link", f"udpout:127.0.0.1:{sim_port}",
             "--gcs-link", f"udpout:127.0.0.1:{gcs_port}", "--duration-s", "3"],
            capture_output=True, text=True, env=ENV, timeout=60)
    finally:
        sim.terminate()
        sim.wait(5)
    assert onb.returncode == 0, onb.stderr
    assert onb.stdout == ""  # stdout stays free for whoever pipes it
    start, end = _lines(onb.stderr)
    assert start["mode"] == "lockstep"
    assert start["sim"] == f"udpout:127.0.0.1:{sim_port}"
    assert start["gcs"].startswith(f"udpout:127.0.0.1:{gcs_port} (from port ")
    assert (start["ctrl"], start["qp"]) == ("mpc", "solver auto (closed-form)")
    assert (float(start["rate"]), float(start["outer"]), float(start["ts"])) == (100, 20, 0.05)
    assert end["why"] == "--duration-s reached"
    # the emulator's frames were ticked: each control tick is 10 ms of vehicle time
    ticks, vt = int(end["ticks"]), float(end["vt"])
    assert ticks >= 20, end.group(0)
    assert abs(vt - ticks * 0.01) <= 0.05, end.group(0)
    assert 2.5 <= float(end["wall"]) <= 30.0
    assert end["timing"] == "lockstep (no deadlines)"


def test_sigterm_real_time_other_controller(tmp_path: Path) -> None:
    params = tmp_path / "p.toml"
    params.write_text('CTRL_TYPE = "pid"\nMPC_TS_S = 0.1\n')
    gcs_port = free_udp_port()
    onb = subprocess.Popen(
        [PY, "-m", "onboard", "--realtime", "--rate-hz", "50", "--params", str(params),
         "--sim-link", f"udpout:127.0.0.1:{free_udp_port()}",
         "--gcs-link", f"udpin:127.0.0.1:{gcs_port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        assert onb.stderr is not None
        first = onb.stderr.readline()  # printed once the links are open
        time.sleep(0.3)
        onb.send_signal(signal.SIGTERM)
        _, rest = onb.communicate(timeout=20)
    finally:
        if onb.poll() is None:
            onb.kill()
            onb.wait(5)
    assert onb.returncode == 0
    start, end = _lines(first + rest)
    assert start["mode"] == "real time"
    assert start["gcs"] == f"udpin:127.0.0.1:{gcs_port}"
    assert (start["ctrl"], start["qp"]) == ("pid", "no QP")
    assert (float(start["rate"]), float(start["outer"])) == (50, 10)
    assert end["why"] == "SIGTERM"
    assert int(end["ticks"]) == 0  # no vehicle: no control tick
    assert re.fullmatch(r"\d+ missed deadlines \(late > 1 period\), lateness p99 \d+ us",
                        end["timing"]), end["timing"]


def test_a_port_in_use_is_an_error_line_then_the_exit_line() -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        onb = subprocess.run([PY, "-m", "onboard", "--gcs-link", f"udpin:127.0.0.1:{port}",
                              "--duration-s", "1"], capture_output=True, text=True, env=ENV,
                             timeout=30)
    assert onb.returncode == 2  # a usage-level error: the port is taken (issue 12)
    lines = onb.stderr.strip().splitlines()
    assert not any(START.match(x) for x in lines), "no start line when a link cannot open"
    m = EXIT.match(lines[-1])
    assert m and m["why"].startswith("error: ") and f"port {port} in use" in m["why"], lines


def test_a_crash_says_so_in_the_exit_line(monkeypatch, capsys) -> None:
    import pytest

    from onboard import process

    def boom(self: process.OnboardProcess, started: object = None) -> int:
        raise RuntimeError("a bug")

    monkeypatch.setattr(process.OnboardProcess, "run", boom)
    monkeypatch.setattr(process.signal, "signal", lambda *a: None)  # keep pytest's handlers
    with pytest.raises(RuntimeError, match="a bug"):
        process.main(["--sim-link", f"udpout:127.0.0.1:{free_udp_port()}"])
    m = EXIT.match(capsys.readouterr().err.strip().splitlines()[-1])
    assert m and m["why"] == "crashed: RuntimeError" and m["ticks"] == "0"
