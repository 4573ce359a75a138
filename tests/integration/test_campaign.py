"""``gcs campaign`` end to end: real lockstep flights of the real processes on Dask.

The small campaign (2 short scenarios x 2 controllers x 2 seeds, the plant's mass dispersed)
flies on a LocalCluster of 2 workers, then again through ``--scheduler`` against a
``dask scheduler`` + two ``dask worker`` started here on free loopback ports; the two must
agree run id by run id (determinism). The first's processes are forked from each worker's
launcher; in the second, one worker forks and one spawns (``QBALL_CAMPAIGN_FORK=0``).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest

from groundstation.campaign.spec import load_spec
from groundstation.campaign.worker import FORK_ENV
from qball_common.link import free_port

# its module-scoped flights are flown once: all of its tests on one xdist worker (loadgroup)
pytestmark = pytest.mark.xdist_group("test_campaign")

DATA = Path(__file__).resolve().parent / "campaign_data"
SMALL = DATA / "small.toml"
BIN = Path(sys.executable).parent
# Two flights of one run id fly the same samples, but their metrics are not always equal: these
# keys are the machine's speed, and (as bench/compare_trees.py explains) the recording can end a
# frame later (sim_time_s + 0.05 s) or miss a datagram the recorder dropped under load, which
# moves the metrics whose window runs to the end (RMS, max tilt) in the 3rd or 4th digit.
TIMING = {"wall_time_s", "speed_x_realtime", "tick_us_p99", "messages_recorded", "mcap_path",
          "qp_solve_us_p50", "qp_solve_us_p99"}
# The flights are compared sample for sample (assert_same_flight); their float metrics within:
# 2 %, or an absolute step by unit for values near zero (a hover's max tilt of 5 mrad moved by a
# lost sample): the mocap's noise for lengths and angles (1 mm, 1 mrad), one frame for times.
NEAR_REL = 0.02
NEAR_ABS = {"_s": 0.051, "_m": 1e-3, "_rad": 1e-3, "_pct": 0.1, "_n": 1e-2}


def _gcs(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "groundstation", "campaign", *args],
                          capture_output=True, text=True, timeout=timeout)


def _records(out: Path) -> dict[str, dict[str, Any]]:
    lines = (out / "results.jsonl").read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    by_id = {r["run_id"]: r for r in recs}
    assert len(by_id) == len(recs), "a run id written twice"
    return by_id


@pytest.fixture(scope="module")
def local_run(
        tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = tmp_path_factory.mktemp("campaign") / "small"
    r = _gcs("run", str(SMALL), "--out", str(out), "--workers", "2", "--keep-logs")
    return out, r


def test_small_campaign_on_a_local_cluster(local_run: tuple[Path, Any]) -> None:
    out, r = local_run
    assert r.returncode == 0, r.stderr[-3000:]
    assert "profile their tasks" not in r.stderr  # the LocalCluster's workers do not
    planned = load_spec(SMALL).runs()
    recs = _records(out)
    assert set(recs) == {p.run_id for p in planned}  # every run, once
    for p in planned:
        rec = recs[p.run_id]
        assert (rec["scenario"], rec["controller"], rec["solver"], rec["seed"]) == (
            p.scenario, p.controller, p.solver, p.seed)
        assert rec["params"] == p.params_dict
        assert rec["status"] == "ok", rec["reason"]
        assert rec["metrics"]["valid"] is True and rec["attempts"] == 1
        assert rec["wall_time_s"] > 0 and rec["worker"]
        # a flight process and its two children (forked: no imports; a short hover flies in
        # about 0.6 CPU s), counted
        assert 0.1 < rec["cpu_s"] < 10 * rec["wall_time_s"]
        assert (out / rec["mcap"]).is_file() and rec["mcap"].startswith(f"runs/{p.run_id}/")
        # forked from each worker's launcher, the flight process and its two children
        assert rec["launch"] == {"flight": "forked", "sim-vehicle": "forked",
                                 "onboard": "forked"}, rec["launch"]
    workers = {rec["worker"] for rec in recs.values()}
    assert len(workers) == 2  # both workers flew
    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == {"planned": 8, "recorded": 8, "missing": 0, "ok": 8, "invalid": 0,
                         "failed": 0}
    assert sorted((g["scenario"], g["arm"], g["ok"]) for g in s["groups"]) == [
        ("hover-short", "mpc", 2), ("hover-short", "pid", 2),
        ("step-short", "mpc", 2), ("step-short", "pid", 2)]
    pairs = [p for p in s["paired"] if p["metric"] == "rms_tracking_error_m"]
    assert [(p["scenario"], p["a"], p["b"], p["n"]) for p in pairs] == [
        ("hover-short", "mpc", "pid", 2), ("step-short", "mpc", "pid", 2)]
    for p in pairs:  # the mean of the two differences, from the records themselves
        d = [recs_metric(recs, p["scenario"], "mpc", seed) - recs_metric(recs, p["scenario"],
                                                                          "pid", seed)
             for seed in (1, 2)]
        assert p["mean"] == pytest.approx(sum(d) / 2)
    assert {f"plots/box-{sc}.png" for sc in ("hover-short", "step-short")} <= set(s["plots"])
    assert "plots/scatter-step-short-SIM_MASS_KG.png" in s["plots"]
    assert all((out / p).stat().st_size > 5000 for p in s["plots"])
    assert "ETA" in r.stderr and "[8/8]" in r.stderr
    assert (out / "summary.md").read_text().count("| hover-short | mpc minus pid |") >= 5


def recs_metric(recs: dict[str, dict[str, Any]], sc: str, ctl: str, seed: int) -> float:
    (rec,) = [r for r in recs.values()
              if (r["scenario"], r["controller"], r["seed"]) == (sc, ctl, seed)]
    return float(rec["metrics"]["rms_tracking_error_m"])


def test_resume_flies_nothing_and_a_rerun_is_refused(local_run: tuple[Path, Any]) -> None:
    out, first = local_run
    assert first.returncode == 0
    before = (out / "results.jsonl").read_bytes()
    r = _gcs("run", str(SMALL), "--out", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    assert "8 already in" in r.stderr and "0 to fly" in r.stderr
    assert "engine:" not in r.stderr  # no cluster was even started
    assert (out / "results.jsonl").read_bytes() == before
    again = _gcs("run", str(SMALL), "--out", str(out))
    assert again.returncode == 1
    assert "results.jsonl exists: --resume" in again.stderr
    rep = _gcs("report", str(out), "--no-plots")
    assert rep.returncode == 0 and "8 of 8 runs: 8 ok" in rep.stdout


def test_resume_after_a_lost_line_flies_only_that_run(local_run: tuple[Path, Any],
                                                      tmp_path: Path) -> None:
    out, first = local_run
    assert first.returncode == 0
    lines = (out / "results.jsonl").read_text().splitlines()
    part = tmp_path / "part"
    part.mkdir()
    (part / "results.jsonl").write_text("\n".join(lines[:7]) + "\n" + lines[7][:40])  # torn
    lost = json.loads(lines[7])["run_id"]
    r = _gcs("run", str(SMALL), "--out", str(part), "--resume", "--workers", "1", "--no-plots")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "7 already in" in r.stderr and "1 to fly" in r.stderr
    recs = _records_last(part)
    assert len(recs) == 8 and recs[lost]["status"] == "ok"


def _records_last(out: Path) -> dict[str, dict[str, Any]]:
    by_id: dict[str, dict[str, Any]] = {}
    for line in (out / "results.jsonl").read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        by_id[rec["run_id"]] = rec
    return by_id




@pytest.fixture()
def dask_cluster(tmp_path: Path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A ``dask scheduler`` and two ``dask worker``s (a process of 1 thread each) on loopback:
    (the address, the workers)."""
    port = free_port(socket.SOCK_STREAM)
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        with open(tmp_path / "scheduler.log", "wb") as log:
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                 "--no-dashboard"], stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True))
        # started as the README says, one a process: the flights of "spawned" are spawned,
        # those of "forked" forked from its launcher (and local_run's all forked): the
        # determinism test below compares the launches sample for sample
        for name, fork in (("spawned", "0"), ("forked", "1")):
            with open(tmp_path / f"worker-{name}.log", "wb") as log:
                procs.append(subprocess.Popen(
                    [str(BIN / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
                     "--name", name, "--host", "127.0.0.1", "--no-dashboard"], stdout=log,
                    stderr=subprocess.STDOUT, start_new_session=True,
                    env={**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
                         FORK_ENV: fork}))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:  # wait until both workers have joined
            try:
                with Client(address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):  # the workers first, then the scheduler
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


def _series(mcap: Path) -> dict[str, tuple[Any, Any]]:
    from groundstation.metrics import load_flight

    f = load_flight(mcap)
    return {"truth position": (f.truth_t_s, f.truth_ned_m),
            "truth roll/pitch": (f.att_t_s, np.c_[f.roll_rad, f.pitch_rad]),
            "duties": (f.pwm_t_s, f.pwm_duty)}


def assert_same_flight(a: Path, b: Path) -> None:
    """The two recordings hold the same samples wherever both have one (keyed by vehicle
    time), and nearly all samples are common to both."""
    sa, sb = _series(a), _series(b)
    for name, (ta, va) in sa.items():
        tb, vb = sb[name]
        ka, kb = np.round(ta * 1e4).astype(np.int64), np.round(tb * 1e4).astype(np.int64)
        common, ia, ib = np.intersect1d(ka, kb, return_indices=True)
        assert len(common) >= 0.98 * max(len(ka), len(kb)), (name, len(ka), len(kb))
        assert np.array_equal(va[ia], vb[ib]), f"{name} differs between {a} and {b}"


def test_same_campaign_through_a_scheduler_and_deterministic(
        local_run: tuple[Path, Any], dask_cluster: tuple[str, list[Any]],
        tmp_path: Path) -> None:
    address, workers = dask_cluster
    out, first = local_run
    assert first.returncode == 0
    other = tmp_path / "via-scheduler"
    r = _gcs("run", str(SMALL), "--out", str(other), "--scheduler", address, "--no-plots",
             "--keep-logs")
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"on {address}" in r.stderr
    assert "profile their tasks" not in r.stderr
    a, b = _records(out), _records(other)
    assert set(a) == set(b)
    assert all(rec["status"] == "ok" for rec in b.values())
    assert len({rec["worker"] for rec in b.values()}) == 2
    for rec in b.values():
        how = "spawned" if rec["worker"].startswith("spawned@") else "forked"
        assert rec["launch"] == {"flight": how, "sim-vehicle": how, "onboard": how}, rec
    # the campaign's end closed the forked worker's launcher; the cluster lives on
    left = [c for w in workers for c in psutil.Process(w.pid).children(recursive=True)
            if c.name() == "qball-launcher"]
    assert not left and all(w.poll() is None for w in workers)
    for rid in a:
        # the flight itself: sample for sample where both recordings hold one
        assert_same_flight(out / a[rid]["mcap"], other / b[rid]["mcap"])
        ma, mb = a[rid]["metrics"], b[rid]["metrics"]
        assert set(ma) == set(mb)
        for k in ma:
            if k in TIMING:
                continue
            if isinstance(ma[k], float) and not isinstance(ma[k], bool):
                # from a recording that may miss a datagram or end a frame later: near
                tol = next((v for u, v in NEAR_ABS.items() if k.endswith(u)), 1e-12)
                assert mb[k] == pytest.approx(ma[k], rel=NEAR_REL, abs=tol), (rid, k, ma[k], mb[k])
            else:
                assert ma[k] == mb[k], (rid, k, ma[k], mb[k])  # flags, reasons, counts


def test_a_refused_parameter_fails_that_run_and_the_campaign_finishes(tmp_path: Path) -> None:
    out = tmp_path / "refused"
    r = _gcs("run", str(DATA / "refused.toml"), "--out", str(out), "--workers", "2",
             "--no-plots")
    assert r.returncode == 0, r.stderr[-3000:]
    recs = _records(out)
    assert len(recs) == 2
    by_mass = {rec["params"]["MDL_MASS_KG"]: rec for rec in recs.values()}
    bad, good = by_mass[25.0], by_mass[float(np.float32(1.4))]
    assert bad["status"] == "failed" and bad["attempts"] == 2  # tried once more
    assert "MDL_MASS_KG" in bad["reason"] and "25" in bad["reason"]
    assert "MDL_MASS_KG" in bad["retry_reason"]
    assert good["status"] == "ok" and good["attempts"] == 1
    # no --keep-logs: no MCAP written anywhere; the metrics from the rows kept in memory
    assert good["metrics"]["mcap_path"] is None and good["metrics"]["messages_recorded"] > 1000
    assert not list(out.glob("**/*.mcap"))
    s = json.loads((out / "summary.json").read_text())
    assert (s["runs"]["ok"], s["runs"]["failed"]) == (1, 1)
    (reason,) = s["reasons"]
    assert reason["status"] == "failed" and reason["count"] == 1
    assert reason["reason"] == "configuration failed"
    assert "retry hover-short pid seed 2" in r.stderr


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ('name = "x"\nscenarios = ["square"]\ncontrollers = ["mpc"]\nseeds = 0\n', "seeds:"),
        ('name = "x"\nscenarios = ["square"]\ncontrollers = ["mpc"]\nseeds = 1\n'
         '[dispersions]\nSIM_MAS = { scale_sd = 0.1 }\n', "dispersions.SIM_MAS"),
        ('name = "x"\nscenarios = ["square"\n', "not valid TOML"),
    ],
)
def test_a_malformed_spec_is_one_line_and_exit_2(tmp_path: Path, text: str, expect: str) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    r = _gcs("run", str(spec), "--out", str(tmp_path / "out"), timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs campaign run: error: ")
    assert expect in lines[0]
    assert not (tmp_path / "out").exists()  # nothing started


def test_report_of_a_directory_without_results(tmp_path: Path) -> None:
    r = _gcs("report", str(tmp_path), timeout=60)
    assert r.returncode == 1 and "results.jsonl: no such file" in r.stderr


def test_a_bad_scheduler_address_or_both_engines_is_exit_2(tmp_path: Path) -> None:
    for extra, expect in ((["--scheduler", "127.0.0.1:8786"], "expected tcp://HOST:PORT"),
                          (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"],
                           "--workers is for the LocalCluster")):
        r = _gcs("run", str(SMALL), "--out", str(tmp_path / "out"), *extra, timeout=60)
        assert r.returncode == 2 and expect in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "out").exists()


