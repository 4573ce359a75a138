"""One self-contained, offline HTML flight report (Bokeh, inline resources: no CDN).

In the spirit of PX4 Flight Review: every time plot shares one time axis (pan or zoom one,
all follow), flight modes are shaded in each, the events are markers with a legend and a
hover text on the timeline (and listed in a numbered table), then trajectory against the
reference in plan and against time, altitude, attitude and body rates against their
set-points with the envelope, velocities, the four motor duties with their bounds (Fig. 4.16),
the outer loops' tilt and lift commands with their bounds, battery, QP time and iterations
(iteration cap flagged), tick time and lateness, estimate against truth, and the metrics,
parameters and metadata as tables.

Set-points that the telemetry does not carry are rebuilt from what it does, as the autopilot
builds them: roll/pitch from ``U_NOR``/``U_EAS`` (:func:`~groundstation.flight_series.
attitude_setpoint_rad`); the attitude LQR regulates body rates to zero, so their set-point is 0.
"""

from __future__ import annotations

import html
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.flight_series import (
    FlightSeries,
    TimingModes,
    attitude_setpoint_rad,
    load_series,
    metadata_number,
    read_metadata,
    timing_modes,
)
from groundstation.metrics import DEFINITIONS, zoh
from qball_common.constants import DUTY_DEADBAND, DUTY_MAX, SOLVERS

__all__ = ["HTML_NAME", "ITERATION_CAPS", "write_html_report"]

HTML_NAME = "report.html"
# Per-axis iteration caps of the solvers that have one (onboard/control/qp.py defaults);
# closed-form is exact in one step, DAQP's active-set limit is not reached on these QPs.
ITERATION_CAPS = {"hildreth": 5000, "osqp": 50000}
# Thesis defaults (Phase I) when the recording does not hold the parameter (DESIGN.md section 4)
DEFAULTS = {"MPC_U_XY_MAX": 0.03, "MPC_LIFT_MIN": -12.0, "MPC_LIFT_MAX": 4.0,
            "ENV_TILT_RAD": 0.2618}
MODE_COLORS = {"STABILIZE": "#9e9e9e", "AUTO": "#4caf50", "GUIDED": "#2196f3",
               "LOITER": "#ffc107", "RTL": "#9c27b0", "LAND": "#f44336"}
EVENT_KINDS = (  # (legend label, colour, marker, test on (source, text))
    ("fault", "#d32f2f", "triangle", lambda s, t: "fault" in t.lower() or "failure" in t.lower()),
    ("payload", "#7b1fa2", "diamond", lambda s, t: "payload" in t.lower()
     or "gripper" in t.lower()),
    ("floor contact", "#5d4037", "square", lambda s, t: "floor" in t.lower()),
    ("take-off / landing", "#1976d2", "inverted_triangle",
     lambda s, t: "takeoff" in t.lower() or "land" in t.lower()),
    ("mission", "#388e3c", "circle", lambda s, t: "mission" in t.lower()
     or "waypoint" in t.lower()),
    ("failsafe / warning", "#f57c00", "hex", lambda s, t: "failsafe" in t.lower()
     or "lost" in t.lower() or "fence" in t.lower()),
    ("other", "#455a64", "circle_x", lambda s, t: True),
)
LINE = {"truth": "#1f77b4", "estimate": "#ff7f0e", "reference": "#2ca02c", "bound": "#d62728"}
_HEIGHT = 230


def _event_kind(src: str, text: str) -> int:
    return next(i for i, (_, _, _, test) in enumerate(EVENT_KINDS) if test(src, text))


