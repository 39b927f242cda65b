"""A standing person's radiation budget, mean radiant temperature and UTCI (effects ``tmrt``, ``utci``).

**Mean radiant temperature** by the six-direction method (Thorsson, Lindberg & Holmer 2007, "Different
methods for estimating the mean radiant temperature in an outdoor urban setting", Int. J. Climatol.
27:1983-1993; Hoeppe 1992) as SOLWEIG computes it (Lindberg, Holmer & Thorsson 2008, Int. J.
Biometeorol. 52:697-713), with the direct beam on a vertical cylinder (Holmer, Lindberg, Rayner &
Thorsson 2015, "How to transform the standing man from a box to a cylinder", ICUC9; UMEP's
``Solweig_2015a_calc.py``, the branch ``cyl == 1 and ani == 0``):

    S_str = a_K (F_cyl K_beam + F_up (K_down + K_up) + F_side (K_n + K_e + K_s + K_w))
          + a_L (F_up (L_down + L_up) + F_side (L_n + L_e + L_s + L_w))

    Tmrt = (S_str / (a_L sigma))^(1/4) - 273.15

``K_beam = DNI cos(elevation)`` times the sun's visibility at the person (the beam on the projected
area of a vertical cylinder per unit area), and the four lateral ``K`` hold everything *but* the
beam (UMEP's ``Kside_veg_v2019a.py``: with ``cyl == 1``, ``KsideI = shadow * radI * cos(altitude)``
and ``KeastI = KsouthI = KwestI = KnorthI = 0``); ``K_down`` keeps the beam on the horizontal, as in
SOLWEIG. Each of the six fluxes is what a flat sensor facing up, down, grid north (+y), east (+x),
south and west receives from the sky, the surfaces at their modelled temperatures and albedos, the
crowns and the ground outside the grid (:mod:`uhi_sim.thermal.exchange`). The constants are
SOLWEIG's for a standing person (its ``constants.py``: ``F_UP_STANDING = 0.06``, ``F_SIDE_STANDING
= 0.22``, ``F_CYL_STANDING = 0.28``; absorptivities 0.70 and 0.97, Hoeppe 1992 and ISO 7726). The
angular weights sum to 1 (2 x 0.06 + 4 x 0.22): in a closed enclosure at uniform temperature T of
emissivity 1, ``S_str = a_L sigma T^4`` and Tmrt = T.

**UTCI** (Jendritzky, de Dear & Havenith 2012, Int. J. Biometeorol. 56:421-428; the operational
procedure of Broede et al. 2012, Int. J. Biometeorol. 56:481-494) through ``pythermalcomfort``'s
vectorised ``utci`` (the polynomial of ``UTCI_a002.f90``). UTCI is defined with the wind speed **at
10 m** (pythermalcomfort's ``v``: "wind speed 10m above ground level"); the index's reference model
brings it to the body's height itself (Broede et al. 2012), so that reduction is part of the index.
The weather file's wind is that 10 m wind (EPW field 21; UMEP met files, whose wind SOLWEIG's
``utci_calculator(Ta, RH, Tmrt, va10m)`` takes as the 10 m wind too), so it enters unchanged: bringing
it to 1.1 m first would apply a profile twice. Calm (below 0.5 m s-1, UTCI's lowest wind) is raised to 0.5 m s-1
(:data:`UTCI_MIN_WIND`, a documented default: the polynomial is not defined below it, and still air at
10 m still moves near a person); every other input outside UTCI's range (``-50 <= Ta <= 50 degC``,
``-30 <= Tmrt - Ta <= 70 K``, wind <= 17 m s-1, vapour pressure <= 5 kPa) gives NaN, counted.
"""

from __future__ import annotations

import warnings

import numpy as np

from uhi_sim.thermal.balance import KELVIN, SIGMA

#: [1] shortwave absorptivity of a person (Hoeppe 1992; SOLWEIG's absK)
ABS_K = 0.70
#: [1] longwave absorptivity of a person (Hoeppe 1992, ISO 7726; SOLWEIG's absL)
ABS_L = 0.97
#: [1] angular weight of the up and the down hemisphere for a standing person (SOLWEIG's Fup)
F_UP = 0.06
#: [1] angular weight of each of the four lateral hemispheres (SOLWEIG's Fside)
F_SIDE = 0.22
#: [1] the direct beam on a standing cylinder (SOLWEIG's Fcyl)
F_CYL = 0.28
#: the six sensors' normals: up, down, then the lateral ones toward grid north (+y), east (+x), south, west
NORMALS = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0],
                    [-1.0, 0.0, 0.0]])
