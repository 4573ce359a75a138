"""sim_vehicle: the emulated Qball-X4 (physics, motors, sensors, payload, battery, faults) and
its MAVLink HIL process. Must not import ``onboard`` or ``groundstation``."""

from sim_vehicle.params import VehicleParams
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand, SensorFrame, SimEvent, Truth

__all__ = ["ActuatorCommand", "SensorFrame", "SimEvent", "Simulator", "Truth", "VehicleParams"]
