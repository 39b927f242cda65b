"""The Gothenburg Kronenhuset data (SOLWEIG's validation site) with and without its CDSM trees.

Needs ../shared/real-data/gothenburg-kronenhuset (GPL, not shipped): skips when it is absent.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from uhi_sim.bench.canopy_gothenburg import DEFAULT_DATA, STATION
from uhi_sim.config import parse_config
from uhi_sim.pipeline import prepare, run
from uhi_sim.scene.canopy import read_canopy_height
from uhi_sim.scene.dsm import read_dsm

pytestmark = [pytest.mark.realdata,
              pytest.mark.skipif(not (DEFAULT_DATA / "CDSM_KRbig.tif").is_file(), reason="Gothenburg data absent")]


def test_gothenburg_cdsm_reads_on_the_dsm_grid():
    dsm = read_dsm(DEFAULT_DATA / "DSM_KRbig.tif")
    h = read_canopy_height(DEFAULT_DATA / "CDSM_KRbig.tif", dsm)  # float64, nodata -3.4e38
    assert h.shape == dsm.shape == (223, 234)
    assert int((h > 0).sum()) == 2966 and h.max() == pytest.approx(24.368, abs=1e-3) and h.min() == 0.0


@pytest.mark.slow
def test_gothenburg_with_and_without_trees(tmp_path):
    data = {"name": "kr", "dsm": str(DEFAULT_DATA / "DSM_KRbig.tif"),
            "period": {"start": "2005-06-21T10:00:00", "end": "2005-06-21T14:00:00", "step": "1h",
                       "timezone": "Etc/GMT-1"},
            "configurations": [{"name": "bare"}, {"name": "trees", "cdsm": str(DEFAULT_DATA / "CDSM_KRbig.tif")}],
            "effects": ["direct", "transmission", "sky"], "sky": {"directions": 32}, "render": {"pixel_size": 1.0},
            "output": {"dir": str(tmp_path), "maps": False}}
    cfg = parse_config(data)
    scene = prepare(cfg)
    summary = run(cfg, progress=False, scene=scene, echo=lambda *a: None)
    assert summary.renders == 2 * (4 + 32)  # the bare DSM (also the trees' opaque part) + the canopy
    with xr.open_dataset(tmp_path / "bare.nc") as b, xr.open_dataset(tmp_path / "trees.nc") as t:
        db, dt = b["direct_irradiation"].values, t["direct_irradiation"].values
        sb, st = b["sky_view_factor"].values, t["sky_view_factor"].values
        through = t["transmitted_irradiation"].values
    canopy = read_canopy_height(DEFAULT_DATA / "CDSM_KRbig.tif", scene.dsm) > 0
    # removing the trees never lowers a cell's beam or sky (pixel-exact: one view box for the run)
    assert np.nanmin(db - dt) >= -1e-3 * np.nanmax(db)
    assert np.nanmin(sb - st) >= -1e-6
    assert np.nanmean(dt) < np.nanmean(db) and np.nanmean(st) < np.nanmean(sb)
    assert 0 < np.nansum(through) < 0.05 * np.nansum(db - dt)  # 3 % of the lost beam comes through
    assert st[STATION] <= sb[STATION] + 1e-6
    assert np.nanmean(sb[canopy]) - np.nanmean(st[canopy]) > 0.1  # under the crowns the sky closes
