"""What the ground station knows about the vehicle, and the one-screen status text.

:class:`TelemetryState` is fed every received message by the client's single reader and keeps
the latest of each type per (sysid, compid), plus link quality from MAVLink sequence gaps.
:func:`snapshot` turns it into a plain dict (the ``--json`` output) and :func:`format_status`
into the screen text. No sockets here: messages are duck-typed pymavlink objects.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from qball_common.ids import MODE_NAMES, SIM_COMPID
from qball_common.mavraw import WireMessage

__all__ = ["LinkQuality", "TelemetryState", "format_status", "snapshot"]

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
_MAV_STATE = {
    0: "UNINIT",
    1: "BOOT",
    2: "CALIBRATING",
    3: "STANDBY",
    4: "ACTIVE",
    5: "CRITICAL",
    6: "EMERGENCY",
    7: "POWEROFF",
    8: "FLIGHT_TERMINATION",
}


@dataclasses.dataclass(slots=True)
class LinkQuality:
    """Received and lost frames of one source, from the 8-bit MAVLink sequence number."""

    received: int = 0
    lost: int = 0
    last_seq: int | None = None

    def observe(self, seq: int) -> None:
        if self.last_seq is not None:
            gap = (seq - self.last_seq - 1) % 256
            # A jump back (duplicate or restart) reads as a huge gap: do not count it as loss.
            if gap < 128:
                self.lost += gap
        self.last_seq = seq
        self.received += 1

    @property
    def loss_pct(self) -> float:
        total = self.received + self.lost
        return 100.0 * self.lost / total if total else 0.0


@dataclasses.dataclass(slots=True)
class TelemetryState:
    """Latest message of each type per source, with receive times on the wall clock (s)."""

    latest: dict[tuple[int, int, str], Any] = dataclasses.field(default_factory=dict)
    rx_time_s: dict[tuple[int, int, str], float] = dataclasses.field(default_factory=dict)
    links: dict[tuple[int, int], LinkQuality] = dataclasses.field(default_factory=dict)
    messages: int = 0
    first_rx_s: float | None = None
    statustext: list[tuple[float, int, str]] = dataclasses.field(default_factory=list)

    def update(self, msg: Any, now_s: float) -> None:
        if isinstance(msg, WireMessage):  # the client's decoder: its header in one call
            sysid, compid, name, seq = msg.frame_head()
        else:
            sysid, compid, name = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
            seq = msg.get_seq()
        key = (sysid, compid, name)
        self.latest[key] = msg
        self.rx_time_s[key] = now_s
        link = self.links.get((sysid, compid))
        if link is None:
            link = self.links[(sysid, compid)] = LinkQuality()
        link.observe(seq)
        self.messages += 1
        if self.first_rx_s is None:
            self.first_rx_s = now_s
        if name == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
            self.statustext.append((now_s, int(msg.severity), str(text).rstrip("\x00")))
            del self.statustext[:-20]

    def get(self, sysid: int, compid: int, name: str) -> Any:
        return self.latest.get((sysid, compid, name))

    def get_any(self, sysid: int, name: str, *, include_truth: bool = False) -> Any:
        """Latest ``name`` from any component of ``sysid`` (most recent receive wins).

        The emulator's component (``SIM_COMPID``) forwards ground truth under the same message
        names as the autopilot's estimate (LOCAL_POSITION_NED, ATTITUDE); it is skipped unless
        ``include_truth``, so truth never shows as the estimate.
        """
        best, best_t = None, -math.inf
        for (s, _c, n), msg in self.latest.items():
            if s != sysid or n != name or (_c == SIM_COMPID and not include_truth):
                continue
            if self.rx_time_s[(s, _c, n)] > best_t:
                best, best_t = msg, self.rx_time_s[(s, _c, n)]
        return best

    def age_s(self, sysid: int, compid: int, name: str, now_s: float) -> float | None:
        t = self.rx_time_s.get((sysid, compid, name))
        return None if t is None else now_s - t


def _num(value: Any, digits: int = 3) -> float | None:
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else round(value, digits)


def wrap_deg(angle_rad: Any) -> float | None:
    """An angle in degrees wrapped to [-180, 180) (the estimate's yaw is continuous: it keeps
    counting turns, so 46 turns read +16560 deg unwrapped)."""
    if angle_rad is None or not math.isfinite(float(angle_rad)):
        return None
    return (math.degrees(float(angle_rad)) + 180.0) % 360.0 - 180.0


def snapshot(state: TelemetryState, sysid: int, compid: int, now_s: float) -> dict[str, Any]:
    """A JSON-ready dict: mode, armed, position, attitude, battery, link (None where unknown).

    ``position`` and ``attitude`` are the estimate of ``sysid/compid`` (the autopilot); the
    emulator's ground truth, when it is on the link, is shown apart under ``truth``.
    """
    hb = state.get(sysid, compid, "HEARTBEAT")
    out: dict[str, Any] = {"sysid": sysid, "compid": compid}
    if hb is not None:
        custom = int(hb.custom_mode)
        out["mode"] = MODE_NAMES.get(custom, f"MODE{custom}")
        out["custom_mode"] = custom
        out["armed"] = bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        out["system_status"] = _MAV_STATE.get(int(hb.system_status), str(hb.system_status))
    else:
        out.update(mode=None, custom_mode=None, armed=None, system_status=None)
    pos = state.get(sysid, compid, "LOCAL_POSITION_NED")
    # the vehicle's own clock (what `gcs fault motor --at-s` counts in): its telemetry's stamp
    out["vehicle_time_s"] = None if pos is None else _num(pos.time_boot_ms / 1000.0, 2)
    if pos is not None:
        out["position"] = {
            "north_m": _num(pos.x),
            "east_m": _num(pos.y),
            "alt_m": _num(-pos.z),
            "vn_m_s": _num(pos.vx),
            "ve_m_s": _num(pos.vy),
            "vd_m_s": _num(pos.vz),
        }
    else:
        out["position"] = None
    att = state.get(sysid, compid, "ATTITUDE")
    if att is not None:
        out["attitude"] = {
            "roll_deg": _num(math.degrees(att.roll), 2),
            "pitch_deg": _num(math.degrees(att.pitch), 2),
            "yaw_deg": _num(wrap_deg(att.yaw), 2),
        }
    else:
        out["attitude"] = None
    bat = state.get_any(sysid, "BATTERY_STATUS")
    sys_status = state.get_any(sysid, "SYS_STATUS")
    battery: dict[str, Any] | None = None
    if bat is not None:
        cells = [v for v in bat.voltages if v not in (0, 65535)]
        battery = {
            "voltage_v": _num(sum(cells) / 1000.0 if cells else None, 2),
            "current_a": _num(bat.current_battery / 100.0 if bat.current_battery >= 0 else None, 2),
            "remaining_pct": None if bat.battery_remaining < 0 else int(bat.battery_remaining),
        }
    elif sys_status is not None:
        battery = {
            "voltage_v": _num(sys_status.voltage_battery / 1000.0, 2),
            "current_a": _num(
                sys_status.current_battery / 100.0 if sys_status.current_battery >= 0 else None, 2
            ),
            "remaining_pct": None
            if sys_status.battery_remaining < 0
            else int(sys_status.battery_remaining),
        }
    out["battery"] = battery
    out["truth"] = None
    if compid != SIM_COMPID:
        tpos = state.get(sysid, SIM_COMPID, "LOCAL_POSITION_NED")
        tatt = state.get(sysid, SIM_COMPID, "ATTITUDE")
        if tpos is not None or tatt is not None:
            out["truth"] = {
                "source": f"{sysid}/{SIM_COMPID} (emulator ground truth, not the estimate)",
                "north_m": None if tpos is None else _num(tpos.x),
                "east_m": None if tpos is None else _num(tpos.y),
                "alt_m": None if tpos is None else _num(-tpos.z),
                "roll_deg": None if tatt is None else _num(math.degrees(tatt.roll), 2),
                "pitch_deg": None if tatt is None else _num(math.degrees(tatt.pitch), 2),
                "yaw_deg": None if tatt is None else _num(wrap_deg(tatt.yaw), 2),
            }
    lq = state.links.get((sysid, compid))
    hb_age = state.age_s(sysid, compid, "HEARTBEAT", now_s)
    span = (now_s - state.first_rx_s) if state.first_rx_s is not None else 0.0
    out["link"] = {
        "heartbeat_age_s": _num(hb_age, 2),
        "received": lq.received if lq else 0,
        "lost": lq.lost if lq else 0,
        "loss_pct": _num(lq.loss_pct, 1) if lq else None,
        "messages_per_s": _num(state.messages / span, 1) if span > 0 else None,
        "vehicle_drop_rate_pct": _num(sys_status.drop_rate_comm / 100.0, 1)
        if sys_status is not None
        else None,
    }
    out["statustext"] = [text for _t, _sev, text in state.statustext[-5:]]
    return out


def _f(value: Any, fmt: str = "{:+.2f}") -> str:
    return "-" if value is None else fmt.format(value)


def format_status(snap: dict[str, Any]) -> str:
    """The one-screen text of a :func:`snapshot`."""
    armed = {True: "ARMED", False: "disarmed", None: "-"}[snap["armed"]]
    lines = [
        f"vehicle {snap['sysid']}/{snap['compid']}  mode {snap['mode'] or '-'}  {armed}  "
        f"state {snap['system_status'] or '-'}  t {_f(snap.get('vehicle_time_s'), '{:.2f}')} s"
    ]
    pos = snap["position"] or {}
    lines.append(
        f"position  N {_f(pos.get('north_m'))} m  E {_f(pos.get('east_m'))} m  "
        f"alt {_f(pos.get('alt_m'))} m   vel N {_f(pos.get('vn_m_s'))} E {_f(pos.get('ve_m_s'))} "
        f"D {_f(pos.get('vd_m_s'))} m/s"
    )
    att = snap["attitude"] or {}
    lines.append(
        f"attitude  roll {_f(att.get('roll_deg'), '{:+.1f}')} deg  "
        f"pitch {_f(att.get('pitch_deg'), '{:+.1f}')} deg  "
        f"yaw {_f(att.get('yaw_deg'), '{:+.1f}')} deg"
    )
    bat = snap["battery"] or {}
    lines.append(
        f"battery   {_f(bat.get('voltage_v'), '{:.2f}')} V  "
        f"{_f(bat.get('current_a'), '{:.2f}')} A  "
        f"{_f(bat.get('remaining_pct'), '{}')} %"
    )
    truth = snap.get("truth")
    if truth:
        lines.append(
            f"truth     N {_f(truth['north_m'])} m  E {_f(truth['east_m'])} m  "
            f"alt {_f(truth['alt_m'])} m   roll {_f(truth['roll_deg'], '{:+.1f}')} "
            f"pitch {_f(truth['pitch_deg'], '{:+.1f}')} deg  ({truth['source']})"
        )
    link = snap["link"]
    lines.append(
        f"link      heartbeat age {_f(link['heartbeat_age_s'], '{:.2f}')} s  "
        f"loss {_f(link['loss_pct'], '{:.1f}')} % "
        f"({link['lost']}/{link['received'] + link['lost']})  "
        f"{_f(link['messages_per_s'], '{:.0f}')} msg/s"
    )
    for text in snap["statustext"]:
        lines.append(f"event     {text}")
    return "\n".join(lines)
