"""The thermal effects end to end (effects reflected, longwave, surface_temperature): real renders, real
ray tracing, the march, the NetCDF. The physics pieces have their own tests (test_thermal_*.py)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import xarray as xr
import yaml
from click.testing import CliRunner
from scenes import box_faces, config, write_epw, write_obj, write_raster

from uhi_sim import demo
from uhi_sim.cli import cli
from uhi_sim.config import parse_config
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.sun import solar_position
from uhi_sim.thermal import balance
from uhi_sim.thermal.march import SPINUP_RESETS

SITE = {"latitude": 51.5, "longitude": -0.13, "altitude": 20.0}
PERIOD = {"start": "2026-06-15T00:00:00Z", "end": "2026-06-17T00:00:00Z", "step": "1h"}


@pytest.fixture(scope="module")
def weather(tmp_path_factory):
    """The demo's synthetic design month (clear sky, 18-28 degC) as an EPW at the site."""
    path = tmp_path_factory.mktemp("w") / "design.epw"
    return write_epw(path, demo.design_weather(), lat=SITE["latitude"], lon=SITE["longitude"])


def thermal_config(tmp, dsm, weather, **extra):
    data = config(tmp, dsm, [{"name": "bare"}], site=SITE, period=PERIOD,
                  irradiance={"model": "weather", "file": str(weather)}, effects=["surface_temperature"],
                  thermal={"spinup_days": 2}, sky={"directions": 32})
    data["output"]["faces"] = True
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k] = {**data[k], **v}
        else:
            data[k] = v
    return parse_config(data)


def column_alone(scene, face: int) -> np.ndarray:
    """(T_rec,) [degC]: the 1-D column of one open horizontal face under the forcing alone (no view
    factors: the whole sky, no surroundings), stepped with the balance directly."""
    h = scene.heat
    f = h.forcing
    i = int(np.flatnonzero(h.faces == face)[0])
    surf = balance.surfaces(h.materials, h.material_index[i:i + 1])
    first = f.start < f.start[0] + np.timedelta64(1, "D")
    state = balance.initial_state(surf, float(np.nanmean(f.ta[first])))
    out, day = [], []
    for t in range(len(f)):
        absorbed = (1 - surf.albedo) * (f.dni[t] * max(f.sun[t][2], 0.0) + f.dhi[t])
        state, fl = balance.step(state, surf, absorbed, f.l_sky[t], f.ta[t], f.wind[t], f.hours[t] * 3600)
        if f.recorded[t]:
            out.append(fl.surface_temperature[0])
            continue
        day.append(fl.surface_temperature[0])
        if len(day) == 24 and (t + 1) // 24 <= SPINUP_RESETS:  # the accelerated spin-up: the column at the day's mean
            state[:] = np.mean(day) + balance.KELVIN
            day = []
    return np.array(out)


def test_open_plane_is_the_column_model_alone(tmp_path, weather):
    dsm = write_raster(tmp_path / "flat.tif", np.full((24, 24), 10.0))
    cfg = thermal_config(tmp_path, dsm, weather)
    scene = prepare(cfg)
    assert any("no 'landcover' raster" in w for w in scene.warnings)
    run(cfg, scene=scene, echo=lambda *_: None, warn=lambda *_: None)
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        centre = 2 * (12 * 24 + 12)  # the first TOP face of cell (12, 12)
        ts = column_alone(scene, centre)
        assert float(ds.face_surface_temperature_mean[centre]) == pytest.approx(ts.mean(), abs=1e-4)
        assert float(ds.face_surface_temperature_max[centre]) == pytest.approx(ts.max(), abs=1e-4)
        # the open plane reflects nothing onto itself, and sees only the sky
        assert float(ds.face_reflected_irradiation[centre]) == pytest.approx(0.0, abs=1e-9)
        assert float(ds.face_longwave_in_mean[centre]) == pytest.approx(
            float(scene.heat.forcing.l_sky[scene.heat.forcing.recorded].mean()), rel=1e-6)  # stored as float32
        # CF units and the cell grid
        assert ds.surface_temperature_mean.units == "degC" and ds.reflected_irradiation.units == "W h m-2"
        assert ds.surface_temperature_mean.shape == (24, 24)
        assert 10.0 < float(ds.surface_temperature_mean[12, 12]) < 60.0


