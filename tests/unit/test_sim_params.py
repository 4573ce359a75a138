"""VehicleParams loading/validation and the SIM_* parameter table."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from sim_vehicle.params import DEFAULT_PARAMS_PATH, VehicleParams
from sim_vehicle.sim_params import PARAMS, ParamError, get_param, set_param
from sim_vehicle.simulator import Simulator
from sim_vehicle.types import ActuatorCommand


def test_shipped_toml_has_table_3_1_with_unit_and_source() -> None:
    p = VehicleParams.load()
    assert (p.mass_kg, p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2) == (1.4, 0.03, 0.04, 0.03)
    assert (p.arm_m, p.yaw_coeff_c, p.k_motor_n, p.w_motor_rad_s) == (0.2, 1.0, 120.0, 15.0)
    assert (p.pwm_deadband, p.pwm_max, p.payload_kg) == (0.06, 0.1, 0.3)
    assert len(p.drag) == 6
    doc = tomllib.loads(DEFAULT_PARAMS_PATH.read_text())
    n = 0
    for section in doc.values():
        for key, entry in section.items():
            assert {"value", "unit", "source"} <= set(entry), key
            n += 1
    assert n >= 40


def test_user_file_overrides(tmp_path: Path) -> None:
    f = tmp_path / "heavy.toml"
    f.write_text("[body]\nmass_kg = { value = 1.54, unit = \"kg\", source = \"+10 %\" }\n"
                 "k1_n_s_m = 0.05\n")
    p = VehicleParams.load(f)
    assert p.mass_kg == 1.54 and p.drag[0] == 0.05 and p.iyy_kg_m2 == 0.04


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("mass_kg = -1.0", "mass_kg"),
        ("ixx_kg_m2 = 0.0", "ixx_kg_m2"),
        ("pwm_deadband = 0.2", "pwm_deadband"),
        ("mocap_drop_prob = 1.5", "mocap_drop_prob"),
        ("k3_n_s_m = -0.1", "drag"),
        ("substeps = 1.5", "substeps"),
        ("noise_enabled = 3", "noise_enabled"),
        ("mass_kg = \"heavy\"", "mass_kg"),
        ("warp_drive = 1", "warp_drive"),
        ("mass_kg = nan", "mass_kg"),
    ],
)
def test_bad_value_names_the_field(tmp_path: Path, text: str, field: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text + "\n")
    with pytest.raises(ValueError, match=field):
        VehicleParams.load(f)


def test_missing_and_broken_files() -> None:
    with pytest.raises(ValueError, match="not found"):
        VehicleParams.load("/nonexistent/params.toml")


def test_direct_construction_validates() -> None:
    with pytest.raises(ValueError, match="frame_dt_s"):
        VehicleParams(frame_dt_s=0.0)
    with pytest.raises(ValueError, match="drag"):
        VehicleParams(drag=(0.0, 0.0, 0.0))  # type: ignore[arg-type]


def test_sim_param_table_and_refusals() -> None:
    sim = Simulator(VehicleParams.load(noise_enabled=False, batt_enabled=False), seed=0)
    names = [p.name for p in PARAMS]
    for required in ("SIM_MOT1_EFF", "SIM_MOT4_EFF", "SIM_FLT_T_S", "SIM_FLT_EFF",
                     "SIM_FLT_MASK", "SIM_PAYLOAD_KG", "SIM_BATT_EN", "SIM_NOISE_EN",
                     "SIM_MASS_KG", "SIM_MOCAP_LAT_MS", "SIM_MOCAP_DROP"):
        assert required in names
    assert all(len(n) <= 16 for n in names)
    assert set_param(sim, "SIM_MOT1_EFF", 0.5) == 0.5
    assert sim.motor_effectiveness == (0.5, 1.0, 1.0, 1.0)
    for bad in (1.5, -0.1, math.nan, math.inf):
        with pytest.raises(ParamError, match="SIM_MOT1_EFF"):
            set_param(sim, "SIM_MOT1_EFF", bad)
    assert get_param(sim, "SIM_MOT1_EFF") == 0.5
    with pytest.raises(ParamError, match="integer"):
        set_param(sim, "SIM_FLT_MASK", 2.5)
    with pytest.raises(ParamError, match="unknown"):
        set_param(sim, "SIM_NOPE", 1.0)
    set_param(sim, "SIM_MASS_KG", 1.54)
    assert sim.mass_kg == pytest.approx(1.54 + 0.3)


def test_scheduled_fault_via_params() -> None:
    sim = Simulator(VehicleParams.load(noise_enabled=False, batt_enabled=False), seed=0)
    set_param(sim, "SIM_FLT_MASK", 2)
    set_param(sim, "SIM_FLT_EFF", 0.9)
    set_param(sim, "SIM_FLT_T_S", 0.05)
    assert get_param(sim, "SIM_FLT_T_S") == 0.05
    for _ in range(5):
        sim.step(ActuatorCommand.hover(0.07))
    assert sim.motor_effectiveness == (1.0, 1.0, 1.0, 1.0)
    sim.step(ActuatorCommand.hover(0.07))
    assert sim.motor_effectiveness == (1.0, 0.9, 1.0, 1.0)
    assert get_param(sim, "SIM_FLT_T_S") == -1.0  # applied: nothing pending


def test_sim_vehicle_imports_no_onboard_groundstation_or_io_in_math() -> None:
    import subprocess
    import sys

    code = ("import sys, sim_vehicle.simulator, sim_vehicle.sim_params; "
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('onboard', 'groundstation', 'pymavlink', 'socket', 'mcap', 'typer')]; "
            "print(','.join(bad))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""
