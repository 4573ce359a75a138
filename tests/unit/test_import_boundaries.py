"""Each package imports only what its README allows (checked on the source, not by running it)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IO_MODULES = {"pymavlink", "socket", "mcap", "typer", "select", "subprocess"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_control_library_imports_no_io():
    files = sorted((ROOT / "onboard" / "control").glob("*.py"))
    assert len(files) >= 8
    for f in files:
        bad = _imports(f) & (IO_MODULES | {"qball_common", "sim_vehicle", "groundstation"})
        assert not bad, f"{f.name} imports {bad}"


def test_onboard_never_imports_the_emulator_or_the_ground_station():
    for f in sorted((ROOT / "onboard").rglob("*.py")):
        bad = _imports(f) & {"sim_vehicle", "groundstation"}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_common_imports_none_of_the_programs():
    for f in sorted((ROOT / "qball_common").glob("*.py")):
        bad = _imports(f) & {"sim_vehicle", "onboard", "groundstation"}
        assert not bad, f"{f.name} imports {bad}"
