"""`gcs scenario run` names where the report went, not only the MCAP (issue 15)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from groundstation import scenario_cli
from groundstation.cli import app


def _fake_run(name: str, opts: object) -> dict:
    return {"scenario": name, "controller": "mpc", "solver": "auto", "seed": 1,
            "mcap_path": "/logs/square-mpc-1.mcap", "valid": True, "invalid_reasons": []}


def test_summary_names_the_report(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenario_cli, "run_scenario", _fake_run)
    r = CliRunner().invoke(app, ["scenario", "run", "square", "--quiet"])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.strip().startswith("report "))
    assert line.split()[1] == str(Path("/logs/square-mpc-1") / "report.html")
    r = CliRunner().invoke(app, ["scenario", "run", "square", "--quiet", "--no-report"])
    assert r.exit_code == 0 and "report.html" not in r.output  # no report, no report line


@pytest.mark.parametrize(("args", "says"), [
    (["--metrics-json", "/proc/version/x.json"], "/proc/version exists and is not a folder"),
    (["--metrics-json", "."], "is a folder"),
    (["--seed", "-1"], "--seed"),
])
def test_a_bad_option_is_refused_before_anything_flies(monkeypatch: pytest.MonkeyPatch,
                                                        args: list[str], says: str) -> None:
    flown: list[str] = []

    def run(name: str, opts: object) -> dict:
        flown.append(name)
        return _fake_run(name, opts)

    monkeypatch.setattr(scenario_cli, "run_scenario", run)
    r = CliRunner().invoke(app, ["scenario", "run", "square", "--quiet", *args])
    assert r.exit_code == 2, r.output
    assert says in r.output and not flown


def test_a_metrics_file_in_folders_the_run_makes_is_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--out runs/a --metrics-json runs/a/m.json: the folders do not exist before the run."""
    monkeypatch.setattr(scenario_cli, "run_scenario", _fake_run)
    target = tmp_path / "runs" / "a" / "m.json"
    r = CliRunner().invoke(app, ["scenario", "run", "square", "--quiet", "--out",
                                 str(tmp_path / "runs" / "a"), "--metrics-json", str(target)])
    assert r.exit_code == 0, r.output
    assert json.loads(target.read_text())["scenario"] == "square"


def test_a_metrics_file_that_cannot_be_written_keeps_the_summary(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A write that fails after the flight (a folder of that name appeared meanwhile) is one
    line, exit 1, and the summary is printed before it."""
    target = tmp_path / "m.json"

    def run(name: str, opts: object) -> dict:
        target.mkdir()  # something made a folder there while the vehicle flew
        return {**_fake_run(name, opts), "rms_tracking_error_m": 0.25}

    monkeypatch.setattr(scenario_cli, "run_scenario", run)
    r = CliRunner().invoke(app, ["scenario", "run", "square", "--quiet", "--metrics-json",
                                 str(target)])
    assert r.exit_code == 1, r.output
    assert "rms_tracking_error_m" in r.output and "0.25" in r.output
    assert f"error: --metrics-json {target}:" in r.output
    assert "Traceback" not in r.output


def test_an_out_that_is_a_file_is_refused_before_anything_flies(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    flown: list[str] = []
    monkeypatch.setattr(scenario_cli, "run_scenario", lambda n, o: flown.append(n))
    f = tmp_path / "a-file"
    f.write_text("x")
    for out in (f, f / "below"):
        r = CliRunner().invoke(app, ["scenario", "run", "square", "--quiet", "--out", str(out)])
        text = " ".join(r.output.replace("│", " ").split())  # typer's box wraps the line
        assert r.exit_code == 2 and "exists and is not a folder" in text, r.output
    assert not flown