#: the weight of each sensor of :data:`NORMALS` in ``S_str``
WEIGHTS = np.array([F_UP, F_UP, F_SIDE, F_SIDE, F_SIDE, F_SIDE])
#: names of the lateral directions, in :data:`NORMALS` order
LATERAL = ("n", "e", "s", "w")

#: [m s-1] UTCI's lowest 10 m wind (Broede et al. 2012): calmer steps are raised to it
UTCI_MIN_WIND = 0.5
#: [degC] UTCI thresholds of heat stress (the UTCI assessment scale, Broede et al. 2012): moderate, strong, very strong,
#: extreme; ``heat_stress_hours`` counts the hours above each
UTCI_THRESHOLDS = (26.0, 32.0, 38.0, 46.0)
UTCI_CATEGORIES = ("moderate", "strong", "very_strong", "extreme")


def absorbed(k_down, k_up, k_lateral, l_down, l_up, l_lateral, k_beam=0.0):
    """[W m-2] a standing person's mean absorbed radiation ``S_str`` (module docstring).

    Parameters
    ----------
    k_down, k_up, l_down, l_up : float or (...) float64
        [W m-2] shortwave and longwave on the upward- and downward-facing sensors (``k_down`` with the
        beam on the horizontal).
    k_lateral, l_lateral : (4, ...) float64
        [W m-2] on the sensors facing north, east, south and west; shortwave without the beam.
    k_beam : float or (...) float64
        [W m-2] ``DNI cos(elevation)`` times the beam's share reaching the person.
    """
    k = F_UP * (np.asarray(k_down) + k_up) + F_SIDE * np.sum(k_lateral, axis=0) + F_CYL * np.asarray(k_beam)
    lw = F_UP * (np.asarray(l_down) + l_up) + F_SIDE * np.sum(l_lateral, axis=0)
    return ABS_K * k + ABS_L * lw


def mean_radiant_temperature(s_str):
    """[degC] ``(S_str / (ABS_L sigma))^(1/4) - 273.15`` of the absorbed radiation ``s_str`` [W m-2]."""
    return np.sqrt(np.sqrt(np.maximum(np.asarray(s_str, dtype=np.float64), 0.0) / (ABS_L * SIGMA))) - KELVIN


def utci(ta, tmrt, wind10, rh) -> tuple[np.ndarray, np.ndarray]:
    """The Universal Thermal Climate Index (module docstring), vectorised.

    Parameters
    ----------
    ta : float or (...) float64
        [degC] air temperature.
    tmrt : (...) float64
        [degC] mean radiant temperature.
    wind10 : float or (...) float64
        [m s-1] wind speed at 10 m (raised to :data:`UTCI_MIN_WIND`).
    rh : float or (...) float64
        [%] relative humidity.

    Returns
    -------
    utci : (...) float64
        [degC]; NaN outside UTCI's validity range (and where an input is NaN).
    invalid : (...) bool
        Where a finite input was outside the range.
    """
    # optional dependency (extra `heat`), imported when UTCI is computed; config.load_config refuses
    # effect utci without it
    from pythermalcomfort.models import utci as _utci

    tmrt = np.asarray(tmrt, dtype=np.float64)
    shape = np.broadcast_shapes(tmrt.shape, np.shape(ta), np.shape(wind10), np.shape(rh))
    ta_b, tr_b, v_b, rh_b = (np.broadcast_to(np.asarray(a, dtype=np.float64), shape).ravel()
                             for a in (ta, tmrt, wind10, rh))
    v_b = np.maximum(v_b, UTCI_MIN_WIND)
    finite = np.isfinite(ta_b) & np.isfinite(tr_b) & np.isfinite(v_b) & np.isfinite(rh_b)
    out = np.full(ta_b.shape, np.nan)
    if finite.any():
        with warnings.catch_warnings():  # out of range: NaN, counted by the caller, not a warning per call
            warnings.simplefilter("ignore", UserWarning)
            r = _utci(tdb=ta_b[finite], tr=tr_b[finite], v=v_b[finite], rh=np.clip(rh_b[finite], 0.0, 100.0),
                      limit_inputs=True, round_output=False)
        out[finite] = np.asarray(r.utci, dtype=np.float64).reshape(-1)
    invalid = finite & ~np.isfinite(out)
    return out.reshape(shape), invalid.reshape(shape)


def heat_stress_levels(u: np.ndarray) -> np.ndarray:
    """(4, ...) bool: UTCI ``u`` [degC] above each of :data:`UTCI_THRESHOLDS` (NaN: False)."""
    u = np.asarray(u)
    return np.stack([u > t for t in UTCI_THRESHOLDS])
