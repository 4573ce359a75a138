"""The autopilot's rooms wired as the core wires them, without the core: for the room tests."""

from __future__ import annotations

import numpy as np

from onboard.control_stack import ControlStack
from onboard.estimator import Estimator
from onboard.guidance import Guidance
from onboard.mission import Item
from onboard.mission_exec import MissionExec
from onboard.modes import Modes
from onboard.params import ParamStore
from onboard.state import Events, FlightState, Result


class Source:
    """A mission protocol that holds ``items`` and does nothing else."""

    def __init__(self, items: list[Item] | None = None) -> None:
        self.items: list[Item] = items or []
        self.version = 0  # no upload ever completes here


class Actions:
    """The mission's actions, recorded; ``modes`` (when set) carries them out."""

    def __init__(self) -> None:
        self.calls: list[tuple[object, ...]] = []
        self.modes: Modes | None = None

    def start_flight(self) -> None:
        self.calls.append(("start_flight",))
        if self.modes is not None:
            self.modes.start_flight()

    def gripper(self, grab: bool) -> None:
        self.calls.append(("gripper", grab))

    def set_mode(self, mode: int, why: str, keep_target: bool = False) -> Result:
        self.calls.append(("set_mode", mode, why, keep_target))
        return self.modes.set_mode(mode, why, keep_target) if self.modes else Result.ACCEPTED


class Rooms:
    """State, parameters and the pure rooms; the estimate is placed with :meth:`at`."""

    def __init__(self, items: list[Item] | None = None,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 params: dict[str, float] | None = None) -> None:
        self.params = ParamStore(params or {})
        self.state = FlightState()
        self.events = Events()
        self.counters = {"refused_setpoints": 0}
        self.estimator = Estimator(0.01)
        self.source = Source(items)
        self.actions = Actions()
        self.stack = ControlStack(self.state, self.params, self.estimator, self.events, 100.0)
        self.guidance = Guidance(self.state, self.params, self.estimator, self.events,
                                 self.counters)
        self.mission = MissionExec(self.state, self.params, self.events, self.source,
                                   self.actions)
        self.modes = Modes(self.state, self.params, self.events, self.estimator, self.guidance,
                           self.stack, self.mission)
        self.actions.modes = self.modes
        # the estimator starts at its first mocap fix: the vehicle stands at ``start``
        n, e, alt = start
        self.estimator.predict(0.0, np.zeros(3))
        self.estimator.correct_mocap(0.0, [n, e, -alt], [1.0, 0.0, 0.0, 0.0])

    def later(self, t_s: float) -> None:
        """Vehicle time ``t_s`` without a new fix (the mocap ages)."""
        self.estimator.predict(t_s, np.zeros(3))
        self.state.vehicle_s = t_s

    def texts(self) -> list[str]:
        out = [t for _, t in self.events.pending]
        self.events.pending.clear()
        return out
