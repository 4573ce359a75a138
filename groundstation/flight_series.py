"""Every time series a flight report draws, read from one MCAP recording in one pass.

:mod:`groundstation.metrics` loads what the metrics need (:class:`~groundstation.metrics.
FlightArrays`); the report draws more: the estimate next to the truth, velocities, rates, the
set-points, the outer-loop commands (``U_NOR``/``U_EAS`` = sin of the tilt commands, ``U_ALT``
= Lift), loop timing, battery, flight modes. :func:`load_series` reads both from the same pass
over the file (the metrics' arrays are built from the same rows, by the same function).

Time axis: vehicle time in s, as in the metrics. Messages without a vehicle time take that of
the tick that sent them, found in the file's order among the autopilot's stamped messages (its
estimate, set-point, duties or a named value): ``BATTERY_STATUS``, as the metrics' untimed
texts, the last one before it; ``HEARTBEAT``, which a tick sends before its telemetry, the
first one after it (the last one before it at the end of a log). So a ground that read a second
of flight late still places a mode change at its tick. Only with neither does one get its time by
interpolating its receive time on the (receive time, vehicle time) pairs of the truth
``LOCAL_POSITION_NED`` (the estimate's when the log holds no truth). NED frame, m; altitude is
``-z``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.logio import read_messages
from groundstation.metrics import FlightArrays, flight_from_messages, qp_samples_us, wanted_topic
from qball_common.ids import MODE_NAMES

__all__ = [
    "FlightSeries",
    "ModeSpan",
    "Track",
    "attitude_setpoint_rad",
    "load_series",
    "metric_windows",
    "read_metadata",
]

F = NDArray[np.float64]
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
UINT16_UNKNOWN = 65535  # BATTERY_STATUS voltages: cell not present
# The channels the report reads beyond the metrics' own: (compid, NAME) of system 1
_EXTRA = {
    (1, "LOCAL_POSITION_NED"), (1, "ATTITUDE"), (25, "LOCAL_POSITION_NED"), (25, "ATTITUDE"),
    (1, "POSITION_TARGET_LOCAL_NED"), (1, "SERVO_OUTPUT_RAW"), (1, "HEARTBEAT"),
    (1, "BATTERY_STATUS"), (1, "NAMED_VALUE_FLOAT"),
}


@dataclasses.dataclass(frozen=True, slots=True)
class Track:
    """Samples ``v`` (n, k) at vehicle times ``t_s`` (n,), in file order."""

    t_s: F
    v: F

    @classmethod
    def empty(cls, k: int) -> Track:
        return cls(np.zeros(0), np.zeros((0, k)))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclasses.dataclass(frozen=True, slots=True)
class ModeSpan:
    """A stretch of vehicle time in one flight mode (``t1_s`` = next change or log end)."""

    t0_s: float
    t1_s: float
    mode: str
    armed: bool


@dataclasses.dataclass(frozen=True, slots=True)
class FlightSeries:
    """What the report plots (see the module docstring for times and frames)."""

    truth_pos: Track  # (n, 6): x y z vx vy vz, NED m and m/s, the emulator's truth (1/25)
    est_pos: Track  # (n, 6): the same, the autopilot's estimate (1/1)
    truth_att: Track  # (n, 6): roll pitch yaw rad, roll/pitch/yaw speed rad/s (1/25)
    est_att: Track  # (n, 6): the same, estimate (1/1)
    target: Track  # (n, 7): x y z vx vy vz yaw of POSITION_TARGET_LOCAL_NED, NaN where masked
    duty: Track  # (n, 4): motor duty 1..4 (SERVO_OUTPUT_RAW / US_PER_DUTY)
    battery: Track  # (n, 3): voltage V, current A, remaining % (NaN where unknown)
    named: dict[str, Track]  # NAMED_VALUE_FLOAT of the autopilot by name, (n, 1)
    modes: tuple[ModeSpan, ...]
    arrays: FlightArrays  # the metrics' arrays of the same file
    t_end_s: float  # last vehicle time of the log (NaN when it holds none)

    @property
    def is_empty(self) -> bool:
        """No vehicle position at all (neither truth nor estimate): nothing to report."""
        return len(self.truth_pos) == 0 and len(self.est_pos) == 0

    def scalar(self, name: str) -> Track:
        """The named value ``name`` (empty when the log has none)."""
        return self.named.get(name, Track.empty(1))


def _f(v: Any) -> float:
    return math.nan if v is None else float(v)


def _report_topic(topic: str) -> bool:
    if wanted_topic(topic):
        return True
    parts = topic.split("/")
    if len(parts) < 5 or parts[1] != "mavlink" or parts[2] != "1" or not parts[3].isdigit():
        return False
    return (int(parts[3]), parts[4]) in _EXTRA


class _Collector:
    """Rows of the wanted topics, sorted into lists as they pass (one pass over the file)."""

    def __init__(self) -> None:
        self.rows: dict[str, list[tuple[float, list[float]]]] = {
            k: [] for k in ("truth_pos", "est_pos", "truth_att", "est_att", "target", "duty")}
        self.named: dict[str, list[tuple[float, list[float]]]] = {}
        # (receive time, the autopilot's last stamped vehicle time or None, values)
        self.untimed: dict[str, list[tuple[int, float | None, list[float]]]] = {
            "battery": [], "hb": []}
        self.clock: dict[str, tuple[list[int], list[float]]] = {"25": ([], []), "1": ([], [])}
        self.last_log_ns: int | None = None
        self.ap_t: float | None = None  # vehicle time of the autopilot's last stamped message
        self._hb_waiting: list[int] = []  # heartbeats with no stamped message after them yet

    def _stamp(self, t_s: float) -> None:
        """A stamped autopilot message at ``t_s``: the anchor of what follows, and of the
        heartbeats waiting for it (a tick sends its heartbeat before its telemetry)."""
        self.ap_t = t_s
        hb = self.untimed["hb"]
        for i in self._hb_waiting:
            hb[i] = (hb[i][0], t_s, hb[i][2])
        self._hb_waiting.clear()

    def tap(self, rows: Iterator[tuple[str, int, int, dict[str, Any]]]
            ) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
        for row in rows:
            self.take(row[0], row[1], row[3])
            yield row

    def take(self, topic: str, log_ns: int, d: dict[str, Any]) -> None:
        self.last_log_ns = log_ns
        parts = topic.split("/")
        if len(parts) < 5 or parts[2] != "1":
            return
        comp, name = parts[3], parts[4]
        if comp == "1" and "time_boot_ms" in d:
            self._stamp(d["time_boot_ms"] / 1e3)
        if name == "LOCAL_POSITION_NED" and comp in ("1", "25"):
            t = d["time_boot_ms"] / 1e3
            self.clock[comp][0].append(log_ns)
            self.clock[comp][1].append(t)
            key = "truth_pos" if comp == "25" else "est_pos"
            self.rows[key].append((t, [_f(d[k]) for k in ("x", "y", "z", "vx", "vy", "vz")]))
        elif name == "ATTITUDE" and comp in ("1", "25"):
            key = "truth_att" if comp == "25" else "est_att"
            self.rows[key].append((d["time_boot_ms"] / 1e3, [_f(d[k]) for k in (
                "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")]))
        elif comp != "1":
            return
        elif name == "POSITION_TARGET_LOCAL_NED":
            mask = int(d["type_mask"])
            # type_mask bits 0..5 ignore x y z vx vy vz, bit 10 ignores yaw
            vals = [math.nan if mask & (1 << i) else _f(d[k])
                    for i, k in enumerate(("x", "y", "z", "vx", "vy", "vz"))]
            vals.append(math.nan if mask & (1 << 10) else _f(d["yaw"]))
            self.rows["target"].append((d["time_boot_ms"] / 1e3, vals))
        elif name == "SERVO_OUTPUT_RAW":
            from qball_common.constants import US_PER_DUTY

            self._stamp(d["time_usec"] / 1e6)
            self.rows["duty"].append((d["time_usec"] / 1e6,
                                      [d[f"servo{i}_raw"] / US_PER_DUTY for i in range(1, 5)]))
        elif name == "NAMED_VALUE_FLOAT" and len(parts) > 5:
            self.named.setdefault(parts[5], []).append((d["time_boot_ms"] / 1e3,
                                                        [_f(d["value"])]))
        elif name == "HEARTBEAT":  # its tick's telemetry comes next: anchored by _stamp
            self._hb_waiting.append(len(self.untimed["hb"]))
            self.untimed["hb"].append((log_ns, self.ap_t, [
                float(d["custom_mode"]), float(int(d["base_mode"]) & ARMED_FLAG)]))
        elif name == "BATTERY_STATUS":
            cells = [v for v in d["voltages"] if v != UINT16_UNKNOWN]
            volt = sum(cells) / 1000.0 if cells else math.nan
            cur = d["current_battery"] / 100.0 if d["current_battery"] >= 0 else math.nan
            rem = float(d["battery_remaining"]) if d["battery_remaining"] >= 0 else math.nan
            self.untimed["battery"].append((log_ns, self.ap_t, [volt, cur, rem]))

    def vehicle_time(self, rows: list[tuple[int, float | None, list[float]]]) -> F:
        """Vehicle time of untimed rows: the anchor (the autopilot's last stamped message before
        the row) where there is one, else the receive time on the truth's clock pairs (else the
        estimate's); NaN with neither."""
        ln, tt = self.clock["25"] if self.clock["25"][0] else self.clock["1"]
        out = np.full(len(rows), np.nan)
        if ln:
            out[:] = np.interp(np.asarray([r[0] for r in rows], dtype=float),
                               np.asarray(ln, dtype=float), np.asarray(tt, dtype=float))
        for i, (_ns, anchor, _vals) in enumerate(rows):
            if anchor is not None:
                out[i] = anchor
        return out