def test_run_without_thermal_effects_renders_and_writes_nothing_thermal(tmp_path, weather):
    dsm = write_raster(tmp_path / "flat.tif", np.full((12, 12), 10.0))
    data = config(tmp_path, dsm, [{"name": "bare"}], site=SITE, period=PERIOD,
                  irradiance={"model": "weather", "file": str(weather)}, effects=["direct"])
    scene = prepare(parse_config(data))
    assert scene.heat is None
    run(parse_config(data), scene=scene, echo=lambda *_: None, warn=lambda *_: None)
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        assert "surface_temperature_mean" not in ds and "time" not in ds.dims


def test_points_series_and_daily_values(tmp_path, weather):
    h = np.full((30, 30), 10.0)
    h[:, 12:18] = 10.0
    h[:, :10] = 30.0  # a 20 m block west of a street
    dsm = write_raster(tmp_path / "street.tif", h)
    pts = [{"name": "street", "x": 1000.0 + 14.5, "y": 2000.0 - 15.5}, {"name": "open", "x": 1000.0 + 27.5,
                                                                       "y": 2000.0 - 15.5}]
    cfg = thermal_config(tmp_path, dsm, weather, output={"points": pts, "daily": True})
    run(cfg, echo=lambda *_: None, warn=lambda *_: None)
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        assert ds.point_kdown.dims == ("time", "point") and ds.point_kdown.shape == (48, 2)
        assert list(ds.point_name.values) == ["street", "open"]
        b = ds.time_bnds.values
        assert (b[:, 1] - b[:, 0] == np.timedelta64(1, "h")).all()
        assert (ds.time.values == b[:, 0] + np.timedelta64(30, "m")).all()
        assert pd.Timestamp(b[0, 0]) == pd.Timestamp("2026-06-15T00:00")
        for v in ("point_kdown", "point_kup", "point_ldown", "point_lup", "point_sunlit", "point_surface_temperature",
                  "point_air_temperature"):
            assert np.isfinite(ds[v].values).all(), v
        # the wall west of the street hides sky: less sky longwave, more from the warm wall; the open
        # point's upward sensor sees sky only
        # the sun below the horizon over the whole step: no beam, not sunlit
        ends = pd.DatetimeIndex(np.concatenate([b[:, 0], b[:, 1]])).tz_localize("UTC")
        _, el = solar_position(ends, SITE["latitude"], SITE["longitude"])
        night = (el[:48] < 0) & (el[48:] < 0)
        assert night.sum() >= 10 and (ds.point_sunlit.values[night] == 0).all()
        assert (ds.point_kdown.values[night] == 0).all()
        assert ds.surface_temperature_daily_mean.dims == ("day", "y", "x") and ds.sizes["day"] == 2
        assert ds.surface_temperature_daily_max.values[0, 15, 27] >= ds.surface_temperature_daily_mean.values[0, 15, 27]


def test_a_point_outside_the_dsm_or_on_a_building_is_an_error(tmp_path, weather):
    h = np.full((12, 12), 10.0)
    dsm = write_raster(tmp_path / "flat.tif", h)
    out = {"points": [{"name": "far", "x": 5000.0, "y": 2000.0 - 5.0}]}
    with pytest.raises(InputFileError, match=r"output.points: point 'far' at x=5000.00.*is outside the DSM"):
        prepare(thermal_config(tmp_path, dsm, weather, output=out))
    lc = write_raster(tmp_path / "lc.tif", np.where(np.arange(12)[None, :] < 6, 2, 1) * np.ones((12, 1)),
                      dtype="uint8", nodata=None)
    out = {"points": [{"name": "roof", "x": 1002.5, "y": 1995.5}]}
    with pytest.raises(InputFileError, match=r"point 'roof' \(row 4, col 2\) is on a building"):
        prepare(thermal_config(tmp_path, dsm, weather, output=out, landcover=str(lc)))


