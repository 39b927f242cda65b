"""Sky longwave when the weather file has none: the clear-sky emissivity models against their
published formulas worked by hand, physical properties (emissivity in (0, 1], monotone in vapour
pressure, overcast = black body at air temperature), Crawford & Duchon's cloud fraction, and
SOLWEIG's clearness index and night-time cloudiness."""

from __future__ import annotations

import numpy as np
import pytest

from uhi_sim.errors import ConfigError
from uhi_sim.skylongwave import (
    SKY_MODELS,
    STEFAN_BOLTZMANN,
    cloud_fraction,
    hold_through_night,
    sky_emissivity,
    sky_longwave,
    solweig_clear_sky_ghi,
    solweig_clearness_index,
    solweig_cloud_fraction,
    vapour_pressure,
)

T15 = 288.15  # [K]


def test_vapour_pressure_published_saturation_values():
    # saturation vapour pressure over water: 6.11 hPa at 0 degC, 23.37 hPa at 20 degC (WMO-No. 8 tables)
    np.testing.assert_allclose(vapour_pressure([0.0, 20.0], 100.0), [6.107, 23.37], atol=0.02)
    assert vapour_pressure(20.0, 50.0) == pytest.approx(vapour_pressure(20.0, 100.0) / 2)


def test_clear_sky_models_against_their_formulas_by_hand():
    e = 10.0  # [hPa] at 15 degC
    # Prata (1996): w = 46.5 * 10 / 288.15 = 1.613743; sqrt(1.2 + 3 w) = 2.457891;
    # 1 - 2.613743 * exp(-2.457891) = 1 - 2.613743 * 0.085616 = 0.776224
    assert SKY_MODELS["prata"](T15, e) == pytest.approx(0.776224, abs=2e-6)
    # dry air: 1 - exp(-sqrt(1.2)) = 0.665609
    assert SKY_MODELS["prata"](T15, 0.0) == pytest.approx(0.665609, abs=2e-6)
    # Brutsaert (1975): 1.24 (10 / 288.15)^(1/7) = 1.24 * 0.618704 = 0.767193
    assert SKY_MODELS["brutsaert"](T15, e) == pytest.approx(0.767193, abs=2e-6)
    # Idso (1981): 0.70 + 5.95e-5 * 10 * exp(1500 / 288.15) = 0.70 + 5.95e-4 * 182.294 = 0.808465
    assert SKY_MODELS["idso"](T15, e) == pytest.approx(0.808465, abs=2e-6)
    # Swinbank (1963): L = 5.31e-13 * 288.15^6 = 303.95 W m-2 whatever the humidity
    np.testing.assert_allclose(sky_longwave(15.0, [20.0, 90.0], "swinbank"), 303.95, atol=0.01)


@pytest.mark.parametrize("model", list(SKY_MODELS))
def test_emissivity_is_physical(model):
    ta = np.linspace(-30.0, 45.0, 31)[:, None]
    rh = np.linspace(1.0, 100.0, 25)[None, :]
    eps = sky_emissivity(ta, rh, model)
    assert (eps > 0).all() and (eps <= 1).all()
    assert (np.diff(eps, axis=1) >= 0).all()  # never falls as the vapour pressure rises
    if model != "swinbank":
        assert (np.diff(eps, axis=1)[eps[:, 1:] < 1] > 0).all()  # and rises where it is not capped
    # overcast: a black body at air temperature, whatever the clear sky
    np.testing.assert_allclose(sky_longwave(ta, rh, model, cloud_fraction=1.0),
                               np.broadcast_to(STEFAN_BOLTZMANN * (ta + 273.15) ** 4, eps.shape), rtol=1e-14)
    # clear and half cloudy (Crawford & Duchon eq. 20: linear in the cloud fraction)
    clear = sky_longwave(ta, rh, model)
    half = sky_longwave(ta, rh, model, cloud_fraction=0.5)
    np.testing.assert_allclose(half, (clear + STEFAN_BOLTZMANN * (ta + 273.15) ** 4) / 2, rtol=1e-13)


def test_plausible_magnitude():
    # a mild humid night (15 degC, 70 %): clear-sky longwave 300-340 W m-2 for every model
    for model in SKY_MODELS:
        assert 290 < sky_longwave(15.0, 70.0, model) < 345, model


def test_unknown_model_lists_the_choices():
    with pytest.raises(ConfigError, match="longwave.sky_model: unknown model 'angstrom'; choose one of prata, "
                                          "brutsaert, swinbank, idso"):
        sky_longwave(15.0, 50.0, "angstrom")


def test_crawford_duchon_cloud_fraction_and_night():
    clf = cloud_fraction([300.0, 700.0, 0.0, 10.0, np.nan], [600.0, 650.0, 0.0, 0.0, 100.0])
    np.testing.assert_allclose(clf, [0.5, 0.0, np.nan, np.nan, np.nan])
    held = hold_through_night([np.nan, 0.2, np.nan, np.nan, 0.6, np.nan])
    np.testing.assert_allclose(held, [0.0, 0.2, 0.2, 0.2, 0.6, 0.6])
    assert hold_through_night([np.nan], initial=0.3).tolist() == [0.3]


def test_solweig_clear_sky_by_hand():
    # zenith 60, June 21 (day 172), 20 degC, 50 %, 1013 hPa, 57.7 N (Smith's G 2.67):
    # m = 17.5 / sqrt(307) = 0.998779; Trpg = 1.021 - 0.084 sqrt(m * 1.012337) = 0.936535;
    # dew point 9.2543 degC = 48.658 degF; u = exp(0.1133 - ln 3.67 + 0.0393 * 48.658) = 2.06553;
    # Tw = 1 - 0.077 (u m)^0.3 = 0.904315; Tar = 0.935^m = 0.935077; D = sqrt(0.967323) = 0.983526;
    # I0 = 1370 * 0.5 * Trpg * Tw * D * Tar = 533.54 W m-2
    i0 = solweig_clear_sky_ghi(60.0, 172, 20.0, 50.0, 1013.0, 57.7)
    assert i0 == pytest.approx(533.54, rel=3e-4)
    assert solweig_clear_sky_ghi(60.0, 172, 20.0, 50.0, np.nan, 57.7) == pytest.approx(i0)  # 1013 when missing
    assert solweig_clear_sky_ghi(95.0, 172, 20.0, 50.0, 1013.0, 57.7) == 0.0
    # CI = 400 / I0 + 1 - (0.1473 ln 30 + 0.3454) = 0.74971 + 0.153604 = 0.90331
    ci = solweig_clearness_index([400.0, 900.0, 0.0], [60.0, 60.0, 95.0], 172, 20.0, 50.0, 1013.0, 57.7)
    assert ci[0] == pytest.approx(0.90331, abs=3e-4) and ci[1] == 1.0 and np.isnan(ci[2])


def test_solweig_cloudiness_holds_through_the_night():
    # night, clear day, cloudy evening, night, night: 0 until the first daytime step; CI >= 0.95 is clear
    zen = np.array([100.0, 60.0, 80.0, 100.0, 110.0])
    ghi = np.array([0.0, 600.0, 20.0, 0.0, 0.0])
    ci = solweig_clearness_index(ghi, zen, 172, 20.0, 50.0, 1013.0, 57.7)
    clf = solweig_cloud_fraction(ghi, zen, 172, 20.0, 50.0, 1013.0, 57.7)
    assert clf[0] == 0.0 and clf[1] == 0.0 and ci[1] == 1.0
    assert 0 < clf[2] < 1 and clf[2] == pytest.approx(1 - ci[2])
    assert clf[3] == clf[4] == clf[2]
