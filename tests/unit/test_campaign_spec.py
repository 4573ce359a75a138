"""Campaign specs: validation (every check, with an input that violates it), the seeded draws,
run ids, the dispersed scenario file and the CPU shares."""

from __future__ import annotations

import hashlib
import json
import os
import threading
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.campaign import tomlw
from groundstation.campaign.params import param_defaults
from groundstation.campaign.spec import (
    SpecError,
    load_spec,
    parse_spec,
    run_id,
    spec_dir,
)
from groundstation.campaign.worker import (
    claim_cpus,
    cpu_shares,
    scenario_source,
    write_dispersed_scenario,
)
from groundstation.scenario import list_scenarios, load_scenario

HERE = Path(__file__).resolve().parent
DATA = HERE.parent / "integration" / "campaign_data"
BASE = {"name": "t", "scenarios": ["square"], "controllers": ["mpc", "pid"], "seeds": 3}


def _spec(**kw: object):  # noqa: ANN202 - a CampaignSpec
    doc = {**BASE, **kw}
    return parse_spec({k: v for k, v in doc.items() if v is not None}, "t.toml", HERE)


# -- validation ------------------------------------------------------------------------------

def test_a_valid_spec() -> None:
    s = _spec(solvers=["auto", "daqp"], samples=2, sampling_seed=7, timeout_s=90,
              dispersions={"SIM_MASS_KG": {"scale_sd": 0.05},
                           "SIM_MOCAP_LAT_MS": {"dist": "uniform", "low": 5, "high": 20},
                           "SIM_KMOT_N": {"dist": "normal", "mean": 120, "sd": 6},
                           "MDL_PAYLOAD_KG": {"values": [0.25, 0.3]}})
    assert s.seeds == (1, 2, 3) and s.samples == 2 and s.sampling_seed == 7
    # PID solves no QP: it flies once per seed and sample, not once per solver
    assert s.arms() == ["mpc/auto", "mpc/daqp", "pid"]
    assert [d.kind for d in s.dispersions] == ["scale_sd", "uniform", "normal", "values"]
    assert len(s.runs()) == 1 * 3 * 2 * 3  # scenario x seeds x samples x arms
    assert {(r.controller, r.solver) for r in s.runs()} == {
        ("mpc", "auto"), ("mpc", "daqp"), ("pid", "auto")}
    assert _spec(controllers=["mpc-efficient", "lqr", "gs-pid"], solvers=["osqp", "daqp"]).arms(
        ) == ["mpc-efficient/osqp", "mpc-efficient/daqp", "lqr", "gs-pid"]
    assert _spec(dispersions={"FTC_EST_EN": {"values": [0, 1.0]}}).dispersions[
        0].values == (0.0, 1.0)  # whole numbers written as floats are whole
    assert _spec(seeds=[4, 9]).seeds == (4, 9)
    assert _spec(controllers="all").controllers == ("mpc", "mpc-efficient", "pid", "gs-pid", "lqr")
    assert len(_spec(scenarios="all").scenarios) == len(list_scenarios())