def test_spinup_repeats_the_first_day_when_the_file_starts_with_the_period(tmp_path):
    recs = [r for r in demo.design_weather() if r[2] in (15, 16)]  # June 15-16 only
    w = write_epw(tmp_path / "two_days.epw", recs, lat=SITE["latitude"], lon=SITE["longitude"])
    dsm = write_raster(tmp_path / "flat.tif", np.full((8, 8), 10.0))
    scene = prepare(thermal_config(tmp_path, dsm, w))
    assert scene.heat.repeated_days == 2
    assert any("2 spin-up day(s) repeat the period's first day" in n for n in scene.warnings)
    f = scene.heat.forcing
    assert len(f) == 24 * 4 and f.recorded.sum() == 48
    np.testing.assert_array_equal(f.ta[:24], f.ta[48:72])  # a spin-up day is the first day again


def test_unknown_land_cover_codes_are_named_with_their_cells(tmp_path, weather):
    dsm = write_raster(tmp_path / "flat.tif", np.full((6, 6), 10.0))
    codes = np.ones((6, 6))
    codes[2, 3] = 9
    lc = write_raster(tmp_path / "lc.tif", codes, dtype="uint8", nodata=None)
    with pytest.raises(InputFileError, match=r"lc.tif: unknown land-cover code\(s\) 9 at \(row, col\) \(2, 3\)"):
        prepare(thermal_config(tmp_path, dsm, weather, landcover=str(lc)))
    other = write_raster(tmp_path / "small.tif", np.ones((5, 6)), dtype="uint8", nodata=None)
    with pytest.raises(InputFileError, match=r"small.tif: the land-cover raster is 5 x 6 cells, the DSM 6 x 6"):
        prepare(thermal_config(tmp_path, dsm, weather, landcover=str(other)))


def test_thermal_results_rank_coolest_first(tmp_path, weather):
    dsm = write_raster(tmp_path / "flat.tif", np.full((24, 24), 10.0))
    crown = write_obj(tmp_path / "crown.obj", [("leaves", box_faces(1004, 1020, 1980, 1996, 14, 18))])
    cfg = thermal_config(tmp_path, dsm, weather, configurations=[{"name": "baseline"},
                                                                 {"name": "shade", "obj": [str(crown)]}],
                         output={"maps": True})
    run(cfg, echo=lambda *_: None, warn=lambda *_: None)
    # the pictures: the shortwave maps, the ranking and the surface temperatures
    assert all((tmp_path / "out" / f).read_bytes()[:4] == b"\x89PNG" for f in ("maps.png", "ranking.png", "heat_maps.png"))
    table = pd.read_csv(tmp_path / "out" / "ranking.csv")
    assert list(table.columns)[-2:] == ["mean_surface_temperature_C", "delta_surface_temperature_K"]
    assert list(table["name"]) == ["shade", "baseline"]  # the shaded ground is cooler
    assert table["delta_surface_temperature_K"].iloc[0] < -0.5
    assert table["delta_surface_temperature_K"].iloc[1] == 0.0


def test_memory_estimate_counts_the_thermal_march(tmp_path, weather, monkeypatch):
    dsm = write_raster(tmp_path / "flat.tif", np.full((60, 60), 10.0))
    plain = config(tmp_path, dsm, [{"name": "bare"}], site=SITE, period=PERIOD,
                   irradiance={"model": "weather", "file": str(weather)})
    # 3,600 cells: 7.2 MB of DSM, 14.4 MB more for the march (and 2.4 B per cell and sun render)
    monkeypatch.setenv("UHI_SIM_MEMORY_LIMIT", str(400 * 2**20 + 12 * 2**20))
    prepare(parse_config(plain))  # fits without the thermal effects
    with pytest.raises(ConfigError, match=r"thermal march: 3,600 cells, 32 sun renders kept"):
        prepare(thermal_config(tmp_path, dsm, weather))


def test_plan_estimates_the_thermal_effects_too(tmp_path, weather):
    dsm = write_raster(tmp_path / "flat.tif", np.full((16, 16), 10.0))
    data = config(tmp_path, dsm, [{"name": "bare"}], site=SITE, period=PERIOD,
                  irradiance={"model": "weather", "file": str(weather)}, effects=["surface_temperature"],
                  sky={"directions": 32})
    path = tmp_path / "heat.yaml"
    path.write_text(yaml.safe_dump(data))
    res = CliRunner().invoke(cli, ["plan", str(path)])
    assert res.exit_code == 0, res.output
    assert "thermal: per configuration, view factors of the" in res.output
    line = next(s for s in res.output.splitlines() if "+ the thermal effects: about" in s)
    assert "s of view factors and" in line and "faces traced and stepped now" in line
