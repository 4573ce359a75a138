"""`gcs scenario run` names where the report went, not only the MCAP (issue 15)."""

from __future__ import annotations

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
