"""One time step of every face's surface energy balance, with conduction into its material.

The balance of a face's surface over a step, all terms [W m-2] per m2 of the face, positive toward
the surface on the left and away from it on the right::

    K_abs + eps L_in = eps sigma Ts^4 + h (Ts - Ta) + G

* ``K_abs``: absorbed shortwave (direct, diffuse, reflected; given by the caller);
* ``eps L_in``: absorbed longwave, ``L_in`` the longwave arriving at the face (sky and surfaces);
  the face's outgoing longwave is ``L_out = eps sigma Ts^4 + (1 - eps) L_in``;
* ``h (Ts - Ta)``: convection, ``h = 2.8 + 3.0 u`` [W m-2 K-1] with ``u`` the wind speed [m s-1]
  (Watmuff, Charters & Proctor 1977, valid to ~7 m s-1; see Palyvos 2008, Appl. Therm. Eng. 28,
  801-808, for the survey). The older ``5.7 + 3.8 u`` (McAdams 1954) also holds the radiative
  exchange, which is modelled here on its own. ``u`` is used as given (the met file's wind,
  measured at 10 m in SOLWEIG's files); where it is missing (NaN), :data:`DEFAULT_WIND` = 2 m s-1,
  the average of 2000 weather stations that FAO-56 recommends without data (Allen et al. 1998, FAO
  Irrigation and Drainage Paper 56, ch. 3);
* ``G``: heat flux into the material at its surface, the implicit conduction step of
  :mod:`.conduction` (backward Euler: ``Ts`` is the surface node's temperature at the end of the
  step, so any step is stable).

The conduction system is eliminated up to the surface node, which leaves one nonlinear equation
per face, ``f(Ts) = K_abs + eps L_in - eps sigma Ts^4 - h (Ts - Ta) - (a0 Ts - r0) = 0``. The
emission is linearised and iterated (Newton): ``f`` is decreasing and concave, so after the first
step the iterates fall monotonically onto the root, which is positive; iteration stops when every
face's ``|f|`` is below ``tol`` (1e-9 W m-2 by default). The returned residual is recomputed from
the new state (``G`` from the surface node's discrete equation), not taken from the iteration.

Water faces carry no conduction: their surface is at the air temperature or a fixed temperature
(:mod:`.materials`); the water body takes up what the surface does not emit or convect (returned as
``conductive`` and ``storage``), so their residual is 0. Tree canopy faces have no state at all:
:func:`air_following` gives their surface temperature and outgoing longwave.

Memory per face (float64, ``N`` layers, ``N + 1`` nodes; 10 layers by default): the state is
``8 (N + 1)`` bytes (88 B); the static :class:`Surfaces` hold ``8 (N + 1) + 8 N + 16`` bytes of
column coefficients and 25 bytes of surface properties (209 B); a step's peak allocation is about
390 B per face (tracemalloc, 10 layers), of which the new state (88 B) and the eight flux arrays
(64 B) are returned. A 2 M-face DSM holds 176 MB of state and 418 MB of coefficients.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uhi_sim.thermal.conduction import Column, eliminate, inner_flux, layer_thicknesses, make_column, substitute
from uhi_sim.thermal.materials import Material

#: Stefan-Boltzmann constant [W m-2 K-4] (CODATA 2018)
SIGMA = 5.670374419e-8
#: 0 degC [K]
KELVIN = 273.15
#: wind speed used where it is missing [m s-1] (Allen et al. 1998, FAO-56: "2 m/s ... average
#: over 2000 weather stations around the globe")
DEFAULT_WIND = 2.0


def convection_coefficient(wind) -> np.ndarray:
    """Convective heat transfer coefficient ``h = 2.8 + 3.0 u`` (Watmuff et al. 1977).

    Parameters
    ----------
    wind : (n,) float64 or float
        Wind speed [m s-1]; NaN: :data:`DEFAULT_WIND`; negative values count as 0.

    Returns
    -------
    (n,) float64 or float
        [W m-2 K-1]
    """
    u = np.asarray(wind, dtype=np.float64)
    u = np.where(np.isfinite(u), np.maximum(u, 0.0), DEFAULT_WIND)
    return 2.8 + 3.0 * u


@dataclass(frozen=True)
class Surfaces:
    """The static properties of ``n`` faces that carry a surface energy balance.

    Attributes
    ----------
    column : Column
        Conduction coefficients, ``(n_nodes, n)`` (:mod:`.conduction`).
    emissivity : (n,) float64
        [1]
    albedo : (n,) float64
        [1] (for the caller's reflected and absorbed shortwave).
    water : (n,) bool
        Faces without conduction, at the air or a fixed temperature.
    water_temperature : (n,) float64
        Fixed water temperature [K]; NaN: the air temperature.
    """

    column: Column
    emissivity: np.ndarray
    albedo: np.ndarray
    water: np.ndarray
    water_temperature: np.ndarray

    @property
    def n(self) -> int:
        return self.emissivity.shape[0]

    @property
    def nbytes(self) -> int:
        """Bytes held by the static properties."""
        return self.column.nbytes + sum(a.nbytes for a in (self.emissivity, self.albedo, self.water,
                                                           self.water_temperature))


def _thicknesses(material: Material, n_layers: int) -> np.ndarray:
    """(n_layers,) float64: a material's layers [m], its deepest split into equal parts to reach ``n_layers``."""
    dz = (np.asarray(material.layers, np.float64) if material.layers is not None
          else layer_thicknesses(material.depth, material.n_layers))
    extra = n_layers - len(dz)
    return np.concatenate([dz[:-1], np.full(extra + 1, dz[-1] / (extra + 1))]) if extra else dz


def surfaces(materials: Sequence[Material], index) -> Surfaces:
    """The static properties of faces from their materials.

    Parameters
    ----------
    materials : sequence of Material
        As returned by :func:`uhi_sim.thermal.materials.face_materials`.
    index : (n,) int
        Each face's index into ``materials``.

    Returns
    -------
    Surfaces
        Every column has the largest layer count of the materials (a material with fewer layers has
        its deepest layer split into equal parts, which changes neither its depth nor its heat).
    """
    index = np.asarray(index, dtype=np.intp)
    n_layers = max(len(m.layers) if m.layers is not None else m.n_layers for m in materials)
    dz = np.stack([_thicknesses(m, n_layers) for m in materials], axis=1)           # (n_layers, n_materials)

    def per(values) -> np.ndarray:
        return np.asarray(values, dtype=np.float64)[index]

    indoor = [m.inner == "indoor" for m in materials]
    column = make_column(
        dz[:, index], per([m.conductivity for m in materials]), per([m.heat_capacity for m in materials]),
        per([1.0 / m.inner_resistance if i else 0.0 for m, i in zip(materials, indoor)]),
        per([m.inner_temperature + KELVIN if i else KELVIN for m, i in zip(materials, indoor)]))
    water = np.asarray([m.inner == "water" for m in materials], bool)[index]
    fixed = per([m.inner_temperature + KELVIN if m.inner == "water" and m.inner_temperature is not None
                 else np.nan for m in materials])
    return Surfaces(column=column, emissivity=per([m.emissivity for m in materials]),
                    albedo=per([m.albedo for m in materials]), water=water, water_temperature=fixed)


def initial_state(surfaces: Surfaces, temperature_c) -> np.ndarray:
    """(n_nodes, n) float64: every node at ``temperature_c`` [degC] (a float or (n,)), in [K]."""
    t = np.broadcast_to(np.asarray(temperature_c, np.float64) + KELVIN, (surfaces.n,))
    return np.repeat(t[None, :], surfaces.column.n_nodes, axis=0)


@dataclass(frozen=True)
class StepFluxes:
    """One step's surface energy balance per face, all (n,) float64.

    Attributes
    ----------
    surface_temperature : (n,) float64
        Surface temperature at the end of the step [degC].
    emitted : (n,) float64
        ``eps sigma Ts^4`` [W m-2].
    longwave_out : (n,) float64
        ``eps sigma Ts^4 + (1 - eps) L_in`` [W m-2].
    convective : (n,) float64
        ``h (Ts - Ta)``, away from the surface [W m-2].
    conductive : (n,) float64
        Heat flux into the material at its surface [W m-2].
    storage : (n,) float64
        Rate of change of the column's heat over the step [W m-2].
    inner : (n,) float64
        Heat flux leaving the column at its inner end (to indoor air) [W m-2]; ``conductive =
        storage + inner`` up to rounding.
    residual : (n,) float64
        ``K_abs + eps L_in - emitted - convective - conductive`` [W m-2].
    """

    surface_temperature: np.ndarray
    emitted: np.ndarray
    longwave_out: np.ndarray
    convective: np.ndarray
    conductive: np.ndarray
    storage: np.ndarray
    inner: np.ndarray
    residual: np.ndarray


def step(state: np.ndarray, surfaces: Surfaces, absorbed_sw, l_in, ta_c, wind, dt_s: float,
         tol: float = 1e-9, max_iter: int = 50, elimination: tuple | None = None) -> tuple[np.ndarray, StepFluxes]:
    """Advance every face's surface energy balance and conduction by one implicit step.

    Parameters
    ----------
    state : (n_nodes, n) float64
        Node temperatures at the start of the step [K] (row 0: the surface).
    surfaces : Surfaces
    absorbed_sw : (n,) float64
        Shortwave absorbed by the face during the step, ``(1 - albedo) K_in`` [W m-2].
    l_in : (n,) float64
        Longwave arriving at the face [W m-2]; the face absorbs ``eps L_in``.
    ta_c : (n,) float64 or float
        Air temperature [degC].
    wind : (n,) float64 or float
        Wind speed [m s-1]; NaN: :data:`DEFAULT_WIND`.
    dt_s : float
        Step [s].
    tol : float
        Newton stops when every face's balance closes to ``tol`` [W m-2].
    max_iter : int
    elimination : tuple, optional
        ``eliminate(surfaces.column, state, dt_s)`` (:func:`.conduction.eliminate`), computed once by a
        caller that solves the same step more than once (it depends on the state and the step only,
        not on the fluxes); default: computed here.

    Returns
    -------
    new_state : (n_nodes, n) float64
        Node temperatures at the end of the step [K].
    fluxes : StepFluxes
    """
    n = surfaces.n
    col = surfaces.column
    eps = surfaces.emissivity
    k_abs = np.broadcast_to(np.asarray(absorbed_sw, np.float64), (n,))
    l_in = np.broadcast_to(np.asarray(l_in, np.float64), (n,))
    ta = np.broadcast_to(np.asarray(ta_c, np.float64) + KELVIN, (n,))
    h = np.broadcast_to(convection_coefficient(wind), (n,))

    alpha, beta, a0, r0 = eliminate(col, state, dt_s) if elimination is None else elimination
    source = k_abs + eps * l_in + h * ta + r0              # the terms of f that do not depend on Ts
    slope = h + a0
    es = eps * SIGMA
    ts = state[0].copy()
    f, t3 = np.empty(n), np.empty(n)
    for _ in range(max_iter):
        np.multiply(ts, ts, out=t3)
        t3 *= ts
        t3 *= es                                           # eps sigma Ts^3
        np.multiply(t3, ts, out=f)
        np.subtract(source, f, out=f)
        f -= slope * ts                                    # f = source - eps sigma Ts^4 - slope Ts
        if not np.any(np.abs(f) >= tol):                   # NaN inputs (nodata) do not hold the others back
            break
        t3 *= 4.0
        t3 += slope                                        # -f'(Ts)
        f /= t3
        ts += f
    new = substitute(alpha, beta, ts)

    water = surfaces.water
    if water.any():
        tw = np.where(np.isnan(surfaces.water_temperature), ta, surfaces.water_temperature)[water]
        new[:, water] = tw
    ts = new[0]
    emitted = ts * ts
    emitted *= emitted
    emitted *= es
    convective = h * (ts - ta)
    cap = col.capacity
    conductive = cap[0] * (ts - state[0]) / dt_s + col.conductance[0] * (ts - new[1])
    storage = np.zeros(n)
    for i in range(col.n_nodes):
        storage += cap[i] * (new[i] - state[i])
    storage /= dt_s
    inner = inner_flux(col, new)
    net = k_abs + eps * l_in - emitted - convective
    if water.any():
        conductive = np.where(water, net, conductive)
        storage = np.where(water, net, storage)
        inner = np.where(water, 0.0, inner)
    return new, StepFluxes(surface_temperature=ts - KELVIN, emitted=emitted,
                           longwave_out=emitted + (1.0 - eps) * l_in, convective=convective,
                           conductive=conductive, storage=storage, inner=inner, residual=net - conductive)


def air_following(ta_c, l_in, emissivity) -> tuple[np.ndarray, np.ndarray]:
    """Surface temperature and outgoing longwave of faces at the air temperature (tree canopy).

    Parameters
    ----------
    ta_c : (n,) float64 or float
        Air temperature [degC].
    l_in : (n,) float64
        Longwave arriving at the faces [W m-2].
    emissivity : (n,) float64 or float
        [1]

    Returns
    -------
    ts_c : (n,) float64
        Surface temperature [degC] (= ``ta_c``).
    longwave_out : (n,) float64
        ``eps sigma Ta^4 + (1 - eps) L_in`` [W m-2].
    """
    l_in = np.asarray(l_in, np.float64)
    ts_c = np.broadcast_to(np.asarray(ta_c, np.float64), l_in.shape).copy()
    eps = np.asarray(emissivity, np.float64)
    return ts_c, eps * SIGMA * (ts_c + KELVIN) ** 4 + (1.0 - eps) * l_in
