"""The HTML flight report: offline, every plot present, set-points rebuilt, cap flagged, and
`gcs report` refusing an empty recording."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from groundstation.cli import app
from groundstation.flight_series import attitude_setpoint_rad, load_series
from groundstation.html_report import write_html_report
from groundstation.recorder import McapRecorder
from qball_common.link import mavlink

sys.path.insert(0, str(Path(__file__).parent))
from html_flight import html_flight  # noqa: E402

# one title per plot the issue lists (section headings and figure titles of the page)
TITLES = (
    "Flight modes and events", "Trajectory, top view", "North against its reference",
    "East against its reference", "Altitude against its reference", "Velocity north",
    "Velocity east", "Velocity up", "Roll against its set-point", "Pitch against its set-point",
    "Yaw against its set-point", "Roll rate", "Pitch rate", "Yaw rate", "Motor 1 duty",
    "Motor 4 duty", "Tilt commands", "Lift command", "Battery voltage and current",
    "QP time per tick", "QP iterations per tick", "Tick compute time and real-time lateness",
    "Position estimate - truth", "Attitude estimate - truth", "Events", "Metrics",
    "Parameters and metadata",
)


def test_page_is_offline_and_holds_every_plot(tmp_path: Path) -> None:
    log = tmp_path / "f.mcap"
    html_flight(log)
    page = write_html_report(log, tmp_path / "r.html", {"rms_tracking_error_m": 0.25})
    text = page.read_text()
    # no resource from the network: every script and style is inline
    assert not re.search(r"<(script|link)[^>]+(src|href)=[\"']?https?:", text)
    assert "cdn.bokeh.org" not in text
    missing = [t for t in TITLES if t not in text]
    assert not missing, missing
    assert "rms_tracking_error_m" in text and "synthetic" in text  # metrics and metadata
    assert 500_000 < page.stat().st_size < 5_000_000


def test_a_mode_flown_twice_is_one_legend_entry(tmp_path: Path) -> None:
    """Bokeh refuses a legend_label of None: a mode entered a second time (LOITER after a goto,
    twice) shares the first band's legend entry instead."""
    log = tmp_path / "f.mcap"
    html_flight(log, mode_until_s=4.0)  # armed in the first mode, then 3, then the first again
    text = write_html_report(log, tmp_path / "r.html", {}).read_text()
    assert "Flight modes and events" in text
    r = CliRunner().invoke(app, ["report", str(log), "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "rep" / "report.html").is_file()


def test_iteration_cap_flagged_only_when_reached(tmp_path: Path) -> None:
    hit, below = tmp_path / "hit.mcap", tmp_path / "below.mcap"
    html_flight(hit, qp_it_peak=5000.0)  # Hildreth's per-axis cap
    html_flight(below, qp_it_peak=4999.0)
    assert "1 samples at the cap" in write_html_report(hit, tmp_path / "a.html", {}).read_text()
    assert "samples at the cap" not in write_html_report(below, tmp_path / "b.html",
                                                         {}).read_text()
    other = tmp_path / "daqp.mcap"
    html_flight(other, qp_it_peak=9000.0, solver="daqp")  # no cap for DAQP: nothing to flag
    assert "samples at the cap" not in write_html_report(other, tmp_path / "c.html",
                                                         {}).read_text()


def test_attitude_setpoint_follows_eq_3_9_in_the_heading_frame(tmp_path: Path) -> None:
    env = 0.2618
    north = tmp_path / "n.mcap"
    html_flight(north, u_nor=0.02, yaw_rad=0.0)
    sp = attitude_setpoint_rad(load_series(north), env)
    # U_NOR = sin(theta_thesis) = -sin(pitch): pitch set-point -asin(0.02), roll 0
    assert np.allclose(sp.v[:, 1], -math.asin(0.02), atol=1e-6)
    assert np.allclose(sp.v[:, 0], 0.0, atol=1e-6)
    east = tmp_path / "e.mcap"
    html_flight(east, u_nor=0.02, yaw_rad=math.pi / 2)  # heading east: north is to the left
    sp = attitude_setpoint_rad(load_series(east), env)
    assert np.allclose(sp.v[:, 0], math.asin(-0.02), atol=1e-5)
    assert np.allclose(sp.v[:, 1], 0.0, atol=1e-5)
    big = tmp_path / "b.mcap"
    html_flight(big, u_nor=0.5)
    assert np.allclose(attitude_setpoint_rad(load_series(big), env).v[:, 1], -env)  # clipped


def _heartbeat_only(path: Path) -> None:
    with McapRecorder(path) as rec:
        hb = mavlink.MAVLink_heartbeat_message(2, 0, 1, 0, 3, 3)
        hb._header.srcSystem, hb._header.srcComponent = 1, 1
        rec.record(hb, 1_700_000_000_000_000_000)


def test_report_exits_1_on_an_empty_recording(tmp_path: Path) -> None:
    runner = CliRunner()
    empty = tmp_path / "empty.mcap"
    _heartbeat_only(empty)
    r = runner.invoke(app, ["report", str(empty), "--out", str(tmp_path / "e")])
    assert r.exit_code == 1
    assert "no vehicle position in the recording (1 MAVLink messages)" in r.output
    assert not (tmp_path / "e").exists()  # nothing written
    flight = tmp_path / "f.mcap"
    html_flight(flight)
    r = runner.invoke(app, ["report", str(flight), "--out", str(tmp_path / "f")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f" / "report.html").is_file() and "report.html" in r.output


def test_no_html_writes_no_page(tmp_path: Path) -> None:
    flight = tmp_path / "f.mcap"
    html_flight(flight)
    r = CliRunner().invoke(app, ["report", str(flight), "--out", str(tmp_path / "f"),
                                 "--no-html"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f" / "altitude.png").is_file()
    assert not (tmp_path / "f" / "report.html").exists()


def test_tick_histogram_names_the_mode_of_the_mpc_step_ticks(tmp_path: Path) -> None:
    from groundstation.flight_series import timing_modes
    from groundstation.report import write_report

    log = tmp_path / "f.mcap"
    html_flight(log)  # 120 samples: OUT_US 500/510/520, TICK_US 520 every 5th, else ~201
    tm = timing_modes(load_series(log))
    assert tm.outer_label == "ticks with the MPC steps (OUT_US, every MPC_TS_S): 120, p50 510 us"
    assert tm.tick_label == "all ticks (TICK_US): 120, p50 201 us"
    assert tm.qp_label == "QP time of each MPC step (QP_US, 3 axes): 120, p50 43 us"
    assert tm.shown_max_us == float(np.percentile(tm.tick_us, 99.5))
    assert tm.beyond(np.array([1.0, tm.shown_max_us + 1.0])) == 1
    text = write_html_report(log, tmp_path / "r.html", {}).read_text()
    assert "Tick time histogram: the upper mode is the ticks that run the MPC steps" in text
    assert tm.outer_label in text and tm.tick_label in text
    png = [f for f in write_report(log, tmp_path / "rep", html=False)
           if f.name == "qp_time_hist.png"][0]
    assert png.stat().st_size > 20_000  # two panels drawn


def test_timing_modes_leave_out_the_zeros_of_no_mpc_step(tmp_path: Path) -> None:
    from groundstation.flight_series import timing_modes

    log = tmp_path / "g.mcap"
    with McapRecorder(log) as rec:
        for i, (qp, out) in enumerate(((0.0, 0.0), (0.0, 0.0), (60.0, 480.0), (70.0, 530.0))):
            for name, v in (("QP_US", qp), ("OUT_US", out), ("TICK_US", 200.0)):
                m = mavlink.MAVLink_named_value_float_message(i * 50, name.encode(), v)
                m._header.srcSystem, m._header.srcComponent = 1, 1
                rec.record(m, 1_700_000_000_000_000_000 + i * 50_000_000)
    tm = timing_modes(load_series(log))
    assert tm.qp_us.tolist() == [60.0, 70.0] and tm.outer_us.tolist() == [480.0, 530.0]
    assert len(tm.tick_us) == 4
    assert tm.outer_label.endswith(": 2, p50 505 us")
