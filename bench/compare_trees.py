"""Fly the same scenario x controller runs with two source trees and compare their metrics.

    python bench/compare_trees.py --base REV [--head REV|PATH] [--all] [--controllers mpc,pid]
                                  [--scenarios square,...] [--out DIR] [--reuse]

A tree is a git revision (exported with ``git archive`` into a temporary directory, so no
worktree is registered) or a directory. Each run is ``python -m groundstation scenario run``
with that tree as the working directory and first on ``PYTHONPATH``, so the runner and the two
children it starts (``sim-vehicle``, ``onboard``) all run that tree's code; the script checks
where each package is imported from before flying. The default head is this checkout's working
tree. Runs: every scenario with mpc and pid (``--all``: every controller).

The metrics JSON of each pair must be equal apart from the timing keys (``TIMING_KEYS``);
floats are compared exactly. Two flights of one tree do not always give equal JSON: the
recording ends a frame earlier or later (``sim_time_s`` +-0.05 s, so every metric whose window
runs to the end moves), and ``fault-single``'s fault notice is sent on the runner's clock, so
it lands at a vehicle time that varies. Where the JSON differs the script compares the two
recordings sample by sample (truth position and attitude, the duties, keyed by vehicle time)
from the lift-off (before it the runner configures on its own clock, and the recorder's first
duty samples come and go) up to 0.1 s before the first input that is not the vehicle's: the
end of the shorter recording, or the autopilot's first PARAM_VALUE after lift-off (the
notice). Equal there is "same flight";
anything else is a difference. Prints a table and exits 1 on a difference. ``--out DIR`` keeps
every metrics JSON and MCAP (``DIR/<tree>/<scenario>-<controller>.*``); with ``--reuse`` a
revision's results already there are read instead of flown again (a commit's code cannot
change; a directory tree is always flown).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TIMING_KEYS = frozenset({
    "wall_time_s", "speed_x_realtime", "tick_us_p99", "messages_recorded", "mcap_path",
})
TIMING_PREFIXES = ("qp_solve_us_",)
DEFAULT_CONTROLLERS = ("mpc", "pid")
PACKAGES = ("groundstation", "onboard", "sim_vehicle", "qball_common")
SERIES = {  # topic -> (vehicle time field, its unit in s, compared fields)
    "/mavlink/1/25/LOCAL_POSITION_NED": ("time_boot_ms", 1e-3, ("x", "y", "z", "vx", "vy", "vz")),
    "/mavlink/1/25/ATTITUDE": ("time_boot_ms", 1e-3, ("roll", "pitch", "yaw")),
    "/mavlink/1/1/SERVO_OUTPUT_RAW": ("time_usec", 1e-6, tuple(f"servo{i}_raw" for i in "12345")),
}
PARAM_VALUE = "/mavlink/1/1/PARAM_VALUE"
MARGIN_S = 0.1  # samples compared up to this much before that input (recording order slack)


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


class Tree:
    """One source tree to fly: a directory, exported from a revision when ``rev`` is set."""

    def __init__(self, spec: str, tmp: Path) -> None:
        path = Path(spec)
        if path.is_dir():
            self.path, self.rev, self.label = path.resolve(), None, f"dir-{path.resolve().name}"
            return
        self.rev = _git("rev-parse", "--verify", f"{spec}^{{commit}}")
        self.label = self.rev[:12]
        self.path = tmp / self.label
        if not self.path.exists():
            self.path.mkdir(parents=True)
            tar = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", self.rev],
                                 check=True, capture_output=True).stdout
            with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
                tf.extractall(self.path, filter="data")
            subprocess.run([sys.executable, "-m", "compileall", "-q", *PACKAGES],
                           cwd=self.path, check=True)

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(self.path), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
        return env

    def check_imports(self) -> None:
        """Every package must come from this tree, not from the venv's editable install."""
        code = ("import importlib, sys\n"
                "for p in sys.argv[1:]: print(importlib.import_module(p).__file__)")
        out = subprocess.run([sys.executable, "-c", code, *PACKAGES], cwd=self.path,
                             env=self.env(), check=True, capture_output=True, text=True).stdout
        for pkg, f in zip(PACKAGES, out.split(), strict=True):
            if not Path(f).resolve().is_relative_to(self.path):
                raise SystemExit(f"{self.label}: {pkg} imported from {f}, not from {self.path}")

    def fly(self, scenario: str, controller: str, out: Path, reuse: bool) -> dict[str, Any]:
        path = out / self.label / f"{scenario}-{controller}.json"
        kept = path.exists() and path.with_suffix(".mcap").exists()
        if reuse and self.rev is not None and kept:
            return dict(json.loads(path.read_text()))
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="compare-trees-") as logs:
            proc = subprocess.run(
                [sys.executable, "-m", "groundstation", "scenario", "run", scenario,
                 "--controller", controller, "--out", logs, "--no-report", "--quiet",
                 "--metrics-json", str(path)],
                cwd=self.path, env=self.env(), capture_output=True, text=True,
            )
            if not path.exists():  # exit 1 for an invalid flight still writes its metrics
                raise SystemExit(f"{self.label} {scenario} {controller}: no metrics "
                                 f"(exit {proc.returncode}): {proc.stderr.strip()[-500:]}")
            result = dict(json.loads(path.read_text()))
            shutil.move(result["mcap_path"], path.with_suffix(".mcap"))
        return result


