"""``gcs scenario run NAME --signing-key FILE``: a scenario flown MAVLink 2 signed end to end.

A short scenario written here (take off at 1 s to 0.5 m, hover, land at 7 s, 9 s in all) is
flown by real sim-vehicle and onboard processes in lockstep: once through the command line
(exit code, metrics JSON, the MCAP scanned byte by byte for the key) and once in-process with
spies on the runner's link and children (both ends really sign: onboard got the key, and every
frame the runner took from onboard carried a valid signature). A runner that does not sign is
refused by the signed onboard (the control that makes "completed" mean something). Bad key
files stop the run with exit 2 before any process starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import zstandard
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from test_onboard_harness import hover_scenario_toml
from typer.testing import CliRunner

import groundstation.scenario as scenario_mod
from groundstation.cli import app
from groundstation.recorder import McapRecorder
from groundstation.scenario import (
    RunOptions,
    ScenarioError,
    SigningSetupError,
    run_scenario,
)
from qball_common.signing import generate_key_file, load_key

# wall-clock bounds, and an unpaced lockstep stack (a core busy) or a tight wall-clock window:
# run last, alone (tools/run_tests.py)
pytestmark = [pytest.mark.realtime, pytest.mark.alone]

SHORT_TOML = hover_scenario_toml("signed-hover", land_s=7.0)


@pytest.fixture
def short_scenario(tmp_path: Path) -> Path:
    p = tmp_path / "signed-hover.toml"
    p.write_text(SHORT_TOML)
    return p


def gcs(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """``gcs ARGS`` as its own process (the real exit code and stderr)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


# --- scanning an MCAP for the key (written here, independent of the recorder) ---------------


def key_forms(key: bytes) -> dict[str, bytes]:
    return {"raw": key, "hex": key.hex().encode(), "HEX": key.hex().upper().encode()}


def mcap_plain_bytes(path: Path) -> list[bytes]:
    """The file itself plus every chunk decompressed here (zstd/lz4/none), all records."""
    import lz4.frame

    data = path.read_bytes()
    out = [data]
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True, skip_magic=False).records:
            if not isinstance(rec, Chunk):
                continue
            if rec.compression == "zstd":
                plain = zstandard.ZstdDecompressor().decompress(
                    rec.data, max_output_size=rec.uncompressed_size)
            elif rec.compression == "lz4":
                plain = lz4.frame.decompress(rec.data)
            else:
                assert rec.compression == "", rec.compression
                plain = rec.data
            assert len(plain) == rec.uncompressed_size
            out.append(plain)
    return out


def key_hits(path: Path, key: bytes) -> list[str]:
    blobs = mcap_plain_bytes(path)
    return [name for name, form in key_forms(key).items() if any(form in b for b in blobs)]


def test_key_scan_finds_a_key_that_is_there(tmp_path: Path) -> None:
    """Control: the scan sees a key put in a compressed recording's metadata and messages."""
    key = bytes(range(7, 39))
    rec = McapRecorder(tmp_path / "control.mcap", metadata={"leak": {"k": key.hex()}})
    rec.start()
    rec.finish()
    assert key_hits(tmp_path / "control.mcap", key) == ["hex"]
    assert len(mcap_plain_bytes(tmp_path / "control.mcap")) >= 1


# --- the signed flight through the command line --------------------------------------------


def test_cli_signed_run_completes_and_mcap_holds_no_key(
    tmp_path: Path, short_scenario: Path
) -> None:
    (tmp_path / "keys").mkdir()
    key_path = generate_key_file(tmp_path / "keys" / "flight.key")
    key = load_key(key_path)
    out = tmp_path / "out"
    metrics = tmp_path / "metrics.json"
    r = gcs(
        "scenario", "run", str(short_scenario), "--signing-key", str(key_path),
        "--out", str(out), "--metrics-json", str(metrics), "--no-report", "--quiet",
    )
    assert r.returncode == 0, r.stderr
    m = json.loads(metrics.read_text())
    assert m["completed"] is True
    assert m["sim_time_s"] >= 9.0
    # hovered at 0.5 m: it flew, not just ran (the errors count the climb from the take-off
    # command on, so the max is the climb's lag)
    assert m["valid"] is True, m["invalid_reasons"]
    assert m["rms_tracking_error_m"] < 0.05 and m["max_tracking_error_m"] < 0.2
    mcap_path = Path(m["mcap_path"])
    assert mcap_path.is_file() and mcap_path.parent == out
    assert m["messages_recorded"] > 1000
    # signed, and said so in the metadata
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        meta = {rec.name: dict(rec.metadata) for rec in make_reader(f).iter_metadata()}
    assert meta["scenario"]["signing"] == "true"
    # the key is nowhere: not in the file, not in any decompressed chunk; nor in the outputs
    assert key_hits(mcap_path, key) == []
    assert len(mcap_plain_bytes(mcap_path)) >= 2  # there were chunks to decompress and scan
    for text in (r.stdout, r.stderr, metrics.read_text()):
        assert key.hex() not in text.lower()
    # the timestamps persisted next to the key (signing links wrote them), mode 0600
    ts = key_path.with_name(key_path.name + ".ts")
    assert ts.is_file() and (ts.stat().st_mode & 0o077) == 0
    assert int(ts.read_text()) > 0


# --- the signed flight in-process: both ends really sign ------------------------------------


