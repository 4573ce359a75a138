"""The autopilot's parameter table and its validation."""

import ast
import math
import re
from pathlib import Path

import pytest

import onboard
from onboard.params import SPECS, ParamError, ParamStore


def test_every_name_fits_mavlink_param_id_and_defaults_are_in_bounds():
    names = [s.name for s in SPECS]
    assert len(names) == len(set(names))
    assert all(len(n) <= 16 for n in names)
    store = ParamStore()
    assert len(store) == len(SPECS)
    for i, s in enumerate(SPECS):
        assert store.by_index(i) == (s.name, float(s.default))
        assert store.index_of(s.name) == i


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e9])
def test_bad_values_are_refused_and_change_nothing(value):
    store = ParamStore()
    before = store["MPC_RW_XY"]
    with pytest.raises(ParamError, match="MPC_RW_XY"):
        store.set("MPC_RW_XY", value)
    assert store["MPC_RW_XY"] == before
    assert store.version == 0


def test_integer_params_refuse_fractions_and_unknown_names():
    store = ParamStore()
    with pytest.raises(ParamError, match="integer"):
        store.set("MPC_NP_XY", 10.5)
    with pytest.raises(ParamError, match="no parameter"):
        store.set("NOPE", 1.0)
    assert store.set("MPC_NP_XY", 30.0) is True
    assert store.set("MPC_NP_XY", 30.0) is False
    assert store.get_int("MPC_NP_XY") == 30


def test_toml_loads_enums_by_name(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[params]\nCTRL_TYPE = "lqr"\nMPC_SOLVER = "osqp"\nMDL_MASS_KG = 1.54\n')
    store = ParamStore.from_toml(p)
    assert store.enum("CTRL_TYPE") == "lqr"
    assert store.enum("MPC_SOLVER") == "osqp"
    assert store["MDL_MASS_KG"] == pytest.approx(1.54)
    p.write_text('CTRL_TYPE = "fuzzy"\n')
    with pytest.raises(ParamError, match="fuzzy"):
        ParamStore.from_toml(p)
    p.write_text("# a README given by mistake\nThis is not TOML.\n")
    with pytest.raises(ParamError, match=f"^{re.escape(str(p))}: not a TOML parameter file"):
        ParamStore.from_toml(p)


def _code_strings(root: Path) -> set[str]:
    """String literals of the onboard code outside the parameter table (docstrings left out)."""
    found: set[str] = set()
    for path in root.rglob("*.py"):
        if path.name == "params.py" and path.parent == root:
            continue
        tree = ast.parse(path.read_text(), str(path))
        docstrings = {
            id(n.value)
            for n in ast.walk(tree)
            if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
        }
        found |= {
            n.value
            for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings
        }
    return found


def test_every_served_parameter_is_read_by_the_autopilot_code():
    """No stub parameters: each name in the table appears as a literal in the code that uses
    it (FTC_EST_EN was once served with nothing behind it)."""
    strings = _code_strings(Path(onboard.__file__).parent)
    unread = [s.name for s in SPECS if s.name not in strings]
    assert unread == []
    with pytest.raises(ParamError, match="no parameter 'FTC_NOTHING'"):
        ParamStore().set("FTC_NOTHING", 1.0)