class _Page:
    """Builds the figures; every time figure shares one x range, the mode shading and the event
    lines."""

    def __init__(self, series: FlightSeries, t_end_s: float) -> None:
        from bokeh.models import Range1d

        self.s = series
        t0 = 0.0
        t1 = t_end_s if math.isfinite(t_end_s) and t_end_s > 0 else 1.0
        self.t0_s, self.t1_s = t0, t1
        self.x_range = Range1d(start=t0, end=t1, bounds=(t0 - 1.0, t1 + 1.0))
        self.events = [e for e in series.arrays.events if math.isfinite(e[0])]
        self._sources: dict[int, tuple[Any, Any]] = {}
        self._shade: Any = None
        self._marks: Any = None

    def time_fig(self, title: str, y_label: str, height: int = _HEIGHT) -> Any:
        from bokeh.models import ColumnDataSource
        from bokeh.plotting import figure

        fig = figure(title=title, x_range=self.x_range, height=height,
                     sizing_mode="stretch_width", tools="xpan,xwheel_zoom,box_zoom,reset,save",
                     active_scroll="xwheel_zoom", x_axis_label="vehicle time (s)",
                     y_axis_label=y_label, output_backend="canvas")
        if self._shade is None:  # one source of mode strips and one of event lines for all
            spans = [m for m in self.s.modes if m.t1_s > m.t0_s]
            self._shade = ColumnDataSource({
                "x0": [m.t0_s for m in spans], "x1": [m.t1_s for m in spans],
                "color": [MODE_COLORS.get(m.mode, "#607d8b") for m in spans],
                "alpha": [0.10 if m.armed else 0.04 for m in spans]})
            self._marks = ColumnDataSource({
                "x": [e[0] for e in self.events],
                "color": [EVENT_KINDS[_event_kind(e[1], e[2])][1] for e in self.events]})
        fig.vstrip("x0", "x1", source=self._shade, fill_color="color", fill_alpha="alpha",
                   line_color=None, level="underlay")
        fig.vspan("x", source=self._marks, line_color="color", line_alpha=0.5,
                  line_dash="dotted", line_width=1)
        return fig

    def source(self, t: Any) -> tuple[Any, str]:
        """The page's data source of time array ``t`` (one per array: a time column is stored
        once however many lines use it) and a free column name in it."""
        from bokeh.models import ColumnDataSource

        key = id(t)
        if key not in self._sources:
            # float32: half the page; 1e-7 relative is far below a pixel
            self._sources[key] = (ColumnDataSource({"t": np.asarray(t, dtype=np.float32)}), t)
        src = self._sources[key][0]
        return src, f"y{len(src.data) - 1}"

    def lines(self, fig: Any, t: Any, cols: Sequence[tuple[Any, str, str, str]]) -> None:
        """``cols``: (values, legend label, colour, dash) drawn against ``t`` (NaN: a gap)."""
        for values, label, color, dash in cols:
            if len(values) == 0 or len(values) != len(t):
                continue
            src, name = self.source(t)
            src.data[name] = np.asarray(values, dtype=np.float32)
            fig.line("t", name, source=src, legend_label=label, line_color=color,
                     line_dash=dash, line_width=1.5)
        if fig.legend:
            fig.legend.click_policy = "hide"
            fig.legend.location = "top_left"
            fig.legend.label_text_font_size = "9pt"
            fig.legend.background_fill_alpha = 0.6

    def bound(self, fig: Any, values: Sequence[float], label: str) -> None:
        t = [self.t0_s, self.t1_s]
        for i, v in enumerate(values):
            fig.line(t, [v, v], line_color=LINE["bound"], line_dash="dashed", line_width=1,
                     legend_label=label if i == 0 else label)


def _timeline(page: _Page) -> Any:
    """Modes as coloured bands (legend: the mode names) and the events as markers by kind."""
    from bokeh.models import ColumnDataSource, HoverTool

    fig = page.time_fig("Flight modes and events (hover a marker for its text; numbers: the "
                         "events table below)", "", 240)
    fig.y_range.start, fig.y_range.end = 0.2, 3.5
    fig.yaxis.ticker = [0.8, 1.8, 3.0]
    fig.yaxis.major_label_overrides = {0.8: "emulator", 1.8: "autopilot", 3.0: "mode"}
    fig.ygrid.visible = False
    for span in page.s.modes:
        if not span.t1_s > span.t0_s:
            continue
        label = span.mode + ("" if span.armed else " (disarmed)")
        # the bands of a mode flown twice share one entry (Bokeh groups a repeated label)
        fig.quad(left=span.t0_s, right=span.t1_s, bottom=2.6, top=3.4,
                 fill_color=MODE_COLORS.get(span.mode, "#607d8b"),
                 fill_alpha=0.8 if span.armed else 0.3, line_color=None, legend_label=label)
    lanes = {"1/1": 1.5, "1/25": 0.5}
    # stack events closer than 2 % of the span in up to 4 levels, so none hides another
    level: dict[int, int] = {}
    last: dict[str, list[float]] = {}
    width_s = max(1e-9, page.t1_s - page.t0_s)
    for i, (t, src, _text) in enumerate(page.events):
        prev = last.setdefault(src, [-math.inf] * 4)
        k = next((j for j in range(4) if t - prev[j] > 0.02 * width_s), i % 4)
        prev[k] = t
        level[i] = k
    for k, (name, color, marker, _test) in enumerate(EVENT_KINDS):
        rows = [(i + 1, t, src, text, level[i]) for i, (t, src, text) in enumerate(page.events)
                if _event_kind(src, text) == k]
        if not rows:
            continue
        src_data = ColumnDataSource({
            "n": [r[0] for r in rows], "t": [r[1] for r in rows],
            "y": [lanes.get(r[2], 0.5) + 0.2 * r[4] for r in rows],
            "src": [("autopilot " if r[2] == "1/1" else "emulator " if r[2] == "1/25" else "")
                    + r[2] for r in rows],
            "text": [r[3] for r in rows]})
        fig.scatter("t", "y", source=src_data, size=13, marker=marker, fill_color=color,
                    line_color="black", legend_label=name)
        fig.text("t", "y", text="n", source=src_data, x_offset=8, y_offset=-7,
                 text_font_size="8pt")
    fig.add_tools(HoverTool(tooltips=[("#", "@n"), ("t", "@t{0.00} s"), ("from", "@src"),
                                      ("event", "@text")]))
    if fig.legend:
        legend = fig.legend[0]
        legend.orientation = "horizontal"
        legend.label_text_font_size = "9pt"
        legend.click_policy = "hide"
        fig.add_layout(legend, "below")  # outside the plot: it hides no marker
    return fig


