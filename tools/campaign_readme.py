"""The README's digest of a campaign: one line per scenario x controller and the paired MPC
differences, from the campaign's ``summary.json`` (``gcs campaign report DIR`` writes it).

Each scenario gets the metric its thesis figure is about (:data:`HEADLINE`: overshoot after the
payload drop, the altitude lost to a fault, the offset under model error, ...) beside the RMS
tracking error that every scenario has. Cells are mean +- sd over the valid runs, with the
5th-95th percentile range; a controller with no valid run reads "-". The last column gives the
most frequent reason a run of that row was not valid, an example of it and its count. The
paired table is ``mpc`` minus each other controller on the same seeds and sampled vehicles
(both runs valid), with the report's bootstrap 95 % interval.

Run: ``.venv/bin/python tools/campaign_readme.py DIR [--write README.md]`` (with ``--write``,
the block between ``<!-- campaign-NAME:start -->`` and ``<!-- campaign-NAME:end -->`` is
replaced, NAME the campaign's name).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

# The metric each scenario's figure is about, by the scenario's name prefix (longest first).
HEADLINE: tuple[tuple[str, str, str], ...] = (
    ("fault-beyond", "touchdown_rate_m_s", "touchdown m/s"),
    ("payload-drop", "payload_overshoot_pct", "overshoot %"),
    ("fault-", "fault_max_alt_loss_m", "fault loss m"),
    ("model-error", "steady_state_offset_m", "offset m"),
    ("envelope", "max_tilt_rad", "max tilt rad"),
    ("square", "max_tilt_rad", "max tilt rad"),
)
RMS = "rms_tracking_error_m"


def headline(scenario: str) -> tuple[str, str]:
    """(metric key, column label) of ``scenario``'s headline metric."""
    for prefix, key, label in HEADLINE:
        if scenario.startswith(prefix):
            return key, label
    return RMS, "RMS err m"


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"  # a statistic of one run has no sd


def _short(text: str, n: int = 90) -> str:
    text = text.replace("|", "/")
    return text if len(text) <= n else text[: n - 3] + "..."


def _cell(stat: dict[str, Any] | None) -> str:
    if stat is None or not stat.get("n"):
        return "-"
    return (f"{_num(stat['mean'])} +- {_num(stat['std'])} "
            f"[{_num(stat['p5'])}, {_num(stat['p95'])}]")


def digest(summary: dict[str, Any]) -> str:
    """The Markdown block for ``summary`` (a ``summary.json`` as loaded)."""
    stats = {(m["scenario"], m["arm"], m["metric"]): m for m in summary["metrics"]}
    paired = {(p["scenario"], p["a"], p["b"], p["metric"]): p for p in summary["paired"]}
    runs = summary["runs"]
    lines = [
        f"{runs['recorded']} of {runs['planned']} runs: {runs['ok']} valid, "
        f"{runs['invalid']} invalid, {runs['failed']} failed.",
        "",
        "| scenario | controller | valid | RMS err m | headline | headline: mean +- sd [p5, p95] "
        "| most runs not valid because |",
        "|---|---|---|---|---|---|---|",
    ]
    why: dict[tuple[str, str], dict[str, Any]] = {}
    for r in summary["reasons"]:  # the most frequent reason of each group
        k = (r["scenario"], r["arm"])
        if k not in why or r["count"] > why[k]["count"]:
            why[k] = r
    scenarios: list[str] = []
    arms: list[str] = []
    for g in summary["groups"]:
        sc, arm = g["scenario"], g["arm"]
        if sc not in scenarios:
            scenarios.append(sc)
        if arm not in arms:
            arms.append(arm)
        key, label = headline(sc)
        w = why.get((sc, arm))
        because = "" if w is None else f"{_short(w['example'])} ({w['count']})"
        lines.append(
            f"| {sc} | {arm} | {g['ok']}/{g['runs']} | {_cell(stats.get((sc, arm, RMS)))} | "
            f"{label} | {_cell(stats.get((sc, arm, key)))} | {because} |"
        )
    others = [a for a in arms if a != "mpc"]
    lines += [
        "",
        "Paired, MPC minus each controller on the headline metric: mean [95 % CI] (pairs).",
        "",
        "| scenario | headline | " + " | ".join(f"mpc - {a}" for a in others) + " |",
        "|---|---|" + "---|" * len(others),
    ]
    for sc in scenarios:
        key, label = headline(sc)
        cells = []
        for a in others:
            p = paired.get((sc, "mpc", a, key))
            cells.append("-" if p is None or p.get("ci95") is None else
                         f"{_num(p['mean'])} [{_num(p['ci95'][0])}, {_num(p['ci95'][1])}] "
                         f"({p['n']})")
        lines.append(f"| {sc} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_block(readme: Path, name: str, block: str) -> None:
    """Replace the ``campaign-NAME`` marked block of ``readme`` (ValueError without markers)."""
    a, b = f"<!-- campaign-{name}:start -->", f"<!-- campaign-{name}:end -->"
    text = readme.read_text()
    if a not in text or b not in text:
        raise ValueError(f"{readme} has no {a} ... {b} markers")
    head, rest = text.split(a, 1)
    _, tail = rest.split(b, 1)
    readme.write_text(head + a + "\n" + block + "\n" + b + tail)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="a campaign directory with summary.json")
    ap.add_argument("--write", type=Path, default=None, metavar="README",
                    help="replace the campaign's marked block in this file")
    ns = ap.parse_args(argv)
    path = ns.dir / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        print(f"error: {path}: {exc} (run gcs campaign report {ns.dir} first)", file=sys.stderr)
        return 2
    block = digest(summary)
    print(block)
    if ns.write is not None:
        try:
            write_block(ns.write, summary["campaign"]["name"], block)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
