"""Ground-station protocols under message loss: completion time and traffic, side by side.

Drives the client's state machines (groundstation.client) against a simulated vehicle on a
simulated clock (no sockets, seeded loss, 5 ms one-way latency, 10 ms tick), for parameter
lists and mission downloads/uploads at 0, 10 and 30 % loss each way. Prints, per case, the
median completion time (s of simulated time), messages sent by the ground, and the ratios
against the loss-free run. Retries/timeouts are the CLI defaults (0.75 s per attempt, 3
retries, 0.3 s parameter gap).

    .venv/bin/python bench/gcs_protocols.py [--runs 20]
"""

from __future__ import annotations

import argparse
import heapq
import math
import statistics
from typing import Any

import numpy as np

from groundstation.client import (
    MissionDownloadTransaction,
    MissionUploadTransaction,
    ParamListTransaction,
    Transaction,
    item_to_msg,
)
from groundstation.missions import MissionItem
from qball_common.link import mavlink

LATENCY_S = 0.005
TICK_S = 0.01
N_PARAMS = 150
N_ITEMS = 40


class SimVehicle:
    """Answers the ground's messages; drops each message either way with probability p."""

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        self.p, self.rng = p, rng
        self.names = [f"PARAM_{i:03d}" for i in range(N_PARAMS)]
        items = [MissionItem(i, 1, 16, param1=1.0, x=0.1 * i, y=-0.1 * i, z=-0.8)
                 for i in range(N_ITEMS)]
        self.mission = [item_to_msg(it, 255, 190) for it in items]
        self.codec_up = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.codec_dn = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx_up = mavlink.MAVLink(None)
        self.rx_dn = mavlink.MAVLink(None)
        self.upload: list[Any] | None = None
        self.pending: tuple[int, float] | None = None  # upload request seq, re-request time

    def lost(self) -> bool:
        return bool(self.rng.random() < self.p)

    def wire_down(self, msg: Any) -> Any:
        return self.rx_dn.parse_buffer(msg.pack(self.codec_dn))[0]

    def _pv(self, i: int) -> Any:
        return mavlink.MAVLink_param_value_message(self.names[i].encode(), float(i),
                                                   mavlink.MAV_PARAM_TYPE_REAL32, N_PARAMS, i)

    def handle(self, msg: Any, now: float) -> list[Any]:
        msg = self.rx_up.parse_buffer(msg.pack(self.codec_up))[0]
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [self._pv(i) for i in range(N_PARAMS)]
        if kind == "PARAM_REQUEST_READ":
            return [self._pv(msg.param_index)]
        if kind == "MISSION_REQUEST_LIST":
            return [mavlink.MAVLink_mission_count_message(255, 190, len(self.mission), 0)]
        if kind == "MISSION_REQUEST_INT":
            return [self.mission[msg.seq]]
        if kind == "MISSION_COUNT":
            self.upload = [None] * msg.count
            return self._request(0, now)
        if kind == "MISSION_ITEM_INT" and self.upload is not None and self.pending is None:
            if msg.seq == len(self.upload) - 1:  # a repeated last item: our ACK was lost
                return [mavlink.MAVLink_mission_ack_message(255, 190, 0, 0)]
            return []
        if kind == "MISSION_ITEM_INT" and self.upload is not None and self.pending:
            if msg.seq != self.pending[0]:
                return []
            self.upload[msg.seq] = msg
            if msg.seq + 1 < len(self.upload):
                return self._request(msg.seq + 1, now)
            self.pending = None
            return [mavlink.MAVLink_mission_ack_message(255, 190, 0, 0)]
        return []

    def _request(self, seq: int, now: float) -> list[Any]:
        self.pending = (seq, now + 0.5)  # the vehicle re-requests after 0.5 s
        return [mavlink.MAVLink_mission_request_int_message(255, 190, seq, 0)]

    def tick(self, now: float) -> list[Any]:
        if self.pending is not None and now >= self.pending[1]:
            return self._request(self.pending[0], now)
        return []


def run(make: Any, p: float, seed: int) -> tuple[float, int, bool]:
    rng = np.random.default_rng(seed)
    veh = SimVehicle(p, rng)
    txn: Transaction = make()
    queue: list[tuple[float, int, str, Any]] = []  # (arrival time, order, to, msg)
    order = 0

    def post(msgs: list[Any], now: float, to: str) -> None:
        nonlocal order
        for m in msgs:
            if not veh.lost():
                order += 1
                heapq.heappush(queue, (now + LATENCY_S, order, to, m))

    now = 0.0
    post(txn.start(now), now, "veh")
    while not txn.done and now < 120.0:
        now += TICK_S
        while queue and queue[0][0] <= now:
            t, _o, to, m = heapq.heappop(queue)
            if to == "veh":
                post(veh.handle(m, t), t, "gcs")
            else:
                post(txn.on_message(veh.wire_down(m), t), t, "veh")
        post(veh.tick(now), now, "gcs")
        post(txn.on_tick(now), now, "veh")
    return now, txn.sent, txn.error is None and txn.done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args()
    tmo, tries = 0.75, 3
    items = [MissionItem(i, 1, 16, x=0.1 * i, z=-0.8) for i in range(N_ITEMS)]
    cases = {
        f"param list ({N_PARAMS})": lambda: ParamListTransaction(
            1, 1, gap_s=0.3, timeout_s=tmo, retries=tries),
        f"mission download ({N_ITEMS})": lambda: MissionDownloadTransaction(
            1, 1, timeout_s=tmo, retries=tries),
        f"mission upload ({N_ITEMS})": lambda: MissionUploadTransaction(
            1, 1, items, timeout_s=tmo, retries=tries),
    }
    print(f"{'protocol':<24} {'loss':>5} {'ok':>6} {'time_s':>8} {'sent':>6} "
          f"{'time x':>7} {'sent x':>7}")
    for name, make in cases.items():
        base_t = base_s = math.nan  # the loss-free run's, set by its first row
        for p in (0.0, 0.1, 0.3):
            res = [run(make, p, seed) for seed in range(args.runs)]
            ok = sum(r[2] for r in res)
            t = statistics.median(r[0] for r in res)
            s = statistics.median(r[1] for r in res)
            if p == 0.0:
                base_t, base_s = t, s
            print(f"{name:<24} {p:>5.0%} {ok:>3}/{args.runs:<2} {t:>8.2f} {s:>6.0f} "
                  f"{t / base_t:>7.1f} {s / base_s:>7.1f}")


if __name__ == "__main__":
    main()
