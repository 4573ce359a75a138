"""The example mission that ships (groundstation/missions/square.waypoints) loads into the real
autopilot, and `gcs mission download` without a FILE prints it (QGC WPL 110) to stdout."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_gcs_stack import Stack, gcs, observer, pump_until

import groundstation

SQUARE = Path(groundstation.__file__).parent / "missions" / "square.waypoints"


def _rows(text: str) -> list[list[float]]:
    return [[float(x) for x in line.split("\t")] for line in text.splitlines()[1:] if line]


def test_square_uploads_and_downloads_to_stdout() -> None:
    st = Stack(("cli", "obs"))
    obs = None
    try:
        st.start()
        obs = observer(st, "obs")
        obs.wait_heartbeat(10.0)
        pump_until(obs, lambda: obs.state.get(1, 1, "LOCAL_POSITION_NED"), 10.0, "estimate")
        ep = st.endpoint("cli")
        r = gcs(ep, "mission", "upload", str(SQUARE))
        assert (r.returncode, r.stdout.strip()) == (0, "mission upload: 6 items ACCEPTED"), (
            r.stderr + st.logs())
        r = gcs(ep, "mission", "download")
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith("QGC WPL 110\n")
        want, got = _rows(SQUARE.read_text()), _rows(r.stdout)
        assert len(got) == 6
        for w, g in zip(want, got, strict=True):  # x/y ride as metres * 1e4 integers
            assert g[:4] == w[:4] and g[4:] == pytest.approx(w[4:], abs=1e-4)
    finally:
        if obs is not None:
            obs.link.close()
        st.close()
