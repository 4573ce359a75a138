"""The campaign report: ``DIR/summary.md``, ``DIR/summary.json`` and PNG plots in ``DIR/plots``.

From ``DIR/results.jsonl`` (and ``DIR/campaign.json`` for the names in spec order):
- per scenario x arm (controller, or controller/solver): runs, ok, invalid, failed;
- the invalid and failed runs grouped by reason, with a count and an example;
- per scenario x arm x metric, over the valid runs: n, mean, std, p5, p50, p95
  (:func:`groundstation.campaign.stats.describe`);
- per scenario, for each pair of arms, the paired difference (first minus second) of each
  flight metric over the seeds and sampled vehicles where both runs are valid, its mean and a
  seeded bootstrap 95 % interval (:func:`groundstation.campaign.stats.bootstrap_mean_ci`);
- plots: per scenario, a box plot with the runs as points of each metric by arm; per scenario
  and dispersed parameter, each metric against the parameter's value.

Only valid runs are results: an invalid or failed run is counted and its reason shown, never
averaged in.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter, defaultdict
from collections.abc import Callable
from itertools import combinations
from pathlib import Path
from typing import Any

from groundstation.campaign.engine import RESULTS, read_results
from groundstation.campaign.spec import arm_label
from groundstation.campaign.stats import bootstrap_mean_ci, describe, paired_differences
from groundstation.markdown import md_cell
from groundstation.metric_definitions import DEFINITIONS
from groundstation.scenario import METRIC_KEYS
from qball_common.constants import QP_CONTROLLERS

NOT_METRICS = frozenset({
    "scenario", "controller", "solver", "seed", "completed", "valid", "invalid_reasons",
    "mission_completed", "mcap_path", "messages_recorded", "sim_time_s", "wall_time_s",
})
# The machine's speed, not the flight's (bench/compare_trees.py leaves them out likewise).
TIMING_METRICS = frozenset({"speed_x_realtime", "qp_solve_us_p50", "qp_solve_us_p99",
                            "tick_us_p99"})
METRICS = tuple(k for k in METRIC_KEYS if k not in NOT_METRICS)
FLIGHT_METRICS = tuple(k for k in METRICS if k not in TIMING_METRICS)
STATUSES = ("ok", "invalid", "failed")
BOOTSTRAP_SEED = 0
FEW_PAIRS = 5  # a paired interval from fewer pairs is marked: it is about their range


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def _reason_parts(rec: dict[str, Any]) -> list[str]:
    """The reasons of an invalid run (each its own), or the failure of a failed one."""
    if rec["status"] == "invalid":
        reasons = (rec.get("metrics") or {}).get("invalid_reasons") or [rec.get("reason", "")]
        return [str(r) for r in reasons]
    text = str(rec.get("reason") or "unknown")
    text = re.sub(r"^\S+ with \S+: ", "", text)  # the runner's "<scenario> with <controller>: "
    # paths of files that are gone: "(log: ...)", or "(not recorded, children logs: ...)"
    text = re.sub(r" \((log: |not recorded).*\)$", "", text)
    return [text]


def _head(reason: str) -> str:
    """A reason's kind: its words before the first colon, numbers dropped (to group by)."""
    parts = reason.split(":", 2)
    # the autopilot's own words come as "autopilot: <its text>": group by its first clause
    head = ":".join(parts[:2]) if parts[0] == "autopilot" and len(parts) > 1 else parts[0]
    return re.sub(r"\s+", " ", re.sub(r"-?\d+(\.\d+)?", "N", head)).strip()


def labeler(records: list[dict[str, Any]], meta: dict[str, Any]) -> Callable[[dict[str, Any]], str]:
    """A run's arm label, as its campaign named the arms: a campaign flown before the baselines
    flew once per seed (its campaign.json lists e.g. "pid/osqp") keeps controller/solver for
    every arm, so its PID runs of two solvers stay two arms instead of one of twice the n."""
    solvers = meta.get("solvers") or sorted({r["solver"] for r in records})
    legacy = len(solvers) > 1 and any(
        "/" in a and a.split("/", 1)[0] not in QP_CONTROLLERS for a in meta.get("arms", []))
    if legacy:
        return lambda r: f"{r['controller']}/{r['solver']}"
    return lambda r: arm_label(r["controller"], r["solver"], solvers)


