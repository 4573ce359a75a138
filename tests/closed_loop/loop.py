"""In-process closed loop: the emulator's physics and the autopilot core, no sockets.

The same data path as the processes (sensor frame -> ``Autopilot.tick`` -> duties), with ground
commands built by pymavlink's codec, so the tick's logic is tested without a network.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from onboard.core import Autopilot, Battery, Now, TickInputs, TickOutputs
from onboard.params import ParamStore
from qball_common.ids import MODES
from qball_common.link import mavlink
from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand

_GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def ground(msg: Any, sysid: int = 255) -> Any:
    """A message as the autopilot receives it from the ground (with a header)."""
    _GCS.srcSystem = sysid
    return mavlink.MAVLink(None).parse_buffer(msg.pack(_GCS))[0]


def duties(out: TickOutputs) -> tuple[float, float, float, float]:
    """The four motor duties of a control tick's outputs, as the emulator takes them."""
    d = out.duty
    if d is None:
        raise ValueError("a housekeeping tick has no duties")
    return float(d[0]), float(d[1]), float(d[2]), float(d[3])


def command(cmd: int, *params: float) -> Any:
    p = list(params) + [0.0] * (7 - len(params))
    return ground(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))


class Loop:
    """Runs ``sim`` and ``ap`` frame by frame at 100 Hz (vehicle time = wall time here)."""

    def __init__(
        self,
        params: dict[str, float] | None = None,
        payload_kg: float = 0.0,
        seed: int = 1,
        vehicle: VehicleParams | None = None,
    ) -> None:
        vp = vehicle if vehicle is not None else VehicleParams.load()
        vp = vp.replace(payload_kg=payload_kg)
        self.sim = Simulator(vp, seed=seed)
        store = ParamStore({"MDL_PAYLOAD_KG": payload_kg, **(params or {})})
        self.ap = Autopilot(store, rate_hz=100.0)
        self.pending: list[Any] = []
        self.out_msgs: list[Any] = []
        self.acks: list[Any] = []
        self.log: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self.events: list[str] = []
        self.frame: Any = None  # the sensor frame of the last tick

    def send(self, msg: Any) -> None:
        self.pending.append(msg)

    def run(self, duration_s: float) -> None:
        n = int(round(duration_s * 100))
        for _ in range(n):
            frame = self.sim.sensors()
            self.frame = frame
            t = frame.t_s
            mocap = []
            if frame.mocap is not None:
                mocap.append(
                    (
                        frame.mocap.capture_t_s,
                        np.array(frame.mocap.pos_ned_m),
                        np.array(frame.mocap.quat),
                    )
                )
            b = frame.battery
            # As sim_vehicle.hil reports it: equal cells in mV, current, consumed, remaining.
            cell_mv = round(b.voltage_v / b.cells * 1000)
            inputs = TickInputs(
                gyro_rad_s=np.array(frame.imu.gyro_frd_rad_s),
                accel_m_s2=np.array(frame.imu.accel_frd_m_s2),
                mocap=mocap,
                battery=Battery(b.cells * cell_mv / 1000.0, b.current_a, b.consumed_mah,
                                round(b.soc * 100), (cell_mv,) * b.cells),
                ground=self.pending,
            )
            self.pending = []
            out = self.ap.tick(Now(t, t), inputs)
            for m in out.to_ground:
                self.out_msgs.append(m)
                if m.get_type() == "COMMAND_ACK":
                    self.acks.append(m)
                if m.get_type() == "STATUSTEXT":
                    text = m.text if isinstance(m.text, str) else m.text.decode()
                    if m.id and m.chunk_seq > 0:  # a chunk of a long text: join it
                        self.events[-1] += text
                    else:
                        self.events.append(text)
            duty = duties(out)
            self.sim.step(ActuatorCommand(duty, out.servo, out.armed))
            tr = self.sim.truth
            self.log.append((t, np.array(tr.pos_ned_m), np.array(tr.euler_rad), np.array(duty)))

    def arm_and_takeoff(self, alt_m: float = 0.8, settle_s: float = 0.5) -> None:
        self.run(settle_s)
        self.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        self.send(command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m))
        self.run(0.02)

    def set_mode(self, name: str) -> None:
        self.send(
            command(
                mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES[name]
            )
        )

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t = np.array([r[0] for r in self.log])
        return (
            t,
            np.array([r[1] for r in self.log]),
            np.array([r[2] for r in self.log]),
            np.array([r[3] for r in self.log]),
        )
