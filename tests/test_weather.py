"""Real weather: DNI and DHI from an EPW file (written here), interval labelling, year mapping."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from scenes import config, write_epw, write_raster
from uhi_sim.config import parse_config
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.weather import read_weather, step_means


def _day(year, month, day, dni, dhi):
    """24 hour-ending records of one day; dni/dhi: callables of the record's hour (1..24)."""
    return [(year, month, day, h, dni(h), dhi(h)) for h in range(1, 25)]


@pytest.fixture
def epw(tmp_path):
    """Two days (June 15-16, labelled 2001), UTC+1: DNI = 10 x hour, DHI = hour."""
    recs = _day(2001, 6, 15, lambda h: 10.0 * h, float) + _day(2001, 6, 16, lambda h: 10.0 * h, float)
    return write_epw(tmp_path / "w.epw", recs, tz=1.0)


def _means(epw, start, step, periods=1):
    starts = pd.date_range(pd.Timestamp(start, tz="UTC"), periods=periods, freq=step)
    return step_means(read_weather(epw), starts, pd.Timedelta(step))


def test_hour_ending_records_in_local_standard_time(epw):
    # UTC 00:00-01:00 is 01:00-02:00 at UTC+1: the record labelled hour 2 (the hour ending 02:00)
    dni, dhi = _means(epw, "2026-06-15T00:00", "1h", periods=24)
    np.testing.assert_allclose(dni[:23], 10.0 * (np.arange(23) + 2))
    np.testing.assert_allclose(dhi[:23], np.arange(23) + 2.0)
    assert dni[23] == 10.0  # UTC 23:00 is 00:00-01:00 on June 16: hour 1


def test_steps_shorter_and_longer_than_an_hour(epw):
    dni, _ = _means(epw, "2026-06-15T00:15", "15min")
    assert dni[0] == pytest.approx(20.0)  # inside the record of hour 2
    dni, _ = _means(epw, "2026-06-15T00:30", "1h")
    assert dni[0] == pytest.approx(25.0)  # half of hour 2, half of hour 3
    dni, _ = _means(epw, "2026-06-15T00:00", "3h")
    assert dni[0] == pytest.approx(30.0)  # mean of hours 2, 3, 4


def test_file_year_maps_onto_any_period_year_and_across_new_year(tmp_path):
    recs = _day(1997, 12, 31, lambda h: 100.0, lambda h: 1.0) + _day(2003, 1, 1, lambda h: 300.0, lambda h: 3.0)
    path = write_epw(tmp_path / "ny.epw", recs, tz=0.0)
    dni, dhi = _means(path, "2030-12-31T23:00", "2h")
    assert dni[0] == pytest.approx(200.0) and dhi[0] == pytest.approx(2.0)


def test_leap_day_reuses_february_28(tmp_path):
    path = write_epw(tmp_path / "feb.epw", _day(2001, 2, 28, lambda h: float(h), lambda h: 0.0), tz=0.0)
    dni, _ = _means(path, "2028-02-29T05:00", "1h")
    assert dni[0] == pytest.approx(6.0)


def test_missing_hours_are_an_error_naming_the_step(epw, tmp_path):
    msg = r"no DNI/DHI for the step starting 2026-06-16T23:00.*06-17 00:00 local standard time, UTC\+1"
    with pytest.raises(InputFileError, match=msg):
        _means(epw, "2026-06-16T22:00", "1h", periods=3)
    recs = _day(2001, 6, 15, lambda h: 9999.0 if h == 12 else 5.0, lambda h: 1.0)
    bad = write_epw(tmp_path / "bad.epw", recs)
    with pytest.raises(InputFileError, match="no DNI/DHI"):
        _means(bad, "2026-06-15T11:00", "1h")
    (tmp_path / "junk.epw").write_text("not an epw\n")
    with pytest.raises(InputFileError, match="junk.epw"):
        read_weather(tmp_path / "junk.epw")
    with pytest.raises(InputFileError, match="weather file not found"):
        read_weather(tmp_path / "nope.epw")


