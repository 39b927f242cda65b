"""Incoming longwave radiation from the sky, for steps whose weather file has none.

``L = eps_all sigma Ta^4`` on a horizontal plane open to the whole sky, with the all-sky emissivity
of Crawford & Duchon (1999), J. Appl. Meteorol. 38:474-480, eq. 20:
``eps_all = clf + (1 - clf) eps_clear`` (clouds radiate as black bodies at air temperature), where
``clf`` [0-1] is the cloud fraction and ``eps_clear`` a named clear-sky emissivity model (key
``longwave.sky_model``; ``Ta`` [K], ``e`` the vapour pressure [hPa]):

* ``prata``: Prata (1996), QJRMS 122:1127-1151, eq. 21: ``w = 46.5 e / Ta`` [g cm-2],
  ``eps = 1 - (1 + w) exp(-(1.2 + 3.0 w)^0.5)``; SOLWEIG's model.
* ``brutsaert``: Brutsaert (1975), Water Resour. Res. 11:742-744: ``eps = 1.24 (e / Ta)^(1/7)``.
* ``swinbank``: Swinbank (1963), QJRMS 89:339-348: ``L = 5.31e-13 Ta^6`` W m-2, i.e.
  ``eps = 5.31e-13 Ta^2 / sigma`` (no humidity).
* ``idso``: Idso (1981), Water Resour. Res. 17:295-304: ``eps = 0.70 + 5.95e-5 e exp(1500 / Ta)``.

Each is capped at 1 (Swinbank above ~327 K and Idso in hot humid air exceed it). The vapour pressure
is ``e = 6.107 10^(7.5 T / (237.3 + T)) RH / 100`` (Tetens 1930, with ``T`` [degC]; the form and
coefficients SOLWEIG uses), ``sigma`` = 5.670374419e-8 W m-2 K-4 (CODATA 2018; SOLWEIG: 5.67051e-8).

**Cloud fraction.** :func:`cloud_fraction` is Crawford & Duchon's ``clf = 1 - s``, ``s`` the ratio of
measured to clear-sky global irradiance (daytime only); :func:`hold_through_night` carries the last
daytime value through the night. :func:`solweig_cloud_fraction` is what SOLWEIG does (Lindberg,
Holmer & Thorsson 2008, Int J Biometeorol 52:697-713; Jonsson et al. 2006; code: umep-rust
``clearnessindex_2013b.py``, ``Solweig_2025a_calc`` / ``pipeline.rs`` and ``timeseries.py``), which this
module reproduces as follows:

1. clear-sky global irradiance ``I0 = Itoa cos z D Trpg Tw Tar`` (Crawford & Duchon 1999 after Meyers
   & Dale 1983), with SOLWEIG's expressions: ``Itoa = 1370`` W m-2; ``D`` = the square root of
   Partridge & Platt's (1975) Earth-Sun distance series; air mass ``m = 35 cos z (1224 cos^2 z + 1)^-0.5``
   (SOLWEIG's form, which is Meyers & Dale's ``35 (1224 cos^2 z + 1)^-0.5`` times ``cos z``);
   ``Trpg = 1.021 - 0.084 (m (0.000949 p + 0.051))^0.5`` (``p`` [hPa], 1013 when missing);
   ``Tw = 1 - 0.077 (u m)^0.3`` with precipitable water ``u = exp(0.1133 - ln(G + 1) + 0.0393 Td)``
   (``Td`` the dew point [degF], Magnus 17.27 / 237.7; ``G`` Smith's (1966) coefficient by |latitude|
   band and season, table :data:`SMITH_G`, northern-hemisphere seasons whatever the hemisphere, as
   SOLWEIG); ``Tar = 0.935^m``;
2. clearness ``CI = ghi / I0 + 1 - (0.1473 ln(90 - zenith_deg) + 0.3454)`` (Lindberg et al. 2008's
   low-sun correction), computed when the sun is up (zenith < 90 deg), set to 1 where above 1,
   undefined (NaN ``ghi``, ``I0 = 0``) or the elevation is below 0.01 deg (SOLWEIG's guard);
3. at night (sun down) the last daytime ``CI`` holds (umep-rust: "the last daytime CI value
   persists"); before the first daytime step ``CI = 1``;
4. ``clf = 1 - CI`` where ``CI < 0.95``, else 0 (SOLWEIG's ``if CI < 0.95: c = 1 - CI``), then
   eq. 20 above with Prata's clear sky: SOLWEIG's sky term for a point with a sky view factor of 1.
"""

from __future__ import annotations

import numpy as np

from uhi_sim.errors import ConfigError

#: [W m-2 K-4] CODATA 2018
STEFAN_BOLTZMANN = 5.670374419e-8
#: [K] 0 degC
KELVIN = 273.15


