"""The LiPo open-circuit curve: linear between the table's points, as numpy's interp computes."""

from __future__ import annotations

import numpy as np

from sim_vehicle.simulator import _OCV_SOC, _OCV_V, cell_ocv_v


def test_cell_ocv_matches_numpy_interp_on_a_fine_grid_and_clamps():
    soc = np.linspace(-0.2, 1.2, 20001)
    ours = np.array([cell_ocv_v(float(x)) for x in soc])
    ref = np.interp(np.clip(soc, 0.0, 1.0), _OCV_SOC, _OCV_V)  # independent computation
    assert np.max(np.abs(ours - ref)) < 1e-12
    assert cell_ocv_v(-1.0) == 3.27 and cell_ocv_v(2.0) == 4.20
    for x, v in zip(_OCV_SOC, _OCV_V, strict=True):  # the table's own points exactly
        assert abs(cell_ocv_v(x) - v) < 1e-12
