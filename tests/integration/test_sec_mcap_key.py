"""Issue 7 test 1 (last part): a signed flight recorded to MCAP holds the key nowhere.

``onboard --signing-key`` in real time, ``gcs --signing-key ... record`` on a second ground link,
a signed hover (and a SETUP_SIGNING carrying the key, refused while armed), then every byte of
the file is scanned: the raw file, every chunk decompressed here with ``zstandard``/``lz4``
(a record walk written in this test), and every message and metadata record read back with the
mcap library. The scan is shown to find the key when it is there (a control recording). A
signed ``gcs replay`` of the file is taken by a signed listener; an unsigned one is not.
"""

from __future__ import annotations

import base64
import importlib.util
import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qball_common.link import SigningConfig, UdpLink, free_udp_port, mavlink

pytestmark = pytest.mark.realtime  # wall-clock bounds: run apart (tools/run_tests.py)

_spec = importlib.util.spec_from_file_location(
    "sec_fuzz", Path(__file__).resolve().parents[2] / "bench" / "fuzz.py")
assert _spec is not None and _spec.loader is not None
fuzz = sys.modules.get("sec_fuzz") or importlib.util.module_from_spec(_spec)
if "sec_fuzz" not in sys.modules:
    sys.modules["sec_fuzz"] = fuzz
    _spec.loader.exec_module(fuzz)

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
OP_CHUNK = 0x06


def key_patterns(key: bytes) -> dict[str, bytes]:
    """Every form the key could take in a file: raw, hex, base64, a JSON list of its bytes."""
    ints = [str(b) for b in key]
    return {
        "raw": key,
        "hex": key.hex().encode(),
        "HEX": key.hex().upper().encode(),
        "base64": base64.b64encode(key).rstrip(b"="),
        "json_list": ", ".join(ints).encode(),
        "json_list_compact": ",".join(ints).encode(),
    }


def decompressed_chunks(data: bytes) -> list[bytes]:
    """Walk MCAP records (opcode u8, length u64) and decompress every chunk's records."""
    import lz4.frame
    import zstandard

    assert data[:8] == MAGIC
    out, i = [], 8
    while i + 9 <= len(data):
        op, n = data[i], struct.unpack_from("<Q", data, i + 1)[0]
        body = data[i + 9: i + 9 + n]
        i += 9 + n
        if op != OP_CHUNK:
            continue
        # start u64, end u64, uncompressed size u64, crc u32, compression (u32 len), records
        usize = struct.unpack_from("<Q", body, 16)[0]
        clen = struct.unpack_from("<I", body, 28)[0]
        comp = body[32: 32 + clen].decode()
        rlen = struct.unpack_from("<Q", body, 32 + clen)[0]
        recs = body[40 + clen: 40 + clen + rlen]
        if comp == "zstd":
            recs = zstandard.ZstdDecompressor().decompress(recs, max_output_size=usize)
        elif comp == "lz4":
            recs = lz4.frame.decompress(recs)
        else:
            assert comp == "", comp
        assert len(recs) == usize
        out.append(recs)
    return out


def scan_for_key(path: Path, key: bytes) -> dict[str, list[str]]:
    """Where each form of the key occurs: 'file', 'chunk N', 'message TOPIC', 'metadata NAME'."""
    from mcap.reader import make_reader

    data = path.read_bytes()
    places: list[tuple[str, bytes]] = [("file", data)]
    chunks = decompressed_chunks(data)
    places += [(f"chunk {k}", c) for k, c in enumerate(chunks)]
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages():
            places.append((f"message {channel.topic}", bytes(message.data)))
        f.seek(0)
        for md in make_reader(f).iter_metadata():
            places.append((f"metadata {md.name}", json.dumps(md.metadata).encode()))
    found: dict[str, list[str]] = {}
    for name, pat in key_patterns(key).items():
        hits = [where for where, blob in places if pat in blob]
        if hits:
            found[name] = hits
    return {"_chunks": [str(len(chunks))], "_places": [str(len(places))], **found}


def test_scan_finds_a_key_that_is_there(tmp_path: Path) -> None:
    """Control: a zstd recording of a SETUP_SIGNING (and the key in metadata) is caught."""
    from groundstation.recorder import McapRecorder

    key = bytes(range(7, 39))
    out = tmp_path / "control.mcap"
    rec = McapRecorder(out, metadata={"vehicle": {"note": key.hex()}}).start()
    msg = mavlink.MAVLink_setup_signing_message(1, 1, list(key), 123)
    msg.pack(mavlink.MAVLink(None, 255, 190))
    rec.record(msg, log_time_ns=time.time_ns())
    rec.finish()
    found = scan_for_key(out, key)
    assert int(found["_chunks"][0]) >= 1
    assert "metadata vehicle" in found["hex"]  # metadata records sit outside the chunks
    # the message is in a zstd chunk: only the decompressing scan sees it, not the raw bytes
    hits = found["json_list_compact"]
    assert "file" not in hits and any(w.startswith("chunk") for w in hits), found
    assert "message /mavlink/255/190/SETUP_SIGNING" in hits, found


