"""Fuzz harness: mutated real traffic and random frames into a running program (loopback only).

Starts ``sim-vehicle`` and ``onboard`` in real time on free loopback ports, flies a hover from
a ground link in this process, records the real traffic it sees, then sends ``--frames``
datagrams (bounded by ``--max-s``) into the chosen program's port:

- random garbage, truncated / bit-flipped / spliced recorded frames (bad CRC, bad length);
- valid-CRC frames of every message id with random or all-0xFF payloads (arrays at their
  maximum counts), from foreign sysids (1..254): a frame from the ground's own sysid with a
  random payload is a real command (a random float is within 1 m of zero half the time), and
  so is one from a sender that has sent a GCS heartbeat (any ground station is admitted unless
  GCS_STRICT 1), so no random HEARTBEAT says MAV_TYPE_GCS;
- valid frames from the ground's sysid with NaN/Inf/+-3.4e38 (and integer extremes) in every
  field of COMMAND_LONG, SET_POSITION_TARGET_LOCAL_NED, PARAM_SET, MISSION_ITEM_INT,
  HIL_ACTUATOR_CONTROLS, built on templates that would leave a hover alone.

Reports frames sent and frames/s, crashes (a process that exited), exceptions logged (Python
tracebacks in the processes' stderr), the loop lateness p99 (the autopilot's ``LATE_US``)
quiet vs during the fuzz, the hover's excursion, and whether a PARAM_REQUEST_READ is answered
afterwards. ``python bench/fuzz.py --target onboard --frames 100000``.
"""

from __future__ import annotations

import argparse
import math
import os
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.launch import end_processes
from qball_common.ids import GCS_COMPID, GCS_SYSID, SIM_COMPID
from qball_common.link import UdpLink, free_udp_port, mavlink

PY = sys.executable
_HEADER = struct.Struct("<BBBBBBBHB")
FLOAT_EXTREMES = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38)
HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT
TRUSTED_SHARE = 0.2  # share of the frames that are NaN/extreme templates from the ground's sysid


