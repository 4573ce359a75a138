"""Plots and a metrics table from one MCAP recording (matplotlib, Agg backend)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.metrics import (  # noqa: E402
    DEFINITIONS,
    FlightArrays,
    compute_metrics,
    load_flight,
    zoh,
)
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX  # noqa: E402

__all__ = ["metrics_markdown", "write_report"]

PNGS = ("trajectory_xy.png", "trajectory_3d.png", "altitude.png", "attitude.png", "pwm.png",
        "qp_time_hist.png")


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
        lines.append(f"| {k} | {s} | {DEFINITIONS.get(k, '')} |")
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
) -> list[Path]:
    """Write the PNG plots, ``metrics.md`` and ``metrics.json`` of a recording.

    Parameters
    ----------
    path : str or Path
        The MCAP recording.
    out_dir : str or Path
        Created if missing.
    metrics : dict, optional
        Precomputed metrics (e.g. with scenario-runner keys filled); computed if None.

    Returns
    -------
    list of Path
        Every file written, PNGs first.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fa = load_flight(path)
    if metrics is None:
        metrics = compute_metrics(path, arrays=fa, tilt_limit_rad=tilt_limit_rad)
    files = [
        _traj_xy(fa, out / PNGS[0]),
        _traj_3d(fa, out / PNGS[1]),
        _altitude(fa, out / PNGS[2]),
        _attitude(fa, out / PNGS[3], tilt_limit_rad),
        _pwm(fa, out / PNGS[4]),
        _qp_hist(fa, out / PNGS[5]),
    ]
    md = out / "metrics.md"
    md.write_text(f"# Metrics: {Path(path).name}\n\n" + metrics_markdown(metrics))
    js = out / "metrics.json"
    js.write_text(json.dumps(metrics, indent=2, default=str, allow_nan=False) + "\n")
    return [*files, md, js]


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


def _altitude(fa: FlightArrays, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(fa.truth_t_s, -fa.truth_ned_m[:, 2], label="altitude (truth)")
    if len(fa.ref_t_s):
        ax.step(fa.ref_t_s, -fa.ref_ned_m[:, 2], where="post", ls="--", label="set-point")
    for t, _src, text in fa.events:
        if math.isfinite(t):
            ax.axvline(t, color="0.6", lw=0.8)
            ax.text(t, ax.get_ylim()[1], text[:30], rotation=90, va="top", fontsize=7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("altitude (m)")
    ax.legend(loc="lower right")
    return _save(fig, path)


def _attitude(fa: FlightArrays, path: Path, limit: float) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(fa.att_t_s, fa.roll_rad, label="roll")
    ax.plot(fa.att_t_s, fa.pitch_rad, label="pitch")
    for s in (-1, 1):
        ax.axhline(s * limit, color="r", ls=":", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (rad)")
    ax.legend()
    return _save(fig, path)


def _pwm(fa: FlightArrays, path: Path) -> Path:
    # as Fig. 4.16: the four motor duties with the 0.06..0.1 working range of Eq. (3.7)
    fig, axes = plt.subplots(4, 1, figsize=(9, 7), sharex=True)
    for i, ax in enumerate(axes):
        if len(fa.pwm_t_s):
            ax.plot(fa.pwm_t_s, fa.pwm_duty[:, i], lw=0.8)
        ax.axhline(DUTY_DEADBAND, color="r", ls=":", lw=1)
        ax.axhline(DUTY_MAX, color="r", ls=":", lw=1)
        ax.set_ylabel(f"motor {i + 1}")
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("PWM duty")
    return _save(fig, path)


def _qp_hist(fa: FlightArrays, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    v = fa.qp_us[np.isfinite(fa.qp_us)]
    if len(v):
        ax.hist(v, bins=50)
    else:
        ax.text(0.5, 0.5, "no QP_US in the log", ha="center", transform=ax.transAxes)
    ax.set_xlabel("QP solve time per tick (us)")
    ax.set_ylabel("ticks")
    return _save(fig, path)
