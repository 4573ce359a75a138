"""Fly every scenario with every controller and print the results table (Markdown).

    python bench/scenarios.py [--controllers mpc,pid,...] [--scenarios square,...] [--readme]

``--readme`` writes the table into README.md between the markers
``<!-- scenario-table:start -->`` and ``<!-- scenario-table:end -->``. The thesis's numbers
stand beside ours in the last column; where our ordering disagrees the README says so.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from groundstation.scenario import (
    CONTROLLERS,
    FlightFailed,
    RunOptions,
    list_scenarios,
    run_scenario,
)

THESIS = {
    ("payload-drop", "pid"): "73 % overshoot",
    ("payload-drop", "gs-pid"): "13.6 % overshoot",
    ("payload-drop", "mpc"): "17 % overshoot",
    ("fault-collective", "mpc"): "0.7 m loss, recovers",
    ("fault-collective", "lqr"): "touches the floor (LQR+PID baseline)",
    ("model-error-tref", "mpc-efficient"): "clear offset (Fig. 4.3)",
    ("model-error", "mpc"): "offset-free",
    ("model-error-tref", "mpc"): "offset-free",
    ("envelope-unconstrained", "mpc"): "> 15 deg from the 2 m square",
    ("envelope", "mpc"): "< 15 deg",
}
COLUMNS = [
    ("rms_tracking_error_m", "RMS err m", "{:.3f}"),
    ("payload_overshoot_pct", "overshoot %", "{:.1f}"),
    ("fault_max_alt_loss_m", "fault loss m", "{:.3f}"),
    ("fault_recovery_s", "recovery s", "{:.1f}"),
    ("steady_state_offset_m", "offset m", "{:.4f}"),
    ("max_tilt_rad", "max tilt deg", "deg"),
    ("hover_max_tilt_rad", "hover tilt deg", "deg"),
    ("hover_thrust_std_n", "thrust std N", "{:.3f}"),
    ("duty_saturation_pct", "duty sat %", "{:.1f}"),
    ("soft_fallback_pct", "soft %", "{:.1f}"),
    ("constraint_violations", "violations", "{}"),
    ("floor_contacts_in_flight", "floor", "{}"),
    ("qp_solve_us_p50", "QP us p50", "{:.0f}"),
    ("tick_us_p99", "tick us p99", "{:.0f}"),
    ("speed_x_realtime", "x real time", "{:.1f}"),
]


def row(name: str, ctrl: str, r: dict) -> str:
    """One table row: the numbers of a valid flight, or why an invalid one is not a result."""
    if r.get("valid"):
        cells = ["yes"] + [fmt(r.get(k), spec) for k, _, spec in COLUMNS]
    else:
        why = "; ".join(r.get("invalid_reasons") or []) or "not completed"
        cells = [f"no: {why}"] + [""] * len(COLUMNS)
    return f"| {name} | {ctrl} | " + " | ".join(cells) + f" | {THESIS.get((name, ctrl), '')} |"


def fmt(value: object, spec: str) -> str:
    if value is None:
        return "-"
    if spec == "deg":
        return f"{float(value) * 57.29578:.1f}"  # type: ignore[arg-type]
    return spec.format(value)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--scenarios", default="")
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="fly every run MAVLink 2 signed with this key file (mode 0600)")
    ns = ap.parse_args(argv)
    if ns.signing_key is not None:
        from qball_common.signing import SigningKeyError, load_key

        try:
            load_key(ns.signing_key)
        except SigningKeyError as exc:
            ap.error(f"--signing-key: {exc}")
    ctrls = [c for c in ns.controllers.split(",") if c]
    names = [s for s in ns.scenarios.split(",") if s] or [s.name for s in list_scenarios()]
    header = ("| scenario | controller | valid | " + " | ".join(c[1] for c in COLUMNS)
              + " | thesis |")
    rows = [header, "|" + "---|" * (len(COLUMNS) + 4)]
    n_valid = n_runs = 0
    t0 = time.monotonic()
    sim_total = wall_total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            for ctrl in ctrls:
                try:
                    r = run_scenario(
                        name, RunOptions(controller=ctrl, out_dir=Path(tmp), report=False,
                                         signing_key=ns.signing_key)
                    )
                except FlightFailed as exc:  # FlightInvalid too: the result says why
                    r = exc.result
                n_runs += 1
                n_valid += bool(r.get("valid"))
                sim_total += r.get("sim_time_s") or 0.0
                wall_total += r.get("wall_time_s") or 0.0
                rows.append(row(name, ctrl, r))
                print(rows[-1], file=sys.stderr, flush=True)
    table = "\n".join(rows)
    table += f"\n\n{n_valid} of {n_runs} flights valid (seed 1)."
    table += (
        f"\n\nWhole stack in lockstep: {sim_total:.0f} s of flight in {wall_total:.0f} s of "
        f"flight wall time = {sim_total / max(wall_total, 1e-9):.1f}x real time "
        f"(bench wall {time.monotonic() - t0:.0f} s, with process start-up)."
    )
    print(table)
    if ns.readme:
        readme = Path(__file__).resolve().parents[1] / "README.md"
        text = readme.read_text()
        a, b = "<!-- scenario-table:start -->", "<!-- scenario-table:end -->"
        if a in text and b in text:
            head, rest = text.split(a, 1)
            _, tail = rest.split(b, 1)
            readme.write_text(head + a + "\n" + table + "\n" + b + tail)
        else:
            print("README.md has no scenario-table markers", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