@pytest.mark.parametrize(
    ("change", "expect"),
    [
        ({"colour": "red"}, "unknown key"),
        ({"name": None}, "name:"),
        ({"name": "a/b"}, "name:"),
        ({"description": 3}, "description:"),
        ({"scenarios": []}, "scenarios:"),
        ({"scenarios": "square"}, "scenarios:"),
        ({"scenarios": ["nope"]}, "no scenario 'nope'"),
        ({"scenarios": ["square", "square"]}, "listed twice"),
        ({"controllers": None}, "controllers: missing"),
        ({"controllers": ["mpc", "mpcc"]}, "controllers: 'mpcc'"),
        ({"controllers": ["pid", "pid"]}, "controllers:.*twice"),
        ({"solvers": ["osqp", "fast"]}, "solvers: 'fast'"),
        ({"seeds": 0}, "seeds:"),
        ({"seeds": None}, "seeds:"),
        ({"seeds": True}, "seeds:"),
        ({"seeds": [1, -2]}, "seeds:"),
        ({"seeds": [1, 1]}, "seeds:.*repeats"),
        ({"seeds": []}, "seeds:"),
        ({"samples": 0}, "samples:"),
        ({"samples": 1.5}, "samples:"),
        ({"sampling_seed": -1}, "sampling_seed:"),
        ({"timeout_s": 0}, "timeout_s:"),
        ({"dispersions": [1]}, "dispersions: must be a table"),
        ({"dispersions": {"SIM_MAS_KG": {"scale_sd": 0.1}}},
         "SIM_MAS_KG.*did you mean SIM_MASS_KG"),
        ({"dispersions": {"sim_mass_kg": {"scale_sd": 0.1}}},
         "sim_mass_kg.*did you mean SIM_MASS_KG"),
        ({"dispersions": {"CTRL_TYPE": {"values": [0, 2]}}},
         "dispersions.CTRL_TYPE: set by the scenario runner.*controllers = "),
        ({"dispersions": {"SIM_HOLD": {"values": [0, 1]}}},
         "dispersions.SIM_HOLD: set by the scenario runner.*holds the emulator"),
        ({"dispersions": {"SIM_HOLD": {"values": [0]}}}, "dispersions.SIM_HOLD"),
        ({"dispersions": {"SIM_MASS_KG": 1.5}}, "SIM_MASS_KG: must be a table"),
        ({"dispersions": {"SIM_MASS_KG": {"values": []}}}, "values: must be a non-empty"),
        ({"dispersions": {"SIM_MASS_KG": {"values": [1.4, "x"]}}}, "values: must be"),
        ({"dispersions": {"SIM_MASS_KG": {"values": [1.4], "sd": 1}}}, "takes no other key"),
        ({"dispersions": {"SIM_MASS_KG": {"scale_sd": 0}}}, "scale_sd: must be"),
        ({"dispersions": {"SIM_MASS_KG": {"scale_sd": 1.5}}}, "scale_sd: must be"),
        ({"dispersions": {"SIM_MASS_KG": {"scale_sd": 0.1, "mean": 1}}}, "scale_sd takes no"),
        ({"dispersions": {"SIM_MASS_KG": {"mean": 1.4, "sd": 0.1}}}, "dist: must be"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "gauss", "mean": 1, "sd": 1}}}, "dist: must"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "normal", "mean": 1.4}}}, "missing \\['sd'\\]"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "normal", "mean": 1.4, "sd": 0.1, "low": 1}}},
         "unknown \\['low'\\]"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "normal", "mean": 1.4, "sd": 0}}},
         "sd: must be > 0"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "normal", "mean": float("nan"), "sd": 1}}},
         "mean: must be a finite"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "uniform", "low": 2, "high": 2}}},
         "low .* must be below high"),
        ({"dispersions": {"SIM_MASS_KG": {"dist": "uniform", "low": "a", "high": 2}}},
         "low: must be a finite"),
        # whole-number parameters (the programs refuse 0.28): values of whole numbers only
        ({"dispersions": {"FTC_EST_EN": {"dist": "uniform", "low": 0, "high": 1}}},
         "dispersions.FTC_EST_EN: FTC_EST_EN takes whole numbers only.*values = "),
        ({"dispersions": {"MPC_NP_XY": {"dist": "normal", "mean": 80, "sd": 5}}},
         "MPC_NP_XY takes whole numbers only"),
        ({"dispersions": {"SIM_FLT_MASK": {"scale_sd": 0.1}}}, "SIM_FLT_MASK takes whole"),
        ({"dispersions": {"FTC_EST_EN": {"values": [0, 0.5]}}},
         "FTC_EST_EN: values: FTC_EST_EN takes whole numbers only"),
        # a relative form around 0 would fly 0 on every run
        ({"dispersions": {"SIM_MOCAP_DROP": {"scale_sd": 0.1}}},
         "dispersions.SIM_MOCAP_DROP: scale_sd is relative to the value in 'square', which is 0"),
    ],
)
def test_each_check_names_the_key(change: dict, expect: str) -> None:
    doc = {**BASE, **change}
    doc = {k: v for k, v in doc.items() if v is not None}
    with pytest.raises(SpecError, match=expect) as err:
        parse_spec(doc, "bad.toml", HERE)
    assert str(err.value).startswith("bad.toml: ")
    assert "\n" not in str(err.value)  # one line


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="no such spec file.*smoke"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec(bad)


def test_scenario_paths_are_relative_to_the_spec() -> None:
    s = load_spec(DATA / "small.toml")
    assert s.scenarios == (str(DATA / "hover-short.toml"), str(DATA / "step-short.toml"))
    assert [r.scenario for r in s.runs()][::4] == ["hover-short", "step-short"]