def _plan(page: _Page, meta: dict[str, dict[str, str]]) -> Any:
    from bokeh.plotting import figure

    s = page.s
    fig = figure(title="Trajectory, top view (east right, north up)", height=480, width=520,
                 match_aspect=True, x_axis_label="east (m)", y_axis_label="north (m)",
                 tools="pan,wheel_zoom,box_zoom,reset,save")
    page.lines(fig, s.truth_pos.v[:, 1], [(s.truth_pos.v[:, 0], "truth", LINE["truth"],
                                           "solid")])
    page.lines(fig, s.est_pos.v[:, 1], [(s.est_pos.v[:, 0], "estimate", LINE["estimate"],
                                         "dotted")])
    page.lines(fig, s.target.v[:, 1], [(s.target.v[:, 0], "reference (target)",
                                        LINE["reference"], "dashed")])
    wps = _mission_waypoints(meta)
    if wps:
        fig.scatter([w[1] for w in wps], [w[0] for w in wps], size=10, marker="circle",
                    fill_alpha=0.0, line_color="black", legend_label="mission waypoints")
    fig.legend.location = "top_left"
    fig.legend.click_policy = "hide"
    return fig


def _mission_waypoints(meta: dict[str, dict[str, str]]) -> list[tuple[float, float]]:
    """(north, east) of the NAV_WAYPOINT items of the recorded mission, read leniently for
    display: the scenarios' missions hold NAV_DELAY items, which the upload loader refuses."""
    text = meta.get("mission", {}).get("qgc_wpl") or ""
    out = []
    for line in text.splitlines()[1:]:
        f = line.split("\t")
        try:
            if len(f) >= 12 and int(f[3]) == 16 and int(f[2]) == 1:  # NAV_WAYPOINT, LOCAL_NED
                out.append((float(f[8]), float(f[9])))
        except ValueError:
            continue
    return out


def _hist(values: Any, title: str, x_label: str, flag: float | None) -> Any:
    from bokeh.plotting import figure

    fig = figure(title=title, height=300, width=520, x_axis_label=x_label,
                 y_axis_label="samples", tools="pan,box_zoom,reset,save")
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v):
        # the range ends a little past the 99.5th percentile: one stalled sample does not squash
        # the rest into one bar (those beyond go in the last bin, counted in the legend)
        hi = max(float(v.min()) + 1.0, 1.2 * float(np.percentile(v, 99.5)))
        beyond = int(np.sum(v > hi))
        counts, edges = np.histogram(np.minimum(v, hi), bins=60, range=(float(v.min()), hi))
        fig.quad(left=edges[:-1].tolist(), right=edges[1:].tolist(), bottom=0,
                 top=counts.tolist(), fill_color=LINE["truth"], line_color="white",
                 legend_label=f"{len(v)} samples" + (f", {beyond} above {hi:.0f} in the last bin"
                                                     if beyond else ""))
        for q, dash in ((50, "solid"), (99, "dashed")):
            x = float(np.percentile(v, q))
            fig.line([x, x], [0, int(counts.max())], line_color="black", line_dash=dash,
                     legend_label=f"p{q} = {x:.0f}")
        if flag is not None:
            fig.line([flag, flag], [0, int(counts.max())], line_color=LINE["bound"],
                     line_width=2, legend_label=f"cap {flag:g}")
        fig.legend.location = "top_right"
    return fig