def vapour_pressure(ta_c, rh):
    """(n,) float64 [hPa]: water vapour pressure from air temperature [degC] and relative humidity [%]
    (Tetens 1930, SOLWEIG's coefficients)."""
    ta_c = np.asarray(ta_c, dtype=np.float64)
    return 6.107 * 10.0 ** (7.5 * ta_c / (237.3 + ta_c)) * np.asarray(rh, dtype=np.float64) / 100.0


def _prata(tk, e):
    w = 46.5 * e / tk
    return 1.0 - (1.0 + w) * np.exp(-np.sqrt(1.2 + 3.0 * w))


def _brutsaert(tk, e):
    return 1.24 * (e / tk) ** (1.0 / 7.0)


def _swinbank(tk, e):
    return 5.31e-13 * tk ** 2 / STEFAN_BOLTZMANN + 0.0 * e


def _idso(tk, e):
    return 0.70 + 5.95e-5 * e * np.exp(1500.0 / tk)


#: name -> clear-sky emissivity (Ta [K], e [hPa]) -> [1], before the cap at 1
SKY_MODELS = {"prata": _prata, "brutsaert": _brutsaert, "swinbank": _swinbank, "idso": _idso}


def sky_emissivity(ta_c, rh, model: str):
    """(n,) float64 [1]: clear-sky emissivity of the atmosphere, in (0, 1].

    Parameters
    ----------
    ta_c : (n,) float
        [degC] air temperature (screen height).
    rh : (n,) float
        [%] relative humidity.
    model : str
        One of :data:`SKY_MODELS`.

    Raises
    ------
    ConfigError
        Unknown model (key ``longwave.sky_model``; the message lists the choices).
    """
    if model not in SKY_MODELS:
        raise ConfigError(f"longwave.sky_model: unknown model {model!r}; choose one of {', '.join(SKY_MODELS)}")
    tk = np.asarray(ta_c, dtype=np.float64) + KELVIN
    return np.minimum(SKY_MODELS[model](tk, vapour_pressure(ta_c, rh)), 1.0)


def sky_longwave(ta_c, rh, model: str, cloud_fraction=None):
    """(n,) float64 [W m-2]: longwave irradiance from the whole sky on a horizontal plane.

    Parameters
    ----------
    ta_c : (n,) float
        [degC] air temperature.
    rh : (n,) float
        [%] relative humidity.
    model : str
        Clear-sky emissivity model, one of :data:`SKY_MODELS`.
    cloud_fraction : (n,) float or None
        [1] in [0, 1] (Crawford & Duchon 1999 eq. 20); None: clear sky. NaN gives NaN.
    """
    eps = sky_emissivity(ta_c, rh, model)
    if cloud_fraction is not None:
        clf = np.clip(np.asarray(cloud_fraction, dtype=np.float64), 0.0, 1.0)
        eps = clf + (1.0 - clf) * eps
    return eps * STEFAN_BOLTZMANN * (np.asarray(ta_c, dtype=np.float64) + KELVIN) ** 4


def cloud_fraction(ghi, ghi_clear):
    """(n,) float64 [1]: Crawford & Duchon's (1999) cloud fraction ``1 - ghi / ghi_clear`` in [0, 1].

    Parameters
    ----------
    ghi : (n,) float
        [W m-2] measured global horizontal irradiance.
    ghi_clear : (n,) float
        [W m-2] clear-sky global horizontal irradiance at the same steps.

    Returns
    -------
    (n,) float64
        NaN where ``ghi_clear <= 0`` or either is NaN (night: see :func:`hold_through_night`).
    """
    ghi = np.asarray(ghi, dtype=np.float64)
    clear = np.asarray(ghi_clear, dtype=np.float64)
    day = np.isfinite(ghi) & np.isfinite(clear) & (clear > 0)
    ratio = np.divide(ghi, clear, out=np.full(np.broadcast(ghi, clear).shape, np.nan), where=day)
    return np.where(day, np.clip(1.0 - ratio, 0.0, 1.0), np.nan)


