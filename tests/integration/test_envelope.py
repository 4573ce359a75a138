"""The flight envelope, Fig. 3.4-3.6 (thesis section 3.1.3), end to end: real sim-vehicle and
onboard processes in lockstep fly ``envelope`` (constrained MPC) and ``envelope-unconstrained``
(the same MPC with its input bounds lifted), squares of 1, 2 and 3 m; everything below is read
from the MCAP's truth (``groundstation.metrics.load_flight``).

- hover before the first step: max truth tilt < 1 deg (a tuning that is stable in hover, not a
  limit cycle capped under 15 deg);
- constrained: per-axis |roll|, |pitch| <= 15 deg over the whole flight (Fig. 3.6);
- unconstrained: above 15 deg, first at or after the start of the 2 m square, never during the
  1 m square (Fig. 3.4: 15 deg is crossed by steps of 2 m and more);
- both fly the whole mission: every corner reached (truth within the waypoint radius) in order,
  the mission completes, and the flight ends held at the origin.

The windows come from the scenario files themselves (the take-off settle is the first
``hold_windows_s`` window's start, each square starts at the ``delay_until`` before its first
corner), so the test follows the files.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from groundstation.metrics import FlightArrays, load_flight
from groundstation.scenario import RunOptions, run_scenario, scenario_dir

# its module-scoped flights are flown once: all of its tests on one xdist worker (loadgroup)
pytestmark = pytest.mark.xdist_group("test_envelope")

LIMIT_DEG = 15.0
_flights: dict[str, tuple[dict, FlightArrays]] = {}


def _doc(scenario: str) -> dict:
    with open(Path(scenario_dir()) / f"{scenario}.toml", "rb") as f:
        return tomllib.load(f)


def _squares(doc: dict) -> dict[float, float]:
    """Side (m) -> vehicle time (s) at which the square's first leg starts."""
    starts: dict[float, float] = {}
    delay = None
    for item in doc["mission"]:
        if item["cmd"] == "delay_until":
            delay = float(item["t_s"])
        elif item["cmd"] == "waypoint":
            side = max(abs(item["n"]), abs(item["e"]))
            if side > 0 and side not in starts:
                assert delay is not None
                starts[side] = delay
    return starts


def _fly(tmp_path_factory, scenario: str) -> tuple[dict, FlightArrays]:
    if scenario not in _flights:
        out = tmp_path_factory.mktemp(scenario)
        r = run_scenario(scenario, RunOptions(controller="mpc", out_dir=out, report=False))
        _flights[scenario] = (r, load_flight(r["mcap_path"]))
    return _flights[scenario]


def _axis_deg(fa: FlightArrays) -> np.ndarray:
    return np.degrees(np.maximum(np.abs(fa.roll_rad), np.abs(fa.pitch_rad)))


@pytest.mark.parametrize("scenario", ["envelope", "envelope-unconstrained"])
def test_hover_before_the_first_step_is_still(tmp_path_factory, scenario):
    doc = _doc(scenario)
    settle = float(doc["hold_windows_s"][0][0])
    first_step = min(_squares(doc).values())
    assert settle < first_step
    _, fa = _fly(tmp_path_factory, scenario)
    m = (fa.att_t_s >= settle) & (fa.att_t_s < first_step)
    assert m.sum() > 100  # truth ATTITUDE over the whole window
    tilt = np.degrees(np.arccos(np.cos(fa.roll_rad[m]) * np.cos(fa.pitch_rad[m])))
    assert tilt.max() < 1.0


def test_constrained_mpc_never_exceeds_15_deg(tmp_path_factory):
    r, fa = _fly(tmp_path_factory, "envelope")
    assert r["completed"]
    assert fa.att_t_s[-1] >= r["sim_time_s"] - 0.5  # the whole flight is in the file
    ax = _axis_deg(fa)
    assert ax.max() <= LIMIT_DEG
    # and the 3 m square really asks for it: the bound is reached, not avoided by a soft flight
    start = _squares(_doc("envelope"))[3.0]
    assert ax[fa.att_t_s >= start].max() > 12.0


def test_unconstrained_mpc_exceeds_15_deg_only_from_the_2_m_square_on(tmp_path_factory):
    r, fa = _fly(tmp_path_factory, "envelope-unconstrained")
    assert r["completed"]
    starts = _squares(_doc("envelope-unconstrained"))
    assert sorted(starts) == [1.0, 2.0, 3.0]
    ax = _axis_deg(fa)
    t = fa.att_t_s
    over = t[ax > LIMIT_DEG]
    assert over.size > 0
    assert over[0] >= starts[2.0]
    one_m = (t >= starts[1.0]) & (t < starts[2.0])
    assert ax[one_m].max() < LIMIT_DEG
    assert ax[one_m].max() > 5.0  # the 1 m square does tilt: it is below 15 deg, not idle
    assert ax[(t >= starts[2.0]) & (t < starts[3.0])].max() > LIMIT_DEG
    assert ax[t >= starts[3.0]].max() > ax[(t >= starts[2.0]) & (t < starts[3.0])].max()


@pytest.mark.parametrize("scenario", ["envelope", "envelope-unconstrained"])
def test_every_corner_is_reached_and_the_flight_ends_held_at_the_origin(tmp_path_factory,
                                                                        scenario):
    doc = _doc(scenario)
    expect = doc["expect"]
    _, fa = _fly(tmp_path_factory, scenario)
    t, p = fa.truth_t_s, fa.truth_ned_m
    pos = np.column_stack([p[:, 0], p[:, 1], -p[:, 2]])  # north, east, altitude
    i = 0
    for corner in expect["visit"]:
        d = np.linalg.norm(pos[i:] - np.asarray(corner, dtype=float), axis=1)
        hit = np.flatnonzero(d < expect["visit_radius_m"])
        assert hit.size, f"{scenario}: corner {corner} not reached after t={t[i]:.1f} s"
        i += int(hit[0]) + 1
    end = expect["end"]
    assert math.dist(pos[-1], (end["n"], end["e"], end["alt_m"])) <= end["tol_m"]
    done = [ev[0] for ev in fa.events if ev[2] == "mission complete"]
    assert done and done[0] < t[-1]
    tk = expect["takeoff"]
    near = (t <= tk["by_s"]) & (np.abs(pos[:, 2] - tk["alt_m"]) <= tk["tol_m"])
    assert near.any()