def _tick_hist(tm: TimingModes) -> Any:
    """Every tick's time (TICK_US) with, over it, the ticks that ran the MPC steps (OUT_US):
    the upper mode of the histogram, named in the legend (issue 15)."""
    from bokeh.plotting import figure

    fig = figure(title="Tick time histogram: the upper mode is the ticks that run the MPC steps",
                 height=320, width=1040, x_axis_label="tick compute time (us)",
                 y_axis_label="ticks", tools="pan,box_zoom,reset,save")
    edges = np.linspace(0.0, tm.shown_max_us, 61)
    for v, label, color in ((tm.tick_us, tm.tick_label, "#999999"),
                            (tm.outer_us, tm.outer_label, LINE["estimate"])):
        if not len(v):
            continue
        counts, _ = np.histogram(np.minimum(v, tm.shown_max_us), bins=edges)
        n = tm.beyond(v)
        fig.quad(left=edges[:-1].tolist(), right=edges[1:].tolist(), bottom=0,
                 top=counts.tolist(), fill_color=color, fill_alpha=0.8, line_color="white",
                 legend_label=label + (f" ({n} above {tm.shown_max_us:.0f} us, in the last bin)"
                                       if n else ""))
    if fig.legend:
        fig.legend.location = "top_right"
    return fig


def _div(text: str) -> Any:
    from bokeh.models.widgets import Div

    # disable_math: no MathJax bundle (1.8 MB) for text that only looks like TeX
    return Div(text=text, sizing_mode="stretch_width", disable_math=True)


def _table(rows: Sequence[Sequence[Any]], head: Sequence[str]) -> str:
    out = ["<table class='qb'><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head)
           + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c)).replace(chr(10), '<br>')}</td>"
                                    for c in r) + "</tr>")
    return "".join(out) + "</table>"


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    if isinstance(v, list):
        return "; ".join(map(str, v)) or "—"
    return str(v)


_CSS = ("<style>table.qb{border-collapse:collapse;font:12px sans-serif;margin:4px 0}"
        "table.qb td,table.qb th{border:1px solid #ccc;padding:2px 6px;text-align:left;"
        "vertical-align:top}table.qb th{background:#eee}h2.qb{font:bold 15px sans-serif;"
        "margin:14px 0 4px}</style>")


def _header(path: Path, s: FlightSeries, metrics: dict[str, Any],
            meta: dict[str, dict[str, str]], cap: int | None, solver: str) -> str:
    sc = meta.get("scenario", {})
    title = f"Flight report: {html.escape(path.name)}"
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    lines = [_CSS, f"<h1 style='font:bold 20px sans-serif;margin:4px 0'>{title}</h1>",
             f"<p style='font:11px sans-serif;color:#666'>written by gcs report at {stamp} "
             f"from {html.escape(str(path))}</p>"]
    what = ", ".join(f"{k} {html.escape(sc[k])}" for k in ("name", "controller", "solver", "seed",
                                                          "mode") if k in sc)
    if what:
        lines.append(f"<p style='font:13px sans-serif'>scenario: {what}</p>")
    if "valid" in metrics:
        if metrics["valid"]:
            lines.append("<p style='font:bold 13px sans-serif;color:#2e7d32'>Valid: the flight "
                         "did what its scenario declares.</p>")
        else:
            why = "; ".join(metrics.get("invalid_reasons") or []) or "not completed"
            lines.append("<p style='font:bold 13px sans-serif;color:#c62828'>Invalid, because "
                         f"{html.escape(why)}. The numbers below are not a result.</p>")
    dur = s.t_end_s if math.isfinite(s.t_end_s) else 0.0
    lines.append(f"<p style='font:12px sans-serif'>{s.arrays.messages_recorded} MAVLink "
                 f"messages, {dur:.1f} s of vehicle time, {len(s.arrays.events)} events. "
                 f"QP solver: {html.escape(solver)}; iteration cap flagged: "
                 f"{cap if cap is not None else 'none for this solver'}. Drag or wheel on "
                 "any time plot: all follow. Click a legend entry to hide it.</p>")
    return "".join(lines)