# ------------------------------------------------------------------ the stack under test
class Stack:
    """sim-vehicle + onboard in real time, and a ground link here. Context manager."""

    def __init__(self, workdir: Path, seed: int = 0, onboard_args: tuple[str, ...] = ()) -> None:
        self.workdir = workdir
        self.seed = seed
        self.onboard_args = onboard_args
        self.sim_port = free_udp_port()
        self.gcs_port = free_udp_port()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.link = UdpLink(f"udpin:127.0.0.1:{self.gcs_port}", GCS_SYSID, GCS_COMPID)
        self.msgs: list[Any] = []
        self.corpus: list[bytes] = []
        self.listeners: list[Callable[[Any], None]] = []
        self._next_hb = 0.0
        self.heartbeat = True

    def _spawn(self, name: str, argv: list[str]) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        err = open(self.workdir / f"{name}.log", "wb")  # noqa: SIM115 (closed with the process)
        self.procs[name] = subprocess.Popen(argv, stdout=err, stderr=subprocess.STDOUT, env=env)
        err.close()

    def start_sim(self) -> None:
        self._spawn(
            "sim",
            [
                PY,
                "-m",
                "sim_vehicle",
                "--link",
                f"udpin:127.0.0.1:{self.sim_port}",
                "--realtime",
                "--seed",
                str(self.seed),
            ],
        )

    def start_onboard(self) -> None:
        self._spawn(
            "onboard",
            [
                PY,
                "-m",
                "onboard",
                "--sim-link",
                f"udpout:127.0.0.1:{self.sim_port}",
                "--gcs-link",
                f"udpout:127.0.0.1:{self.gcs_port}",
                "--realtime",
                *self.onboard_args,
            ],
        )

    def __enter__(self) -> Stack:
        self.link.open()
        self.start_sim()
        self.start_onboard()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """SIGTERM (the programs end cleanly: onboard writes its --lateness-log), then SIGKILL
        whatever is still running after 3 s."""
        end_processes(self.procs.values())
        self.link.close()

    def kill(self, name: str) -> None:
        p = self.procs[name]
        p.kill()
        p.wait(5)

    def log_text(self, name: str) -> str:
        path = self.workdir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def pump(self, timeout_s: float = 0.01, record: bool = False) -> list[Any]:
        now = time.monotonic()
        if self.heartbeat and now >= self._next_hb:
            self._next_hb = now + 0.5
            self.send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
                )
            )
        out = self.link.poll() if self.link.wait(timeout_s) else []
        for m in out:
            if record and len(self.corpus) < 5000:
                self.corpus.append(bytes(m.get_msgbuf()))
            for fn in self.listeners:
                fn(m)
        return out

    def send(self, msg: Any) -> None:
        self.link.send(msg)

    def wait_for(
        self,
        pred: Callable[[Any], bool],
        timeout_s: float,
        after: Callable[[], None] | None = None,
        every_s: float = 0.5,
    ) -> Any:
        end = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < end:
            if after is not None and time.monotonic() >= next_send:
                after()
                next_send = time.monotonic() + every_s
            for m in self.pump(0.02):
                if pred(m):
                    return m
        return None

    def command(
        self, cmd: int, *params: float, target_compid: int = 1, timeout_s: float = 3.0
    ) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        msg = mavlink.MAVLink_command_long_message(1, target_compid, cmd, 0, *p)
        return self.wait_for(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
            timeout_s,
            after=lambda: self.send(msg),
        )

    def param_read(self, name: str, compid: int = 1, timeout_s: float = 3.0) -> Any:
        req = mavlink.MAVLink_param_request_read_message(1, compid, name.encode(), -1)
        return self.wait_for(
            lambda m: (
                m.get_type() == "PARAM_VALUE"
                and m.param_id == name
                and m.get_srcComponent() == compid
            ),
            timeout_s,
            after=lambda: self.send(req),
        )

    def onboard_addr(self) -> tuple[str, int] | None:
        return self.link.peer

    def hover(self, alt_m: float = 0.5, settle_s: float = 6.0) -> bool:
        """Arm, take off to ``alt_m`` and let it settle; True when the take-off was accepted."""
        if (
            self.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 10.0)
            is None
        ):
            return False
        ok = None
        end = time.monotonic() + 10.0
        while time.monotonic() < end:  # mocap must be flowing before the arm is accepted
            ack = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED:
                ok = ack
                break
            self.wait_for(lambda m: False, 0.3)
        if ok is None:
            return False
        ack = self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m)
        if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
            return False
        self.wait_for(lambda m: False, settle_s)
        return True


def truth_ned(m: Any) -> tuple[float, float, float] | None:
    """The emulator's truth position (its LOCAL_POSITION_NED, routed by onboard)."""
    if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcComponent() == SIM_COMPID:
        return (float(m.x), float(m.y), float(m.z))
    return None