def summarize(records: list[dict[str, Any]], meta: dict[str, Any] | None = None,
              n_resamples: int | None = None) -> dict[str, Any]:
    """The summary (what summary.json holds) of ``records`` (one per run id)."""
    meta = meta or {}
    label = labeler(records, meta)
    for r in records:
        r["_arm"] = label(r)
    scenarios = list(dict.fromkeys(meta.get("scenarios", []) + [r["scenario"] for r in records]))
    arms = list(dict.fromkeys(meta.get("arms", []) + [r["_arm"] for r in records]))
    status = Counter(r["status"] for r in records)
    planned = meta.get("planned_runs", len(records))
    recorded_ids = {r["run_id"] for r in records}
    missing = [i for i in meta.get("run_ids", []) if i not in recorded_ids]
    out: dict[str, Any] = {
        "campaign": {k: meta.get(k) for k in ("name", "description", "source", "seeds",
                                               "samples", "sampling_seed", "dispersions",
                                               "command")},
        "runs": {"planned": planned, "recorded": len(records), "missing": len(missing),
                 **{s: status.get(s, 0) for s in STATUSES}},
        "groups": [], "reasons": [], "metrics": [], "paired": [],
    }
    cell: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        cell[(r["scenario"], r["_arm"])].append(r)
    for sc in scenarios:
        for arm in arms:
            recs = cell.get((sc, arm), [])
            if not recs:
                continue
            c = Counter(r["status"] for r in recs)
            out["groups"].append({"scenario": sc, "arm": arm, "runs": len(recs),
                                  **{s: c.get(s, 0) for s in STATUSES}})
            # each reason with the runs that gave it (a run may give several reasons)
            reasons: dict[tuple[str, str], dict[str, str]] = defaultdict(dict)
            for r in recs:
                if r["status"] != "ok":
                    for part in _reason_parts(r):
                        reasons[(r["status"], _head(part))].setdefault(r["run_id"], part)
            for (st, head), texts in sorted(reasons.items(), key=lambda kv: -len(kv[1])):
                out["reasons"].append({"scenario": sc, "arm": arm, "status": st, "reason": head,
                                       "count": len(texts), "example": next(iter(texts.values()))})
            ok = [r for r in recs if r["status"] == "ok"]
            for m in METRICS:
                vals = [v for v in (_num((r.get("metrics") or {}).get(m)) for r in ok)
                        if v is not None]
                if vals:
                    out["metrics"].append({"scenario": sc, "arm": arm, "metric": m,
                                           "timing": m in TIMING_METRICS, **describe(vals)})
        for a, b in combinations([x for x in arms if (sc, x) in cell], 2):
            for m in FLIGHT_METRICS:
                va = {(r["seed"], r["sample"]): _num((r.get("metrics") or {}).get(m))
                      for r in cell[(sc, a)] if r["status"] == "ok"}
                vb = {(r["seed"], r["sample"]): _num((r.get("metrics") or {}).get(m))
                      for r in cell[(sc, b)] if r["status"] == "ok"}
                d = paired_differences(va, vb)
                if not d:
                    continue
                kw = {} if n_resamples is None else {"n_resamples": n_resamples}
                ci = bootstrap_mean_ci(d, seed=BOOTSTRAP_SEED, **kw)
                out["paired"].append({"scenario": sc, "a": a, "b": b, "metric": m, "n": len(d),
                                      "mean": sum(d) / len(d),
                                      "ci95": None if ci is None else list(ci)})
    for r in records:
        r.pop("_arm", None)
    return out


