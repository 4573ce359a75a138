"""The emulator's truth stays off a stock ground link (issue 12): onboard with one project
link (``--gcs-link``: the recorder's, truth kept as ``/mavlink/1/25/...``) and one stock link
(``--stock-gcs-link``: what MAVSDK, MAVProxy or QGC use). Over the same seconds the project
link carries the emulator's HIL_STATE_QUATERNION / LOCAL_POSITION_NED / ATTITUDE and the stock
link none of them, only the autopilot's telemetry and the emulator's parameter replies."""

from __future__ import annotations

import collections
import time
from typing import Any

from test_gcs_stack import Stack, observer, pump_until

from qball_common.link import mavlink

TRUTH = {"HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE", "NAMED_VALUE_FLOAT",
         "HEARTBEAT"}


def test_truth_goes_to_the_project_link_only_and_sim_params_pass_on_both() -> None:
    st = Stack(("proj", "stock"), stock=("stock",))
    links: list[Any] = []
    try:
        st.start()
        proj, stock = observer(st, "proj"), observer(st, "stock")
        links += [proj, stock]
        seen: dict[str, collections.Counter[tuple[int, str]]] = {
            "proj": collections.Counter(), "stock": collections.Counter()}
        proj.add_listener(lambda m, _ns: seen["proj"].update([(m.get_srcComponent(),
                                                                m.get_type())]))
        stock.add_listener(lambda m, _ns: seen["stock"].update([(m.get_srcComponent(),
                                                                  m.get_type())]))
        proj.wait_heartbeat(10.0)
        stock.wait_heartbeat(10.0)
        # The autopilot's heartbeats come before the emulator listens (its imports take
        # longer): a request forwarded then is lost (stop 20's CI run). Ask once the emulator's
        # truth is on the project link, as a user would once the vehicle is up.
        pump_until(proj, lambda: seen["proj"][(25, "HIL_STATE_QUATERNION")] > 0, 10.0,
                   "the emulator's first truth frame on the project link")
        # a broadcast parameter list from the stock station reaches the emulator too
        stock.send(mavlink.MAVLink_param_request_list_message(1, 0))
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            proj.pump(0.02)
            stock.pump(0.02)
        for kind in ("HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE"):
            assert seen["proj"][(25, kind)] > 20, (kind, seen["proj"])  # 50 Hz of vehicle time
            assert seen["stock"][(25, kind)] == 0, kind
        assert not {k for c, k in seen["stock"] if c == 25} & TRUTH, seen["stock"]
        assert seen["stock"][(25, "PARAM_VALUE")] > 5, st.logs()  # the emulator's SIM_* ones
        for kind in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE", "HEARTBEAT"):
            assert seen["stock"][(1, kind)] > 0, kind  # the autopilot's own, unchanged
            assert seen["proj"][(1, kind)] > 0, kind
    finally:
        for c in links:
            c.link.close()
        st.close()