def hold_through_night(values, initial: float = 0.0):
    """(n,) float64: ``values`` (a time series in step order) with each NaN replaced by the last
    finite value before it, and leading NaNs by ``initial`` (the last daytime cloudiness holds through
    the night; a series that starts at night starts clear, as SOLWEIG)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    idx = np.where(np.isfinite(v), np.arange(v.size), -1)
    last = np.maximum.accumulate(idx) if v.size else idx
    return np.where(last >= 0, v[np.maximum(last, 0)], initial)


#: Smith (1966) via Meyers & Dale (1983): G by |latitude| band [deg, upper bound] and season
#: (day of year in (335, 60], (60, 152], (152, 244], (244, 335]), as SOLWEIG's clearnessindex_2013b
SMITH_G = ((10.0, (3.37, 2.85, 2.80, 2.64)), (20.0, (2.99, 3.02, 2.70, 2.93)), (30.0, (3.60, 3.00, 2.98, 2.93)),
           (40.0, (3.04, 3.11, 2.92, 2.94)), (50.0, (2.70, 2.95, 2.77, 2.71)), (60.0, (2.52, 3.07, 2.67, 2.93)),
           (70.0, (1.76, 2.69, 2.61, 2.61)), (80.0, (1.60, 1.67, 2.24, 2.63)), (90.1, (1.11, 1.44, 1.94, 2.02)))
#: [W m-2] SOLWEIG's solar constant in clearnessindex_2013b
SOLWEIG_ITOA = 1370.0
#: SOLWEIG: conditions with CI >= this are clear (no cloud correction)
SOLWEIG_CLEAR_CI = 0.95


def _smith_g(latitude: float, doy):
    band = next(g for top, g in SMITH_G if abs(latitude) < top)
    doy = np.asarray(doy)
    season = np.select([(doy > 60) & (doy <= 152), (doy > 152) & (doy <= 244), (doy > 244) & (doy <= 335)],
                       [1, 2, 3], 0)
    return np.asarray(band)[season]


def solweig_clear_sky_ghi(zenith_deg, doy, ta_c, rh, pressure, latitude: float):
    """(n,) float64 [W m-2]: SOLWEIG's clear-sky global irradiance ``I0`` (step 1 of the module
    docstring); 0 with the sun down.

    Parameters
    ----------
    zenith_deg : (n,) float
        [deg] solar zenith.
    doy : (n,) int
        Day of the year (1-366).
    ta_c, rh : (n,) float
        [degC], [%].
    pressure : (n,) float or None
        [hPa]; None or NaN: 1013 hPa (SOLWEIG).
    latitude : float
        [deg] of the site.
    """
    zen = np.radians(np.asarray(zenith_deg, dtype=np.float64))
    cosz = np.cos(zen)
    p = np.full(np.shape(cosz), 1013.0) if pressure is None else np.asarray(pressure, dtype=np.float64)
    p = np.where(np.isfinite(p), p, 1013.0)
    phi = np.maximum(np.asarray(rh, dtype=np.float64) / 100.0, 0.01)  # SOLWEIG's guard against log(0)
    ta = np.asarray(ta_c, dtype=np.float64)
    b = 2.0 * np.pi * np.asarray(doy, dtype=np.float64) / 365.0
    d = np.sqrt(1.00011 + 0.034221 * np.cos(b) + 0.001280 * np.sin(b) + 0.000719 * np.cos(2 * b)
                + 0.000077 * np.sin(2 * b))
    up = cosz > 0
    m = 35.0 * cosz * (1224.0 * cosz ** 2 + 1.0) ** -0.5
    trpg = 1.021 - 0.084 * np.sqrt(np.where(up, m, 0.0) * (0.000949 * p + 0.051))
    gamma = 17.27 * ta / (237.7 + ta) + np.log(phi)
    td_f = 237.7 * gamma / (17.27 - gamma) * 1.8 + 32.0
    u = np.exp(0.1133 - np.log(_smith_g(latitude, doy) + 1.0) + 0.0393 * td_f)
    tw = 1.0 - 0.077 * (u * np.where(up, m, 0.0)) ** 0.3
    tar = 0.935 ** m
    return np.where(up, SOLWEIG_ITOA * cosz * trpg * tw * d * tar, 0.0)


def solweig_clearness_index(ghi, zenith_deg, doy, ta_c, rh, pressure, latitude: float):
    """(n,) float64 [1]: SOLWEIG's clearness index ``CI`` (steps 1-2 of the module docstring) in
    (-inf, 1]; NaN with the sun down (zenith >= 90 deg). Parameters as
    :func:`solweig_clear_sky_ghi`, and ``ghi`` [W m-2]."""
    zenith = np.asarray(zenith_deg, dtype=np.float64)
    i0 = solweig_clear_sky_ghi(zenith, doy, ta_c, rh, pressure, latitude)
    day = zenith < 90.0
    ok = (90.0 - zenith >= 0.01) & (i0 > 0)
    corr = 0.1473 * np.log(np.where(ok, 90.0 - zenith, 1.0)) + 0.3454
    ci = np.asarray(ghi, dtype=np.float64) / np.where(ok, i0, 1.0) + (1.0 - corr)
    ci = np.where(ok & np.isfinite(ci), np.minimum(ci, 1.0), 1.0)
    return np.where(day, ci, np.nan)


def solweig_cloud_fraction(ghi, zenith_deg, doy, ta_c, rh, pressure, latitude: float):
    """(n,) float64 [1]: SOLWEIG's cloud fraction for the sky longwave (steps 1-4 of the module
    docstring), a time series in step order: ``1 - CI`` where ``CI < 0.95``, else 0; the last daytime
    value through the night, 0 before the first daytime step. Use with ``sky_longwave(..., "prata",
    cloud_fraction=...)`` for SOLWEIG's sky. Parameters as :func:`solweig_clearness_index`."""
    ci = hold_through_night(solweig_clearness_index(ghi, zenith_deg, doy, ta_c, rh, pressure, latitude), 1.0)
    return np.where(ci < SOLWEIG_CLEAR_CI, 1.0 - ci, 0.0)
