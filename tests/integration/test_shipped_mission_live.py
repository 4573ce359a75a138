"""The example missions that ship: groundstation/missions/square.waypoints loads into the real
autopilot, and `gcs mission download` without a FILE prints it (QGC WPL 110) to stdout;
groundstation/missions/square.plan (QGC JSON, global frame) uploads with `gcs mission upload`
and the autopilot flies it through its origin, every corner reached in the truth."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from test_gcs_stack import Stack, gcs, observer, pump_until, relax_sim_timeout

import groundstation

SQUARE = Path(groundstation.__file__).parent / "missions" / "square.waypoints"
SQUARE_PLAN = SQUARE.with_suffix(".plan")


def _rows(text: str) -> list[list[float]]:
    return [[float(x) for x in line.split("\t")] for line in text.splitlines()[1:] if line]


def test_square_uploads_and_downloads_to_stdout() -> None:
    st = Stack(("cli", "obs"))
    obs = None
    try:
        st.start()
        obs = observer(st, "obs")
        obs.wait_heartbeat(10.0)
        pump_until(obs, lambda: obs.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "estimate")
        ep = st.endpoint("cli")
        r = gcs(ep, "mission", "upload", str(SQUARE))
        assert (r.returncode, r.stdout.strip()) == (0, "mission upload: 6 items ACCEPTED"), (
            r.stderr + st.logs())
        r = gcs(ep, "mission", "download")
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith("QGC WPL 110\n")
        want, got = _rows(SQUARE.read_text()), _rows(r.stdout)
        assert len(got) == 6
        for w, g in zip(want, got, strict=True):  # x/y ride as metres * 1e4 integers
            assert g[:4] == w[:4] and g[4:] == pytest.approx(w[4:], abs=1e-4)
    finally:
        if obs is not None:
            obs.link.close()
        st.close()


def test_square_plan_uploads_with_gcs_and_flies_through_the_origin() -> None:
    st = Stack(("cli", "obs"))
    obs = None
    try:
        st.start()
        obs = observer(st, "obs", heartbeat=True)
        obs.wait_heartbeat(10.0)
        pump_until(obs, lambda: obs.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "estimate")
        relax_sim_timeout(obs)
        r = gcs(st.endpoint("cli"), "mission", "upload", str(SQUARE_PLAN))
        assert (r.returncode, r.stdout.strip()) == (0, "mission upload: 6 items ACCEPTED"), (
            r.stderr + st.logs())
        reached: dict[int, tuple[float, float, float]] = {}

        def on_msg(msg: Any, _rx_ns: int) -> None:
            if msg.get_type() == "MISSION_ITEM_REACHED":
                truth = obs.state.get(1, 25, "LOCAL_POSITION_NED")
                reached.setdefault(msg.seq, (truth.x, truth.y, -truth.z))

        obs.add_listener(on_msg)
        obs.arm_when_ready(10.0)
        obs.set_mode("AUTO")
        pump_until(obs, lambda: 5 in reached, 60.0, "square.plan flown to its landing")
        assert sorted(reached) == [0, 1, 2, 3, 4, 5]
        corners = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
        for seq, (n, e) in enumerate(corners, start=1):
            tn, te, ta = reached[seq]  # reached = held its 5 s there (radius WP_RADIUS_M 5 cm)
            assert math.dist((tn, te, ta), (n, e, 0.8)) < 0.08, (seq, reached[seq])
        assert math.hypot(*reached[5][:2]) < 0.08 and reached[5][2] < 0.05  # landed at home
    finally:
        if obs is not None:
            obs.link.close()
        st.close()