class _Spy:
    """Wrap the runner's UdpLink and child starts, to look at them after the run."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, strip_signing: bool = False) -> None:
        self.links: list[scenario_mod.UdpLink] = []
        self.argv: dict[str, list[str]] = {}
        real_link = scenario_mod.UdpLink
        real_start = scenario_mod._Children.start

        def make_link(*args, **kwargs):
            if strip_signing:
                kwargs["signing"] = None
            link = real_link(*args, **kwargs)
            self.links.append(link)
            return link

        def start(children, name, argv, **kw):
            self.argv[name] = list(argv)
            real_start(children, name, argv, **kw)

        monkeypatch.setattr(scenario_mod, "UdpLink", make_link)
        monkeypatch.setattr(scenario_mod._Children, "start", start)


def test_signed_run_both_ends_sign(
    tmp_path: Path, short_scenario: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "keys").mkdir()
    key_path = generate_key_file(tmp_path / "keys" / "k.key")
    spy = _Spy(monkeypatch)
    r = run_scenario(
        str(short_scenario),
        RunOptions(out_dir=tmp_path / "out", report=False, signing_key=key_path),
    )
    assert r["completed"] is True
    (link,) = spy.links
    assert link.signing is not None and link.signing.key == load_key(key_path)
    # onboard was told the key (and sim-vehicle, on the unsigned HIL link, was not)
    onb = spy.argv["onboard"]
    assert onb[onb.index("--signing-key") + 1] == str(key_path.resolve())
    assert "--signing-key" not in spy.argv["sim-vehicle"]
    # nearly everything the runner took from onboard carried a valid signature
    # (unsigned HEARTBEATs are allowed through; nothing was rejected)
    assert link.stats.signed_in > 1000
    assert link.stats.signed_in >= 0.9 * link.stats.messages_in
    assert link.stats.rejected_signing == 0


def test_unsigned_runner_is_refused_by_signed_onboard(
    tmp_path: Path, short_scenario: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Control: onboard has the key but the runner does not sign -> the configuration fails.

    So the completed signed run above really depended on the runner's signatures.
    """
    (tmp_path / "keys").mkdir()
    key_path = generate_key_file(tmp_path / "keys" / "k.key")
    spy = _Spy(monkeypatch, strip_signing=True)
    with pytest.raises(ScenarioError, match="configuration failed"):
        run_scenario(
            str(short_scenario),
            RunOptions(out_dir=tmp_path / "out", report=False, signing_key=key_path),
        )
    (link,) = spy.links
    assert link.signing is None
    assert "--signing-key" in spy.argv["onboard"]


# --- bad key files: exit 2, nothing started -------------------------------------------------


def test_cli_world_readable_key_exit_2_before_anything(
    tmp_path: Path, short_scenario: Path
) -> None:
    key_path = tmp_path / "open.key"
    key_path.write_text(os.urandom(32).hex() + "\n")
    key_path.chmod(0o644)
    out = tmp_path / "out"
    r = gcs("scenario", "run", str(short_scenario), "--signing-key", str(key_path),
            "--out", str(out), timeout_s=30.0)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(key_path) in lines[0] and "0644" in lines[0] and "chmod 600" in lines[0]
    assert lines[0].startswith("gcs scenario run: error: --signing-key:")
    assert r.stdout == ""
    assert not out.exists()  # nothing ran: no output directory, no MCAP
    assert key_path.read_text().strip().lower() not in r.stderr.lower()


@pytest.mark.parametrize(
    ("content", "mode", "needle"),
    [
        (None, 0o600, "No such file"),
        ("not-hex\n", 0o600, "64 hex characters"),
        ("ab" * 32 + "\n", 0o640, "readable by group/others"),
    ],
)
def test_bad_key_raises_before_any_process(
    tmp_path: Path, short_scenario: Path, monkeypatch: pytest.MonkeyPatch,
    content: str | None, mode: int, needle: str,
) -> None:
    key_path = tmp_path / "bad.key"
    if content is not None:
        key_path.write_text(content)
        key_path.chmod(mode)
    spy = _Spy(monkeypatch)
    out = tmp_path / "out"
    with pytest.raises(SigningSetupError) as err:
        run_scenario(str(short_scenario), RunOptions(out_dir=out, signing_key=key_path))
    assert str(key_path) in str(err.value) and needle in str(err.value)
    assert spy.links == [] and spy.argv == {}
    assert not out.exists()


def test_global_signing_key_reaches_the_scenario_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``gcs --signing-key FILE scenario run`` signs too; the subcommand's flag wins over it."""
    (tmp_path / "keys").mkdir()
    k1 = generate_key_file(tmp_path / "keys" / "global.key")
    k2 = generate_key_file(tmp_path / "keys" / "local.key")
    seen: list[RunOptions] = []

    def fake_run(name: str, opts: RunOptions) -> dict:
        seen.append(opts)
        raise SigningSetupError("--signing-key: stop here")

    import groundstation.scenario_cli as cli_mod

    monkeypatch.setattr(cli_mod, "run_scenario", fake_run)
    runner = CliRunner()
    r = runner.invoke(app, ["--signing-key", str(k1), "scenario", "run", "square"])
    assert r.exit_code == 2
    r = runner.invoke(app, ["--signing-key", str(k1), "scenario", "run", "square",
                            "--signing-key", str(k2)])
    assert r.exit_code == 2
    r = runner.invoke(app, ["scenario", "run", "square"])
    assert r.exit_code == 2
    assert [None if o.signing_key is None else Path(o.signing_key) for o in seen] == [
        k1, k2, None
    ]
