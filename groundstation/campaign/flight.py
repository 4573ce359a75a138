"""One campaign flight in a process of its own: ``python -m groundstation.campaign.flight REQ OUT``.

The Dask task (:func:`groundstation.campaign.worker.fly`) starts this process and waits for it,
so the flight's ground (client, recorder) runs as ``gcs scenario run`` runs it, with the GIL of
its own process: not beside the Dask worker's event loop, whose periodic work (the profiler,
heartbeats, the memory monitor) held the GIL while the worker's core was busy and starved the
ground for seconds, until the autopilot's ground-link failsafe landed the vehicle.

REQ is a JSON object: ``scenario`` (a scenario file), ``controller``, ``solver``, ``seed``,
``out_dir``, ``pin`` (the runner's CPU plan within the cores this process inherits),
``timeout_s`` (the wall timeout, or null for the runner's own), ``record`` (default true;
false: no MCAP, the metrics from the same rows kept in memory) and ``fork`` (default false:
fork the emulator and the autopilot when this process has them imported, as a process forked
from :mod:`groundstation.campaign.zygote` has; :mod:`groundstation.forking`). OUT receives
``status`` (``ok``, ``invalid`` or ``failed``), ``reason``, ``result`` (the runner's result
dict, JSON-safe, or null when nothing flew) and ``children`` (how the emulator and the
autopilot started: ``{"sim-vehicle": "forked", ...}``, empty when they did not). Exit 0
once OUT is written, whatever the flight did.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from groundstation.scenario import (
    FlightFailed,
    FlightInvalid,
    RunOptions,
    ScenarioError,
    run_scenario,
)

__all__ = ["fly_here", "json_safe", "main"]


def json_safe(v: Any) -> Any:
    """``v`` with NaN/inf as None and numpy scalars as Python numbers (JSON has neither)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None  # JSON has no NaN; a metric that is not a number is no value
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    if hasattr(v, "item"):  # numpy scalar
        return json_safe(v.item())
    return v


def fly_here(scenario: str, opts: RunOptions) -> tuple[str, str, dict[str, Any] | None]:
    """(status, reason, result) of one flight flown by this process."""
    try:
        return "ok", "", run_scenario(scenario, opts)
    except FlightInvalid as exc:  # flew to its end, did not do what it must
        reasons = exc.result.get("invalid_reasons") or []
        return "invalid", "; ".join(str(r) for r in reasons), exc.result
    except FlightFailed as exc:  # crash, timeout, a child died: the metrics so far
        return "failed", str(exc), exc.result
    except ScenarioError as exc:  # e.g. a parameter refused: nothing flew
        return "failed", str(exc), None


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m groundstation.campaign.flight REQUEST.json OUT.json",
              file=sys.stderr)
        return 2
    req = json.loads(Path(args[0]).read_text())
    opts = RunOptions(controller=req["controller"], solver=req["solver"], seed=int(req["seed"]),
                      out_dir=Path(req["out_dir"]), report=False, progress=None,
                      pin_cpus=bool(req["pin"]), wall_timeout_s=req["timeout_s"],
                      record=bool(req.get("record", True)),
                      fork_children=bool(req.get("fork", False)), launched={})
    try:
        status, reason, result = fly_here(req["scenario"], opts)
    except Exception as exc:  # noqa: BLE001 - told to the campaign, never lost
        status, reason, result = "failed", f"{type(exc).__name__}: {exc}", None
    Path(args[1]).write_text(json.dumps(
        {"status": status, "reason": reason, "result": json_safe(result),
         "children": opts.launched}))
    return 0


if __name__ == "__main__":
    from qball_common.quick_exit import quick_exit

    quick_exit(main())  # OUT is written and closed: no teardown to wait for
