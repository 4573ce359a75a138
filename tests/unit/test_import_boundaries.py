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
ONBOARD_PURE = ("state", "guidance", "modes", "failsafes", "mission_exec", "control_stack", "fence",
                "estimator", "params", "outer", "health", "globalframe")
ONBOARD_EDGE = ("commands", "ground", "telemetry", "routing", "mission", "process", "options",
                "console")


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


# --- ground station, common and emulator seams (issue 11) ------------------------------------
# pymavlink and mcap private state is reached only through the one adapter per library.
ADAPTERS = {"qball_common/mavlink_internals.py", "groundstation/mcap_internals.py"}
# a parsed message's private state, pymavlink's char-field raw bytes, our wire-values attribute,
# mcap's RecordBuilder buffer
_PRIVATE_ATTRS = {"_msgbuf", "_payload", "_crc", "_header", "_qb_wire", "_buffer"}


def _private_uses(path: Path) -> list[str]:
    """Private attributes of other objects (not ``self``) and name-mangled names ``path`` uses."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and not (
                isinstance(node.value, ast.Name) and node.value.id == "self"):
            a = node.attr
            if a in _PRIVATE_ATTRS or a.startswith("_Writer__") or (
                    a.startswith("_") and a.endswith("_raw") and a != "_forward_raw"):
                found.append(f"{path.name}:{node.lineno} .{a}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                node.value.startswith("_Writer__") or node.value in _PRIVATE_ATTRS):
            found.append(f"{path.name}:{node.lineno} {node.value!r}")
        elif isinstance(node, ast.JoinedStr):  # f"_{field}_raw": pymavlink's char bytes
            parts = [v.value for v in node.values if isinstance(v, ast.Constant)]
            if parts and str(parts[0]).startswith("_") and str(parts[-1]).endswith("_raw"):
                found.append(f"{path.name}:{node.lineno} f-string _..._raw")
    return found


def _package_files(*packages: str) -> list[Path]:
    return sorted(f for p in packages for f in (ROOT / p).rglob("*.py"))


def test_library_private_state_only_in_the_adapters():
    files = _package_files("groundstation", "qball_common", "sim_vehicle", "onboard")
    assert {str(f.relative_to(ROOT)) for f in files} >= ADAPTERS
    for f in files:
        if str(f.relative_to(ROOT)) not in ADAPTERS:
            assert not _private_uses(f), _private_uses(f)
    # the check sees what it is for: the adapters do use such state
    assert all(_private_uses(ROOT / a) for a in ADAPTERS)


def test_one_frame_codec_computes_the_crc():
    users = {str(f.relative_to(ROOT)) for f in _package_files(
        "groundstation", "qball_common", "sim_vehicle") if "fastcrc" in _imports(f)}
    assert users == {"qball_common/mavraw.py"}


def test_common_needs_no_recorder_and_no_cli():
    for f in sorted((ROOT / "qball_common").glob("*.py")):
        bad = _imports(f) & {"mcap", "typer"}
        assert not bad, f"{f.name} imports {bad}"
    for name in ("mavraw", "mavlink_internals", "mission_items"):
        f = ROOT / "qball_common" / f"{name}.py"
        bad = _imports(f) & {"socket", "select", "subprocess"}
        assert not bad, f"{f.name} imports {bad}"


def test_ground_protocols_and_data_need_no_socket_recorder_or_cli():
    pure = ("protocol", "command_protocol", "param_protocol", "mission_protocol", "missions",
            "flight", "fast_json", "scenario_config")
    for name in pure:
        f = ROOT / "groundstation" / f"{name}.py"
        bad = _imports(f) & {"socket", "select", "subprocess", "mcap", "typer"}
        assert not bad, f"{f.name} imports {bad}"
    assert _imports(ROOT / "groundstation" / "flight.py") <= {"__future__", "dataclasses",
                                                              "typing", "numpy"}


def test_only_the_command_line_modules_import_typer():
    users = {f.name for f in sorted((ROOT / "groundstation").glob("*.py"))
             if "typer" in _imports(f)}
    assert users == {"cli.py", "cli_base.py", "cli_fault.py", "cli_key.py", "cli_logs.py",
                     "cli_mission.py", "cli_param.py", "cli_vehicle.py", "scenario_cli.py"}


def test_the_parameter_table_is_pure_and_the_ground_describes_from_it():
    """One table (issue 15): the autopilot and the emulator serve it, the ground station reads
    the units and descriptions from qball_common, never from the programs it talks to."""
    table = _modules(ROOT / "qball_common" / "param_table.py")
    assert table <= {"__future__", "dataclasses", "math", "qball_common.constants",
                     "qball_common.ids"}, table
    assert "qball_common.param_table" in _modules(ROOT / "onboard" / "params.py")
    assert "qball_common.param_table" in _modules(ROOT / "sim_vehicle" / "sim_params.py")
    cli = _modules(ROOT / "groundstation" / "cli_param.py")
    assert "qball_common.param_table" in cli
    for f in sorted((ROOT / "groundstation").glob("*.py")):  # the campaign's defaults aside
        bad = _imports(f) & {"onboard", "sim_vehicle"}
        assert not bad, f"groundstation/{f.name} imports {bad}"


def test_the_emulator_needs_no_recorder_cli_or_ground_station():
    for f in _package_files("sim_vehicle"):
        bad = _imports(f) & {"mcap", "typer", "groundstation"}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"