def _solver(meta: dict[str, dict[str, str]]) -> str:
    name = meta.get("scenario", {}).get("solver")
    if name:
        return name
    idx = metadata_number(meta, "MPC_SOLVER")
    if idx is not None and 0 <= int(idx) < len(SOLVERS):
        return SOLVERS[int(idx)]
    return "unknown"


def _param(meta: dict[str, dict[str, str]], name: str) -> float:
    v = metadata_number(meta, name)
    return DEFAULTS[name] if v is None else v


def build_layout(path: Path, s: FlightSeries, metrics: dict[str, Any],
                 meta: dict[str, dict[str, str]], envelope_rad: float | None = None) -> Any:
    """The Bokeh layout of the whole page."""
    from bokeh.layouts import column, row

    page = _Page(s, s.t_end_s)
    env = envelope_rad if envelope_rad is not None else _param(meta, "ENV_TILT_RAD")
    solver = _solver(meta)
    cap = ITERATION_CAPS.get(solver)
    deg = 180.0 / math.pi
    tp, ep, tg = s.truth_pos, s.est_pos, s.target
    parts: list[Any] = [_div(_header(path, s, metrics, meta, cap, solver)), _timeline(page)]

    parts.append(_div("<h2 class='qb'>Trajectory</h2>"))
    axes = (("north", 0, 1.0), ("east", 1, 1.0), ("altitude", 2, -1.0))
    pos_figs = []
    for name, i, sign in axes:
        f = page.time_fig(f"{name.capitalize()} against its reference", f"{name} (m)")
        page.lines(f, tp.t_s, [(sign * tp.v[:, i], "truth", LINE["truth"], "solid")])
        page.lines(f, ep.t_s, [(sign * ep.v[:, i], "estimate", LINE["estimate"], "dotted")])
        page.lines(f, tg.t_s, [(sign * tg.v[:, i], "reference", LINE["reference"], "dashed")])
        pos_figs.append(f)
    parts.append(row(_plan(page, meta), column(*pos_figs[:2], sizing_mode="stretch_width"),
                     sizing_mode="stretch_width"))
    parts.append(pos_figs[2])

    parts.append(_div("<h2 class='qb'>Velocities</h2>"))
    for name, i, sign in (("north", 3, 1.0), ("east", 4, 1.0), ("up", 5, -1.0)):
        f = page.time_fig(f"Velocity {name}", f"v {name} (m/s)", 180)
        page.lines(f, tp.t_s, [(sign * tp.v[:, i], "truth", LINE["truth"], "solid")])
        page.lines(f, ep.t_s, [(sign * ep.v[:, i], "estimate", LINE["estimate"], "dotted")])
        page.lines(f, tg.t_s, [(sign * tg.v[:, i], "reference (feed-forward)",
                                LINE["reference"], "dashed")])
        parts.append(f)

    parts.append(_div("<h2 class='qb'>Attitude and body rates</h2>"))
    sp = attitude_setpoint_rad(s, env)
    ta, ea = s.truth_att, s.est_att
    for name, i in (("roll", 0), ("pitch", 1)):
        f = page.time_fig(f"{name.capitalize()} against its set-point, envelope "
                          f"±{env * deg:.1f} deg", f"{name} (deg)")
        page.lines(f, ta.t_s, [(ta.v[:, i] * deg, "truth", LINE["truth"], "solid")])
        page.lines(f, ea.t_s, [(ea.v[:, i] * deg, "estimate", LINE["estimate"], "dotted")])
        page.lines(f, sp.t_s, [(sp.v[:, i] * deg if len(sp) else [],
                                "set-point (from U_NOR/U_EAS)", LINE["reference"], "dashed")])
        page.bound(f, (-env * deg, env * deg), "envelope")
        parts.append(f)
    f = page.time_fig("Yaw against its set-point (wrapped to ±180 deg)", "yaw (deg)")
    wrap = lambda a: (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi  # noqa: E731
    page.lines(f, ta.t_s, [(wrap(ta.v[:, 2]) * deg, "truth", LINE["truth"], "solid")])
    page.lines(f, ea.t_s, [(wrap(ea.v[:, 2]) * deg, "estimate", LINE["estimate"], "dotted")])
    page.lines(f, tg.t_s, [(wrap(tg.v[:, 6]) * deg, "set-point", LINE["reference"], "dashed")])
    parts.append(f)
    for name, i in (("roll", 3), ("pitch", 4), ("yaw", 5)):
        f = page.time_fig(f"{name.capitalize()} rate (set-point 0: the attitude LQR drives "
                          "the rates to zero)", f"{name} rate (deg/s)", 180)
        page.lines(f, ta.t_s, [(ta.v[:, i] * deg, "truth", LINE["truth"], "solid")])
        page.lines(f, ea.t_s, [(ea.v[:, i] * deg, "estimate", LINE["estimate"], "dotted")])
        page.bound(f, (0.0,), "set-point 0")
        parts.append(f)

    parts.append(_div("<h2 class='qb'>Motor duties (Fig. 4.16) and outer-loop commands</h2>"))
    du = s.duty
    for m in range(4):
        f = page.time_fig(f"Motor {m + 1} duty, working range {DUTY_DEADBAND:g}..{DUTY_MAX:g}",
                          "duty", 160)
        page.lines(f, du.t_s, [(du.v[:, m] if len(du) else [], f"motor {m + 1}",
                                LINE["truth"], "solid")])
        page.bound(f, (DUTY_DEADBAND, DUTY_MAX), "bounds (Eq. 3.7)")
        parts.append(f)
    umax = _param(meta, "MPC_U_XY_MAX")
    f = page.time_fig(f"Tilt commands sin(theta), sin(phi), bounds ±{umax:g}", "sin(tilt)")
    for name, color in (("U_NOR", LINE["truth"]), ("U_EAS", LINE["estimate"])):
        tr = s.scalar(name)
        page.lines(f, tr.t_s, [(tr.v[:, 0], f"{name} ({'north' if 'N' in name[2] else 'east'})",
                                color, "solid")])
    page.bound(f, (-umax, umax), "bounds (MPC_U_XY_MAX)")
    parts.append(f)
    lo, hi = _param(meta, "MPC_LIFT_MIN"), _param(meta, "MPC_LIFT_MAX")
    f = page.time_fig(f"Lift command (4T - mg), bounds {lo:g}..{hi:g} N", "Lift (N)")
    tr = s.scalar("U_ALT")
    page.lines(f, tr.t_s, [(tr.v[:, 0], "U_ALT", LINE["truth"], "solid")])
    page.bound(f, (lo, hi), "bounds (MPC_LIFT_MIN/MAX)")
    parts.append(f)

    parts.append(_div("<h2 class='qb'>Battery</h2>"))
    parts.append(_battery(page))

    parts.append(_div("<h2 class='qb'>Solver and loop timing</h2>"))
    qp, it = s.scalar("QP_US"), s.scalar("QP_IT")
    f = page.time_fig("QP time per tick (all axes)", "QP time (us)")
    page.lines(f, qp.t_s, [(qp.v[:, 0], "QP_US", LINE["truth"], "solid")])
    parts.append(f)
    f = page.time_fig("QP iterations per tick (sum of the axes)" + (
        f"; red: at or above the {solver} cap of {cap}" if cap is not None else ""),
        "iterations")
    page.lines(f, it.t_s, [(it.v[:, 0], "QP_IT", LINE["truth"], "solid")])
    if cap is not None:
        page.bound(f, (float(cap),), f"{solver} cap {cap}")
        hit = it.v[:, 0] >= cap if len(it) else np.zeros(0, dtype=bool)
        if np.any(hit):
            f.scatter(it.t_s[hit].tolist(), it.v[hit, 0].tolist(), size=7, color="red",
                      legend_label=f"{int(hit.sum())} samples at the cap")
    parts.append(f)
    tick, late = s.scalar("TICK_US"), s.scalar("LATE_US")
    f = page.time_fig("Tick compute time and real-time lateness", "us")
    page.lines(f, tick.t_s, [(tick.v[:, 0], "TICK_US (slowest tick of each period)",
                              LINE["truth"], "solid")])
    page.lines(f, late.t_s, [(late.v[:, 0], "LATE_US (largest lateness)", LINE["estimate"],
                              "solid")])
    parts.append(f)
    tm = timing_modes(s)
    parts.append(row(_hist(tm.qp_us, "QP time histogram (one sample per MPC step)",
                           "QP time per MPC step, three axes (us)", None),
                     _hist(it.v[:, 0], "QP iterations histogram", "iterations per tick",
                           float(cap) if cap is not None else None)))
    parts.append(_tick_hist(tm))

    parts.append(_div("<h2 class='qb'>Estimate against truth</h2>"))
    parts.extend(_estimate_error(page))

    parts.append(_div("<h2 class='qb'>Events</h2>" + _table(
        [(i + 1, f"{t:.2f}", src, EVENT_KINDS[_event_kind(src, text)][0], text)
         for i, (t, src, text) in enumerate(s.arrays.events)],
        ("#", "t (s)", "from", "kind", "text"))))
    parts.append(_div("<h2 class='qb'>Metrics</h2>" + _table(
        [(k, _fmt(v), DEFINITIONS.get(k, "")) for k, v in metrics.items()],
        ("metric", "value", "definition"))))
    meta_rows = [(name, k, v) for name, rec in meta.items() for k, v in rec.items()]
    parts.append(_div("<h2 class='qb'>Parameters and metadata</h2>" + _table(
        meta_rows, ("record", "key", "value"))))
    return column(*parts, sizing_mode="stretch_width")


def _battery(page: _Page) -> Any:
    from bokeh.models import LinearAxis, Range1d

    b = page.s.battery
    f = page.time_fig("Battery voltage and current", "voltage (V)")
    page.lines(f, b.t_s, [(b.v[:, 0] if len(b) else [], "voltage", LINE["truth"], "solid")])
    cur = b.v[:, 1] if len(b) else np.zeros(0)
    finite = cur[np.isfinite(cur)]
    if len(finite):
        f.extra_y_ranges = {"current": Range1d(start=0.0, end=max(1.0, float(finite.max()) * 1.1))}
        f.add_layout(LinearAxis(y_range_name="current", axis_label="current (A)"), "right")
        src, name = page.source(b.t_s)
        src.data[name] = np.asarray(cur, dtype=np.float32)
        f.line("t", name, source=src, y_range_name="current", line_color=LINE["estimate"],
               legend_label="current")
    return f


def _estimate_error(page: _Page) -> list[Any]:
    s = page.s
    figs = []
    f = page.time_fig("Position estimate - truth", "error (cm)")
    if len(s.est_pos) and len(s.truth_pos):
        truth_at = zoh(s.est_pos.t_s, s.truth_pos.t_s, s.truth_pos.v[:, :3])
        err = (s.est_pos.v[:, :3] - truth_at) * 100.0
        err[:, 2] *= -1.0  # altitude error, up positive
        page.lines(f, s.est_pos.t_s, [(err[:, 0], "north", LINE["truth"], "solid"),
                                      (err[:, 1], "east", LINE["estimate"], "solid"),
                                      (err[:, 2], "altitude", LINE["reference"], "solid")])
    figs.append(f)
    f = page.time_fig("Attitude estimate - truth", "error (deg)")
    if len(s.est_att) and len(s.truth_att):
        truth_at = zoh(s.est_att.t_s, s.truth_att.t_s, s.truth_att.v[:, :3])
        err = s.est_att.v[:, :3] - truth_at
        err = ((err + math.pi) % (2 * math.pi) - math.pi) * 180.0 / math.pi
        page.lines(f, s.est_att.t_s, [(err[:, 0], "roll", LINE["truth"], "solid"),
                                      (err[:, 1], "pitch", LINE["estimate"], "solid"),
                                      (err[:, 2], "yaw", LINE["reference"], "solid")])
    figs.append(f)
    return figs


def write_html_report(
    path: str | Path,
    out_file: str | Path,
    metrics: dict[str, Any],
    *,
    series: FlightSeries | None = None,
    envelope_rad: float | None = None,
) -> Path:
    """Write the HTML report of recording ``path`` to ``out_file``; returns the path.

    Parameters
    ----------
    path : str or Path
        The MCAP recording.
    out_file : str or Path
        The page to write (its directory must exist).
    metrics : dict
        The metrics table (e.g. :func:`~groundstation.metrics.compute_metrics`).
    series : FlightSeries, optional
        Already loaded series of ``path`` (loaded here if None).
    envelope_rad : float, optional
        Tilt envelope, rad; default: ``ENV_TILT_RAD`` from the recording, else 15 deg.
    """
    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    path = Path(path)
    s = series if series is not None else load_series(path)
    meta = read_metadata(path)
    layout = build_layout(path, s, metrics, meta, envelope_rad)
    page = file_html(layout, resources=INLINE, title=f"Flight report: {path.name}")
    out = Path(out_file)
    out.write_text(page, encoding="utf-8")
    return out

