"""Direct and diffuse irradiance from global horizontal irradiance alone, by a named model.

Every model returns ``(dni, dhi)`` that close on the global irradiance: ``ghi = dni cos(z) + dhi``
(to rounding), with ``dni = 0`` and ``dhi = ghi`` where the zenith exceeds ``MAX_ZENITH`` (87 deg, pvlib's
default for all its models: near the horizon ``1 / cos z`` turns small errors in the diffuse fraction
into huge beams) or ``ghi <= 0``.

Models (key ``irradiance.decomposition``):

* ``reindl``: Reindl, Beckman & Duffie (1990), "Diffuse fraction correlations", Solar Energy
  45(1):1-7, doi:10.1016/0038-092X(90)90060-P, the correlation in clearness index ``kt``, solar
  elevation ``alpha``, air temperature ``Ta`` [degC] and relative humidity ``phi`` [0-1] (their
  eq. for the "full" set of predictors), with the paper's constraints:

  * ``0 <= kt <= 0.3``: ``1.000 - 0.232 kt + 0.0239 sin(alpha) - 0.000682 Ta + 0.0195 phi``, at most 1.0;
  * ``0.3 < kt < 0.78``: ``1.329 - 1.716 kt + 0.267 sin(alpha) - 0.00357 Ta + 0.106 phi``, in [0.1, 0.97];
  * ``kt >= 0.78``: ``0.426 kt - 0.256 sin(alpha) + 0.00349 Ta + 0.0734 phi``, at least 0.1.

  Where Ta or RH is missing, the paper's correlation in ``kt`` alone (``1.020 - 0.248 kt`` <= 1.0;
  ``1.45 - 1.67 kt`` 0.1..0.97; ``0.147``), as SOLWEIG falls back (its ``diffusefraction.py``, which
  uses the same coefficients but no constraints). ``kt = ghi / (I0 cos z)`` with pvlib's
  extraterrestrial irradiance ``I0`` (Spencer 1971, solar constant 1366.1 W m-2) and pvlib's
  :func:`~pvlib.irradiance.clearness_index` (``cos z >= 0.065``, ``kt <= 2``); SOLWEIG uses
  1370 W m-2 times the square root of the Earth-Sun distance factor, up to 2 % off in ``kt``.
* ``erbs``, ``erbs_driesse``, ``boland``, ``orgill_hollands``, ``louche``: pvlib's diffuse-fraction
  models (:mod:`pvlib.irradiance`), as pvlib returns them with ``max_zenith=87`` (``louche``'s
  own default is 90).
* ``disc``, ``dirint``: pvlib's direct-beam models; ``dhi = ghi - dni cos z`` (as pvlib's
  :func:`~pvlib.irradiance.complete_irradiance`), the beam capped at ``ghi / cos z``. ``dirint`` uses
  the step's neighbours (its ``delta_kt_prime``), so ``times`` should be the period's consecutive steps.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pvlib

from uhi_sim.errors import ConfigError

#: [deg] above this zenith: no beam, all diffuse (pvlib's default max_zenith of its decomposition models)
MAX_ZENITH = 87.0
#: [hPa] standard atmosphere, where a step has no pressure (ISO 2533)
STANDARD_PRESSURE = 1013.25


def _reindl(ghi, zenith, times, ta, rh, pressure):
    kt = pvlib.irradiance.clearness_index(ghi, zenith, pvlib.irradiance.get_extra_radiation(times))
    return None, ghi * reindl_diffuse_fraction(kt, 90.0 - zenith, ta, rh)


def _pvlib_diffuse(name):
    def model(ghi, zenith, times, ta, rh, pressure):
        out = getattr(pvlib.irradiance, name)(ghi, zenith, times, max_zenith=MAX_ZENITH)
        return np.asarray(out["dni"], dtype=np.float64), np.asarray(out["dhi"], dtype=np.float64)
    return model


def _disc(ghi, zenith, times, ta, rh, pressure):
    out = pvlib.irradiance.disc(ghi, zenith, times, pressure=pressure * 100.0, max_zenith=MAX_ZENITH)
    return np.asarray(out["dni"], dtype=np.float64), None


def _dirint(ghi, zenith, times, ta, rh, pressure):
    out = pvlib.irradiance.dirint(pd.Series(ghi, index=times), pd.Series(zenith, index=times), times,
                                  pressure=pressure * 100.0, max_zenith=MAX_ZENITH)
    return np.nan_to_num(np.asarray(out, dtype=np.float64)), None


#: name -> function (ghi, zenith, times, ta, rh, pressure [hPa]) -> (dni or None, dhi or None)
MODELS = {"reindl": _reindl, "erbs": _pvlib_diffuse("erbs"), "erbs_driesse": _pvlib_diffuse("erbs_driesse"),
          "boland": _pvlib_diffuse("boland"), "orgill_hollands": _pvlib_diffuse("orgill_hollands"),
          "louche": _pvlib_diffuse("louche"), "disc": _disc, "dirint": _dirint}


def reindl_diffuse_fraction(kt, elevation_deg, ta_c=None, rh=None):
    """Diffuse fraction ``dhi / ghi`` [1] of Reindl, Beckman & Duffie (1990) (see the module docstring).

    Parameters
    ----------
    kt : (n,) float
        [1] clearness index ``ghi / (I0 cos z)``.
    elevation_deg : (n,) float
        [deg] solar elevation.
    ta_c, rh : (n,) float or None
        [degC] air temperature and [%] relative humidity; where either is None or NaN, the
        correlation in ``kt`` alone.

    Returns
    -------
    (n,) float64
        [1] in [0.1, 1] (``kt`` alone: [0.147, 1]).
    """
    kt = np.asarray(kt, dtype=np.float64)
    n = np.broadcast(kt, elevation_deg).shape
    sin_a = np.sin(np.radians(np.broadcast_to(np.asarray(elevation_deg, dtype=np.float64), n)))
    ta = np.broadcast_to(np.nan if ta_c is None else np.asarray(ta_c, dtype=np.float64), n)
    phi = np.broadcast_to(np.nan if rh is None else np.asarray(rh, dtype=np.float64) / 100.0, n)
    low, mid, high = kt <= 0.3, (kt > 0.3) & (kt < 0.78), kt >= 0.78
    full = np.select([low, mid, high], [
        np.minimum(1.000 - 0.232 * kt + 0.0239 * sin_a - 0.000682 * ta + 0.0195 * phi, 1.0),
        np.clip(1.329 - 1.716 * kt + 0.267 * sin_a - 0.00357 * ta + 0.106 * phi, 0.1, 0.97),
        np.maximum(0.426 * kt - 0.256 * sin_a + 0.00349 * ta + 0.0734 * phi, 0.1)], np.nan)
    kt_only = np.select([low, mid, high], [np.minimum(1.020 - 0.248 * kt, 1.0),
                                           np.clip(1.45 - 1.67 * kt, 0.1, 0.97), np.full(n, 0.147)], np.nan)
    return np.where(np.isfinite(ta) & np.isfinite(phi), full, kt_only)


def decompose(ghi, zenith_deg, times, model: str, ta=None, rh=None, pressure=None) -> tuple[np.ndarray, np.ndarray]:
    """Direct normal and diffuse horizontal irradiance from global horizontal irradiance.

    Parameters
    ----------
    ghi : (n,) float
        [W m-2] global horizontal irradiance (mean over each step).
    zenith_deg : (n,) float
        [deg] solar zenith angle (at each step's midpoint).
    times : (n,) pandas.DatetimeIndex
        The steps' midpoints (day of year for the extraterrestrial irradiance; ``dirint``'s neighbours).
    model : str
        One of :data:`MODELS`.
    ta : (n,) float or None
        [degC] air temperature (``reindl``).
    rh : (n,) float or None
        [%] relative humidity (``reindl``).
    pressure : (n,) float or None
        [hPa] air pressure (``disc``, ``dirint``); None or NaN: 1013.25 hPa.

    Returns
    -------
    dni, dhi : (n,) float64
        [W m-2], with ``ghi = dni cos(zenith) + dhi``; NaN where ``ghi`` is NaN.

    Raises
    ------
    ConfigError
        Unknown model (the message lists the choices; key ``irradiance.decomposition``).
    """
    if model not in MODELS:
        raise ConfigError(f"irradiance.decomposition: unknown model {model!r}; choose one of {', '.join(MODELS)}")
    ghi = np.atleast_1d(np.asarray(ghi, dtype=np.float64))
    zenith = np.broadcast_to(np.asarray(zenith_deg, dtype=np.float64), ghi.shape).copy()
    times = pd.DatetimeIndex(times)
    p = np.full(ghi.shape, STANDARD_PRESSURE) if pressure is None else np.asarray(pressure, dtype=np.float64)
    p = np.where(np.isfinite(p), p, STANDARD_PRESSURE)
    g = np.where(np.isfinite(ghi), ghi, 0.0)
    dni, dhi = MODELS[model](g, zenith, times, ta, rh, p)
    cosz = np.cos(np.radians(zenith))
    beam = (zenith <= MAX_ZENITH) & (g > 0)
    if dni is None:  # a diffuse-fraction model: the beam is the rest
        dhi = np.minimum(np.asarray(dhi, dtype=np.float64), g)
        dni = np.where(beam, (g - dhi) / np.where(beam, cosz, 1.0), 0.0)
    else:  # a beam model (or pvlib's closed pair): the diffuse is the rest
        dni = np.where(beam, np.clip(dni, 0.0, g / np.where(beam, cosz, 1.0)), 0.0)
        dhi = g - dni * cosz
    dhi = np.where(beam, dhi, g)
    bad = ~np.isfinite(ghi)
    return np.where(bad, np.nan, dni), np.where(bad, np.nan, dhi)