def _g(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(s: dict[str, Any], plots: list[str]) -> str:
    c, runs = s["campaign"], s["runs"]
    lines = [f"# Campaign {c.get('name') or ''}", ""]
    if c.get("description"):
        lines += [str(c["description"]), ""]
    if c.get("command"):
        lines += ["Command: `" + " ".join(str(a) for a in c["command"]) + "`", ""]
    lines += [
        f"{runs['recorded']} of {runs['planned']} planned runs recorded ({runs['missing']} "
        f"missing): {runs['ok']} ok, {runs['invalid']} invalid, {runs['failed']} failed. "
        "Statistics are over the valid (ok) runs only.", "",
    ]
    if c.get("dispersions"):
        lines += ["Dispersions (seeds " + ", ".join(map(str, c.get("seeds") or []))
                  + f"; {c.get('samples')} draw(s) per seed, sampling seed "
                  f"{c.get('sampling_seed')}):", ""]
        lines += [f"- `{k}`: {v}" for k, v in c["dispersions"].items()] + [""]
    lines += ["## Runs", "", "| scenario | arm | runs | ok | invalid | failed |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {g['scenario']} | {g['arm']} | {g['runs']} | {g['ok']} | {g['invalid']} | "
              f"{g['failed']} |" for g in s["groups"]]
    if s["reasons"]:
        lines += ["", "## Invalid and failed runs", "",
                  "Runs is how many runs gave the reason; a run may give several, so the rows "
                  "of a cell can add up to more than its invalid and failed runs.", "",
                  "| scenario | arm | status | reason | runs | example |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {r['scenario']} | {r['arm']} | {r['status']} | {md_cell(r['reason'])} | "
                  f"{r['count']} | {md_cell(r['example'][:200])} |" for r in s["reasons"]]
    lines += ["", "## Metrics over the valid runs", "",
              "Timing metrics (marked *) measure the machine, not the flight."]
    order = {m: i for i, m in enumerate(METRICS)}
    for sc in dict.fromkeys(m["scenario"] for m in s["metrics"]):
        lines += ["", f"### {sc}", "", "| metric | arm | n | mean | std | p5 | p50 | p95 |",
                  "|---|---|---|---|---|---|---|---|"]
        rows = sorted((m for m in s["metrics"] if m["scenario"] == sc),
                      key=lambda m: order.get(m["metric"], len(order)))  # arms side by side
        for m in rows:
            star = "*" if m["timing"] else ""
            lines.append(f"| {m['metric']}{star} | {m['arm']} | {m['n']} | {_g(m['mean'])} | "
                         f"{_g(m['std'])} | {_g(m['p5'])} | {_g(m['p50'])} | {_g(m['p95'])} |")
    if s["paired"]:
        lines += ["", "## Paired differences (same seed and sampled vehicle, both valid)", "",
                  "Mean of (first arm - second arm) over the pairs, with a percentile-bootstrap "
                  "95 % interval of that mean (seeded; none below 2 pairs). With few pairs the "
                  "interval is about their range (2 pairs: exactly their two values) and says "
                  "little: intervals from fewer than 5 pairs are marked †.", "",
                  "| scenario | difference | metric | pairs | mean | 95 % CI |",
                  "|---|---|---|---|---|---|"]
        for p in s["paired"]:
            ci = "-" if p["ci95"] is None else f"[{_g(p['ci95'][0])}, {_g(p['ci95'][1])}]"
            if p["ci95"] is not None and p["n"] < FEW_PAIRS:
                ci += " †"
            lines.append(f"| {p['scenario']} | {p['a']} minus {p['b']} | {p['metric']} | "
                         f"{p['n']} | {_g(p['mean'])} | {ci} |")
    shown = list(dict.fromkeys(m["metric"] for m in s["metrics"]))
    if shown:
        lines += ["", "## Metric definitions", "",
                  "As `groundstation/metrics.py` computes them, over every sample of their "
                  "window (the same text as each flight's report).", ""]
        lines += [f"- `{m}`: {DEFINITIONS.get(m, '(no definition recorded)')}" for m in shown]
    if plots:
        lines += ["", "## Plots", ""] + [f"- [{p}]({p})" for p in plots]
    return "\n".join(lines) + "\n"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _varies(recs: list[dict[str, Any]], m: str) -> bool:
    vals = {_num((r.get("metrics") or {}).get(m)) for r in recs} - {None}
    return len(vals) > 1


def _layout(fig: Any) -> None:
    """Fixed spacing (tight_layout takes seconds per figure of many panels)."""
    h_in = fig.get_figheight()  # 0.6 in for the title above, 0.5 in for the labels below
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.5 / h_in, top=1 - 0.6 / h_in,
                        hspace=0.6, wspace=0.3)