# ------------------------------------------------------------------ frame generators
def _frame(msg_id: int, payload: bytes, crc_extra: int, sysid: int, compid: int, seq: int) -> bytes:
    head = _HEADER.pack(
        0xFD, len(payload), 0, 0, seq & 0xFF, sysid, compid, msg_id & 0xFFFF, msg_id >> 16
    )
    crc = mavlink.x25crc(head[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return head + payload + struct.pack("<H", crc.crc)


class Fuzzer:
    """Generates fuzz datagrams from a seeded generator and a corpus of real frames."""

    def __init__(self, rng: np.random.Generator, corpus: list[bytes], target: str) -> None:
        self.rng = rng
        self.corpus = corpus or [
            bytes(
                mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(
                    mavlink.MAVLink(None, 255, 190)
                )
            )
        ]
        self.target = target
        self.classes = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)
        self.trusted = mavlink.MAVLink(
            None,
            srcSystem=GCS_SYSID if target == "onboard" else 1,
            srcComponent=GCS_COMPID if target == "onboard" else 1,
        )
        self.templates = self._templates()
        self.seq = 0
        self.counts: dict[str, int] = {}

    def _templates(self) -> list[Any]:
        m = mavlink
        cl = m.MAVLink_command_long_message
        mask_pos = 0b110111111000
        if self.target == "onboard":
            return [
                cl(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
                cl(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 2, 0, 0, 0, 0, 0),  # custom mode 2: none
                cl(1, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, 0, 0, 0.5),
                cl(1, 1, m.MAV_CMD_DO_SET_SERVO, 0, 9, 1500, 0, 0, 0, 0, 0),
                cl(1, 1, m.MAV_CMD_INJECT_FAILURE, 0, 101, 1, 1, 0, 0, 0, 0),
                cl(1, 1, m.MAV_CMD_DO_GRIPPER, 0, 1, 1, 0, 0, 0, 0, 0),
                m.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 7, mask_pos, 0.0, 0.0, -0.5, 0, 0, 0, 0, 0, 0, 0, 0
                ),  # frame 7: refused
                m.MAVLink_param_set_message(1, 1, b"TELEM_RATE_HZ", 20.0, m.MAV_PARAM_TYPE_REAL32),
                m.MAVLink_mission_item_int_message(
                    1,
                    1,
                    0,
                    m.MAV_FRAME_LOCAL_NED,
                    m.MAV_CMD_NAV_WAYPOINT,
                    0,
                    1,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    -0.5,
                    0,
                ),
            ]
        return [
            m.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, 0, 0),  # disarmed stop command
            cl(1, SIM_COMPID, m.MAV_CMD_INJECT_FAILURE, 0, 101, 0, 9, 0, 0, 0, 0),
            m.MAVLink_param_set_message(
                1, SIM_COMPID, b"SIM_FLT_T_S", -1.0, m.MAV_PARAM_TYPE_REAL32
            ),
            cl(1, SIM_COMPID, m.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0),
        ]

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def garbage(self) -> bytes:
        n = int(self.rng.integers(1, 280))
        data = bytearray(self.rng.bytes(n))
        if self.rng.random() < 0.5:
            data[0] = 0xFD  # looks like a frame start
        return bytes(data)

    def mutated(self) -> bytes:
        f = bytearray(self.corpus[int(self.rng.integers(0, len(self.corpus)))])
        k = int(self.rng.integers(0, 4))
        if k == 0:  # bit flips
            for _ in range(int(self.rng.integers(1, 6))):
                i = int(self.rng.integers(0, len(f)))
                f[i] ^= 1 << int(self.rng.integers(0, 8))
        elif k == 1:  # truncated
            f = f[: int(self.rng.integers(0, max(1, len(f))))]
        elif k == 2:  # spliced with another frame
            g = self.corpus[int(self.rng.integers(0, len(self.corpus)))]
            f = f[: int(self.rng.integers(0, len(f) + 1))] + bytearray(
                g[int(self.rng.integers(0, len(g))) :]
            )
        else:  # length byte lies
            if len(f) > 2:
                f[1] = int(self.rng.integers(0, 256))
        return bytes(f)

    def valid_random(self) -> bytes:
        cls = self.classes[int(self.rng.integers(0, len(self.classes)))]
        size = cls.unpacker.size
        payload = b"\xff" * size if self.rng.random() < 0.2 else self.rng.bytes(size)
        payload = (
            payload[: int(self.rng.integers(1, size + 1))] if self.rng.random() < 0.3 else payload
        )
        sysid = int(self.rng.integers(1, 255))
        if self.target == "onboard" and sysid == GCS_SYSID:
            sysid = 254
        if self.target == "onboard" and cls.id == HEARTBEAT_ID and len(payload) > 4 \
                and payload[4] == mavlink.MAV_TYPE_GCS:
            # A GCS heartbeat makes its sender a ground station (GCS_STRICT 0, issue 12), whose
            # random commands the autopilot then obeys by design: strangers stay strangers.
            payload = payload[:4] + bytes([mavlink.MAV_TYPE_GCS + 1]) + payload[5:]
        self.seq += 1
        return _frame(
            cls.id, payload, cls.crc_extra, sysid, int(self.rng.integers(0, 256)), self.seq
        )

    def extreme(self) -> bytes:
        tpl = self.templates[int(self.rng.integers(0, len(self.templates)))]
        names = list(tpl.fieldnames)
        vals = [v.encode() if isinstance(v, str) else v for v in (getattr(tpl, n) for n in names)]
        i = int(self.rng.integers(0, len(names)))
        fmt = tpl.fieldtypes[i]
        v = vals[i]
        if fmt in ("float", "double"):
            x = FLOAT_EXTREMES[int(self.rng.integers(0, len(FLOAT_EXTREMES)))]
            vals[i] = [x] * len(v) if isinstance(v, list) else x
        elif fmt == "char":
            vals[i] = bytes(self.rng.integers(1, 256, 16).astype(np.uint8))
        elif names[i] not in ("target_system", "target_component"):
            bits = int(fmt.replace("uint", "").replace("int", "").replace("_t", "") or 8)
            signed = not fmt.startswith("uint")
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
            x = lo if self.rng.random() < 0.5 else hi
            vals[i] = [x] * len(v) if isinstance(v, list) else x
        msg = type(tpl)(*vals)
        return bytes(msg.pack(self.trusted))

    def frames(self, n: int) -> Iterator[bytes]:
        for _ in range(n):
            r = self.rng.random()
            if r < 0.2:
                kind, f = "garbage", self.garbage()
            elif r < 0.45:
                kind, f = "mutated", self.mutated()
            elif r < 1.0 - TRUSTED_SHARE:
                kind, f = "valid_random", self.valid_random()
            else:
                kind, f = "extreme", self.extreme()
            self._count(kind)
            yield f