def samples(mcap: Path) -> tuple[dict[tuple[str, int], tuple[Any, ...]], float, float, float]:
    """The compared samples by (topic, vehicle time), the vehicle times (s) of the lift-off
    (truth 5 cm up), of the last sample, and of the first PARAM_VALUE after lift-off (inf: none)."""
    from groundstation.logio import read_messages

    out: dict[tuple[str, int], tuple[Any, ...]] = {}
    end_s, lift_s, notice_s = 0.0, float("inf"), float("inf")
    wanted = set(SERIES) | {PARAM_VALUE}
    for topic, _ns, _seq, d in read_messages(mcap, where=lambda t: t in wanted):
        if topic == PARAM_VALUE:
            if lift_s < end_s and notice_s == float("inf"):
                notice_s = end_s
            continue
        tkey, unit, fields = SERIES[topic]
        out[(topic, int(d[tkey]))] = tuple(d[f] for f in fields)
        end_s = max(end_s, int(d[tkey]) * unit)
        if lift_s == float("inf") and topic.endswith("LOCAL_POSITION_NED") and d["z"] < -0.05:
            lift_s = end_s
    return out, lift_s, end_s, notice_s


def same_flight(a: Path, b: Path) -> str | None:
    """None if the recordings differ before the first input that is not the vehicle's, else
    a note on what the two share ("... up to t = X s")."""
    sa, lift_a, end_a, notice_a = samples(a)
    sb, lift_b, end_b, notice_b = samples(b)
    upto = min(end_a, end_b, notice_a, notice_b)
    unit = {topic: u for topic, (_f, u, _c) in SERIES.items()}
    start = min(lift_a, lift_b)
    keys = {k for k in sa.keys() | sb.keys() if start <= k[1] * unit[k[0]] <= upto - MARGIN_S}
    if not keys or any(sa.get(k) != sb.get(k) for k in keys):
        return None
    why = "notice" if upto in (notice_a, notice_b) else "end of the shorter recording"
    return (f"{len(keys)} samples equal from lift-off at {start:.2f} s to {upto:.2f} s ({why}; "
            f"ends {end_a:.2f}/{end_b:.2f} s)")


def is_timing(key: str) -> bool:
    return key in TIMING_KEYS or key.startswith(TIMING_PREFIXES)


def differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Keys whose values differ (exactly: JSON floats round-trip), the timing keys left out."""
    keys = sorted((set(a) | set(b)) - {k for k in set(a) | set(b) if is_timing(k)})
    return [k for k in keys if k not in a or k not in b or a[k] != b[k]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="git revision or directory")
    ap.add_argument("--head", default=str(ROOT), help="git revision or directory (default: .)")
    ap.add_argument("--all", action="store_true", help="every controller, not mpc and pid only")
    ap.add_argument("--controllers", default="", help="comma-separated, overrides --all")
    ap.add_argument("--scenarios", default="", help="comma-separated (default: every scenario)")
    ap.add_argument("--out", default=None, help="keep the metrics JSON files here")
    ap.add_argument("--reuse", action="store_true", help="read a revision's kept results")
    ns = ap.parse_args(argv)
    from groundstation.scenario import CONTROLLERS, list_scenarios

    controllers = ([c for c in ns.controllers.split(",") if c]
                   or list(CONTROLLERS if ns.all else DEFAULT_CONTROLLERS))
    scenarios = [s for s in ns.scenarios.split(",") if s] or [s.name for s in list_scenarios()]
    with tempfile.TemporaryDirectory(prefix="compare-trees-src-") as tmp:
        out = Path(ns.out) if ns.out else Path(tmp) / "results"
        base, head = Tree(ns.base, Path(tmp)), Tree(ns.head, Path(tmp))
        base.check_imports()
        head.check_imports()
        print(f"base {base.label} ({base.path}), head {head.label} ({head.path})")
        print("| scenario | controller | valid base/head | result |")
        print("|---|---|---|---|")
        n_diff = 0
        for scenario in scenarios:
            for ctrl in controllers:
                a = base.fly(scenario, ctrl, out, ns.reuse)
                b = head.fly(scenario, ctrl, out, ns.reuse)
                diff = differences(a, b)
                stem = f"{scenario}-{ctrl}.mcap"
                same = same_flight(out / base.label / stem, out / head.label / stem) if diff else ""
                n_diff += same is None
                what = "identical" if not diff else (
                    ("same flight: " + str(same) + "; metrics differ: " if same is not None
                     else "DIFFERENT: ")
                    + ", ".join(f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in diff))
                print(f"| {scenario} | {ctrl} | {a.get('valid')}/{b.get('valid')} | {what} |",
                      flush=True)
    n = len(scenarios) * len(controllers)
    print(f"\n{n - n_diff} of {n} runs the same flight (metrics identical apart from "
          f"{', '.join(sorted(TIMING_KEYS))}, {TIMING_PREFIXES[0]}*, or the recordings equal "
          "sample by sample up to the first input that is not the vehicle's)")
    return 1 if n_diff else 0


if __name__ == "__main__":
    sys.exit(main())
