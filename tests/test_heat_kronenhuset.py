"""The thermal model at SOLWEIG's validation site, the Kronenhuset courtyard (Gothenburg, 2005-10-07):
the station's modelled fluxes at 1.1 m against the measured ones, hour by hour, through the whole
pipeline (config -> run -> NetCDF). Needs ../shared/real-data/gothenburg-kronenhuset (GPL, not shipped)."""

from __future__ import annotations

import pandas as pd
import pytest
import xarray as xr

from benchmarks._common import GOTHENBURG
from uhi_sim.bench import kronenhuset as kr
from uhi_sim.config import parse_config
from uhi_sim.run import run

pytestmark = [pytest.mark.realdata, pytest.mark.slow,
              pytest.mark.skipif(not (GOTHENBURG / "measurements_kr.csv").is_file(), reason="Kronenhuset data absent")]


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    """(modelled, measured) hourly frames at the station, indexed by the interval's UTC start."""
    out = tmp_path_factory.mktemp("kr")
    cfg = parse_config(kr.config_dict(GOTHENBURG.resolve(), out), base_dir=out)
    run(cfg, echo=lambda *_: None, warn=lambda *_: None)
    with xr.open_dataset(out / "run" / "courtyard.nc") as ds:
        start = pd.DatetimeIndex(ds.time_bnds.values[:, 0]).tz_localize("UTC")
        model = pd.DataFrame({k: ds[v].isel(point=0).values.astype(float) for k, v in kr.COMPONENTS.items()},
                             index=pd.DatetimeIndex(start, name="start"))
        assert list(ds.point_name.values) == ["Kronenhuset courtyard measurement station"]
    return model, kr.measured(GOTHENBURG)


def test_station_fluxes_at_least_as_good_as_solweig(station):
    model, meas = station
    e = kr.errors(model, meas)
    assert all(v["n"] == 12 for v in e.values())  # hours 07-18, each with its met row
    # SOLWEIG on the same day (its current release): Kdown RMSE 47-51, Kup 6.6, Ldown bias +39-45
    assert e["Kdown"]["rmse"] < 47.0
    assert e["Kup"]["rmse"] < 6.6
    assert e["Ldown"]["bias"] < 45.0
    assert e["Lup"]["rmse"] < 20.0
    # the shaded courtyard: the hours ending 15 and 16 are the ones with direct sun, as measured
    sunny = model.index[(model["Kdown"] - meas["Kdown"].reindex(model.index)).notna() & (model["Kdown"] > 90)]
    assert sorted(((sunny + pd.Timedelta(hours=kr.TZ_HOURS + 1)).hour).tolist()) == [15, 16]


@pytest.mark.xfail(strict=True, reason="issue 20's goals: the measured Ldown needs a sky emissivity (~0.72 at noon) "
                   "below every clear-sky model's (0.79-0.83); see docs/accuracy.md")
def test_station_reaches_the_issue_goals(station):
    model, meas = station
    e = kr.errors(model, meas)
    assert e["Lup"]["rmse"] <= kr.GOALS["Lup_rmse"]
    assert abs(e["Ldown"]["bias"]) <= kr.GOALS["Ldown_abs_bias"]
