"""Global horizontal irradiance split into direct normal and diffuse: closure for every model,
pvlib's models as pvlib computes them, Reindl et al. (1990) against its piecewise formulas by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pvlib
import pytest

from uhi_sim.decomposition import MAX_ZENITH, MODELS, decompose, reindl_diffuse_fraction
from uhi_sim.errors import ConfigError


@pytest.fixture(scope="module")
def day():
    """A day at 57.7 N (Gothenburg), hourly midpoints; GHI from pvlib's clear sky scaled by a
    cloudiness that sweeps the clearness index from overcast to clear."""
    times = pd.date_range("2005-06-21T00:30Z", periods=24, freq="1h")
    loc = pvlib.location.Location(57.7, 11.97)
    zenith = loc.get_solarposition(times)["apparent_zenith"].to_numpy()
    ghi = loc.get_clearsky(times)["ghi"].to_numpy() * np.linspace(0.15, 1.05, 24)
    ta = np.linspace(12.0, 24.0, 24)
    rh = np.linspace(95.0, 35.0, 24)
    return times, zenith, ghi, ta, rh


@pytest.mark.parametrize("model", list(MODELS))
def test_every_model_closes_on_global(day, model):
    times, zenith, ghi, ta, rh = day
    dni, dhi = decompose(ghi, zenith, times, model, ta=ta, rh=rh, pressure=np.full(24, 1005.0))
    np.testing.assert_allclose(dni * np.cos(np.radians(zenith)) + dhi, ghi, atol=1e-9)
    assert (dni >= 0).all() and (dhi >= 0).all() and (dhi <= ghi + 1e-9).all()
    low = zenith > MAX_ZENITH
    assert (dni[low] == 0).all() and np.array_equal(dhi[low], ghi[low])
    assert (dni[~low] > 0).any()


@pytest.mark.parametrize("model", ["erbs", "erbs_driesse", "boland", "orgill_hollands", "louche"])
def test_pvlib_diffuse_models_are_pvlibs(day, model):
    times, zenith, ghi, _, _ = day
    want = getattr(pvlib.irradiance, model)(ghi, zenith, times, max_zenith=MAX_ZENITH)  # louche's default: 90
    dni, dhi = decompose(ghi, zenith, times, model)
    np.testing.assert_allclose(dni, want["dni"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(dhi, want["dhi"], rtol=1e-12, atol=1e-9)


def test_pvlib_beam_models_are_pvlibs(day):
    times, zenith, ghi, _, _ = day
    up = zenith <= MAX_ZENITH
    dni, _ = decompose(ghi, zenith, times, "disc", pressure=np.full(24, 950.0))
    want = pvlib.irradiance.disc(ghi, zenith, times, pressure=95000.0)["dni"].to_numpy()
    np.testing.assert_allclose(dni[up], want[up], rtol=1e-12)
    dni, _ = decompose(ghi, zenith, times, "dirint")
    want = pvlib.irradiance.dirint(pd.Series(ghi, times), pd.Series(zenith, times), times).to_numpy()
    np.testing.assert_allclose(dni[up], np.nan_to_num(want[up]), rtol=1e-12)


def test_reindl_against_the_papers_formulas_by_hand():
    # full correlation, elevation 30 deg (sin 0.5), Ta 20 degC, RH 50 %:
    # kt 0.2:  1.000 - 0.232*0.2 + 0.0239*0.5 - 0.000682*20 + 0.0195*0.5 = 0.96166
    # kt 0.5:  1.329 - 1.716*0.5 + 0.267*0.5 - 0.00357*20 + 0.106*0.5   = 0.5861
    # kt 0.85: 0.426*0.85 - 0.256*0.5 + 0.00349*20 + 0.0734*0.5         = 0.3406
    got = reindl_diffuse_fraction([0.2, 0.5, 0.85], 30.0, 20.0, 50.0)
    np.testing.assert_allclose(got, [0.96166, 0.5861, 0.3406], atol=1e-12)
    # the constraints: interval 1 at most 1.0 (kt 0.05, sun overhead, -10 degC, RH 100 %: 1.0386);
    # interval 2 at least 0.1 (kt 0.75, 10 deg, 35 degC, RH 10 %: -0.0260) and at most 0.97
    # (kt 0.31, 90 deg, -30 degC, RH 100 %: 1.329 - 0.53196 + 0.267 + 0.1071 + 0.106 = 1.27714)
    got = reindl_diffuse_fraction([0.05, 0.75, 0.31], [90.0, 10.0, 90.0], [-10.0, 35.0, -30.0], [100.0, 10.0, 100.0])
    np.testing.assert_allclose(got, [1.0, 0.1, 0.97], atol=1e-12)
    # without Ta/RH, the correlation in kt alone: 1.020 - 0.248*0.2; 1.45 - 1.67*0.5; 0.147
    np.testing.assert_allclose(reindl_diffuse_fraction([0.2, 0.5, 0.9], 30.0), [0.9704, 0.615, 0.147], atol=1e-12)
    mixed = reindl_diffuse_fraction([0.5, 0.5], 30.0, [20.0, np.nan], [50.0, 50.0])
    np.testing.assert_allclose(mixed, [0.5861, 0.615], atol=1e-12)


def test_reindl_in_decompose_uses_pvlibs_clearness_index():
    times = pd.DatetimeIndex([pd.Timestamp("2005-10-07T11:00Z")] * 2)
    zenith = np.array([60.0, 60.0])
    kt = pvlib.irradiance.clearness_index(np.array([150.0, 500.0]), zenith, pvlib.irradiance.get_extra_radiation(times))
    dni, dhi = decompose([150.0, 500.0], zenith, times, "reindl", ta=[15.0, 15.0], rh=[70.0, 70.0])
    np.testing.assert_allclose(dhi / [150.0, 500.0], reindl_diffuse_fraction(kt, 30.0, 15.0, 70.0), rtol=1e-12)


def test_night_missing_and_unknown_models():
    times = pd.date_range("2005-10-07T00:00Z", periods=3, freq="1h")
    dni, dhi = decompose([5.0, np.nan, 0.0], [95.0, 50.0, 40.0], times, "reindl")
    assert dni[0] == 0 and dhi[0] == 5.0 and np.isnan(dni[1]) and np.isnan(dhi[1]) and dni[2] == dhi[2] == 0
    with pytest.raises(ConfigError, match="irradiance.decomposition: unknown model 'perez'; choose one of reindl, "
                                          "erbs, erbs_driesse, boland, orgill_hollands, louche, disc, dirint"):
        decompose([1.0], [10.0], times[:1], "perez")
