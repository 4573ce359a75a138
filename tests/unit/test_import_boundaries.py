"""Each package imports only what its README allows (checked on the source, not by running it)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IO_MODULES = {"pymavlink", "socket", "mcap", "typer", "select", "subprocess"}
# The one module of qball_common the control library may import: names and numbers, no I/O.
CONTROL_MAY_IMPORT = {"qball_common.constants"}


def _modules(path: Path) -> set[str]:
    """Every absolute module an ``import`` or ``from ... import`` of ``path`` names, in full."""
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _imports(path: Path) -> set[str]:
    return {m.split(".")[0] for m in _modules(path)}


def test_control_library_imports_no_io():
    files = sorted((ROOT / "onboard" / "control").glob("*.py"))
    assert len(files) >= 8
    for f in files:
        bad = _imports(f) & (IO_MODULES | {"sim_vehicle", "groundstation"})
        assert not bad, f"{f.name} imports {bad}"


def test_control_library_takes_only_the_constants_from_common():
    users = set()
    for f in sorted((ROOT / "onboard" / "control").glob("*.py")):
        common = {m for m in _modules(f) if m.split(".")[0] == "qball_common"}
        assert common <= CONTROL_MAY_IMPORT, f"{f.name} imports {common - CONTROL_MAY_IMPORT}"
        users |= {f.name} if common else set()
    assert {"config.py", "mixer.py", "models.py"} <= users  # the names, the PWM range, gravity


def test_the_constants_module_is_pure():
    for name in CONTROL_MAY_IMPORT | {"qball_common.ids"}:
        f = ROOT / (name.replace(".", "/") + ".py")
        assert _modules(f) <= {"__future__", "typing"}, f"{name} imports {_modules(f)}"


def test_onboard_never_imports_the_emulator_or_the_ground_station():
    for f in sorted((ROOT / "onboard").rglob("*.py")):
        bad = _imports(f) & {"sim_vehicle", "groundstation"}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_common_imports_none_of_the_programs():
    for f in sorted((ROOT / "qball_common").glob("*.py")):
        bad = _imports(f) & {"sim_vehicle", "onboard", "groundstation"}
        assert not bad, f"{f.name} imports {bad}"