def write_plots(records: list[dict[str, Any]], meta: dict[str, Any], out_dir: Path) -> list[str]:
    """Box + strip plots per scenario, scatter per scenario x dispersed parameter; the paths
    written, relative to ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    plot_dir = out_dir / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    label = labeler(records, meta)
    ok = [r for r in records if r["status"] == "ok"]
    arms = list(dict.fromkeys(meta.get("arms", []) + [label(r) for r in ok]))
    params = list(dict.fromkeys(list((meta.get("dispersions") or {}).keys())
                                + [k for r in ok for k in r.get("params", {})]))
    rng = np.random.default_rng(0)  # jitter of the strip points: the same picture every time
    written: list[str] = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for sc in dict.fromkeys(r["scenario"] for r in ok):
        recs = [r for r in ok if r["scenario"] == sc]
        by_arm = {a: [r for r in recs if label(r) == a] for a in arms}
        metrics = [m for m in FLIGHT_METRICS if _varies(recs, m)]  # a flat line says nothing
        if not metrics:
            continue
        cols = min(4, len(metrics))
        rows = math.ceil(len(metrics) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
        for ax, m in zip(axes.flat, metrics, strict=False):
            data, names, hues = [], [], []
            for k, a in enumerate(arms):
                vals = [v for v in (_num((r.get("metrics") or {}).get(m)) for r in by_arm[a])
                        if v is not None]
                if vals:
                    data.append(vals)
                    names.append(a)
                    hues.append(colors[k % len(colors)])  # the arm's colour in every plot
            ax.boxplot(data, showfliers=False)
            for i, (vals, hue) in enumerate(zip(data, hues, strict=True), start=1):
                ax.plot(i + rng.uniform(-0.12, 0.12, len(vals)), vals, "o", ms=3, alpha=0.6,
                        color=hue)
            ax.set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
            ax.set_title(m, fontsize=9)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(metrics):]:
            ax.axis("off")
        fig.suptitle(f"{sc}: valid runs by controller")
        _layout(fig)
        name = f"plots/box-{_safe(sc)}.png"
        fig.savefig(out_dir / name, dpi=80)
        plt.close(fig)
        written.append(name)
        for p in params:
            fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows),
                                     squeeze=False)
            for ax, m in zip(axes.flat, metrics, strict=False):
                for i, a in enumerate(arms):
                    pts = [(r["params"][p], _num((r.get("metrics") or {}).get(m)))
                           for r in by_arm[a] if p in r.get("params", {})]
                    pts = [(x, y) for x, y in pts if y is not None]
                    if pts:
                        ax.plot([x for x, _ in pts], [y for _, y in pts], "o", ms=3, alpha=0.7,
                                color=colors[i % len(colors)], label=a)
                ax.set_title(m, fontsize=9)
                ax.set_xlabel(p, fontsize=8)
                ax.grid(alpha=0.3)
            for ax in list(axes.flat)[len(metrics):]:
                ax.axis("off")
            handles, labels = axes.flat[0].get_legend_handles_labels()
            if handles:
                fig.legend(handles, labels, loc="upper right", fontsize=8)
            fig.suptitle(f"{sc}: metrics against {p} (valid runs)")
            _layout(fig)
            name = f"plots/scatter-{_safe(sc)}-{_safe(p)}.png"
            fig.savefig(out_dir / name, dpi=80)
            plt.close(fig)
            written.append(name)
    return written


def write_report(out_dir: Path, *, plots: bool = True) -> dict[str, Any]:
    """Write summary.json, summary.md and the plots of the campaign in ``out_dir``; returns the
    summary. Raises FileNotFoundError when there is no results.jsonl."""
    out_dir = Path(out_dir)
    results = out_dir / RESULTS
    if not results.is_file():
        raise FileNotFoundError(f"{results}: no such file (not a campaign directory?)")
    meta_path = out_dir / "campaign.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    records = read_results(results)
    summary = summarize(records, meta)
    written = write_plots(records, meta, out_dir) if plots else []
    summary["plots"] = written
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out_dir / "summary.md").write_text(summary_markdown(summary, written))
    return summary