@pytest.mark.timeout(90)
def test_signed_flight_recording_holds_no_key(tmp_path: Path) -> None:
    key_file = tmp_path / "qball.key"
    gen = subprocess.run([fuzz.PY, "-m", "groundstation", "key", "generate", str(key_file)],
                         capture_output=True, text=True, timeout=30)
    assert gen.returncode == 0, gen.stderr
    key = bytes.fromhex(key_file.read_text().strip())
    assert key_file.stat().st_mode & 0o777 == 0o600
    rec_port = free_udp_port()
    out = tmp_path / "signed.mcap"
    with fuzz.Stack(tmp_path, seed=5, onboard_args=(
            "--signing-key", str(key_file), "--gcs-link", f"udpout:127.0.0.1:{rec_port}")) as st:
        st.link.set_signing(SigningConfig.from_key_file(key_file, link_id=3))
        rec_err = open(tmp_path / "gcs.err", "w")  # noqa: SIM115 (closed below)
        gcs = subprocess.Popen(
            [fuzz.PY, "-m", "groundstation", "--signing-key", str(key_file), "--link",
             f"udpin:127.0.0.1:{rec_port}", "--timeout", "10", "record", "--out", str(out)],
            stdout=rec_err, stderr=subprocess.STDOUT)
        try:
            end = time.monotonic() + 20.0
            while time.monotonic() < end and "recording to" not in \
                    (tmp_path / "gcs.err").read_text():
                st.pump(0.1)
            assert "recording to" in (tmp_path / "gcs.err").read_text()
            assert st.hover(0.5, settle_s=2.0), st.log_text("onboard")[-2000:]
            # the key itself travels to onboard (refused while armed) and must not come back
            texts: list[str] = []
            st.listeners.append(
                lambda m: texts.append(str(m.text)) if m.get_type() == "STATUSTEXT" else None)
            st.send(mavlink.MAVLink_setup_signing_message(1, 1, list(key), 1))
            st.wait_for(lambda m: False, 3.0)
            assert any("signing setup refused: armed" in t for t in texts), texts
            assert st.link.stats.signed_in > 100 and st.link.stats.rejected_signing == 0
        finally:
            if gcs.poll() is None:
                gcs.send_signal(signal.SIGINT)
            try:
                gcs.wait(20)
            finally:
                if gcs.poll() is None:
                    gcs.kill()
                    gcs.wait(5)
                rec_err.close()
        logs = st.log_text("onboard") + st.log_text("sim")
    gcs_log = (tmp_path / "gcs.err").read_text()
    n_rec = int(gcs_log.split("record: ", )[-1].split()[0])
    assert n_rec > 500, gcs_log  # the recorder took signed traffic
    found = scan_for_key(out, key)
    assert int(found.pop("_chunks")[0]) >= 1
    assert int(found.pop("_places")[0]) > n_rec // 2
    assert found == {}, f"key found in the recording: {found}"
    for text in (gcs_log, logs, " ".join(texts)):
        for name, pat in key_patterns(key).items():
            if name != "raw":
                assert pat.decode() not in text, name

    # a signed replay of the file passes a signed listener; an unsigned one does not
    for signed in (True, False):
        port = free_udp_port()
        sig = SigningConfig(key, 0, None)
        with UdpLink(f"udpin:127.0.0.1:{port}", 1, 1, signing=sig) as rx:
            argv = [fuzz.PY, "-m", "groundstation"]
            if signed:
                argv += ["--signing-key", str(key_file)]
            argv += ["replay", str(out), "--rate", "0", "--topics", "/mavlink/1/1/*",
                     "--out", f"udpout:127.0.0.1:{port}"]
            rp = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
            got: list[str] = []
            try:
                end = time.monotonic() + 30.0
                while time.monotonic() < end and (rp.poll() is None or rx.wait(0.2)):
                    if rx.wait(0.05):
                        got += [m.get_type() for m in rx.poll()]
            finally:
                if rp.poll() is None:
                    rp.kill()
                rp_out = rp.communicate(timeout=10)[0].decode()
            sent = int(rp_out.rsplit("replay: ", 1)[1].split()[0])
            non_hb = sum(1 for t in got if t != "HEARTBEAT")
            assert sent > 500, rp_out
            if signed:
                # lossless loopback at full speed can still overflow the socket: most, not all
                assert non_hb > 0.9 * sent * (1 - got.count("HEARTBEAT") / max(1, len(got)))
                assert rx.stats.rejected_signing == 0
            else:
                assert non_hb == 0
                assert rx.stats.rejected_unsigned > 0.5 * sent