def _track(rows: list[tuple[float, list[float]]], k: int) -> Track:
    if not rows:
        return Track.empty(k)
    return Track(np.asarray([r[0] for r in rows], dtype=float),
                 np.asarray([r[1] for r in rows], dtype=float).reshape(-1, k))


def load_series(path: str | Path) -> FlightSeries:
    """Read the report's series and the metrics' :class:`FlightArrays` from ``path`` at once.

    Raises
    ------
    groundstation.logio.LogError
        Not an MCAP file, or a corrupt one.
    """
    col = _Collector()
    counts: dict[str, int] = {}
    arrays = flight_from_messages(col.tap(read_messages(path, where=_report_topic,
                                                        counts=counts)))
    n_mav = sum(n for t, n in counts.items() if t.startswith("/mavlink/"))
    arrays = dataclasses.replace(arrays, messages_recorded=n_mav)
    tracks = {k: _track(rows, 4 if k == "duty" else 7 if k == "target" else 6)
              for k, rows in col.rows.items()}
    named = {n: _track(rows, 1) for n, rows in col.named.items()}
    batt = col.untimed["battery"]
    battery = (Track(col.vehicle_time(batt), np.asarray([r[2] for r in batt], dtype=float))
               if batt else Track.empty(3))
    ends = [float(tr.t_s.max()) for tr in tracks.values() if len(tr)]
    t_end = max(ends) if ends else math.nan
    hb = col.untimed["hb"]
    modes = _mode_spans(col.vehicle_time(hb), [r[2] for r in hb], t_end)
    return FlightSeries(
        truth_pos=tracks["truth_pos"], est_pos=tracks["est_pos"],
        truth_att=tracks["truth_att"], est_att=tracks["est_att"], target=tracks["target"],
        duty=tracks["duty"], battery=battery, named=named, modes=modes, arrays=arrays,
        t_end_s=t_end)


