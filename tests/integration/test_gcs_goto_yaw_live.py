"""``gcs goto N E ALT --yaw DEG`` against the real stack (sim-vehicle + onboard, lockstep,
loopback, free ports): the vehicle flies to the point *and* turns to the yaw, by its truth, its
estimate and its published yaw target; LOITER after the stream ends keeps that yaw."""

from __future__ import annotations

import math
import subprocess
import time
from typing import Any

import pytest
from test_gcs_stack import ENV, PY, Stack, gcs, observer, pump_until, relax_sim_timeout

from qball_common.ids import MODES, SIM_COMPID
from qball_common.link import mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

GOAL = (0.3, -0.2, 0.6)  # N, E, alt (m)
YAW_DEG = 30.0


def _yaw_err_deg(yaw_rad: float) -> float:
    return math.degrees(math.remainder(yaw_rad - math.radians(YAW_DEG), 2 * math.pi))


def test_gcs_goto_yaw_30_turns_the_vehicle_and_reaches_the_point() -> None:
    st = Stack(("cli", "obs"), speed=2.0)
    obs = None
    truth_yaw: list[tuple[float, float]] = []  # (vehicle s, rad) of the emulator's ATTITUDE

    def _listen(msg: Any, _rx_ns: int) -> None:
        if msg.get_type() == "ATTITUDE" and msg.get_srcComponent() == SIM_COMPID:
            truth_yaw.append((msg.time_boot_ms / 1000.0, float(msg.yaw)))

    try:
        st.start()
        obs = observer(st, "obs", heartbeat=True)  # keeps the ground-link failsafe quiet
        obs.add_listener(_listen)
        obs.wait_heartbeat(10.0)
        pump_until(obs, lambda: obs.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "estimate")
        relax_sim_timeout(obs)
        ep = st.endpoint("cli")
        assert gcs(ep, "arm").returncode == 0
        assert gcs(ep, "takeoff", str(GOAL[2])).returncode == 0
        pump_until(obs, lambda: (p := obs.position_ned()) and p[2] > GOAL[2] - 0.03, 30.0,
                   "climb")
        assert abs(math.degrees(obs.state.get(1, SIM_COMPID, "ATTITUDE").yaw)) < 1.0
        goto = subprocess.Popen(
            [PY, "-m", "groundstation", "--link", ep, "goto", *map(str, GOAL), "--yaw",
             str(YAW_DEG), "--tolerance", "0.05", "--hold", "2"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        try:
            end = time.monotonic() + 60.0
            while goto.poll() is None and time.monotonic() < end:
                obs.pump(0.05)
        finally:
            if goto.poll() is None:
                goto.kill()
            out, err = goto.communicate(timeout=10)
        assert goto.returncode == 0, (out, err)
        assert "goto: reached N 0.3 E -0.2 alt 0.6 m" in out
        obs.spin(0.3)  # the last telemetry of the hold
        att_truth = obs.state.get(1, SIM_COMPID, "ATTITUDE")
        att_est = obs.state.get(1, 1, "ATTITUDE")
        tgt = obs.state.get(1, 1, "POSITION_TARGET_LOCAL_NED")
        assert abs(_yaw_err_deg(att_truth.yaw)) < 1.0, math.degrees(att_truth.yaw)
        assert abs(_yaw_err_deg(att_est.yaw)) < 1.0, math.degrees(att_est.yaw)
        assert abs(math.degrees(tgt.yaw) - YAW_DEG) < 1e-3
        assert not tgt.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        pos = obs.position_ned()
        assert pos is not None and math.dist(pos, GOAL) < 0.05
        # it turned clockwise seen from above (NED yaw +), from about 0 to 30 deg
        yaws = [math.degrees(y) for _, y in truth_yaw]
        assert min(yaws) < 2.0 and 28.0 < yaws[-1] < 32.0 and max(yaws) < 35.0, (min(yaws),
                                                                                  max(yaws))
        # The stream ended: the set-point-loss failsafe holds (LOITER), at the same yaw.
        pump_until(obs, lambda: obs.heartbeat().custom_mode == MODES["LOITER"], 10.0, "LOITER")
        t_loiter = truth_yaw[-1][0]
        obs.spin(1.5)
        later = [y for t, y in truth_yaw if t >= t_loiter]
        assert later and max(abs(_yaw_err_deg(y)) for y in later) < 1.0
    finally:
        if obs is not None:
            obs.link.close()
        st.close()
