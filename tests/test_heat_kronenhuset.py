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
        model = pd.DataFrame({k: ds[v].isel(point=0).values.astype(float) for k, v in kr.ALL.items()},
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
    # issue 21: Tmrt of the standing person, under SOLWEIG's current release on this day (6.0-6.7 K)
    assert e["Tmrt"]["rmse"] < 6.0
    assert abs(e["Tmrt"]["bias"]) < 5.0
    # the lateral sensors face grid north, east, south, west as the instruments did: the south-facing one
    # gets the afternoon sun, the north-facing one never the beam
    assert e["Ks"]["rmse"] < 40.0 and e["Kn"]["rmse"] < 40.0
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


@pytest.mark.xfail(strict=True, reason="issue 21's Tmrt goals (RMSE <= 4.8 K, |bias| <= 2 K): the file's measured Tmrt "
                   "is 3.1 K (RMSE 3.9 K) below the six-direction formula applied to the station's own measured "
                   "fluxes, so even a model that reproduced every flux would miss the bias; see docs/accuracy.md")
def test_station_tmrt_reaches_the_issue_goals(station):
    model, meas = station
    e = kr.errors(model, meas)
    assert e["Tmrt"]["rmse"] <= kr.GOALS["Tmrt_rmse"]
    assert abs(e["Tmrt"]["bias"]) <= kr.GOALS["Tmrt_abs_bias"]


def test_the_formula_on_the_measured_fluxes_is_not_the_files_measured_tmrt():
    """The reference row of the bench: the six-direction Tmrt of the measured fluxes sits 3-8 K above the
    file's measured Tmrt at every hour but the last two (the file's Tmrt is not this formula's)."""
    meas = kr.measured(GOTHENBURG)
    e = kr.errors(kr.formula_tmrt(meas).to_frame(), meas, ("Tmrt",))["Tmrt"]
    assert e["n"] == 12
    assert 2.5 < e["bias"] < 3.5 and 3.5 < e["rmse"] < 4.5
