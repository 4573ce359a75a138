"""Real processes on loopback: fuzzed input during a hover, and faults of the processes."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from qball_common.link import UdpLink, mavlink

# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]

_spec = importlib.util.spec_from_file_location(
    "sec_fuzz", Path(__file__).resolve().parents[2] / "bench" / "fuzz.py")
assert _spec is not None and _spec.loader is not None
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["sec_fuzz"] = fuzz
_spec.loader.exec_module(fuzz)

FRAMES = 20_000


@pytest.mark.timeout(90)
def test_fuzz_onboard_during_hover(tmp_path: Path) -> None:
    r = fuzz.run_fuzz("onboard", FRAMES, max_s=15.0, seed=1, rate_hz=4000.0, workdir=tmp_path)
    assert r["frames"] == FRAMES, r
    assert r["crashes"] == 0 and r["exceptions"] == 0, r["logs_tail"]
    assert r["excursion_fuzz_m"] <= 0.05, r
    assert r["param_answered_onboard"] and r["param_answered_sim"]
    assert r["armed_after"] and r["mode_after"] == 4  # still GUIDED, still flying
    assert abs(r["hover_alt_m"] - 0.5) < 0.05


@pytest.mark.timeout(90)
def test_fuzz_sim_vehicle(tmp_path: Path) -> None:
    r = fuzz.run_fuzz("sim", FRAMES, max_s=15.0, seed=2, rate_hz=4000.0, workdir=tmp_path)
    assert r["frames"] == FRAMES, r
    assert r["crashes"] == 0 and r["exceptions"] == 0, r["logs_tail"]
    assert r["param_answered_sim"] and r["param_answered_onboard"]


def _texts(msgs: list[Any]) -> list[str]:
    return [str(m.text) for m in msgs if m.get_type() == "STATUSTEXT"]


@pytest.mark.timeout(60)
def test_sim_killed_link_lost_within_timeout_and_disarmed(tmp_path: Path) -> None:
    with fuzz.Stack(tmp_path, seed=3) as st:
        assert st.hover(0.5, settle_s=2.0), st.log_text("onboard")[-2000:]
        t_kill = time.monotonic()
        st.kill("sim")
        lost = st.wait_for(
            lambda m: m.get_type() == "STATUSTEXT" and "vehicle link lost" in str(m.text), 3.0)
        t_lost = time.monotonic()
        assert lost is not None
        # FS_SIM_TMO_S = 0.5 s after the last frame, + one housekeeping tick and the UDP hop
        assert t_lost - t_kill <= 0.5 + 0.15
        hb = st.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 2.5)
        assert hb is not None
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED == 0
        assert hb.system_status == mavlink.MAV_STATE_CRITICAL


@pytest.mark.timeout(90)
def test_onboard_killed_esc_timeout_gcs_reports_and_reconnects(tmp_path: Path) -> None:
    """onboard killed: the emulator stops the motors by its ESC timeout (real time), `gcs record`
    reports the lost link, reconnects to a restarted onboard by itself, and a killed recorder
    leaves a recoverable file."""
    import signal
    import subprocess

    with fuzz.Stack(tmp_path, seed=4) as st:
        assert st.hover(0.5, settle_s=2.0)
        # the gcs recorder listens on its own port: a second ground link of onboard
        rec_port = fuzz.free_udp_port()
        st.kill("onboard")
        st.onboard_args = ("--gcs-link", f"udpout:127.0.0.1:{rec_port}")
        st.start_onboard()
        out = tmp_path / "rec.mcap"
        gcs = subprocess.Popen([fuzz.PY, "-m", "groundstation", "--link",
                                f"udpin:127.0.0.1:{rec_port}", "--timeout", "10", "record",
                                "--out", str(out), "--no-params"],
                               stdout=subprocess.DEVNULL, stderr=open(tmp_path / "gcs.err", "w"))
        try:
            assert st.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
                               10.0) is not None
            assert st.hover(0.5, settle_s=2.0)
            time.sleep(1.5)
            t_kill = time.monotonic()
            st.kill("onboard")
            # emulator truth: motors stop by the ESC timeout (0.2 s) and the vehicle falls
            # (nothing routes truth now, so listen to the emulator directly on its port)
            time.sleep(0.6)  # its peer is silent > 0.5 s: a probe with a valid frame takes over
            floor_at = None
            with UdpLink(f"udpout:127.0.0.1:{st.sim_port}", 1, 1) as probe:
                end = time.monotonic() + 2.0
                while time.monotonic() < end and floor_at is None:
                    probe.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
                    probe.wait(0.05)
                    for m in probe.poll():
                        p = fuzz.truth_ned(m)
                        if p is not None and -p[2] < 0.05:
                            floor_at = time.monotonic()
            assert floor_at is not None, "vehicle did not come down after onboard died"
            # ESC timeout 0.2 s + a 0.32 s fall from 0.5 m (+ the probe's start)
            assert floor_at - t_kill < 1.5
            time.sleep(3.0)  # gcs LINK_LOST_S = 2.5 s after the last heartbeat
            st.start_onboard()
            back = st.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
                               5.0)
            assert back is not None, st.log_text("onboard")[-2000:]
            end = time.monotonic() + 10.0
            err = ""
            while time.monotonic() < end and "vehicle link back" not in err:
                st.pump(0.1)
                err = (tmp_path / "gcs.err").read_text()
            gcs.send_signal(signal.SIGKILL)
            gcs.wait(10)
            err = (tmp_path / "gcs.err").read_text()
        finally:
            if gcs.poll() is None:
                gcs.kill()
                gcs.wait(5)
        assert "vehicle link lost" in err, err
        assert "vehicle link back" in err.split("vehicle link lost", 1)[1], err
    assert out.exists() and out.stat().st_size > 0
    rec = subprocess.run([fuzz.PY, "-m", "groundstation", "log", "recover", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert rec.returncode == 0, rec.stderr
    kept = int(rec.stdout.split("log recover:", 1)[1].split()[0])
    assert kept > 100
