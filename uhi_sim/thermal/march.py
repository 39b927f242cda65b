"""The time-ordered march of the thermal effects: every DSM face's shortwave, longwave and
temperature, step by step through the spin-up days and the period.

The renders came first, in whatever order was cheapest: each sun bin's lit fraction of every face
(one byte per face and bin), the sky view factor, and the view factors between surfaces (who sees
whom, :mod:`uhi_sim.thermal.exchange`). The march is array work only, no render. Per step ``t`` and
face ``f`` (all [W m-2] per m2 of the face):

* direct ``S_f = DNI_t max(0, n_f . s_t) lit_f(bin_t)`` (the step's own cosine, its bin's lit
  fraction), diffuse ``D_f = DHI_t SVF_f`` (isotropic sky, canopy opaque);
* reflected (the first bounce): every DSM face ``g`` leaves ``J_g = albedo_g (S_g + D_g)``
  (Lambertian), a crown's top ``LEAF_ALBEDO x GHI_t`` and its underside what the ground reflects up to
  it, ``LEAF_ALBEDO x OUTSIDE_ALBEDO x GHI_t``, the ground outside the DSM ``OUTSIDE_ALBEDO x GHI_t``:
  ``R_f = sum_g F_fg J_g + F_f,top J_top + F_f,under J_under + F_f,outside J_outside``;
* incoming longwave ``L_f = S_f + F_f,canopy eps_leaf sigma Ta^4 + F_f,top (1 - eps_leaf) L_sky +
  F_f,under (1 - eps_leaf) sigma Ta^4 + F_f,outside L_outside + sum_g F_fg Lout_g`` (``L_outside =
  eps_out sigma Ta^4 + (1 - eps_out) L_sky``: grey bodies reflect what they see): the canopy and the ground outside the DSM are at the air temperature, every
  face ``g`` at its own (``Lout = eps sigma Ts^4 + (1 - eps) L_in``). The sky's part ``S_f`` is
  anisotropic by default: the clear sky's emissivity grows toward the horizon (Martin & Berdahl
  1984), so a receiver that sees only the sky near the zenith (a courtyard's floor) gets less than
  ``F_sky L_sky``: ``S_f = F_sky sigma Ta^4 - D_f (sigma Ta^4 - L_sky)`` with ``D_f`` its sky view
  weighted by the sky's relative deficit (:attr:`Exchange.sky_deficit`; an open horizontal plane
  gets exactly ``L_sky``);
* the balance (:func:`uhi_sim.thermal.balance.step`) with ``K_abs = (1 - albedo)(S + D + R)``.

The faces' own outgoing longwave enters each other's ``L_in``; a step is solved with the previous
step's ``Lout`` and then once more with the ``Lout`` it gave (:data:`EXCHANGE_PASSES` = 2: a
predictor and a corrector), which takes the lag of one step out of the exchange. The conduction's
Thomas elimination depends on the state and the step only, so both passes share one
(:func:`uhi_sim.thermal.conduction.eliminate`).

Points (people's radiometers at ``output.height``) read the same quantities through their own view
factors: an upward-facing sensor (``point_kdown``, ``point_ldown``: the sun through the point's own
sun visibility, the sky, and the surfaces above the horizon) and a downward-facing one
(``point_kup``, ``point_lup``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uhi_sim.thermal import balance, person
from uhi_sim.thermal.conduction import eliminate

#: [1] shortwave albedo of tree canopy (Oke 1987, *Boundary Layer Climates*, table 1.1: deciduous
#: trees 0.15-0.18; the lower end)
LEAF_ALBEDO = 0.15
#: [1] longwave emissivity of tree canopy (Oke 1987, table 1.1: trees 0.97-0.98)
LEAF_EMISSIVITY = 0.98
#: the ground outside the DSM, seen by rays that leave the grid downward: at the air temperature,
#: with the albedo and emissivity of SOLWEIG's paved classes (0.18 and 0.95); its longwave exitance is
#: ``eps sigma Ta^4 + (1 - eps) L_sky`` (emitted, and the sky's reflected)
OUTSIDE_ALBEDO = 0.18
OUTSIDE_EMISSIVITY = 0.95
#: balance solves per step: the predictor with the previous step's outgoing longwave of the faces
#: seen, and a corrector with what the predictor gave
EXCHANGE_PASSES = 2
#: spin-up days after which every face's column is set to its mean surface temperature of that day
#: (an accelerated spin-up: in a periodic state a column with a zero-flux foot has a uniform mean
#: temperature equal to its surface's mean, so the slow deep layers start there instead of creeping
#: toward it over weeks; roofs and walls relax to their indoor side within a day)
SPINUP_RESETS = 2


@dataclass(frozen=True)
class Forcing:
    """What drives every step, in time order (spin-up steps first). All (T,) unless noted.

    Attributes
    ----------
    start : (T,) datetime64[ns]
        UTC start of each step's interval.
    hours : (T,) float64
        [h] the step's length.
    sun : (T, 3) float64
        Unit vector toward the sun (grid frame: x east, y north, z up); the step's own.
    dni, dhi, ghi : (T,) float64
        [W m-2] direct normal, diffuse horizontal and global horizontal irradiance.
    l_sky : (T,) float64
        [W m-2] the sky's longwave on a horizontal surface.
    ta : (T,) float64
        [degC] air temperature.
    wind : (T,) float64
        [m s-1] wind speed (NaN: :data:`uhi_sim.thermal.balance.DEFAULT_WIND`).
    lit_row : (T,) int64
        Row of the lit fractions (the step's sun bin) or -1: no beam this step.
    recorded : (T,) bool
        The step belongs to the period (False: spin-up).
    day : (T,) int64
        Day of the period (0, 1, ...; -1 for spin-up steps).
    point_tau : (T,) float64
        [1] canopy transmissivity of the beam at the step (points under a crown).
    sub_sun : (T, S, 3) float64
        The sun at ``S`` instants spread evenly over each step (the middles of ``S`` equal parts): a
        point's sun visibility is their mean, so a step half in a wall's shadow gives half the beam
        (``S`` = 0 without points).
    """

    start: np.ndarray
    hours: np.ndarray
    sun: np.ndarray
    dni: np.ndarray
    dhi: np.ndarray
    ghi: np.ndarray
    l_sky: np.ndarray
    ta: np.ndarray
    wind: np.ndarray
    lit_row: np.ndarray
    recorded: np.ndarray
    day: np.ndarray
    point_tau: np.ndarray
    sub_sun: np.ndarray
    #: (T,) float64 [%] relative humidity (effect ``utci``); None where nothing needs it
    rh: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.hours)

    @property
    def n_days(self) -> int:
        return int(self.day.max()) + 1 if len(self.day) else 0


@dataclass(frozen=True)
class Exchange:
    """View factors of ``n`` receivers (faces or point sensors) over the full sphere; each row sums to 1.

    Attributes
    ----------
    sky, canopy, outside : (n,) float64
        [1] view factor to the sky, to tree canopy, to the ground outside the DSM.
    faces : scipy.sparse.csr_matrix (n, m)
        [1] view factors to the ``m`` balance faces (their order in the march).
    sky_deficit : (n,) float64 or None
        [1] the sky view weighted by the sky's longwave deficit toward each direction
        (:func:`uhi_sim.thermal.exchange.sky_deficit`, Martin & Berdahl 1984); None or equal to
        ``sky``: an isotropic sky.
    """

    sky: np.ndarray
    canopy: np.ndarray
    outside: np.ndarray
    faces: object
    sky_deficit: np.ndarray | None = None
    canopy_above: np.ndarray | None = None

    def reflected(self, radiosity: np.ndarray, ghi: float, seen: np.ndarray | None = None) -> np.ndarray:
        """(n,) float64 [W m-2]: shortwave reflected onto each receiver by the faces seen (their
        ``radiosity``), the crowns and the ground outside the DSM. A crown's top, seen from above, is in
        the sun's light (``LEAF_ALBEDO GHI``); its underside and shaded sides get what the ground below
        reflects (``LEAF_ALBEDO OUTSIDE_ALBEDO GHI``). ``seen``: ``faces @ radiosity`` when the caller
        has it already."""
        top = self.canopy if self.canopy_above is None else self.canopy_above
        under = self.canopy - top
        seen = self.faces @ radiosity if seen is None else seen
        return seen + LEAF_ALBEDO * ghi * (top + OUTSIDE_ALBEDO * under) + OUTSIDE_ALBEDO * ghi * self.outside

    def sky_longwave(self, l_sky: float, black: float) -> np.ndarray:
        """(n,) float64 [W m-2]: the sky's longwave on each receiver, ``l_sky`` the sky's on an open
        horizontal plane and ``black`` = ``sigma Ta^4``: ``F_sky black - D (black - l_sky)`` with ``D`` the
        deficit-weighted sky view (isotropic: ``F_sky l_sky``)."""
        d = self.sky if self.sky_deficit is None else self.sky_deficit
        return self.sky * black - d * (black - l_sky)

    def longwave(self, lout: np.ndarray, l_sky: float, black: float, canopy: float, outside: float,
                 seen: np.ndarray | None = None) -> np.ndarray:
        """(n,) float64 [W m-2]: longwave arriving from the faces seen (their ``lout``), the sky, the canopy and
        the ground outside the DSM. ``canopy``: the crowns' emission; they also reflect ``1 - LEAF_EMISSIVITY``
        of what reaches them: a crown's top the sky's ``l_sky``, its underside and shaded sides the
        surroundings near the air temperature (``black``), as :meth:`reflected` splits the shortwave.
        ``seen``: ``faces @ lout`` when the caller has it already."""
        seen = self.faces @ lout if seen is None else seen
        top = self.canopy if self.canopy_above is None else self.canopy_above
        crowns = canopy * self.canopy + (1.0 - LEAF_EMISSIVITY) * (l_sky * top + black * (self.canopy - top))
        return seen + self.sky_longwave(l_sky, black) + crowns + outside * self.outside


@dataclass
class PointSeries:
    """Per recorded step and point, (T_rec, p) float64 [W m-2] and [degC] and [1].

    With effect ``tmrt`` also the lateral sensors' shortwave (with the beam on the sensor) and longwave ``kn``,
    ``ke``, ``ks``, ``kw``, ``ln``, ``le``, ``ls``, ``lw`` (facing grid north, east, south, west),
    ``tmrt`` [degC]; with ``utci`` also ``utci`` [degC] (NaN outside its validity); else None.
    """

    kdown: np.ndarray
    kup: np.ndarray
    ldown: np.ndarray
    lup: np.ndarray
    sunlit: np.ndarray
    surface_temperature: np.ndarray
    air_temperature: np.ndarray
    kn: np.ndarray | None = None
    ke: np.ndarray | None = None
    ks: np.ndarray | None = None
    kw: np.ndarray | None = None
    ln: np.ndarray | None = None
    le: np.ndarray | None = None
    ls: np.ndarray | None = None
    lw: np.ndarray | None = None
    tmrt: np.ndarray | None = None
    utci: np.ndarray | None = None
    #: point steps whose UTCI inputs were outside its validity (NaN written)
    utci_invalid: int = 0


@dataclass
class MarchResult:
    """The period's per-face results of the balance faces, (n,) float64 (daily: (days, n) float32).

    ``surface_temperature_mean``/``_max`` [degC], ``reflected_irradiation`` [W h m-2],
    ``longwave_in_mean``/``longwave_out_mean`` [W m-2]; ``daily`` holds ``<name>_daily_mean`` and
    ``<name>_daily_max`` for surface temperature and the two longwave means per day when asked.
    """

    variables: dict[str, np.ndarray]
    daily: dict[str, np.ndarray] = field(default_factory=dict)
    points: PointSeries | None = None
    max_residual: float = 0.0
    steps: int = 0
    #: the person grid's results (:class:`PersonGrid`): ``tmrt_mean``, ``tmrt_max`` (m,) [degC], with UTCI
    #: ``utci_mean``, ``utci_max`` (m,) [degC] and ``heat_stress_hours`` (4, m) [h]; daily:
    #: ``<name>_daily_mean`` / ``_daily_max`` (days, m) and ``heat_stress_hours_daily`` (days, 4, m)
    person: dict[str, np.ndarray] = field(default_factory=dict)
    person_daily: dict[str, np.ndarray] = field(default_factory=dict)
    #: (cell or point) steps whose UTCI inputs were outside its validity (NaN written)
    utci_invalid: int = 0
    utci_invalid_points: int = 0


@dataclass(frozen=True)
class PointSensors:
    """The points' sensors: view factors of the upward- and downward-facing ones, the sun's visibility.

    Attributes
    ----------
    up, down : Exchange
        (p rows each).
    sun_open, sun_canopy : (T, p) float64
        [1] per step: the beam on a horizontal plane at the point relative to ``DNI`` (the mean over the
        step's :attr:`Forcing.sub_sun` of ``max(0, sin elevation)`` where the sun is seen), split into
        what arrives in the open and what arrives through a crown (its transmissivity applies).
    ground : list of (k_i,) int64
        Each point's balance faces under it (the top faces of its cell).
    """

    up: Exchange
    down: Exchange
    sun_open: np.ndarray
    sun_canopy: np.ndarray
    ground: list
    #: effect ``tmrt``: the sensors facing grid north, east, south and west (p rows each)
    lateral: tuple | None = None
    #: (T, p) float64 [1]: like ``sun_open`` / ``sun_canopy`` with ``cos elevation`` for ``sin``: the beam on
    #: a standing cylinder's projected area relative to ``DNI`` (effect ``tmrt``)
    cyl_open: np.ndarray | None = None
    cyl_canopy: np.ndarray | None = None
    utci: bool = False
    #: (4, T, p) float64 [1]: the beam on the lateral sensors (``max(0, n . s)`` for ``sin``), in the open
    #: and through a crown (effect ``tmrt``)
    side_open: np.ndarray | None = None
    side_canopy: np.ndarray | None = None


#: :attr:`PersonGrid.sun` codes: the sun hidden, seen in the open, seen through a crown
SUN_HIDDEN, SUN_OPEN, SUN_CANOPY = 0, 1, 2


@dataclass(frozen=True)
class PersonGrid:
    """A standing person at every ground cell (effect ``tmrt``, :mod:`uhi_sim.thermal.person`).

    Attributes
    ----------
    exchange : Exchange
        (m rows) the six hemispheres' view factors summed with the angular weights (``F_up`` up and
        down, ``F_side`` each lateral: :func:`uhi_sim.thermal.exchange.build_combined_operator`); its
        ``faces`` matrix float32 (4 B a weight, 4 B a column index: the operator's memory, half of float64).
        A step's shortwave is ``exchange.sky DHI + exchange.reflected(...)`` plus the beam, its longwave
        ``exchange.longwave(...)``: two float32 sparse products a step (scipy's product with a (n, 2)
        block is slower than two with vectors: 1.7 s against 0.9 s for 1e6 rows of 106 weights).
    sun : (n_bins, m) uint8
        The sun seen from each person in each sun bin (:data:`SUN_HIDDEN`, :data:`SUN_OPEN`,
        :data:`SUN_CANOPY`), traced at the bin's direction.
    utci : bool
        Also UTCI (effect ``utci``; needs :attr:`Forcing.rh`).
    """

    exchange: Exchange
    sun: np.ndarray
    utci: bool = False

    @property
    def n(self) -> int:
        return int(self.sun.shape[1]) if self.sun.ndim == 2 else int(len(self.exchange.sky))

    @property
    def nbytes(self) -> int:
        """[B] the operator's and the sun codes' memory."""
        f = self.exchange.faces
        vec = sum(v.nbytes for v in (self.exchange.sky, self.exchange.canopy, self.exchange.outside,
                                     self.exchange.sky_deficit, self.exchange.canopy_above) if v is not None)
        return int(f.data.nbytes + f.indices.nbytes + f.indptr.nbytes + vec + self.sun.nbytes)


def march(forcing: Forcing, surfaces: balance.Surfaces, normals: np.ndarray, svf: np.ndarray, lit: np.ndarray,
          lit_faces: np.ndarray, exchange: Exchange, daily: bool = False, points: PointSensors | None = None,
          start_temperature: float | None = None, lit_scale: float = 255.0,
          spinup_resets: int = SPINUP_RESETS, persons: PersonGrid | None = None) -> MarchResult:
    """Step every balance face through ``forcing`` (see the module docstring).

    Parameters
    ----------
    forcing : Forcing
    surfaces : balance.Surfaces
        The ``n`` balance faces' materials.
    normals : (n, 3) float64
        Unit normals of the balance faces.
    svf : (n,) float64
        [1] sky view factor of each balance face (effect ``sky``).
    lit : (n_bins, n_dsm) uint8
        Each sun bin's lit fraction of every DSM face, in ``1 / lit_scale``.
    lit_faces : (n,) int64
        The balance faces' columns in ``lit`` (their DSM face indices).
    exchange : Exchange
        The balance faces' view factors (columns: the balance faces).
    daily : bool
        Also keep daily means and maxima.
    points : PointSensors, optional
    start_temperature : float, optional
        [degC] every node's temperature before the first step; default: the mean air temperature of
        the first day of steps.
    spinup_resets : int
        After each of the first ``spinup_resets`` whole spin-up days, every node of a face is set to
        that day's mean surface temperature of the face (:data:`SPINUP_RESETS`); 0: none.
    persons : PersonGrid, optional
        A person at each ground cell: Tmrt (and UTCI) per recorded step, summed into the period's
        and each day's mean, maximum and heat-stress hours (:attr:`MarchResult.person`).

    Returns
    -------
    MarchResult
    """
    n = surfaces.n
    T = len(forcing)
    if start_temperature is None:
        first = forcing.start < forcing.start[0] + np.timedelta64(1, "D")
        start_temperature = float(np.nanmean(forcing.ta[first]))
    state = balance.initial_state(surfaces, start_temperature)
    albedo = surfaces.albedo
    sigma, kelvin = balance.SIGMA, balance.KELVIN
    lout = np.full(n, sigma * (start_temperature + kelvin) ** 4)  # surroundings at the start temperature
    ts = np.full(n, start_temperature)

    rec = forcing.recorded
    total_h = float(forcing.hours[rec].sum())
    acc = {k: np.zeros(n) for k in ("surface_temperature_mean", "reflected_irradiation", "longwave_in_mean",
                                    "longwave_out_mean")}
    tmax = np.full(n, -np.inf)
    n_days = forcing.n_days
    days: dict[str, np.ndarray] = {}
    day_hours = np.zeros(n_days)
    if daily:
        for k in ("surface_temperature", "longwave_in", "longwave_out"):
            days[f"{k}_daily_mean"] = np.zeros((n_days, n), np.float64)
        days["surface_temperature_daily_max"] = np.full((n_days, n), -np.inf)
    n_rec = int(rec.sum())
    pts = None
    if points is not None:
        p = points.up.sky.shape[0]
        pts = PointSeries(*(np.full((n_rec, p), np.nan) for _ in range(7)))
        if points.lateral is not None:
            for name in ("kn", "ke", "ks", "kw", "ln", "le", "ls", "lw", "tmrt") + (("utci",) if points.utci else ()):
                setattr(pts, name, np.full((n_rec, p), np.nan))
    acc_p = _PersonSums(persons, n_days, daily) if persons is not None else None
    cos = np.empty(n)
    direct = np.empty(n)
    max_res = 0.0
    k_rec = 0
    # the accelerated spin-up: the spin-up day of each step, and the steps that end one of the first days
    spin_day = ((forcing.start - forcing.start[0]) // np.timedelta64(1, "D")).astype(np.int64)
    reset_after = {t for t in range(T - 1) if not rec[t] and spin_day[t + 1] != spin_day[t]
                   and spin_day[t] < spinup_resets}
    day_ts, day_h = np.zeros(n), 0.0
    for t in range(T):
        dt = float(forcing.hours[t]) * 3600.0
        ta = float(forcing.ta[t])
        ta_k4 = sigma * (ta + kelvin) ** 4
        row = int(forcing.lit_row[t])
        if row >= 0 and forcing.dni[t] > 0:
            np.matmul(normals, forcing.sun[t], out=cos)
            np.maximum(cos, 0.0, out=cos)
            np.multiply(lit[row, lit_faces], cos, out=direct)
            direct *= forcing.dni[t] / lit_scale
        else:
            direct.fill(0.0)
        k_in = direct + forcing.dhi[t] * svf
        ghi = float(forcing.ghi[t])
        radiosity = albedo * k_in
        reflected = exchange.reflected(radiosity, ghi)
        absorbed = (1.0 - albedo) * (k_in + reflected)
        l_sky = float(forcing.l_sky[t])
        # the ground outside the DSM is grey at the air temperature: it emits and reflects the sky it sees
        # (under a sky that is a black body at Ta it leaves exactly sigma Ta^4, as a closed surrounding must)
        l_canopy = LEAF_EMISSIVITY * ta_k4
        l_out_ground = OUTSIDE_EMISSIVITY * ta_k4 + (1.0 - OUTSIDE_EMISSIVITY) * l_sky
        elim = eliminate(surfaces.column, state, dt)  # the conduction's part, the same in every pass
        for _ in range(EXCHANGE_PASSES):
            l_in = exchange.longwave(lout, l_sky, ta_k4, l_canopy, l_out_ground)
            new_state, fl = balance.step(state, surfaces, absorbed, l_in, ta, forcing.wind[t], dt, elimination=elim)
            lout = fl.longwave_out
        state = new_state
        ts = fl.surface_temperature
        max_res = max(max_res, float(np.abs(fl.residual).max()) if n else 0.0)
        if not rec[t]:
            day_ts += ts * forcing.hours[t]
            day_h += float(forcing.hours[t])
            if t in reset_after:
                state[:] = (day_ts / day_h + kelvin)[None, :]
                day_ts[:], day_h = 0.0, 0.0
            continue
        h = float(forcing.hours[t])
        acc["surface_temperature_mean"] += ts * h
        acc["reflected_irradiation"] += reflected * h
        acc["longwave_in_mean"] += l_in * h
        acc["longwave_out_mean"] += lout * h
        np.maximum(tmax, ts, out=tmax)
        d = int(forcing.day[t])
        day_hours[d] += h
        if daily:
            days["surface_temperature_daily_mean"][d] += ts * h
            days["longwave_in_daily_mean"][d] += l_in * h
            days["longwave_out_daily_mean"][d] += lout * h
            np.maximum(days["surface_temperature_daily_max"][d], ts, out=days["surface_temperature_daily_max"][d])
        if pts is not None:
            _points_step(points, pts, k_rec, t, forcing, radiosity, lout, ts, ghi, l_sky, ta_k4, l_canopy,
                         l_out_ground)
        if acc_p is not None:
            acc_p.add(t, d, forcing, radiosity, lout, ghi, l_sky, ta_k4, l_canopy, l_out_ground)
        k_rec += 1
    out = {k: v / total_h for k, v in acc.items() if k != "reflected_irradiation"}
    out["reflected_irradiation"] = acc["reflected_irradiation"]
    out["surface_temperature_max"] = tmax
    if daily:
        for k in ("surface_temperature_daily_mean", "longwave_in_daily_mean", "longwave_out_daily_mean"):
            days[k] = (days[k] / day_hours[:, None]).astype(np.float32)
        days["surface_temperature_daily_max"] = days["surface_temperature_daily_max"].astype(np.float32)
    res = MarchResult(out, days, pts, max_res, T)
    if acc_p is not None:
        res.person, res.person_daily = acc_p.results(total_h, day_hours)
        res.utci_invalid = acc_p.invalid
    if pts is not None:
        res.utci_invalid_points = pts.utci_invalid
    return res


class _PersonSums:
    """The person grid's sums over the recorded steps (:func:`march`)."""

    def __init__(self, grid: PersonGrid, n_days: int, daily: bool):
        m = grid.n
        self.grid, self.daily = grid, daily
        n_faces = grid.exchange.faces.shape[1]
        self.radiosity, self.lout = np.zeros(n_faces, np.float32), np.zeros(n_faces, np.float32)
        self.tmrt_sum, self.tmrt_max = np.zeros(m), np.full(m, -np.inf)
        self.invalid = 0
        if grid.utci:
            self.utci_sum, self.utci_h, self.utci_max = np.zeros(m), np.zeros(m), np.full(m, -np.inf)
            self.stress = np.zeros((len(person.UTCI_THRESHOLDS), m))
        if daily:
            self.d = {"tmrt_daily_mean": np.zeros((n_days, m)), "tmrt_daily_max": np.full((n_days, m), -np.inf)}
            if grid.utci:
                self.d.update(utci_daily_mean=np.zeros((n_days, m)), utci_daily_max=np.full((n_days, m), -np.inf),
                              utci_daily_hours=np.zeros((n_days, m)),
                              heat_stress_hours_daily=np.zeros((n_days, len(person.UTCI_THRESHOLDS), m)))

    def add(self, t: int, d: int, forcing: Forcing, radiosity, lout, ghi, l_sky, black, l_canopy, l_outside) -> None:
        g, ex = self.grid, self.grid.exchange
        self.radiosity[:] = radiosity
        self.lout[:] = lout
        k = ex.sky * float(forcing.dhi[t]) + ex.reflected(None, ghi, seen=ex.faces @ self.radiosity)
        row = int(forcing.lit_row[t])
        dni = float(forcing.dni[t])
        if 0 <= row < g.sun.shape[0] and dni > 0:
            code = g.sun[row]
            vis = (code == SUN_OPEN) + float(forcing.point_tau[t]) * (code == SUN_CANOPY)
            s = forcing.sun[t]
            k = k + dni * vis * (person.F_UP * max(float(s[2]), 0.0) + person.F_CYL * float(np.hypot(s[0], s[1])))
        lw = ex.longwave(None, l_sky, black, l_canopy, l_outside, seen=ex.faces @ self.lout)
        tmrt = person.mean_radiant_temperature(person.ABS_K * k + person.ABS_L * lw)
        h = float(forcing.hours[t])
        self.tmrt_sum += tmrt * h
        np.maximum(self.tmrt_max, tmrt, out=self.tmrt_max)
        if self.daily:
            self.d["tmrt_daily_mean"][d] += tmrt * h
            np.maximum(self.d["tmrt_daily_max"][d], tmrt, out=self.d["tmrt_daily_max"][d])
        if g.utci:
            u, bad = person.utci(float(forcing.ta[t]), tmrt, _wind(forcing.wind[t]), float(forcing.rh[t]))
            self.invalid += int(bad.sum())
            ok = np.isfinite(u)
            uh = np.where(ok, u, 0.0) * h
            self.utci_sum += uh
            self.utci_h += ok * h
            np.fmax(self.utci_max, u, out=self.utci_max)
            levels = person.heat_stress_levels(u) * h
            self.stress += levels
            if self.daily:
                self.d["utci_daily_mean"][d] += uh
                self.d["utci_daily_hours"][d] += ok * h
                np.fmax(self.d["utci_daily_max"][d], u, out=self.d["utci_daily_max"][d])
                self.d["heat_stress_hours_daily"][d] += levels

    def results(self, total_h: float, day_hours: np.ndarray) -> tuple[dict, dict]:
        def finite(a):
            return np.where(np.isfinite(a), a, np.nan)

        out = {"tmrt_mean": self.tmrt_sum / total_h, "tmrt_max": finite(self.tmrt_max)}
        days = {}
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.grid.utci:
                out.update(utci_mean=np.where(self.utci_h > 0, self.utci_sum / self.utci_h, np.nan),
                           utci_max=finite(self.utci_max), heat_stress_hours=self.stress)
            if self.daily:
                d = self.d
                days["tmrt_daily_mean"] = (d["tmrt_daily_mean"] / day_hours[:, None]).astype(np.float32)
                days["tmrt_daily_max"] = finite(d["tmrt_daily_max"]).astype(np.float32)
                if self.grid.utci:
                    hrs = d["utci_daily_hours"]
                    days["utci_daily_mean"] = np.where(hrs > 0, d["utci_daily_mean"] / hrs, np.nan).astype(np.float32)
                    days["utci_daily_max"] = finite(d["utci_daily_max"]).astype(np.float32)
                    days["heat_stress_hours_daily"] = d["heat_stress_hours_daily"].astype(np.float32)
        return out, days


def _wind(w) -> float:
    """[m s-1] a step's 10 m wind (NaN: :data:`uhi_sim.thermal.balance.DEFAULT_WIND`)."""
    w = float(w)
    return w if np.isfinite(w) else balance.DEFAULT_WIND


def _points_step(points: PointSensors, pts: PointSeries, k: int, t: int, forcing: Forcing, radiosity, lout, ts,
                 ghi, l_sky, black, l_canopy, l_out_ground) -> None:
    """Fill row ``k`` of the point series from step ``t``."""
    tau = forcing.point_tau[t]
    beam_h = points.sun_open[t] + tau * points.sun_canopy[t]  # [1] horizontal beam relative to DNI
    dni = float(forcing.dni[t])
    s_up = np.clip(forcing.sub_sun[t][:, 2], 0.0, None).mean()
    sunlit = beam_h / s_up if s_up > 0 else np.zeros_like(beam_h)
    up, down = points.up, points.down
    dhi = float(forcing.dhi[t])
    pts.sunlit[k] = sunlit
    pts.kdown[k] = dni * beam_h + up.sky * dhi + up.reflected(radiosity, ghi)
    pts.kup[k] = down.sky * dhi + down.reflected(radiosity, ghi)
    pts.ldown[k] = up.longwave(lout, l_sky, black, l_canopy, l_out_ground)
    pts.lup[k] = down.longwave(lout, l_sky, black, l_canopy, l_out_ground)
    pts.surface_temperature[k] = [float(np.mean(ts[g])) if len(g) else np.nan for g in points.ground]
    pts.air_temperature[k] = float(forcing.ta[t])
    if points.lateral is None:
        return
    k_side, l_side = [], []
    for i, (name, ex) in enumerate(zip(person.LATERAL, points.lateral)):
        diffuse = ex.sky * dhi + ex.reflected(radiosity, ghi)  # the person's lateral shortwave: no beam
        k_side.append(diffuse)
        getattr(pts, "k" + name)[k] = diffuse + dni * (points.side_open[i, t] + tau * points.side_canopy[i, t])
        l_side.append(ex.longwave(lout, l_sky, black, l_canopy, l_out_ground))
        getattr(pts, "l" + name)[k] = l_side[-1]
    beam = dni * (points.cyl_open[t] + tau * points.cyl_canopy[t])
    s_str = person.absorbed(pts.kdown[k], pts.kup[k], np.array(k_side), pts.ldown[k], pts.lup[k], np.array(l_side),
                            beam)
    pts.tmrt[k] = person.mean_radiant_temperature(s_str)
    if pts.utci is not None:
        u, bad = person.utci(float(forcing.ta[t]), pts.tmrt[k], _wind(forcing.wind[t]), float(forcing.rh[t]))
        pts.utci[k] = u
        pts.utci_invalid += int(bad.sum())
