"""The report's untimed rows (HEARTBEAT, BATTERY_STATUS) take the vehicle time of the
autopilot's last stamped message before them, not an interpolated receive time: a ground that
reads a batch late would otherwise put a mode change seconds away from its tick."""

from __future__ import annotations

import math
from typing import Any

from groundstation.flight_series import _Collector, _mode_spans
from qball_common.ids import MODES

ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED


def _take(col: _Collector, topic: str, log_s: float, **d: Any) -> None:
    col.take(topic, int(round(log_s * 1e9)), d)


def _truth(col: _Collector, log_s: float, ms: int) -> None:
    _take(col, "/mavlink/1/25/LOCAL_POSITION_NED", log_s, time_boot_ms=ms, x=0.0, y=0.0,
          z=-1.0, vx=0.0, vy=0.0, vz=0.0)


def _hb(col: _Collector, log_s: float, mode: str) -> None:
    _take(col, "/mavlink/1/1/HEARTBEAT", log_s, custom_mode=MODES[mode], base_mode=ARMED)


def _battery(col: _Collector, log_s: float) -> None:
    _take(col, "/mavlink/1/1/BATTERY_STATUS", log_s, voltages=[4000] * 3 + [65535] * 7,
          current_battery=250, battery_remaining=90)


def _duties(col: _Collector, log_s: float, usec: int) -> None:
    _take(col, "/mavlink/1/1/SERVO_OUTPUT_RAW", log_s, time_usec=usec,
          **{f"servo{i}_raw": 1700 for i in range(1, 5)})


def test_a_late_batch_places_mode_changes_and_battery_at_the_autopilots_ticks() -> None:
    col = _Collector()
    _truth(col, 1.0, 10_000)
    _truth(col, 2.0, 20_000)  # read in time: receive 1 s = 10 s of vehicle time
    _hb(col, 2.0, "AUTO")  # a tick's heartbeat comes before its telemetry
    _duties(col, 2.0, 20_000_000)
    late = 9.0  # all below read in one batch
    _truth(col, late, 95_000)
    _hb(col, late, "LOITER")
    _duties(col, late, 99_990_000)  # the LOITER tick's duties
    _take(col, "/mavlink/1/1/NAMED_VALUE_FLOAT/CTL_N", late, time_boot_ms=130_000, value=1.0)
    _battery(col, late)  # in a tick's telemetry: after the tick's stamped messages
    _hb(col, late, "LAND")
    _take(col, "/mavlink/1/1/LOCAL_POSITION_NED", late, time_boot_ms=140_000, x=0.0, y=0.0,
          z=-1.0, vx=0.0, vy=0.0, vz=0.0)
    _truth(col, late, 150_000)
    _hb(col, late, "STABILIZE")  # the log ends before its tick's telemetry: the last before
    hb_t = col.vehicle_time(col.untimed["hb"])
    # receive-time interpolation would give 20 s, then 95 s (the first truth read at 9 s) for
    # every late one
    assert list(hb_t) == [20.0, 99.99, 140.0, 140.0]
    assert list(col.vehicle_time(col.untimed["battery"])) == [130.0]
    spans = _mode_spans(hb_t, [r[2] for r in col.untimed["hb"]], 150.0)
    assert [(s.mode, s.t0_s, s.t1_s) for s in spans] == [
        ("AUTO", 20.0, 99.99), ("LOITER", 99.99, 140.0), ("LAND", 140.0, 140.0),
        ("STABILIZE", 140.0, 150.0)]


def test_with_no_autopilot_stamp_a_row_takes_its_receive_time_on_the_truth_clock() -> None:
    col = _Collector()
    _truth(col, 1.0, 10_000)
    _truth(col, 2.0, 20_000)
    _hb(col, 1.5, "AUTO")
    _battery(col, 1.25)
    assert list(col.vehicle_time(col.untimed["hb"])) == [15.0]
    assert list(col.vehicle_time(col.untimed["battery"])) == [12.5]


def test_without_any_clock_an_untimed_row_has_no_time() -> None:
    col = _Collector()
    _hb(col, 1.0, "AUTO")
    assert math.isnan(col.vehicle_time(col.untimed["hb"])[0])
