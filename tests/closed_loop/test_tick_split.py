"""The process sends the actuator message between ``tick_control`` and ``tick_finish`` (the
emulator steps while the telemetry is built): the split tick must fly exactly as ``tick``."""

from __future__ import annotations

from typing import Any

import numpy as np
from loop import Loop, duties

from onboard.core import Now, TickInputs
from qball_common.link import mavlink
from sim_vehicle.types import ActuatorCommand

_MAV = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def _split_run(lp: Loop, seconds: float, record: list[Any]) -> None:
    """Loop.run with the tick in its two parts."""
    for _ in range(int(round(seconds * 100))):
        f = lp.sim.sensors()
        mocap = [] if f.mocap is None else [
            (f.mocap.capture_t_s, np.array(f.mocap.pos_ned_m), np.array(f.mocap.quat))]
        inputs = TickInputs(gyro_rad_s=np.array(f.imu.gyro_frd_rad_s), mocap=mocap,
                            battery_v=f.battery.voltage_v, ground=lp.pending)
        lp.pending = []
        out = lp.ap.tick_control(Now(f.t_s, f.t_s), inputs)
        assert not any(m.get_type() == "LOCAL_POSITION_NED" for m in out.to_ground)
        duty = duties(out)  # what the process sends before finishing
        lp.ap.tick_finish(out)
        lp.ap.tick_finish(out)  # a second call adds nothing
        record.append((duty, [bytes(m.pack(_MAV)) for m in out.to_ground]))
        lp.sim.step(ActuatorCommand(duty, out.servo, out.armed))


def _whole_run(lp: Loop, seconds: float, record: list[Any]) -> None:
    for _ in range(int(round(seconds * 100))):
        n0 = len(lp.out_msgs)
        lp.run(0.01)
        record.append((tuple(float(d) for d in lp.log[-1][3]),
                       [bytes(m.pack(_MAV)) for m in lp.out_msgs[n0:]]))


def test_split_tick_flies_and_reports_exactly_as_the_whole_tick() -> None:
    a, b = Loop(seed=3), Loop(seed=3)
    ra: list[Any] = []
    rb: list[Any] = []
    for lp in (a, b):
        lp.arm_and_takeoff(0.8)
    _whole_run(a, 6.0, ra)
    _split_run(b, 6.0, rb)
    assert len(ra) == len(rb) == 600
    lpned = bytes((32, 0, 0))  # LOCAL_POSITION_NED's id on the wire: one per telemetry period
    assert sum(1 for _, msgs in rb for m in msgs if m[7:10] == lpned) > 100
    for (da, ma), (db, mb) in zip(ra, rb, strict=True):
        assert da == db
        # TICK_US/QP_US carry measured times and differ run to run: compare message ids only
        assert [m[7:10] for m in ma] == [m[7:10] for m in mb]
    pa, pb = a.sim.truth.pos_ned_m, b.sim.truth.pos_ned_m
    assert pa == pb and abs(pa[2] + 0.8) < 0.05