def _mode_spans(t_s: F, rows: list[list[float]], t_end_s: float) -> tuple[ModeSpan, ...]:
    """One span per (mode, armed) run of heartbeats; a heartbeat before any clock sample (NaN
    time) starts at the log's first vehicle time."""
    spans: list[ModeSpan] = []
    for t, (mode, armed) in zip(t_s, rows, strict=True):
        name = MODE_NAMES.get(int(mode), f"mode {int(mode)}")
        key = (name, bool(armed))
        t = float(t) if math.isfinite(t) else 0.0  # no clock in the log at all
        if spans and (spans[-1].mode, spans[-1].armed) == key:
            continue
        if spans:
            spans[-1] = dataclasses.replace(spans[-1], t1_s=t)
        spans.append(ModeSpan(t, t_end_s, name, bool(armed)))
    return tuple(s for s in spans if not s.t1_s < s.t0_s)


def attitude_setpoint_rad(series: FlightSeries, envelope_rad: float) -> Track:
    """Roll and pitch set-points (n, 2) at the estimate's attitude times, rebuilt from the outer
    loops' commands as the autopilot builds them (Eq. 3.9-3.10): ``U_NOR`` = sin(theta_thesis)
    = -sin(pitch), ``U_EAS`` = sin(roll), turned into the heading frame by the estimated yaw,
    each angle clipped to the envelope. NaN where no command was in effect (not flying)."""
    est = series.est_att
    un, ue = series.scalar("U_NOR"), series.scalar("U_EAS")
    if len(est) == 0 or len(un) == 0 or len(ue) == 0:
        return Track.empty(2)
    from groundstation.metrics import zoh

    t = est.t_s
    n = zoh(t, un.t_s, un.v[:, 0])
    e = zoh(t, ue.t_s, ue.v[:, 0])
    yaw = est.v[:, 2]
    fwd = np.cos(yaw) * n + np.sin(yaw) * e
    right = -np.sin(yaw) * n + np.cos(yaw) * e
    pitch = np.clip(-np.arcsin(np.clip(fwd, -1, 1)), -envelope_rad, envelope_rad)
    roll = np.clip(np.arcsin(np.clip(right, -1, 1)), -envelope_rad, envelope_rad)
    # the commands go out only while flying: none after the last one
    stale = t > max(un.t_s[-1], ue.t_s[-1]) + 0.5
    pitch[stale] = np.nan
    roll[stale] = np.nan
    return Track(t, np.column_stack([roll, pitch]))


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The recording's metadata records by name (the last of a name wins).

    The summary's index of a finished file, else a scan (an unfinished file).
    """
    from mcap.reader import make_reader

    from groundstation.logio import LogError, log_info

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            out = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        if out:
            return out
    except Exception:  # noqa: BLE001 - an unfinished file has no summary: scan it
        pass
    try:
        return dict(log_info(path)["metadata_records"])
    except LogError:
        return {}


def metadata_number(meta: dict[str, dict[str, str]], name: str) -> float | None:
    """A parameter's value from the metadata (``parameters_1`` of ``gcs record``, or the
    scenario's ``parameters``); None when the recording does not hold it."""
    for rec in ("parameters_1", "parameters"):
        raw = meta.get(rec, {}).get(name)
        if raw is None:
            continue
        try:
            v = json.loads(raw) if not isinstance(raw, int | float) else raw
            return float(v)
        except (TypeError, ValueError):
            continue
    return None


