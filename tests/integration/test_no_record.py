"""A flight flown without its MCAP (``gcs scenario run --no-record``, campaign runs without
``--keep-logs``) has the metrics its recording would have given: the memory sink keeps the
rows the metrics read as the recorder writes them.

The proof flies one flight into both sinks at once (the same messages), then reads the file
with ``load_flight``, the memory's rows with the same ``flight_from_messages`` and its columns
(what the runner reads) with ``flight_from_columns``: every array equal.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import groundstation.scenario as gs
from groundstation.metrics import (
    flight_from_columns,
    flight_from_messages,
    load_flight,
    wanted_topic,
)
from groundstation.recorder import MemoryRecorder

HOVER = Path(__file__).resolve().parent / "campaign_data" / "hover-short.toml"


def test_one_flight_into_both_sinks_gives_the_same_arrays(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    mem = MemoryRecorder(wanted_topic).start()
    added: list[Any] = []
    orig = gs.GroundClient.add_listener

    def add_listener(self: Any, fn: Any) -> None:  # the runner's recorder, and ours beside it
        orig(self, fn)
        if not added:
            added.append(fn)
            orig(self, mem.record)

    monkeypatch.setattr(gs.GroundClient, "add_listener", add_listener)
    gc.unfreeze()  # whatever an earlier test in this process froze
    frozen: list[int] = []
    real_freeze = gc.freeze

    def freeze() -> None:  # the runner's, before its flight loop
        real_freeze()
        frozen.append(gc.get_freeze_count())

    monkeypatch.setattr(gs.gc, "freeze", freeze)
    result = gs.run_scenario(str(HOVER), gs.RunOptions(controller="pid", out_dir=tmp_path,
                                                       report=False))
    mem.finish()
    assert added, "the runner registered no listener"
    # the flight ran with the start-up's objects frozen, and the runner gave them back
    assert len(frozen) == 1 and frozen[0] > 1000
    assert gc.get_freeze_count() == 0
    from_file = load_flight(result["mcap_path"])
    from_rows = dataclasses.replace(flight_from_messages(mem.rows()),
                                    messages_recorded=mem.mavlink_count)
    from_columns = dataclasses.replace(flight_from_columns(mem.columns()),
                                       messages_recorded=mem.mavlink_count)
    assert from_file.messages_recorded == from_rows.messages_recorded > 1000
    assert mem.unrecorded == 0
    for from_memory in (from_rows, from_columns):
        for f in dataclasses.fields(from_file):
            a, b = getattr(from_file, f.name), getattr(from_memory, f.name)
            if isinstance(a, np.ndarray):
                assert a.shape == b.shape and a.dtype == b.dtype, f.name
                assert np.array_equal(a, b, equal_nan=True), f.name
            else:
                assert a == b, f.name
    assert len(from_file.truth_t_s) > 500 and from_file.events  # a flight, not empty arrays


def test_no_record_writes_no_mcap_and_gives_the_metrics(tmp_path: Path) -> None:
    out, metrics = tmp_path / "out", tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "groundstation", "scenario", "run", str(HOVER),
                        "--controller", "pid", "--no-record", "--out", str(out), "--quiet",
                        "--metrics-json", str(metrics)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not list(out.glob("**/*.mcap"))
    m = json.loads(metrics.read_text())
    assert m["mcap_path"] is None
    assert m["messages_recorded"] > 1000
    assert 0 < m["rms_tracking_error_m"] < 1.0  # a take-off and hover: cm, not nothing
    assert "report" not in r.stdout  # --no-record implies --no-report


def test_no_record_with_live_is_a_usage_error(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "groundstation", "scenario", "run", str(HOVER),
                        "--no-record", "--live", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "--no-record" in r.stderr
    assert not list(tmp_path.glob("**/*"))  # nothing started, nothing written


def test_the_runner_refuses_a_report_or_live_view_without_a_recording(tmp_path: Path) -> None:
    for opts in (gs.RunOptions(out_dir=tmp_path, record=False),  # report=True by default
                 gs.RunOptions(out_dir=tmp_path, record=False, report=False, live_port=0)):
        with pytest.raises(gs.ScenarioError, match="not recorded"):
            gs.run_scenario(str(HOVER), opts)


def test_a_flight_that_raises_gives_its_frozen_objects_back(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    """The flight loop's gc.freeze is undone on the way out of an error too (a process that
    flies again would otherwise keep each flight's start-up objects out of the collector);
    and it is left alone in a process that held frozen objects before (a campaign's forked
    flight: the launcher's imports stay frozen)."""
    calls: list[int] = []
    real = gs._vehicle_time_s  # noqa: SLF001

    def boom(client: Any) -> float:
        calls.append(gc.get_freeze_count())
        if len(calls) > 1 and calls[-1] > calls[0]:  # in the flight loop, past the freeze
            raise RuntimeError("boom in the flight loop")
        return real(client)

    monkeypatch.setattr(gs, "_vehicle_time_s", boom)
    gc.unfreeze()
    with pytest.raises(RuntimeError, match="boom"):
        gs.run_scenario(str(HOVER), gs.RunOptions(controller="pid", out_dir=tmp_path / "a",
                                                  record=False, report=False))
    assert calls[0] == 0 and calls[-1] > 1000  # it raised inside the frozen loop
    assert gc.get_freeze_count() == 0
    calls.clear()
    gc.freeze()  # as the campaign's launcher does before it forks a flight
    try:
        held = gc.get_freeze_count()
        with pytest.raises(RuntimeError, match="boom"):  # frozen more once in the loop
            gs.run_scenario(str(HOVER), gs.RunOptions(controller="pid", out_dir=tmp_path / "b",
                                                      record=False, report=False))
        assert gc.get_freeze_count() >= held
    finally:
        gc.unfreeze()
