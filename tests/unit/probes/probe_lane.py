"""Run only by test_port_lane.py::test_each_xdist_worker_gets_its_lane, named on the command
line of an xdist session of its own (not ``test_*.py``: the suite never collects it): each
case writes the lane its worker was given."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from qball_common.link import PORT_LANE_ENV


@pytest.mark.parametrize("i", range(6))
def test_lane_probe(i: int) -> None:
    out = Path(os.environ["QBALL_LANE_PROBE_OUT"])
    (out / os.environ["PYTEST_XDIST_WORKER"]).write_text(os.environ[PORT_LANE_ENV])
