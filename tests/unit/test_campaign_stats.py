"""The campaign's statistics and the report's summary, against numbers computed here by hand or
by numpy/scipy directly, never by the code under test."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import scipy.stats

from groundstation.campaign.report import summarize, summary_markdown
from groundstation.campaign.stats import bootstrap_mean_ci, describe, paired_differences


def test_describe_golden() -> None:
    # [1, 2, 3, 4, 10]: mean 4; sample var (9 + 4 + 1 + 0 + 36) / 4 = 12.5; linear percentiles
    # at positions 0.05 * 4 = 0.2 (1.2), 2 (3) and 3.8 (4 + 0.8 * 6 = 8.8)
    d = describe([3.0, 1.0, 10.0, 2.0, 4.0])
    assert d["n"] == 5 and d["mean"] == 4.0
    assert d["std"] == pytest.approx(math.sqrt(12.5), rel=1e-12)
    assert (d["p5"], d["p50"], d["p95"]) == pytest.approx((1.2, 3.0, 8.8), rel=1e-12)


def test_describe_edges() -> None:
    one = describe([2.5])
    assert one == {"n": 1, "mean": 2.5, "std": None, "p5": 2.5, "p50": 2.5, "p95": 2.5}
    assert describe([])["n"] == 0 and describe([])["mean"] is None
    assert describe([1.0, math.nan, None, math.inf, 3.0])["mean"] == 2.0  # type: ignore[list-item]


def _bootstrap_by_hand(x: np.ndarray, b: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = []
    idx = rng.integers(0, len(x), size=(b, len(x)))
    for row in idx:  # one resample at a time, as the method is written down
        means.append(sum(x[i] for i in row) / len(x))
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def test_bootstrap_matches_the_written_procedure() -> None:
    x = np.array([-3.1, -2.0, -4.4, -2.9, -3.6, -1.8, -3.3])
    lo, hi = bootstrap_mean_ci(list(x), n_resamples=2000, seed=11)  # type: ignore[misc]
    assert (lo, hi) == pytest.approx(_bootstrap_by_hand(x, 2000, 11), abs=1e-12)
    assert lo < x.mean() < hi
    assert bootstrap_mean_ci(list(x), n_resamples=2000, seed=11) == (lo, hi)  # seeded


def test_bootstrap_agrees_with_scipy() -> None:
    x = np.random.default_rng(5).normal(2.0, 1.5, size=60)
    lo, hi = bootstrap_mean_ci(list(x), seed=0)  # type: ignore[misc]
    ref = scipy.stats.bootstrap((x,), np.mean, n_resamples=20_000, method="percentile",
                                confidence_level=0.95, rng=np.random.default_rng(1))
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.05 * width)
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.05 * width)
    # and the normal theory: mean +- 1.96 s / sqrt(n), within 10 % of its width
    se = x.std(ddof=1) / math.sqrt(len(x))
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.1)


def test_bootstrap_refusals() -> None:
    assert bootstrap_mean_ci([1.0]) is None
    with pytest.raises(ValueError, match="level"):
        bootstrap_mean_ci([1.0, 2.0], level=1.0)
    with pytest.raises(ValueError, match="n_resamples"):
        bootstrap_mean_ci([1.0, 2.0], n_resamples=0)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_mean_ci([1.0, math.nan])


def test_paired_differences() -> None:
    a: dict[Any, float | None] = {(1, 0): 5.0, (2, 0): 7.0, (3, 0): None, (4, 0): 1.0}
    b: dict[Any, float | None] = {(1, 0): 4.0, (2, 0): 9.0, (3, 0): 2.0, (5, 0): 0.0}
    assert paired_differences(a, b) == [1.0, -2.0]  # keys both hold a number, in key order


def _rec(sc: str, ctl: str, seed: int, status: str = "ok", **metrics: Any) -> dict[str, Any]:
    m: dict[str, Any] = {"valid": status == "ok", "invalid_reasons": [], **metrics}
    reason = ""
    if status == "invalid":
        m["invalid_reasons"] = ["take-off not reached: 0.06 of 0.80 m by 12.0 s",
                                "mission not completed: last item reached 1 of 3",
                                "autopilot: failsafe: ground link lost -> LAND"]
        reason = "; ".join(m["invalid_reasons"])
    if status == "failed":
        reason = f"{sc} with {ctl}: crash: truth tilt 1.30 rad at t=3.0 s (log: /tmp/x.mcap)"
        m = None  # type: ignore[assignment]
    return {"run_id": f"{sc}-{ctl}-{seed}", "scenario": sc, "controller": ctl, "solver": "auto",
            "seed": seed, "sample": 0, "params": {"SIM_MASS_KG": 1.4 + seed / 100},
            "status": status, "reason": reason, "metrics": m}


def test_a_reasons_count_is_the_runs_that_gave_it() -> None:
    """Two invalid runs give "take-off not reached", one of them twice (the runner's check and
    the autopilot's own words share the head): 2 runs, not 3 reasons; the table says so."""
    recs = [_rec("square", "pid", 1, "invalid"), _rec("square", "pid", 2, "invalid")]
    recs[1]["metrics"]["invalid_reasons"].append("take-off not reached: by the autopilot")
    meta = {"name": "t", "scenarios": ["square"], "arms": ["pid"], "solvers": ["auto"],
            "planned_runs": 2, "run_ids": [r["run_id"] for r in recs]}
    s = summarize(recs, meta)
    counts = {r["reason"]: r["count"] for r in s["reasons"]}
    assert counts["take-off not reached"] == 2 and counts["mission not completed"] == 2
    md = summary_markdown(s, [])
    assert "| reason | runs | example |" in md and "a run may give several" in md


def test_summary_counts_stats_and_pairs() -> None:
    mpc = [0.30, 0.32, 0.35, 0.31, 0.40]
    pid = [0.36, 0.33, 0.41, 0.37]  # seed 5: pid invalid
    recs = [_rec("square", "mpc", s + 1, rms_tracking_error_m=v) for s, v in enumerate(mpc)]
    recs += [_rec("square", "pid", s + 1, rms_tracking_error_m=v) for s, v in enumerate(pid)]
    recs += [_rec("square", "pid", 5, "invalid", rms_tracking_error_m=0.9)]
    recs += [_rec("square", "pid", 6, "failed"), _rec("square", "mpc", 6, "failed")]
    # a run without its MCAP names the children's logs (removed with the run's scratch)
    recs[-1]["reason"] = ("square with mpc: crash: truth tilt 1.30 rad at t=3.0 s (not "
                          "recorded, children logs: /tmp/scenario-square-x)")
    meta = {"name": "t", "scenarios": ["square"], "arms": ["mpc", "pid"], "solvers": ["auto"],
            "planned_runs": 14, "run_ids": [r["run_id"] for r in recs] + ["a", "b"]}
    s = summarize(recs, meta)
    assert s["runs"] == {"planned": 14, "recorded": 12, "missing": 2, "ok": 9, "invalid": 1,
                         "failed": 2}
    assert [(g["arm"], g["runs"], g["ok"], g["invalid"], g["failed"]) for g in s["groups"]] == [
        ("mpc", 6, 5, 0, 1), ("pid", 6, 4, 1, 1)]
    rms = {m["arm"]: m for m in s["metrics"] if m["metric"] == "rms_tracking_error_m"}
    assert rms["mpc"]["n"] == 5 and rms["mpc"]["mean"] == pytest.approx(np.mean(mpc))
    assert rms["mpc"]["std"] == pytest.approx(np.std(mpc, ddof=1))
    assert rms["pid"]["n"] == 4  # the invalid run's 0.9 is not a result
    assert rms["pid"]["mean"] == pytest.approx(np.mean(pid))
    (pair,) = [p for p in s["paired"] if p["metric"] == "rms_tracking_error_m"]
    d = np.array(mpc[:4]) - np.array(pid)  # seeds 1-4: both valid
    assert (pair["a"], pair["b"], pair["n"]) == ("mpc", "pid", 4)
    assert pair["mean"] == pytest.approx(d.mean())
    assert pair["ci95"] == pytest.approx(list(_bootstrap_by_hand(d, 10_000, 0)), abs=1e-12)
    reasons = {(r["arm"], r["status"], r["reason"]): r["count"] for r in s["reasons"]}
    assert reasons == {("pid", "invalid", "take-off not reached"): 1,
                       ("pid", "invalid", "mission not completed"): 1,
                       ("pid", "invalid", "autopilot: failsafe"): 1,
                       ("pid", "failed", "crash"): 1, ("mpc", "failed", "crash"): 1}
    md = summary_markdown(s, ["plots/box-square.png"])
    assert "12 of 14 planned runs recorded (2 missing): 9 ok, 1 invalid, 2 failed" in md
    assert "| square | mpc minus pid | rms_tracking_error_m | 4 |" in md
    row = next(ln for ln in md.splitlines() if "| rms_tracking_error_m | 4 |" in ln)
    assert row.endswith("] † |")  # 4 pairs: an interval that is about their range, marked
    s5 = summarize(recs + [_rec("square", "mpc", 7, rms_tracking_error_m=0.3),
                           _rec("square", "pid", 7, rms_tracking_error_m=0.3)], meta)
    row = next(ln for ln in summary_markdown(s5, []).splitlines()
               if "| rms_tracking_error_m | 5 |" in ln)
    assert row.endswith("] |")  # 5 pairs: not marked
    from groundstation.metric_definitions import DEFINITIONS

    defs = md.split("## Metric definitions", 1)[1]  # each metric shown, defined where it is read
    assert f"- `rms_tracking_error_m`: {DEFINITIONS['rms_tracking_error_m']}" in defs
    assert "(no definition recorded)" not in defs
    assert "/tmp/x.mcap" not in md  # paths of removed files left out of the reasons
    assert "/tmp/scenario-square-x" not in md and "not recorded" not in md


def test_an_arm_has_one_colour_in_every_plot(tmp_path: Any, monkeypatch: pytest.MonkeyPatch
                                              ) -> None:
    """A metric only the second arm has (the first's is None) draws its strip points in the
    second arm's colour, the one its scatter points have, not the first colour of the cycle."""
    import matplotlib.axes

    from groundstation.campaign.report import write_plots

    drawn: list[tuple[tuple[float, ...], Any, Any]] = []
    plot = matplotlib.axes.Axes.plot

    def spy(self: Any, *args: Any, **kw: Any) -> Any:
        drawn.append((tuple(np.asarray(args[1], dtype=float)), kw.get("color"), kw.get("label")))
        return plot(self, *args, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", spy)
    recs = [_rec("square", "mpc", s, rms_tracking_error_m=0.1 + s / 100,
                 payload_overshoot_pct=None) for s in (1, 2)]
    recs += [_rec("square", "pid", s, rms_tracking_error_m=0.2 + s / 100,
                  payload_overshoot_pct=5.0 + s) for s in (1, 2)]
    write_plots(recs, {"arms": ["mpc", "pid"], "solvers": ["auto"]}, tmp_path)
    pid_overshoot = (6.0, 7.0)
    strip = [c for y, c, label in drawn if y == pid_overshoot and label is None]
    scatter = [c for y, c, label in drawn if y == pid_overshoot and label == "pid"]
    mpc = {c for y, c, label in drawn if label == "mpc"}
    assert strip and scatter and mpc
    assert set(strip) == set(scatter) and not set(strip) & mpc


def test_a_campaign_flown_with_baselines_per_solver_keeps_its_arms() -> None:
    """Results from before the baselines flew once per seed (campaign.json arms 'pid/osqp'):
    PID's two solvers stay two arms of 2 runs each, not one arm of 4; a campaign of today
    (arms 'mpc/auto', 'mpc/osqp', 'pid') labels PID by its name."""
    recs = []
    for solver in ("auto", "osqp"):
        for ctl in ("mpc", "pid"):
            for seed in (1, 2):
                r = _rec("square", ctl, seed, rms_tracking_error_m=0.3 + seed / 100)
                r["solver"], r["run_id"] = solver, f"{ctl}-{solver}-{seed}"
                recs.append(r)
    old = {"arms": ["mpc/auto", "mpc/osqp", "pid/auto", "pid/osqp"], "solvers": ["auto", "osqp"]}
    groups = {g["arm"]: g["runs"] for g in summarize([dict(r) for r in recs], old)["groups"]}
    assert groups == {"mpc/auto": 2, "mpc/osqp": 2, "pid/auto": 2, "pid/osqp": 2}
    new = {"arms": ["mpc/auto", "mpc/osqp", "pid"], "solvers": ["auto", "osqp"]}
    today = [dict(r) for r in recs if r["controller"] == "mpc" or r["solver"] == "auto"]
    groups = {g["arm"]: g["runs"] for g in summarize(today, new)["groups"]}
    assert groups == {"mpc/auto": 2, "mpc/osqp": 2, "pid": 2}