# ------------------------------------------------------------------ the run
def cpu_s(pid: int) -> float:
    """User + system CPU time of ``pid`` so far, s (``/proc/PID/stat``)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets ``pid`` has open (``/proc/PID/fd``)."""
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(int(target[8:-1]))
    return out


def udp_sockets(pid: int) -> list[dict[str, int]]:
    """The UDP sockets of ``pid``: local port, receive queue bytes and kernel drops."""
    inodes = socket_inodes(pid)
    rows = []
    with open(f"/proc/{pid}/net/udp") as f:
        next(f)
        for line in f:
            c = line.split()
            if int(c[9]) in inodes:
                rows.append({"port": int(c[1].split(":")[1], 16),
                             "rx_queue": int(c[4].split(":")[1], 16), "drops": int(c[12])})
    return rows


def rx_queue_bytes(pid: int) -> int:
    """Bytes waiting in the receive queues of ``pid``'s UDP sockets (``/proc/PID/net/udp``)."""
    return sum(s["rx_queue"] for s in udp_sockets(pid))


def percentile(values: list[float], q: float) -> float:
    """The ``q`` th percentile of ``values`` (nan when there are none)."""
    return float(np.percentile(values, q)) if values else math.nan


def p99(values: list[float]) -> float:
    return percentile(values, 99)


def require_hover(st: Stack) -> None:
    """Take off (:meth:`Stack.hover`); raise with the onboard log's tail if it did not."""
    if not st.hover():
        raise RuntimeError(
            f"hover did not start; onboard log:\n{st.log_text('onboard')[-2000:]}"
        )


Position = tuple[float, float, float]


def excursions(pos: dict[str, list[Position]]) -> tuple[float, dict[str, float]]:
    """``(hover_alt_m, {phase: excursion_m})``: the mean truth position of the ``"quiet"``
    phase (origin if none) and each phase's largest distance from it, m (nan if empty)."""
    q = np.array(pos["quiet"]) if pos["quiet"] else np.zeros((1, 3))
    centre = q.mean(axis=0)

    def excursion(key: str) -> float:
        arr = np.array(pos[key]) if pos[key] else np.zeros((0, 3))
        return float(np.max(np.linalg.norm(arr - centre, axis=1))) if len(arr) else math.nan

    return float(-centre[2]), {key: excursion(key) for key in pos}


