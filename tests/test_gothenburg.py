"""The Gothenburg Kronenhuset data (SOLWEIG's validation site): with and without its CDSM trees;
shadows against the ray march; the station's direct-sun timing against the 2005-10-07 measurements.

Needs ../shared/real-data/gothenburg-kronenhuset (GPL, not shipped): skips when it is absent.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from benchmarks import gothenburg
from benchmarks.canopy_gothenburg import DEFAULT_DATA, STATION
from uhi_sim.config import parse_config
from uhi_sim.prepare import prepare
from uhi_sim.run import run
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


@pytest.mark.slow
def test_design_sun_run_agrees_with_raymarch(tmp_path):
    """Three design-sun runs of the real pipeline (config -> run -> NetCDF) against raymarch_lit.

    The DSM is meshed as flat-topped columns (``mesh.wall_angle`` 0.01 deg), the geometry the ray
    march models with ``sample="nearest"``; a cell agrees when the two sunlit fractions are within a
    quarter of a cell (the ray march samples 4 x 4 points per cell, about 20 s per sun position).
    """

    walls = None
    for az, el in gothenburg.DESIGN_SUNS:
        out = tmp_path / f"sun_{az:g}_{el:g}"
        cfg = gothenburg.config(DEFAULT_DATA, sun={"positions": [{"azimuth": az, "elevation": el, "hours": 1.0}]},
                                mesh={"wall_angle": gothenburg.PRISM_WALL_ANGLE},
                                output={"dir": str(out), "maps": False})
        summary = run(cfg, progress=False, echo=lambda *a: None)
        assert summary.renders == 1
        with xr.open_dataset(out / "dsm.nc") as ds:
            gl = ds["sun_hours"].values  # [h] = sunlit fraction for a 1 h position
            offset = float(ds.attrs["grid_north_offset_deg"])
        dsm = read_dsm(cfg.dsm.path)
        if walls is None:
            walls = gothenburg.wall_adjacent(dsm.heights, dsm.cell_size)
        assert np.isfinite(gl).all()
        agree, agree_wall, mae = gothenburg.agreement(gl, dsm.heights, dsm.cell_size, az + offset, el, walls)
        print(f"sun {az:g}/{el:g}: {100 * agree:.2f}% of cells agree, {100 * agree_wall:.2f}% of the "
              f"{int(walls.sum())} cells beside walls, MAE {mae:.3f}")
        assert agree >= 0.97
        assert agree_wall >= 0.97
        assert mae <= 0.06


@pytest.mark.slow
def test_station_sees_direct_sun_only_in_the_afternoon():
    """2005-10-07: measured diffuse only 08-14 (UTC+1), direct sun in the hours ending 15 and 16."""
    steps = gothenburg.station_steps(DEFAULT_DATA, step="20min")
    table = gothenburg.hourly(steps, gothenburg.read_met(DEFAULT_DATA / "MetFile_Prepared.txt"),
                              gothenburg.read_measurements(DEFAULT_DATA / "measurements_kr.csv"), "20min").set_index("hour")
    assert (table.loc[8:14, "lit_fraction"] == 0).all()
    assert (table.loc[15:16, "lit_fraction"] > 0.2).all()
    assert table.loc[17:18, "lit_fraction"].max() == 0
    # the measured hours with direct sun are the modelled ones
    sunny_obs = table.index[table["direct_measured"] > 50]
    sunny_model = table.index[table["direct_model"] > 20]
    assert list(sunny_obs) == list(sunny_model) == [15, 16]
