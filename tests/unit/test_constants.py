"""The names and numbers the programs share are defined once (qball_common.constants, ids).

The runner selects the controller and the solver by name through the autopilot's own table, so
the index it sends and the one the autopilot decodes agree by construction, whatever the order.
"""

import ast
from pathlib import Path

import pytest

from groundstation import scenario
from onboard import params as onboard_params
from onboard.control import config, qp
from onboard.params import ParamError, ParamStore
from qball_common import constants
from qball_common.constants import CONTROLLERS, ENUMS, SOLVERS, enum_index
from qball_common.ids import param_id
from sim_vehicle.params import VehicleParams

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("onboard", "groundstation", "sim_vehicle", "qball_common")


def test_every_side_holds_the_one_table():
    assert onboard_params.ENUMS is ENUMS
    assert scenario.CONTROLLERS is CONTROLLERS and scenario.SOLVERS is SOLVERS
    assert onboard_params.CONTROLLERS is CONTROLLERS and onboard_params.SOLVERS is SOLVERS
    assert CONTROLLERS == ("mpc", "mpc-efficient", "pid", "gs-pid", "lqr")
    assert SOLVERS == ("auto", "hildreth", "osqp", "daqp", "closed-form")
    assert qp.SOLVER_NAMES == ("hildreth", "osqp", "daqp", "closed-form")  # the real solvers


def _decoded(selection: dict[str, int]) -> tuple[str, str]:
    store = ParamStore()
    for name, value in selection.items():
        store.set(name, float(value))  # as PARAM_SET carries it: a float
    return store.enum("CTRL_TYPE"), store.enum("MPC_SOLVER")


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_runner_selects_what_the_autopilot_decodes(controller):
    for solver in SOLVERS:
        assert _decoded(scenario.selection_params(controller, solver)) == (controller, solver)


def test_a_reordered_table_still_flies_the_named_controller(monkeypatch):
    monkeypatch.setitem(ENUMS, "CTRL_TYPE", tuple(reversed(CONTROLLERS)))
    monkeypatch.setitem(ENUMS, "MPC_SOLVER", tuple(reversed(SOLVERS)))
    for controller in CONTROLLERS:
        sel = scenario.selection_params(controller, "osqp")
        assert sel["CTRL_TYPE"] == len(CONTROLLERS) - 1 - CONTROLLERS.index(controller)
        assert _decoded(sel) == (controller, "osqp")
    # a copy of the list that missed the reorder is refused, not flown
    with pytest.raises(ParamError, match="not an enumeration"):
        ParamStore().choice("CTRL_TYPE", CONTROLLERS)


def test_an_unknown_name_is_refused_by_name():
    with pytest.raises(ValueError, match="CTRL_TYPE: 'fuzzy' is not one of mpc, mpc-efficient"):
        enum_index("CTRL_TYPE", "fuzzy")
    with pytest.raises(ValueError, match="solver must be one of"):
        config.MpcConfig(solver="fuzzy")


def test_the_emulator_toml_agrees_with_the_shared_constants():
    p = VehicleParams.load()
    assert p.g_m_s2 == constants.G_M_S2 == 9.81
    assert p.k_motor_n == constants.K_MOTOR_N == 120.0  # Table 3.1
    assert p.pwm_deadband == constants.DUTY_DEADBAND == 0.06  # thesis 4.1.2
    assert p.pwm_max == constants.DUTY_MAX == 0.1
    assert constants.DUTY_DEADBAND < constants.DUTY_IDLE < constants.DUTY_MAX
    assert round(constants.DUTY_MAX * constants.US_PER_DUTY) == 2000  # full scale: 2000 us


@pytest.mark.parametrize(
    "raw, name",
    [(b"MPC_SOLVER\x00\x00\x00\x00\x00\x00", "MPC_SOLVER"), ("CTRL_TYPE\x00junk", "CTRL_TYPE"),
     (b"SIM_HOLD        ", "SIM_HOLD"), ("FS_BATT_V", "FS_BATT_V"), (b"\xffX\x00", "\ufffdX")],
)
def test_param_id_decodes_the_wire_field(raw, name):
    assert param_id(raw) == name


def _scan(pred) -> list[str]:
    hits = []
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            if f.name == "constants.py" and f.parent.name == "qball_common":
                continue
            for node in ast.walk(ast.parse(f.read_text())):
                if pred(node):
                    hits.append(f"{f.relative_to(ROOT)}:{node.lineno}")  # type: ignore[attr-defined]
    return hits


def test_gravity_and_the_pwm_numbers_are_written_once():
    once = {9.81, 0.0605, 20000.0}  # gravity, armed idle, us per duty

    def is_copy(node: ast.AST) -> bool:
        return (isinstance(node, ast.Constant) and type(node.value) in (int, float)
                and node.value in once)

    assert _scan(is_copy) == []


def test_the_name_lists_are_written_once():
    def is_copy(node: ast.AST) -> bool:
        if not isinstance(node, ast.Tuple | ast.List | ast.Set):
            return False
        words = [e.value for e in node.elts if isinstance(e, ast.Constant)]
        names = set(CONTROLLERS) | set(SOLVERS)  # a dispatch on one or two is no copy
        return len(words) >= 3 and all(w in names for w in words)

    assert _scan(is_copy) == []