def run_fuzz(
    target: str,
    frames: int,
    max_s: float,
    seed: int = 0,
    rate_hz: float = 4000.0,
    quiet_s: float = 3.0,
    workdir: Path | None = None,
    onboard_args: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Hover, measure quietly, fuzz ``target`` ("onboard" or "sim"), check it still answers."""
    if target not in ("onboard", "sim"):
        raise ValueError(f"target = {target!r}: use onboard or sim")
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    wd = Path(tmp.name) if tmp is not None else Path(workdir)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    report: dict[str, Any] = {"target": target}
    late: dict[str, list[float]] = {"quiet": [], "fuzz": []}
    pos: dict[str, list[tuple[float, float, float]]] = {"quiet": [], "fuzz": []}
    phase = ["quiet"]
    texts: list[str] = []  # the vehicle's STATUSTEXTs from the quiet phase on (what it did)

    def listen(m: Any) -> None:
        if m.get_type() == "STATUSTEXT":
            texts.append(f"{phase[0]}: {m.get_srcComponent()}: {m.text}")
        if (
            m.get_type() == "NAMED_VALUE_FLOAT"
            and m.name == "LATE_US"
            and m.get_srcComponent() == 1
        ):
            late[phase[0]].append(float(m.value))
        p = truth_ned(m)
        if p is not None:
            pos[phase[0]].append(p)

    try:
        with Stack(wd, seed, onboard_args=onboard_args) as st:
            require_hover(st)
            st.listeners.append(listen)
            pid = st.procs["onboard"].pid
            c0, w0 = cpu_s(pid), time.monotonic()
            end = time.monotonic() + quiet_s
            while time.monotonic() < end:
                st.pump(0.02, record=True)
            report["cpu_quiet_pct"] = 100 * (cpu_s(pid) - c0) / (time.monotonic() - w0)
            if target == "onboard":
                addr = st.onboard_addr()
            else:
                addr = ("127.0.0.1", st.sim_port)
            assert addr is not None
            fz = Fuzzer(rng, st.corpus, target)
            import socket

            raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            phase[0] = "fuzz"
            sent = 0
            t0 = time.monotonic()
            c1 = cpu_s(pid)
            burst = max(1, int(rate_hz * 0.005))
            gen = fz.frames(frames)
            try:
                while sent < frames and time.monotonic() - t0 < max_s:
                    for f in (next(gen, None) for _ in range(min(burst, frames - sent))):
                        if f is None:
                            break
                        try:
                            raw.sendto(f, addr)
                        except OSError:
                            pass
                        sent += 1
                    st.pump(0.0)
                    delay = t0 + sent / rate_hz - time.monotonic()
                    if delay > 0:
                        st.pump(delay)
            finally:
                raw.close()
            fuzz_s = time.monotonic() - t0
            report["cpu_fuzz_pct"] = 100 * (cpu_s(pid) - c1) / fuzz_s
            report["rx_queue_end_bytes"] = rx_queue_bytes(pid)
            t_end = time.monotonic()
            drained = [math.nan, t_end]  # seconds to an empty queue; when it was last checked

            def watch_backlog(m: Any) -> None:  # checked while the checks below run
                now = time.monotonic()
                if math.isnan(drained[0]) and now - drained[1] >= 0.02:
                    drained[1] = now
                    if rx_queue_bytes(pid) == 0:
                        drained[0] = now - t_end

            st.listeners.append(watch_backlog)
            phase[0] = "after"
            late["after"] = []
            pos["after"] = []
            st.wait_for(lambda m: False, 1.0)
            crashed = [n for n, p in st.procs.items() if p.poll() is not None]
            # asked as a ground station does: re-sent every 3 s, up to 3 times (the fuzz's
            # backlog drains at the ground budget first: 2-3 s, longer on a loaded machine)
            answered_ap = any(st.param_read("TELEM_RATE_HZ", 1) is not None for _ in range(3))
            answered_sim = any(
                st.param_read("SIM_FLT_T_S", SIM_COMPID) is not None for _ in range(3)
            )
            hb = st.wait_for(
                lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 2.0
            )
            logs = {n: st.log_text(n) for n in st.procs}
            report["backlog_drain_s"] = drained[0]  # nan: not empty by the end of the checks
    finally:
        if tmp is not None:
            tmp.cleanup()
    hover_alt_m, excursion = excursions(pos)
    report.update(
        {
            "frames": sent,
            "seconds": fuzz_s,
            "frames_per_s": sent / fuzz_s if fuzz_s > 0 else math.nan,
            "kinds": fz.counts,
            "crashes": len(crashed),
            "crashed": crashed,
            "exceptions": sum(t.count("Traceback") for t in logs.values()),
            "late_p99_quiet_us": p99(late["quiet"]),
            "late_p99_fuzz_us": p99(late["fuzz"]),
            "hover_alt_m": hover_alt_m,
            "excursion_quiet_m": excursion["quiet"],
            "excursion_fuzz_m": excursion["fuzz"],
            "texts": texts[-20:],
            "param_answered_onboard": answered_ap,
            "param_answered_sim": answered_sim,
            "armed_after": bool(
                hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            ),
            "mode_after": None if hb is None else int(hb.custom_mode),
            "logs_tail": {n: t[-1500:] for n, t in logs.items()},
        }
    )
    return report


def add_stack_args(ap: argparse.ArgumentParser) -> None:
    """The options of the stack both benches start: ``--seed`` and ``--rt-priority``."""
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="run onboard with --rt-priority N (SCHED_FIFO; root or CAP_SYS_NICE)")


def onboard_extra(ns: argparse.Namespace) -> tuple[str, ...]:
    """The ``onboard`` arguments the options of :func:`add_stack_args` ask for."""
    return () if ns.rt_priority is None else ("--rt-priority", str(ns.rt_priority))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/fuzz.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", choices=("onboard", "sim", "both"), default="both")
    ap.add_argument("--frames", type=int, default=20_000, help="datagrams to send (bounded)")
    ap.add_argument("--max-s", type=float, default=60.0, help="stop the fuzz phase after this long")
    ap.add_argument("--rate-hz", type=float, default=4000.0, help="datagrams per second")
    add_stack_args(ap)
    ns = ap.parse_args(argv)
    if not 1 <= ns.frames <= 10_000_000 or not 0 < ns.max_s <= 3600:
        ap.error("--frames must be in 1..1e7 and --max-s in (0, 3600]")
    targets = ("onboard", "sim") if ns.target == "both" else (ns.target,)
    extra = onboard_extra(ns)
    rows = [run_fuzz(t, ns.frames, ns.max_s, ns.seed, ns.rate_hz, onboard_args=extra)
            for t in targets]
    cols = [
        "target",
        "frames",
        "frames_per_s",
        "crashes",
        "exceptions",
        "late_p99_quiet_us",
        "late_p99_fuzz_us",
        "cpu_quiet_pct",
        "cpu_fuzz_pct",
        "rx_queue_end_bytes",
        "backlog_drain_s",
        "excursion_quiet_m",
        "excursion_fuzz_m",
        "param_answered_onboard",
        "param_answered_sim",
        "armed_after",
    ]
    print(" | ".join(cols))
    for r in rows:
        cells = [f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols]
        print(" | ".join(cells))
    for r in rows:
        q, f = r["late_p99_quiet_us"], r["late_p99_fuzz_us"]
        print(
            f"{r['target']}: lateness p99 fuzzed/quiet = {f / q if q else math.nan:.2f}; "
            f"kinds {r['kinds']}"
        )
        if r["crashes"] or r["exceptions"]:
            print(r["logs_tail"])
    return 1 if any(r["crashes"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