def test_cloudy_day_counts_as_cloudy(tmp_path):
    """A clear day then an overcast one (equator, UTC): the overcast day renders nothing and gives no
    beam and no sun hours; its diffuse light still counts (SVF 1 on an open plane)."""
    clear = _day(2001, 3, 20, lambda h: 800.0 if 7 <= h <= 18 else 0.0, lambda h: 100.0 if 7 <= h <= 18 else 0.0)
    cloudy = _day(2001, 3, 21, lambda h: 0.0, lambda h: 200.0 if 7 <= h <= 18 else 0.0)
    epw = write_epw(tmp_path / "w.epw", clear + cloudy)
    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((10, 10)))
    out = {}
    for day in ("2026-03-20", "2026-03-21"):
        data = config(tmp_path / day, dsm, [{"name": "c"}], effects=["direct", "sky", "global"], sky={"directions": 16},
                      period={"start": f"{day}T00:00:00Z", "end": f"{day}T23:59:59Z", "step": "1h"},
                      irradiance={"model": "weather", "file": str(epw)})
        summary = run(parse_config(data), progress=False, echo=lambda *a: None)
        with xr.open_dataset(tmp_path / day / "out" / "c.nc") as ds:
            out[day] = (summary, {k: float(ds[k].mean()) for k in ("sun_hours", "direct_irradiation",
                                                                    "diffuse_irradiation", "global_irradiation")})
            assert "weather file" in ds.attrs["sampling"]
    s_clear, clear_v = out["2026-03-20"]
    s_cloudy, cloudy_v = out["2026-03-21"]
    assert s_cloudy.passes.sun_renders == 0 and s_clear.passes.sun_renders > 0
    assert cloudy_v["sun_hours"] == 0 and cloudy_v["direct_irradiation"] == 0
    assert cloudy_v["diffuse_irradiation"] == pytest.approx(12 * 200.0, rel=1e-6)
    assert clear_v["diffuse_irradiation"] == pytest.approx(12 * 100.0, rel=1e-6)
    assert clear_v["sun_hours"] > 9 and clear_v["direct_irradiation"] > 4000  # 800 W m-2 on a plane, sun up 12 h
    assert cloudy_v["global_irradiation"] == pytest.approx(cloudy_v["diffuse_irradiation"])


def test_weather_config_keys(tmp_path):
    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((4, 4)))
    period = {"start": "2026-06-15T00:00:00Z", "end": "2026-06-16T00:00:00Z", "step": "1h"}
    with pytest.raises(ConfigError, match=r"irradiance: model 'weather' needs 'file"):
        parse_config(config(tmp_path, dsm, [{"name": "a"}], period=period, irradiance={"model": "weather"}))
    with pytest.raises(ConfigError, match="only read with model 'weather'"):
        parse_config(config(tmp_path, dsm, [{"name": "a"}], period=period, irradiance={"file": "x.epw"}))
    with pytest.raises(ConfigError, match="irradiance.model: 'weather' needs a 'period'"):
        parse_config(config(tmp_path, dsm, [{"name": "a"}], irradiance={"model": "weather", "file": "x.epw"}))
    with pytest.raises(ConfigError, match=r"irradiance.model: Input should be 'clearsky' or 'weather'"):
        parse_config(config(tmp_path, dsm, [{"name": "a"}], period=period, irradiance={"model": "tmy"}))
    far = write_epw(tmp_path / "far.epw", _day(2001, 6, 15, lambda h: 0.0, lambda h: 0.0), lat=40.0)
    scene = prepare(parse_config(config(tmp_path, dsm, [{"name": "a"}], period=period,
                                        irradiance={"model": "weather", "file": str(far)})))
    assert any("km from the site" in w for w in scene.warnings)
