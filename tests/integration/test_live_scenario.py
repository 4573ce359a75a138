"""`gcs scenario run square --live`: a Foxglove WebSocket client receives the MAVLink pose,
the transforms and the scene channels while it flies, and the MCAP holds the same channels
(the ones the shipped layout names among them)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import groundstation
from groundstation.logio import log_info
from qball_common.link import free_port

sys.path.insert(0, str(Path(__file__).parents[1] / "unit"))
from test_scene_live import _client_messages  # noqa: E402

# the client must connect and subscribe while a lockstep flight of a few seconds of wall time
# flies: run apart (tools/run_tests.py); beside the parallel session it once connected too late
# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]
WANT = {"/mavlink/1/1/LOCAL_POSITION_NED", "/tf", "/scene/trail", "/scene/mission",
        "/scene/fence", "/reference/pose"}
# The mission and the fence go out at the start and again every 2 s of wall time: a channel's
# first message advertises it, and the client, subscribing then, may have only the repeats of
# a flight of 3 s of wall time (it once got one mission). The streams: at least two each.
LEAST = {"/scene/mission": 1, "/scene/fence": 1}




def test_square_live(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_STREAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "scenario", "run", "square", "--live",
         "--live-port", str(port), "--out", str(tmp_path), "--no-report"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        got: dict[str, list[dict]] = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                got = _client_messages(port, WANT, 20.0, LEAST)
                break
            except OSError:  # not serving yet
                time.sleep(0.2)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-3000:]
    assert f"live: Foxglove WebSocket on ws://127.0.0.1:{port}" in err
    missing = [t for t in WANT if len(got.get(t, [])) < LEAST.get(t, 2)]
    assert not missing, (missing, {t: len(v) for t, v in got.items()}, got.get("_status"))
    assert {m["child_frame_id"] for m in got["/tf"]} <= {"base_link", "truth"}
    assert "time_boot_ms" in got["/mavlink/1/1/LOCAL_POSITION_NED"][0]
    assert got["/scene/mission"][-1]["entities"][0]["texts"][0]["text"] == "WP1"
    log = next(tmp_path.glob("*.mcap"))
    info = log_info(log)
    assert info["schemas"]["/scene/trail"] == "foxglove.SceneUpdate"
    layout = json.loads((Path(groundstation.__file__).parent / "foxglove" / "layout.json")
                        .read_text())
    named = {p["value"].rsplit(".", 1)[0] for cfg in layout["configById"].values()
             for p in cfg.get("paths", [])}
    named |= set(next(v for k, v in layout["configById"].items()
                      if k.startswith("3D!"))["topics"])
    assert named <= set(info["topics"]), named - set(info["topics"])
