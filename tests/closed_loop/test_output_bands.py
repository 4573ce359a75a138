"""The altitude output bands of the constrained scenarios do what their files say (in process:
the emulator's physics and the autopilot core, no sockets; same mission, parameters and seed as
the scenario runner gives them).

- ``fault-collective-constrained``: the soft 1 cm band binds (its slack is active after the
  fault) and changes the flight (a smaller loss than the same flight without the band), but
  cannot keep the loss inside the band (the fault is not in the model).
- ``payload-drop-constrained``: in the thesis's setting (``MDL_MASS_EST`` 0) the hard 2 cm band
  is infeasible at the release, so the MPC flies its soft fallback there (status
  ``infeasible``), and the band is exceeded; with the model mass following the drop (the
  default) it is infeasible for a few steps and holds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from loop import Loop, command

from groundstation.scenario import CONTROLLERS, load_scenario
from onboard.mission import Item
from qball_common.link import mavlink
from sim_vehicle.sim_params import set_param


@dataclasses.dataclass
class Flight:
    t_s: np.ndarray
    alt_m: np.ndarray
    steps: list[tuple[float, str, float]]  # per altitude MPC step: (t, status, slack)


def fly(name: str, without: tuple[str, ...] = (), extra: dict[str, float] | None = None) -> Flight:
    """Fly scenario ``name`` with the MPC in process, leaving out the onboard params ``without``
    and adding ``extra``."""
    sc = load_scenario(name)
    params = {k: v for k, v in sc.onboard_params.items() if k not in without}
    params.update(extra or {})
    loop = Loop(params={"CTRL_TYPE": CONTROLLERS.index("mpc"), **params},
                payload_kg=sc.payload_kg, seed=1)
    for k, v in sc.sim_params.items():
        set_param(loop.sim, k, v)
    loop.ap.missions.items = [
        Item(i.seq, i.command, i.frame, i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z)
        for i in sc.mission
    ]
    steps: list[tuple[float, str, float]] = []
    tick = loop.ap.tick
    last: list[object] = [None]

    def recording_tick(now, inputs):
        out = tick(now, inputs)
        ctrl = loop.ap.stack.controllers.get("alt")  # built at take-off
        sol = getattr(ctrl, "last_solution", None)
        if sol is not None and sol is not last[0]:
            last[0] = sol
            slack = float(sol.du[-1]) if len(sol.du) > ctrl.config.nc else 0.0
            steps.append((loop.sim.t_s, sol.status, slack))
        return out

    loop.ap.tick = recording_tick  # type: ignore[method-assign]
    loop.run(0.02)
    loop.send(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    loop.run(0.02)
    loop.set_mode("AUTO")
    loop.run(sc.duration_s - 0.04)
    assert "mission complete" in loop.events
    t, pos, _, _ = loop.arrays()
    return Flight(t, -pos[:, 2], steps)


def _window(f: Flight, a: float, b: float) -> np.ndarray:
    return (f.t_s >= a) & (f.t_s <= b)


def test_fault_collective_soft_band_binds_and_changes_the_loss():
    sc = load_scenario("fault-collective-constrained")
    assert sc.onboard_params["MPC_ALT_YCON"] == 1  # soft
    band = sc.onboard_params["MPC_ALT_YBAND"]
    t_f, sp = 25.0, 0.8
    con = fly("fault-collective-constrained")
    free = fly("fault-collective-constrained", without=("MPC_ALT_YCON", "MPC_ALT_YBAND"))
    loss = {k: float((sp - f.alt_m[_window(f, t_f, t_f + 10)]).max()) for k, f in
            (("con", con), ("free", free))}
    # binds: the slack is used in the seconds after the fault (and the free flight has none)
    assert any(s > 1e-6 for t, _, s in con.steps if t_f <= t <= t_f + 3)
    assert all(s == 0.0 for _, _, s in free.steps)
    assert band < loss["free"]  # narrower than the loss without it
    assert loss["con"] < loss["free"] - 0.003  # a different flight: a smaller loss
    assert loss["con"] > band  # but the band does not hold (the fault is not in the model)


def test_payload_drop_hard_band_is_infeasible_at_the_release_and_falls_back_to_soft():
    """The thesis's setting (the model mass does not follow the drop, MDL_MASS_EST 0)."""
    sc = load_scenario("payload-drop-constrained")
    assert sc.onboard_params["MPC_ALT_YCON"] == 2  # hard
    band = sc.onboard_params["MPC_ALT_YBAND"]
    t_rel, sp = 30.0, 0.7
    thesis = {"MDL_MASS_EST": 0}
    con = fly("payload-drop-constrained", extra=thesis)
    free = fly("payload-drop-constrained", without=("MPC_ALT_YCON", "MPC_ALT_YBAND"), extra=thesis)
    after = [st for t, st, _ in con.steps if t_rel <= t <= t_rel + 3]
    assert after.count("infeasible") >= 5  # the release: hard QP infeasible, soft fallback
    assert all(st == "optimal" for _, st, _ in free.steps)
    peak = {k: float((f.alt_m[_window(f, t_rel, t_rel + 10)] - sp).max()) for k, f in
            (("con", con), ("free", free))}
    assert peak["con"] > band  # the hard band does not hold
    assert peak["con"] < peak["free"]  # its soft fallback still trims the jump


def test_payload_drop_hard_band_holds_when_the_model_mass_follows_the_drop():
    """The default (MDL_MASS_EST 1): the IMU finds the release on its first sample and the
    model mass follows; the hard 2 cm band is infeasible for a few steps only, and holds."""
    sc = load_scenario("payload-drop-constrained")
    band = sc.onboard_params["MPC_ALT_YBAND"]
    t_rel, sp = 30.0, 0.7
    con = fly("payload-drop-constrained")
    thesis = fly("payload-drop-constrained", extra={"MDL_MASS_EST": 0})
    n_inf = {k: sum(st == "infeasible" for _, st, _ in f.steps) for k, f in
             (("con", con), ("thesis", thesis))}
    assert 0 < n_inf["con"] < n_inf["thesis"] / 10
    peak = float((con.alt_m[_window(con, t_rel, t_rel + 10)] - sp).max())
    assert peak <= band
