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


# The onboard rooms that decide (pure) and the edge modules that speak MAVLink or own sockets.
ONBOARD_PURE = ("state", "guidance", "modes", "failsafes", "mission_exec", "control_stack",
                "estimator", "params", "outer")
ONBOARD_EDGE = ("commands", "ground", "telemetry", "routing", "mission", "process")


def _runtime_modules(path: Path) -> set[str]:
    """As :func:`_modules`, without the imports under ``if TYPE_CHECKING:`` (types only)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and \
                node.test.id == "TYPE_CHECKING":
            node.body = []
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_onboard_rooms_import_no_io():
    for name in ONBOARD_PURE:
        f = ROOT / "onboard" / f"{name}.py"
        bad = {m.split(".")[0] for m in _runtime_modules(f)} & IO_MODULES
        assert not bad, f"onboard/{name}.py imports {bad}"
        # nor qball_common's link (pymavlink) or an edge module of onboard
        edge = {m for m in _runtime_modules(f) if m == "qball_common.link"
                or m.removeprefix("onboard.") in ONBOARD_EDGE}
        assert not edge, f"onboard/{name}.py imports {edge}"


def test_onboard_core_speaks_mavlink_only_through_its_edge_modules():
    core = _modules(ROOT / "onboard" / "core.py")
    assert not {m.split(".")[0] for m in core} & IO_MODULES
    assert "qball_common.link" not in core
    assert {"onboard.ground", "onboard.commands", "onboard.telemetry"} <= core
    users = {f.stem for f in (ROOT / "onboard").glob("*.py")
             if "qball_common.link" in _modules(f) or "pymavlink" in _imports(f)}
    assert users <= set(ONBOARD_EDGE), users - set(ONBOARD_EDGE)


def test_every_onboard_module_is_classified():
    names = {f.stem for f in (ROOT / "onboard").glob("*.py")} - {"__init__", "__main__", "core"}
    assert names == set(ONBOARD_PURE) | set(ONBOARD_EDGE)
