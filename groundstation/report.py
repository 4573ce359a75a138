"""Plots and a metrics table from one MCAP recording (matplotlib, Agg backend), and the HTML
page of :mod:`groundstation.html_report` beside them.

The PNGs shade the flight modes, number the events (markers on the time axis, the list under
the plot: labels at a line overlapped when events were close) and draw the attitude against
its set-point (rebuilt from the outer loops' commands, see
:func:`groundstation.flight_series.attitude_setpoint_rad`) and the labelled envelope."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.flight_series import (  # noqa: E402
    FlightSeries,
    TimingModes,
    attitude_setpoint_rad,
    load_series,
    timing_modes,
)
from groundstation.markdown import md_cell  # noqa: E402
from groundstation.metrics import (  # noqa: E402
    DEFINITIONS,
    FlightArrays,
    compute_metrics,
    zoh,
)
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX  # noqa: E402

__all__ = ["EmptyRecordingError", "metrics_markdown", "write_report"]

PNGS = ("trajectory_xy.png", "trajectory_3d.png", "altitude.png", "attitude.png", "pwm.png",
        "qp_time_hist.png")


class EmptyRecordingError(ValueError):
    """A recording with no vehicle position (neither truth nor estimate): nothing to plot."""


def metrics_markdown(metrics: dict[str, Any]) -> str:
    """A Markdown table of ``metrics`` with each one's definition (None shown as an em dash),
    under a line that says whether the flight is a result (``valid``) and, if not, why."""
    lines = []
    if "valid" in metrics:
        if metrics["valid"]:
            lines += ["**Valid**: the flight did what its scenario declares.", ""]
        else:
            why = "; ".join(metrics.get("invalid_reasons") or []) or "not completed"
            lines += [f"**Invalid**, because {why}. The numbers below are not a result.", ""]
    lines += ["| metric | value | definition |", "|---|---|---|"]
    for k, v in metrics.items():
        if v is None:
            s = "—"
        elif isinstance(v, float):
            s = f"{v:.4g}" if math.isfinite(v) else str(v)
        elif isinstance(v, list):
            s = "; ".join(str(x) for x in v) or "—"
        else:
            s = str(v)
        lines.append(f"| {k} | {md_cell(s)} | {md_cell(DEFINITIONS.get(k, ''))} |")
    return "\n".join(lines) + "\n"


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(
    path: str | Path,
    out_dir: str | Path,
    metrics: dict[str, Any] | None = None,
    *,
    tilt_limit_rad: float = 0.2618,
    html: bool = True,
    allow_empty: bool = True,
) -> list[Path]:
    """Write the PNG plots, ``metrics.md``, ``metrics.json`` and the HTML page of a recording.

    Parameters
    ----------
    path : str or Path
        The MCAP recording.
    out_dir : str or Path
        Created if missing.
    metrics : dict, optional
        Precomputed metrics (e.g. with scenario-runner keys filled); computed if None.
    html : bool
        Also write ``report.html`` (:mod:`groundstation.html_report`).
    allow_empty : bool
        False: raise :class:`EmptyRecordingError`, writing nothing, when the recording holds
        no vehicle position (``gcs report`` then exits 1).

    Returns
    -------
    list of Path
        Every file written, PNGs first, the HTML page last.
    """
    series = load_series(path)
    if series.is_empty and not allow_empty:
        raise EmptyRecordingError(
            f"{path}: no vehicle position in the recording ({series.arrays.messages_recorded} "
            "MAVLink messages): nothing to report")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fa = series.arrays
    if metrics is None:
        metrics = compute_metrics(path, arrays=fa, tilt_limit_rad=tilt_limit_rad)
    files = [
        _traj_xy(fa, out / PNGS[0]),
        _traj_3d(fa, out / PNGS[1]),
        _altitude(series, out / PNGS[2]),
        _attitude(series, out / PNGS[3], tilt_limit_rad),
        _pwm(series, out / PNGS[4]),
        _qp_hist(series, out / PNGS[5]),
    ]
    md = out / "metrics.md"
    md.write_text(f"# Metrics: {Path(path).name}\n\n" + metrics_markdown(metrics))
    js = out / "metrics.json"
    js.write_text(json.dumps(metrics, indent=2, default=str, allow_nan=False) + "\n")
    files += [md, js]
    if html:
        from groundstation.html_report import HTML_NAME, write_html_report

        files.append(write_html_report(path, out / HTML_NAME, metrics, series=series,
                                       envelope_rad=tilt_limit_rad))
    return files


# mode colours shared with the HTML page
_MODE_COLORS = {"STABILIZE": "#9e9e9e", "AUTO": "#4caf50", "GUIDED": "#2196f3",
                "LOITER": "#ffc107", "RTL": "#9c27b0", "LAND": "#f44336"}


def _shade_modes(ax: Any, series: FlightSeries, legend: bool = True) -> None:
    """Flight modes as background bands (lighter when disarmed), one legend entry each."""
    seen: set[str] = set()
    for m in series.modes:
        if not m.t1_s > m.t0_s:
            continue
        label = m.mode + ("" if m.armed else " (disarmed)")
        ax.axvspan(m.t0_s, m.t1_s, color=_MODE_COLORS.get(m.mode, "#607d8b"),
                   alpha=0.12 if m.armed else 0.05, lw=0,
                   label=f"mode {label}" if legend and label not in seen else None)
        seen.add(label)


def _mark_events(ax: Any, events: tuple[tuple[float, str, str], ...]) -> list[str]:
    """Numbered markers on the top edge of ``ax``; returns the numbered lines for a list."""
    lines = []
    trans = ax.get_xaxis_transform()
    last_t, level = -math.inf, 0
    span = max(1e-9, float(np.diff(ax.get_xlim())[0]))
    for i, (t, src, text) in enumerate(events):
        if not math.isfinite(t):
            continue
        level = level + 1 if t - last_t < 0.02 * span and level < 3 else 0  # stack close ones
        last_t = t
        ax.axvline(t, color="0.5", lw=0.6, ls=":")
        y = 0.97 - 0.07 * level
        ax.plot([t], [y], marker="v", color="k", ms=5, transform=trans, clip_on=False)
        ax.text(t, y, f" {i + 1}", transform=trans, fontsize=7, va="center", ha="left")
        who = {"1/1": "autopilot", "1/25": "emulator"}.get(src, src)
        lines.append(f"{i + 1:>2}  {t:7.2f} s  {who}: {text[:70]}")
    return lines


def _event_list(fig: Any, lines: list[str], top: float) -> None:
    """The numbered event lines under the axes (at most 24; the HTML page has them all)."""
    if len(lines) > 24:
        lines = [*lines[:24], f"... {len(lines) - 24} more in report.html"]
    fig.text(0.01, top, "\n".join(lines) or "no events", fontsize=7, family="monospace",
             va="top")


def _ref_at_truth(fa: FlightArrays) -> np.ndarray:
    if len(fa.ref_t_s) == 0:
        return np.full((len(fa.truth_t_s), 3), np.nan)
    return zoh(fa.truth_t_s, fa.ref_t_s, fa.ref_ned_m)


def _traj_xy(fa: FlightArrays, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 6))
    p, r = fa.truth_ned_m, _ref_at_truth(fa)
    ax.plot(p[:, 1], p[:, 0], label="truth")
    ax.plot(r[:, 1], r[:, 0], "--", label="reference")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title("Trajectory, top view")
    return _save(fig, path)


def _traj_3d(fa: FlightArrays, path: Path) -> Path:
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    p, r = fa.truth_ned_m, _ref_at_truth(fa)
    ax.plot(p[:, 1], p[:, 0], -p[:, 2], label="truth")
    ax.plot(r[:, 1], r[:, 0], -r[:, 2], "--", label="reference")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("altitude (m)")
    ax.legend()
    return _save(fig, path)


def _altitude(series: FlightSeries, path: Path) -> Path:
    fa = series.arrays
    n_ev = min(25, len(fa.events))
    fig = plt.figure(figsize=(9, 4 + 0.13 * n_ev + 0.3))
    ax = fig.add_axes((0.08, 1 - 3.4 / fig.get_figheight(), 0.9, 3.0 / fig.get_figheight()))
    _shade_modes(ax, series)
    ax.plot(fa.truth_t_s, -fa.truth_ned_m[:, 2], label="altitude (truth)")
    if len(fa.ref_t_s):
        ax.step(fa.ref_t_s, -fa.ref_ned_m[:, 2], where="post", ls="--", label="set-point")
    if len(fa.truth_t_s):
        ax.set_xlim(float(fa.truth_t_s[0]), float(fa.truth_t_s[-1]))
    lines = _mark_events(ax, fa.events)
    ax.set_xlabel("vehicle time (s)")
    ax.set_ylabel("altitude (m)")
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title("Altitude, set-point, flight modes and numbered events", fontsize=9)
    _event_list(fig, lines, 1 - 3.9 / fig.get_figheight())
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _attitude(series: FlightSeries, path: Path, limit: float) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    deg = 180.0 / math.pi
    tr, est, tg = series.truth_att, series.est_att, series.target
    sp = attitude_setpoint_rad(series, limit)
    for i, (ax, name) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        _shade_modes(ax, series, legend=i == 0)
        wrap = i == 2  # yaw wrapped to +-180 deg, as the status screen shows it
        for track, label, style in ((tr, "truth", "-"), (est, "estimate", ":")):
            if len(track):
                v = track.v[:, i]
                v = (v + math.pi) % (2 * math.pi) - math.pi if wrap else v
                ax.plot(track.t_s, v * deg, style, lw=0.9, label=label)
        if i < 2:
            if len(sp):
                ax.plot(sp.t_s, sp.v[:, i] * deg, "--", lw=0.9, label="set-point")
            for sgn in (-1, 1):
                ax.axhline(sgn * limit * deg, color="r", ls=":", lw=1,
                           label=f"envelope ±{limit * deg:.0f} deg" if sgn > 0 else None)
        elif len(tg):
            ax.plot(tg.t_s, ((tg.v[:, 6] + math.pi) % (2 * math.pi) - math.pi) * deg, "--",
                    lw=0.9, label="set-point")
        ax.set_ylabel(f"{name} (deg)")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("vehicle time (s)")
    axes[0].set_title("Attitude against its set-point and the envelope", fontsize=9)
    return _save(fig, path)


def _pwm(series: FlightSeries, path: Path) -> Path:
    # as Fig. 4.16: the four motor duties with the 0.06..0.1 working range of Eq. (3.7)
    fa = series.arrays
    fig, axes = plt.subplots(4, 1, figsize=(9, 7), sharex=True)
    for i, ax in enumerate(axes):
        _shade_modes(ax, series, legend=i == 0)
        if len(fa.pwm_t_s):
            ax.plot(fa.pwm_t_s, fa.pwm_duty[:, i], lw=0.8)
        ax.axhline(DUTY_DEADBAND, color="r", ls=":", lw=1, label="bounds 0.06, 0.1")
        ax.axhline(DUTY_MAX, color="r", ls=":", lw=1)
        ax.set_ylabel(f"motor {i + 1}")
    axes[0].legend(loc="lower right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("vehicle time (s)")
    axes[0].set_title("PWM duty")
    return _save(fig, path)


def _qp_hist(series: FlightSeries, path: Path) -> Path:
    """QP time per MPC step (left) and tick time (right) with its upper mode named: the ticks
    that ran the MPC steps (OUT_US), drawn over every tick (TICK_US). Both on the x range up to
    TICK_US's 99.5th percentile, so one stalled tick does not squash the rest into a bar."""
    tm = timing_modes(series)
    fig, (ax_qp, ax_tick) = plt.subplots(1, 2, figsize=(12, 4.5))
    if len(tm.qp_us):
        qp_max = max(1.0, 1.2 * float(np.percentile(tm.qp_us, 99.5)))
        n_out = int(np.sum(tm.qp_us > qp_max))
        ax_qp.hist(np.minimum(tm.qp_us, qp_max), bins=np.linspace(0.0, qp_max, 51), color="C0",
                   label=tm.qp_label + (f" ({n_out} above {qp_max:.0f} us, in the last bin)"
                                        if n_out else ""))
        for q, ls in ((50, "-"), (99, "--")):
            x = float(np.percentile(tm.qp_us, q))
            ax_qp.axvline(x, color="k", ls=ls, lw=1, label=f"p{q} {x:.0f} us")
        ax_qp.legend(fontsize=7, loc="upper right")
    else:
        ax_qp.text(0.5, 0.5, "no QP_US in the log", ha="center", transform=ax_qp.transAxes)
    ax_qp.set_xlabel("QP solve time per MPC step, three axes (us)")
    ax_qp.set_ylabel("MPC steps")
    ax_qp.set_title("QP time (QP_US)")
    bins = np.linspace(0.0, tm.shown_max_us, 51)
    if len(tm.tick_us):
        ax_tick.hist(np.minimum(tm.tick_us, tm.shown_max_us), bins=bins, color="0.6",
                     label=tm.tick_label + _beyond(tm, tm.tick_us))
        if len(tm.outer_us):
            counts, _e, _p = ax_tick.hist(
                np.minimum(tm.outer_us, tm.shown_max_us), bins=bins, color="C1", alpha=0.85,
                label=tm.outer_label + _beyond(tm, tm.outer_us))
            x = float(np.median(tm.outer_us))
            k = min(len(counts) - 1, int(np.searchsorted(bins, x)) - 1)
            ax_tick.annotate(f"{MODE_NAME}\n(p50 {x:.0f} us)", xy=(x, float(counts[k])),
                             xytext=(0.55, 0.45), textcoords="axes fraction", fontsize=8,
                             arrowprops={"arrowstyle": "->", "color": "C1"})
        ax_tick.legend(fontsize=7, loc="upper right")
    else:
        ax_tick.text(0.5, 0.5, "no TICK_US in the log", ha="center", transform=ax_tick.transAxes)
    ax_tick.set_xlabel("tick compute time (us)")
    ax_tick.set_ylabel("ticks")
    ax_tick.set_title("Tick time (TICK_US) and its upper mode (OUT_US)")
    return _save(fig, path)


MODE_NAME = "ticks that run the three MPC steps\n(every MPC_TS_S: 1 tick in 5)"


def _beyond(tm: TimingModes, v: Any) -> str:
    n = tm.beyond(v)
    return f" ({n} above {tm.shown_max_us:.0f} us, in the last bin)" if n else ""