def test_the_local_cluster_runs_with_the_campaigns_dask_settings() -> None:
    """Every server of the LocalCluster a campaign starts (workers, nannies, scheduler) runs its
    housekeeping at engine.LOCAL_CLUSTER_CONFIG's periods, not at Dask's own defaults, and the
    workers do not profile their tasks; this process's configuration is left as it was."""
    import dask
    import distributed
    import yaml
    from dask.utils import parse_timedelta

    from groundstation.campaign.engine import LOCAL_CLUSTER_CONFIG, dask_client

    shipped = yaml.safe_load((Path(distributed.__file__).parent / "distributed.yaml").read_text())

    def default(key: str) -> Any:
        node = shipped
        for part in key.split("."):
            node = node[part]
        return node

    assert all(default(k) != v for k, v in LOCAL_CLUSTER_CONFIG.items()), "Dask's own value"
    ms = {k: 1000.0 * parse_timedelta(v) for k, v in LOCAL_CLUSTER_CONFIG.items()
          if isinstance(v, str)}
    want = {"tick": ms["distributed.admin.tick.interval"],
            "ticks": ms["distributed.admin.tick.cycle"],
            "monitor": ms["distributed.admin.system-monitor.interval"]}
    memory = ms["distributed.worker.memory.monitor-interval"]
    before = {k: dask.config.get(k) for k in LOCAL_CLUSTER_CONFIG}

    def periods(dask_worker: Any = None, dask_scheduler: Any = None) -> dict[str, float]:
        server = dask_worker if dask_worker is not None else dask_scheduler
        return {k: float(pc.callback_time) for k, pc in server.periodic_callbacks.items()}

    with dask_client(2, None) as client:
        workers = client.run(periods)
        nannies = client.run(periods, nanny=True)
        scheduler = client.run_on_scheduler(periods)
    assert len(workers) == len(nannies) == 2
    for got in (*workers.values(), *nannies.values(), scheduler):
        assert {k: got.get(k) for k in want} == want
    for got in (*workers.values(), *nannies.values()):
        assert got["memory_monitor"] == memory
    for got in workers.values():
        assert not any("profile" in k for k in got)  # no task profiler
    assert {k: dask.config.get(k) for k in LOCAL_CLUSTER_CONFIG} == before