def test_shipped_specs() -> None:
    thesis = load_spec("thesis")
    assert len(thesis.runs()) == len(list_scenarios()) * 5 * 20
    assert {d.name for d in thesis.dispersions} == {
        "SIM_MASS_KG", "SIM_KMOT_N", "SIM_WMOT_RAD_S", "SIM_MOCAP_LAT_MS"}
    smoke = load_spec(spec_dir() / "smoke.toml")
    assert len(smoke.runs()) == 8


# -- the draws -------------------------------------------------------------------------------

def test_defaults_come_from_the_programs() -> None:
    d = param_defaults()
    assert (d["SIM_MASS_KG"], d["SIM_KMOT_N"], d["SIM_WMOT_RAD_S"], d["SIM_MOCAP_LAT_MS"]) == (
        1.4, 120.0, 15.0, 10.0)
    assert d["MDL_MASS_KG"] == 1.4 and d["FTC_EFF"] == 1.0
    assert not {"CTRL_TYPE", "MPC_SOLVER", "SIM_HOLD", "SIM_HOLD_AT_S"} & set(d)


def _name_key(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big")


def test_draw_matches_an_independent_computation() -> None:
    s = _spec(sampling_seed=3, dispersions={"SIM_MASS_KG": {"scale_sd": 0.05},
                                            "SIM_MOCAP_LAT_MS": {"dist": "uniform", "low": 5,
                                                                 "high": 20}})
    for r in s.runs():
        g = np.random.default_rng([3, r.seed, r.sample, _name_key("SIM_MASS_KG")])
        mass = float(np.float32(1.4 * (1 + 0.05 * g.standard_normal())))
        g = np.random.default_rng([3, r.seed, r.sample, _name_key("SIM_MOCAP_LAT_MS")])
        lat = float(np.float32(g.uniform(5, 20)))
        assert r.params_dict == {"SIM_MASS_KG": mass, "SIM_MOCAP_LAT_MS": lat}


def test_draws_repeat_and_pair() -> None:
    disp = {"SIM_MASS_KG": {"scale_sd": 0.05}}
    a, b = _spec(dispersions=disp).runs(), _spec(dispersions=disp).runs()
    assert a == b  # the same spec gives the same runs
    by_seed: dict[int, set] = {}
    for r in a:
        by_seed.setdefault(r.seed, set()).add(r.params)
    assert all(len(v) == 1 for v in by_seed.values())  # every controller flies that vehicle
    assert len({next(iter(v)) for v in by_seed.values()}) == 3  # each seed another vehicle
    other = _spec(dispersions=disp, sampling_seed=1).runs()
    assert {r.params for r in other}.isdisjoint({r.params for r in a})
    more = _spec(dispersions={**disp, "SIM_KMOT_N": {"scale_sd": 0.05}}).runs()
    assert [r.params_dict["SIM_MASS_KG"] for r in more] == [
        r.params_dict["SIM_MASS_KG"] for r in a]  # adding one leaves the others' draws


def test_relative_draw_is_around_the_scenario_value() -> None:
    disp = {"SIM_MASS_KG": {"scale_sd": 0.05}}
    sq = _spec(dispersions=disp).runs()
    me = _spec(dispersions=disp, scenarios=["model-error"]).runs()
    assert load_scenario("model-error").sim_params["SIM_MASS_KG"] == 1.54
    for r1, r2 in zip(sq, me, strict=True):  # same standard draw, other base
        assert r2.params_dict["SIM_MASS_KG"] / 1.54 == pytest.approx(
            r1.params_dict["SIM_MASS_KG"] / 1.4, rel=1e-6)


def test_distributions_have_their_moments() -> None:
    s = _spec(seeds=4000, controllers=["pid"],
              dispersions={"SIM_KMOT_N": {"dist": "normal", "mean": 120, "sd": 6},
                           "SIM_MOCAP_LAT_MS": {"dist": "uniform", "low": 5, "high": 20},
                           "MDL_PAYLOAD_KG": {"values": [0.25, 0.3, 0.35]}})
    runs = s.runs()
    k = np.array([r.params_dict["SIM_KMOT_N"] for r in runs])
    lat = np.array([r.params_dict["SIM_MOCAP_LAT_MS"] for r in runs])
    pay = [r.params_dict["MDL_PAYLOAD_KG"] for r in runs]
    assert abs(k.mean() - 120) < 0.5 and abs(k.std() - 6) < 0.4  # 4000 draws: se 0.1 / 0.07
    assert lat.min() >= 5 and lat.max() <= 20 and abs(lat.mean() - 12.5) < 0.3
    assert set(pay) == {float(np.float32(v)) for v in (0.25, 0.3, 0.35)}
    assert all(v == float(np.float32(v)) for v in k)  # what PARAM_SET carries


def test_a_repeated_draw_is_flown_once() -> None:
    runs = _spec(samples=5, dispersions={"MDL_PAYLOAD_KG": {"values": [0.3]}}).runs()
    assert len(runs) == 3 * 2  # 5 samples of one value: one run per seed and controller


# -- run ids ---------------------------------------------------------------------------------

def test_run_id_golden() -> None:
    text = ('{"controller":"mpc","params":{"A":1.5,"B":2.0},"scenario":"square",'
            '"seed":3,"solver":"auto"}')
    assert run_id("square", "mpc", "auto", 3, {"B": 2.0, "A": 1.5}) == hashlib.sha256(
        text.encode()).hexdigest()[:16]
    base = run_id("square", "mpc", "auto", 3, {"A": 1.5})
    assert len({base, run_id("payload-drop", "mpc", "auto", 3, {"A": 1.5}),
                run_id("square", "pid", "auto", 3, {"A": 1.5}),
                run_id("square", "mpc", "daqp", 3, {"A": 1.5}),
                run_id("square", "mpc", "auto", 4, {"A": 1.5}),
                run_id("square", "mpc", "auto", 3, {"A": 1.50001}),
                run_id("square", "mpc", "auto", 3, {})}) == 7
    assert all(len(r.run_id) == 16 for r in _spec().runs())
    assert len({r.run_id for r in _spec().runs()}) == 6


# -- the dispersed scenario file -------------------------------------------------------------

@pytest.mark.parametrize("sc", [s.name for s in list_scenarios()])
def test_toml_writer_round_trips_every_scenario(sc: str) -> None:
    doc = tomllib.loads(scenario_source(sc).read_text())
    assert tomllib.loads(tomlw.dumps(doc)) == doc


def test_toml_writer_values() -> None:
    doc = {"a": 1, "b": -2.5, "c": "x \"q\" \u00e9\n", "d": [1, [2.0]], "e": True,
           "f": float("inf"), "t": {"k-1": {"x": 1}, "key with space": [{"y": 2}]},
           "arr": [{"p": 1}, {"p": 2}]}
    assert tomllib.loads(tomlw.dumps(doc)) == doc
    with pytest.raises(TypeError, match="cannot write"):
        tomlw.dumps({"a": object()})


def test_dispersed_scenario(tmp_path: Path) -> None:
    path = write_dispersed_scenario("model-error", {"SIM_MASS_KG": 1.6, "MDL_MASS_KG": 1.3,
                                                    "SIM_KMOT_N": 118.0}, tmp_path / "x.toml")
    orig, new = load_scenario("model-error"), load_scenario(str(path))
    assert new.sim_params == {**orig.sim_params, "SIM_MASS_KG": 1.6, "SIM_KMOT_N": 118.0}
    assert new.onboard_params == {**orig.onboard_params, "MDL_MASS_KG": 1.3}
    assert (new.name, new.mission, new.expect, new.hold_windows_s, new.duration_s) == (
        orig.name, orig.mission, orig.expect, orig.hold_windows_s, orig.duration_s)
    nameless = tmp_path / "nameless.toml"
    text = (DATA / "hover-short.toml").read_text().replace('name = "hover-short"\n', "")
    nameless.write_text(text)
    out = write_dispersed_scenario(str(nameless), {}, tmp_path / "other.toml")
    assert load_scenario(str(out)).name == "nameless"  # the name the runner gave the source


# -- CPU shares ------------------------------------------------------------------------------

def test_cpu_shares() -> None:
    assert cpu_shares([1, 0], 2) == [[0], [1]]
    assert cpu_shares(list(range(8)), 3) == [[0, 1, 2], [3, 4, 5], [6, 7]]
    assert cpu_shares([0, 1], 3) == []  # more flights than cores: no shares
    assert cpu_shares([0, 1, 2, 3], 1) == []


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs two cores")
def test_claim_cpus_gives_each_flight_its_own_share(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from groundstation.campaign import worker

    monkeypatch.setattr(worker, "LOCK_DIR", tmp_path)  # not the shares a campaign here holds
    cpus = sorted(os.sched_getaffinity(0))
    shares = cpu_shares(cpus, 2)
    with claim_cpus(1) as (alone, pin):
        assert alone is None and pin  # alone: the runner's own plan
    go, held, done = threading.Event(), threading.Event(), threading.Event()
    seen: list = []

    def other() -> None:  # a second worker's thread, started before the first claims
        go.wait(10)
        with claim_cpus(2) as claim:
            seen.append(claim)
            held.set()
            done.wait(10)

    t = threading.Thread(target=other)
    t.start()
    try:
        with claim_cpus(2) as (a, pin_a):
            assert pin_a and sorted(a or ()) in shares
            assert os.sched_getaffinity(0) == a  # this thread (and its children) held to it
            go.set()
            assert held.wait(10)
            b, pin_b = seen[0]
            assert pin_b and b is not None and not (a & b)  # the other share
    finally:
        go.set()
        done.set()
        t.join(10)
    with claim_cpus(len(cpus) + 1) as (c, pin_c):
        assert c is None and not pin_c  # oversubscribed: the kernel places them
    assert sorted(os.sched_getaffinity(0)) == cpus  # given back


def test_results_reader_skips_a_torn_line(tmp_path: Path) -> None:
    from groundstation.campaign.engine import read_results

    p = tmp_path / "results.jsonl"
    p.write_text(json.dumps({"run_id": "a", "status": "failed"}) + "\n"
                 + json.dumps({"run_id": "b", "status": "ok"}) + "\n"
                 + json.dumps({"run_id": "a", "status": "ok"}) + "\n" + '{"run_id": "c", "st')
    recs = read_results(p)
    assert [(r["run_id"], r["status"]) for r in recs] == [("a", "ok"), ("b", "ok")]


def test_campaign_list_names_the_shipped_specs() -> None:
    from typer.testing import CliRunner

    from groundstation.cli import app

    r = CliRunner().invoke(app, ["campaign", "list", "--json"])
    assert r.exit_code == 0, r.output
    rows = {x["name"]: x["runs"] for x in json.loads(r.output)}
    assert rows == {"smoke": 8, "thesis": len(list_scenarios()) * 5 * 20,
                    "false-alarms": 9 * 5 * 20}


def test_workers_that_profile_their_tasks_are_named() -> None:
    """engine._profiling asks every worker for Dask's profiler setting (client.run); a worker
    left at Dask's default (on) is named, one started with the README's setting is not."""
    import dask

    from groundstation.campaign.engine import PROFILE_KEY, _profiling

    class _Client:  # client.run: the function on each worker, by address
        def __init__(self, settings: dict[str, bool | None]) -> None:
            self.settings = settings

        def run(self, fn: Any) -> dict[str, Any]:
            out = {}
            for addr, on in self.settings.items():
                with dask.config.set({PROFILE_KEY: on} if on is not None else {}):
                    out[addr] = fn()
            return out

    got = _profiling(_Client({"tcp://b:2": True, "tcp://a:1": None, "tcp://c:3": False}))
    assert got == ["tcp://a:1", "tcp://b:2"]  # None: Dask's own default, which is on
    assert _profiling(_Client({"tcp://c:3": False})) == []


def test_a_folder_named_as_a_shipped_spec_does_not_hide_it(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """``gcs campaign run smoke --out smoke`` run again from the same folder: ``./smoke`` is the
    campaign's out folder, and ``smoke`` is still the shipped spec; a file of that name (no
    suffix) is read as the spec it is."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "smoke").mkdir()
    assert load_spec("smoke").name == load_spec(spec_dir() / "smoke.toml").name
    own = tmp_path / "mine"
    own.write_text((spec_dir() / "smoke.toml").read_text().replace('name = "smoke"',
                                                                   'name = "mine"'))
    assert load_spec("mine").name == "mine"


def test_resume_refuses_another_campaigns_runs(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """--resume into a folder whose results are not this spec's runs (another spec, or this one
    changed) is refused before anything starts, naming the campaign that flew them; the
    folder is left as it was. Runs of this spec's own plan resume (nothing to fly here)."""
    import groundstation.campaign.engine as engine
    from groundstation.campaign.engine import CampaignError, run_campaign

    def no_cluster(*a: Any, **kw: Any) -> Any:
        raise AssertionError("a cluster was started: the refusal came too late")

    monkeypatch.setattr(engine, "dask_client", no_cluster)
    spec = load_spec("smoke")
    out = tmp_path / "tiny"
    out.mkdir()
    (out / "results.jsonl").write_text(json.dumps({"run_id": "0123abcd", "status": "ok"}) + "\n")
    (out / "campaign.json").write_text(json.dumps({"name": "tiny", "source": "tiny.toml"}))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(CampaignError, match=r"holds 1 of 1 runs that are not in the plan of "
                                            r"'smoke' \(flown by campaign 'tiny' of tiny.toml\)"):
        run_campaign(spec, out, resume=True, say=lambda s: None)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    own = tmp_path / "own"
    own.mkdir()
    (own / "results.jsonl").write_text("".join(
        json.dumps({"run_id": r.run_id, "status": "ok"}) + "\n" for r in spec.runs()))
    outcome = run_campaign(spec, own, resume=True, say=lambda s: None)
    assert outcome.flown == 0 and outcome.skipped == len(spec.runs())
    # a campaign flown before the baselines flew once: its PID runs with a second solver
    two = _spec(solvers=["auto", "osqp"])
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    recs = [{"run_id": r.run_id, "status": "ok", "controller": r.controller,
             "solver": r.solver} for r in two.runs()]
    recs += [{"run_id": f"pid-osqp-{seed}", "status": "ok", "controller": "pid",
              "solver": "osqp"} for seed in two.seeds]
    (legacy / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    with pytest.raises(CampaignError, match=r"holds 3 runs of PID, GS-PID or LQR with a solver "
                                            r"other than 'auto'.*remove those lines"):
        run_campaign(two, legacy, resume=True, say=lambda s: None)


def test_an_out_that_is_a_file_is_one_clear_error(tmp_path: Path) -> None:
    from groundstation.campaign.engine import CampaignError, run_campaign

    f = tmp_path / "notadir"
    f.write_text("mine\n")
    for out in (f, f / "sub" / "dir"):  # the file itself, or a folder below it
        with pytest.raises(CampaignError, match="notadir exists and is not a folder"):
            run_campaign(load_spec("smoke"), out, say=lambda s: None)
    assert f.read_text() == "mine\n"


def test_an_interrupt_while_reporting_says_the_runs_are_kept(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """Ctrl-C or SIGTERM while the report is written: exit 130, and the line says every run is
    recorded and which command writes the report (not the flying phase's --resume)."""
    from typer.testing import CliRunner

    import groundstation.campaign.engine as engine
    import groundstation.campaign.report as report
    from groundstation.cli import app

    def flown(spec: Any, out_dir: Path, **kw: Any) -> Any:
        return engine.CampaignOutcome(8, 0, 8, {"ok": 8}, 1.0, 2, None)

    def interrupted(out_dir: Path, plots: bool = True) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(engine, "run_campaign", flown)
    monkeypatch.setattr(report, "write_report", interrupted)
    r = CliRunner().invoke(app, ["campaign", "run", "smoke", "--out", str(tmp_path / "c")])
    assert r.exit_code == 130, r.output
    assert "interrupted while writing the report" in r.output
    assert f"gcs campaign report {tmp_path / 'c'}" in r.output


@pytest.mark.parametrize(("flown", "workers", "says"), [
    (0, 0, "campaign smoke: flew nothing (8 already done); 8 of 8 recorded"),
    (8, 1, "campaign smoke: flew 8 runs in 1.0 s on 1 worker (0 already done)"),
    (8, 2, "campaign smoke: flew 8 runs in 1.0 s on 2 workers (0 already done)"),
])
def test_the_closing_line_says_what_was_flown(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              flown: int, workers: int, says: str) -> None:
    from typer.testing import CliRunner

    import groundstation.campaign.engine as engine
    import groundstation.campaign.report as report
    from groundstation.cli import app

    monkeypatch.setattr(engine, "run_campaign", lambda spec, out_dir, **kw: engine.CampaignOutcome(
        8, 8 - flown, flown, {"ok": flown}, 1.0, workers, None))
    monkeypatch.setattr(report, "write_report", lambda out_dir, plots=True: {"runs": {
        "recorded": 8, "planned": 8, "ok": 8, "invalid": 0, "failed": 0}})
    r = CliRunner().invoke(app, ["campaign", "run", "smoke", "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    assert says in r.output


# -- the engine's progress, on a fake cluster ------------------------------------------------

class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t


class _Future:
    def __init__(self, key: str, rec: dict[str, Any], clock: _Clock) -> None:
        self.key, self._rec, self._clock = key, rec, clock

    def result(self) -> dict[str, Any]:
        self._clock.t += 1.0  # each flight takes a second
        return self._rec

    def release(self) -> None:
        pass


class _AsCompleted:
    def __init__(self, futures: list[_Future]) -> None:
        self._todo = list(futures)

    def __iter__(self):  # noqa: ANN204 - an iterator of futures
        while self._todo:
            yield self._todo.pop(0)

    def add(self, fut: _Future) -> None:
        self._todo.append(fut)


class _Client:
    """What run_campaign uses of a distributed.Client: one worker, flights that end ok."""

    def __init__(self, clock: _Clock) -> None:
        self.clock = clock
        self.dashboard_link = None

    def scheduler_info(self) -> dict[str, Any]:
        return {"workers": {"tcp://127.0.0.1:1": {"nthreads": 1}}}

    def run(self, fn: Any) -> dict[str, Any]:
        return {}

    def register_plugin(self, plugin: Any) -> None:
        pass

    def submit(self, fn: Any, task: Any, **kw: Any) -> _Future:
        rec = {"run_id": task.run_id, "status": "ok", "reason": None, "wall_time_s": 1.0}
        return _Future(kw["key"], rec, self.clock)


def test_progress_counts_every_recorded_run_and_its_eta_starts_with_the_flights(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """On --resume the ok / invalid / failed counts cover the runs already recorded too (as
    [n/N] does), and the ETA is paced by the flights, not by the cluster's start-up."""
    import contextlib

    import distributed

    import groundstation.campaign.engine as engine

    clock = _Clock()

    @contextlib.contextmanager
    def slow_cluster(workers: Any, scheduler: Any, config: Any = None) -> Any:
        clock.t += 100.0  # a cluster that takes 100 s to start
        yield _Client(clock)

    monkeypatch.setattr(engine, "dask_client", slow_cluster)
    monkeypatch.setattr(distributed, "as_completed", _AsCompleted)
    monkeypatch.setattr(engine, "time", clock)
    spec = load_spec("smoke")
    runs = spec.runs()
    out = tmp_path / "c"
    out.mkdir()
    before = [{"run_id": runs[0].run_id, "status": "ok"},
              {"run_id": runs[1].run_id, "status": "failed", "reason": "x"}]
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in before))
    said: list[str] = []
    outcome = engine.run_campaign(spec, out, resume=True, say=said.append)
    lines = [s for s in said if s.startswith("[")]
    assert len(lines) == 6 and outcome.flown == 6 and outcome.counts == {"ok": 6}
    assert lines[0].startswith("[3/8] ok")
    assert "| ok 2 invalid 0 failed 1 |" in lines[0]  # the two recorded runs counted
    assert "| ok 7 invalid 0 failed 1 |" in lines[-1]
    assert "ETA 0:00:05" in lines[0]  # 1 s a flight, 5 to go (not 101 s a flight)
    assert "ETA 0:00:00" in lines[-1]


def test_a_timeout_in_the_campaign_is_not_called_the_clusters(monkeypatch: pytest.MonkeyPatch
                                                                ) -> None:
    """--scheduler: only a wait for workers that times out says "no worker joined"."""
    import distributed

    import groundstation.campaign.engine as engine

    class Client:
        joined = True

        def __init__(self, address: str, timeout: float) -> None:
            pass

        def wait_for_workers(self, n: int, timeout: float) -> None:
            if not Client.joined:
                raise TimeoutError("no workers")

        def close(self) -> None:
            pass

    monkeypatch.setattr(distributed, "Client", Client)
    with pytest.raises(TimeoutError, match="the campaign's own"):
        with engine.dask_client(None, "tcp://127.0.0.1:1"):
            raise TimeoutError("the campaign's own")
    Client.joined = False
    with pytest.raises(engine.CampaignError, match="no worker joined in 30 s"):
        with engine.dask_client(None, "tcp://127.0.0.1:1"):
            pass
