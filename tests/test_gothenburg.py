"""The real 1 m DSM of central Gothenburg (skips when ../shared/real-data is absent)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from uhi_sim.bench import gothenburg

DATA = gothenburg.find_data()
pytestmark = [pytest.mark.realdata,
              pytest.mark.skipif(DATA is None, reason=f"Gothenburg data not in {gothenburg.DATA}")]


def test_design_sun_run_agrees_with_raymarch(tmp_path):
    """Three design-sun runs of the real pipeline (config -> run -> NetCDF) against raymarch_lit.

    The DSM is meshed as flat-topped columns (``mesh.wall_angle`` 0.01 deg), the geometry the ray
    march models; a cell agrees when the two sunlit fractions are within a quarter of a cell.
    """
    from uhi_sim.pipeline import run
    from uhi_sim.scene.dsm import read_dsm

    walls = None
    for az, el in gothenburg.DESIGN_SUNS:
        out = tmp_path / f"sun_{az:g}_{el:g}"
        cfg = gothenburg.config(DATA, sun={"positions": [{"azimuth": az, "elevation": el, "hours": 1.0}]},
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
    steps = gothenburg.station_steps(DATA, step="20min")
    table = gothenburg.hourly(steps, gothenburg.read_met(DATA / "MetFile_Prepared.txt"),
                              gothenburg.read_measurements(DATA / "measurements_kr.csv"), "20min").set_index("hour")
    assert (table.loc[8:14, "lit_fraction"] == 0).all()
    assert (table.loc[15:16, "lit_fraction"] > 0.2).all()
    assert table.loc[17:18, "lit_fraction"].max() == 0
    # the measured hours with direct sun are the modelled ones
    sunny_obs = table.index[table["direct_measured"] > 50]
    sunny_model = table.index[table["direct_model"] > 20]
    assert list(sunny_obs) == list(sunny_model) == [15, 16]
