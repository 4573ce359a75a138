"""Stock MAVProxy (test extra) drives the real stack paced at real time over loopback: it sees
the vehicle, names the modes, fetches the parameters, arms, takes off and lands, and says no
"fence breach" (issue 12: SYS_STATUS had no GEOFENCE health bit)."""

from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from test_gcs_stack import ENV, Stack

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which(
    "mavproxy.py")

pytestmark = [pytest.mark.slow, pytest.mark.realtime,
              pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (test extra)")]


class MavProxy:
    """mavproxy.py as a child on stdin/stdout; its output lines collected by a thread."""

    def __init__(self, master: str, work: Path) -> None:
        assert MAVPROXY is not None
        self.proc = subprocess.Popen(
            [sys.executable, MAVPROXY, "--master", master, "--state-basedir", str(work),
             "--nowait"], cwd=work, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1, env=ENV, start_new_session=True)
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._q.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait_for(self, part: str, timeout_s: float) -> str:
        """The first line (from now on or already seen) containing ``part``."""
        for line in self.lines:
            if part in line:
                return line
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.lines.append(line)
            if part in line:
                return line
        raise AssertionError(f"MAVProxy never printed {part!r}; last lines:\n"
                             + "\n".join(self.lines[-30:]))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=5.0)


def test_mavproxy_names_modes_fetches_params_arms_takes_off_without_a_false_fence_alarm() -> None:
    st = Stack(("mp",), speed=1.0, stock=("mp",))  # real-time paced; a stock link (no truth)
    work = Path(tempfile.mkdtemp(prefix="mavproxy-"))
    mp = None
    try:
        st.start()
        mp = MavProxy(f"udpin:127.0.0.1:{st.gcs_ports['mp']}", work)
        mp.wait_for("Detected vehicle 1:1", 30.0)
        mp.wait_for("Mode STABILIZE", 15.0)  # the ArduCopter name of custom mode 0
        mp.wait_for("fence present", 10.0)
        mp.send("param fetch")
        got = mp.wait_for("Received ", 60.0)  # "Received N parameters" (after an FTP try)
        assert int(got.split("Received ")[1].split()[0]) >= 50
        mp.send("param show GCS_SYSID")
        mp.wait_for("GCS_SYSID", 10.0)
        mp.send("mode GUIDED")
        mp.wait_for("Mode GUIDED", 10.0)
        mp.send("arm throttle")
        mp.wait_for("COMPONENT_ARM_DISARM: ACCEPTED", 10.0)
        mp.send("takeoff 0.8")
        mp.wait_for("NAV_TAKEOFF: ACCEPTED", 10.0)
        mp.wait_for("AP: takeoff to 0.80 m", 10.0)  # the vehicle's STATUSTEXT, shown as AP:
        time.sleep(6.0)  # 0.8 m at 0.16 m/s
        mp.send("mode LAND")
        mp.wait_for("Mode LAND", 10.0)
        mp.wait_for("AP: landed", 30.0)
        assert not [line for line in mp.lines if "fence breach" in line]
        assert st.alive()
    finally:
        if mp is not None:
            mp.close()
        st.close()
        shutil.rmtree(work, ignore_errors=True)