def metric_windows(meta: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The arguments of :func:`~groundstation.metrics.compute_metrics` a scenario's recording
    names in its ``scenario`` metadata (``hold_windows_s``, ``tilt_limit_rad``): what the
    runner computed its metrics with. Empty for a recording without them (``gcs record``)."""
    scen = meta.get("scenario", {})
    out: dict[str, Any] = {}
    try:
        holds = json.loads(scen["hold_windows_s"])
        out["hold_windows_s"] = [(float(a), float(b)) for a, b in holds]
    except (KeyError, TypeError, ValueError):
        pass
    try:
        tilt = float(json.loads(scen["tilt_limit_rad"]))
        if math.isfinite(tilt):
            out["tilt_limit_rad"] = tilt
    except (KeyError, TypeError, ValueError):
        pass
    return out


@dataclasses.dataclass(frozen=True, slots=True)
class TimingModes:
    """The tick-time histogram's parts, named (issue 15): every tick (TICK_US) and, of them,
    the ticks that ran the three outer-loop MPC steps (OUT_US, one per MPC_TS_S); their time is
    the upper mode of TICK_US (about 2.5x an attitude-loop-only tick), where the QP is a small
    part (QP_US: the three solves of that step)."""

    tick_us: F  # finite TICK_US samples
    outer_us: F  # finite OUT_US samples, zeros (a period without an outer step) left out
    qp_us: F  # finite QP_US samples from the first MPC step on (metrics.qp_samples_us)
    shown_max_us: float  # the histograms' x range ends here (the 99.5th percentile of TICK_US)

    @property
    def outer_label(self) -> str:
        if not len(self.outer_us):
            return "no OUT_US in the log"
        return (f"ticks with the MPC steps (OUT_US, every MPC_TS_S): {len(self.outer_us)}, "
                f"p50 {np.median(self.outer_us):.0f} us")

    @property
    def tick_label(self) -> str:
        if not len(self.tick_us):
            return "no TICK_US in the log"
        return f"all ticks (TICK_US): {len(self.tick_us)}, p50 {np.median(self.tick_us):.0f} us"

    @property
    def qp_label(self) -> str:
        if not len(self.qp_us):
            return "no QP_US in the log"
        return (f"QP time of each MPC step (QP_US, 3 axes): {len(self.qp_us)}, "
                f"p50 {np.median(self.qp_us):.0f} us")

    def beyond(self, v: F) -> int:
        """Samples of ``v`` right of the shown range (counted in the legend, not drawn)."""
        return int(np.sum(v > self.shown_max_us))


def timing_modes(series: FlightSeries) -> TimingModes:
    def finite(name: str) -> F:
        v = series.scalar(name).v[:, 0]
        return v[np.isfinite(v)]

    tick, outer, qp = finite("TICK_US"), finite("OUT_US"), finite("QP_US")
    outer, qp = outer[outer > 0], qp_samples_us(qp)  # the samples qp_solve_us_* read
    pool = tick if len(tick) else qp
    shown = float(np.percentile(pool, 99.5)) if len(pool) else 1.0
    return TimingModes(tick, outer, qp, max(shown, 1.0))
