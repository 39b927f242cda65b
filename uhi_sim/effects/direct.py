"""Effect ``direct``: sun hours and direct (beam) irradiation per face, every tree part opaque.

Per face and rendered sun step ``t`` (lit fraction ``f``, incidence cosine ``n.s``):

* ``sun_hours += f * sunshine_hours[t]`` [h], where ``sunshine_hours`` is the step's duration, except
  with a weather file, where only steps with DNI >= ``irradiance.sunshine_threshold`` (WMO: 120
  W m-2) count as sunshine;
* ``direct_irradiation += f * max(0, n.s) * DNI[t] * hours[t]`` [Wh m-2] per m2 of the face;
* with a hot-hours window (``ranking.hot_hours``, local apparent solar time, a period only):
  ``hot_sun += f * hot_hours[t]``, where ``hot_hours[t]`` is the part of the step's sunshine hours in
  the window (:func:`uhi_sim.sun.window_share`), and ``hot_hours_shaded = sum_t hot_hours[t] - hot_sun``
  [h]: the window's sunshine hours the face spends in shade.

A step is rendered when the sun is up and, with a weather file, when it has any beam (DNI > 0):
night steps and overcast steps cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uhi_sim.exposure import FaceNormals
from uhi_sim.sun import SunPath

NAME = "direct"
#: the per-cell variables of this effect
VARIABLES = ("sun_hours", "direct_irradiation", "hot_hours_shaded")
#: key of the plain (unweighted) beam sum in :class:`BeamSums`
BEAM = "beam"


@dataclass(frozen=True)
class BeamSteps:
    """What each sun step contributes to the beam sums.

    Attributes
    ----------
    render : (n,) bool
        Steps that need a sun-view render.
    sunshine_hours : (n,) float64
        [h] added to ``sun_hours`` per unit lit fraction.
    beam_wh : (n,) float64
        [Wh m-2] DNI x duration: added to the direct sums per unit lit fraction and unit ``n.s``.
    hot_hours : (n,) float64 or None
        [h] the part of ``sunshine_hours`` inside the hot-hours window (``ranking.hot_hours``); None
        without a window (design-sun positions).
    """

    render: np.ndarray
    sunshine_hours: np.ndarray
    beam_wh: np.ndarray
    hot_hours: np.ndarray | None = None

    @property
    def indices(self) -> np.ndarray:
        """(k,) int64: the steps to render, in time order."""
        return np.flatnonzero(self.render)


def beam_steps(sun: SunPath, sunshine_threshold: float | None = None,
               hot_share: np.ndarray | None = None) -> BeamSteps:
    """The rendered steps and their weights for a sun path.

    Parameters
    ----------
    sun : SunPath
    sunshine_threshold : float, optional
        [W m-2] measured irradiance (a weather file's): only steps with some beam are rendered, and a
        step counts as sunshine where its DNI reaches this (WMO: 120 W m-2). None (clear sky): every
        step with the sun up is rendered and counts as sunshine.
    hot_share : (n,) float64, optional
        [1] share of each step in the hot-hours window (:func:`uhi_sim.sun.window_share`).
    """
    weather = sunshine_threshold is not None
    render = sun.up & (sun.dni > 0) if weather else sun.up.copy()
    sunshine = sun.hours * ((sun.dni >= sunshine_threshold) if weather else 1.0)
    sunshine = np.where(render, sunshine, 0.0)
    hot = None if hot_share is None else sunshine * np.asarray(hot_share, dtype=np.float64)
    return BeamSteps(render, sunshine, np.where(render, sun.dni * sun.hours, 0.0), hot)


@dataclass
class BeamSums:
    """Per-face beam sums of one geometry over the rendered steps.

    Attributes
    ----------
    sun_hours : (n,) float64
        [h]
    direct : dict of str -> (n,) float64
        [Wh m-2] ``sum_t f * max(0, n.s) * beam_wh[t] * w[t]`` for each named step weighting ``w``
        (:data:`BEAM`: ``w = 1``; transmission adds one per transmissivity series).
    hot_sun : (n,) float64 or None
        [h] ``sum_t f * hot_hours[t]``: sunlit hours inside the hot-hours window (None: no window).
    """

    sun_hours: np.ndarray
    direct: dict[str, np.ndarray]
    hot_sun: np.ndarray | None = None

    @classmethod
    def zeros(cls, n: int, keys, hot: bool = False) -> "BeamSums":
        return cls(np.zeros(n), {k: np.zeros(n) for k in keys}, np.zeros(n) if hot else None)

    def add(self, lit: np.ndarray, cos_incidence: np.ndarray, sunshine_hours: float, beam_wh: float,
            weights: dict[str, float], scratch: np.ndarray, work: np.ndarray | None = None,
            hot_hours: float = 0.0) -> None:
        """Add one step.

        Parameters
        ----------
        lit, cos_incidence : (n,) float64
            Lit fraction [1] and n.s [1] per face.
        sunshine_hours : float
            [h]
        beam_wh : float
            [Wh m-2] DNI x duration.
        weights : dict of str -> float
            The step's weight per key of ``direct``.
        scratch, work : (n,) float64
            Work arrays (``work`` optional: without it one array is allocated per call).
        hot_hours : float
            [h] the step's sunshine hours inside the hot-hours window (added to ``hot_sun``).
        """
        work = np.empty_like(scratch) if work is None else work
        np.multiply(lit, sunshine_hours, out=work)
        self.sun_hours += work
        if self.hot_sun is not None and hot_hours:
            np.multiply(lit, hot_hours, out=work)
            self.hot_sun += work
        np.maximum(cos_incidence, 0.0, out=scratch)
        scratch *= lit
        for key, arr in self.direct.items():
            w = beam_wh * weights[key]
            if w:
                np.multiply(scratch, w, out=work)
                arr += work

    def add_bin(self, lit: np.ndarray, cos_rep: np.ndarray, normals: np.ndarray, representative: np.ndarray,
                directions: np.ndarray, sunshine_hours: np.ndarray, beam_wh: np.ndarray,
                weights: dict[str, np.ndarray], scratch: np.ndarray, hot_hours: np.ndarray | None = None) -> None:
        """Add the ``m`` steps of one sun-direction bin, all sharing one render's lit fractions.

        The same sums as :meth:`add` once per step with ``lit * (n.s_i > 0)`` and the step's own
        ``n.s_i`` (up to rounding), at the cost of about two steps, whatever ``m``: where every step
        faces the face (``n.s_i > 0`` for all ``i``), ``sum_i max(0, n.s_i) beam_i w_i = n . sum_i
        beam_i w_i s_i`` exactly, so one matrix product per weighting does. Only faces that might see
        some steps of the bin from behind (``0 < n.r <= max |s_i - r|``, grazing faces, few) are summed
        step by step. Faces with ``n.r <= 0`` have ``lit = 0``.

        Parameters
        ----------
        lit : (n,) float64
            Lit fraction of the bin's render (0 where ``cos_rep <= 0``).
        cos_rep : (n,) float64
            ``n.r`` for the bin's representative direction ``r``.
        normals : (n, 3) float64 or FaceNormals
        representative : (3,) float64
            ``r``, the unit vector the bin was rendered at.
        directions : (m, 3) float64
            The steps' own unit vectors toward the sun.
        sunshine_hours, beam_wh : (m,) float64
            [h], [Wh m-2] per step (:class:`BeamSteps`).
        weights : dict of str -> (m,) float64
            Per-step weighting of each key of ``direct``.
        scratch : (n,) float64
        hot_hours : (m,) float64, optional
            [h] per step, inside the hot-hours window (added to ``hot_sun`` like the sun hours).
        """
        directions = np.asarray(directions, dtype=np.float64)
        normals = FaceNormals.of(normals)
        hours = float(np.sum(sunshine_hours))
        np.multiply(lit, hours, out=scratch)
        self.sun_hours += scratch
        hot = None if self.hot_sun is None or hot_hours is None else np.asarray(hot_hours, dtype=np.float64)
        hot_total = float(hot.sum()) if hot is not None else 0.0
        if hot_total:
            np.multiply(lit, hot_total, out=scratch)
            self.hot_sun += scratch
        vectors = {}
        for key, arr in self.direct.items():
            wb = beam_wh * weights[key]
            vec = wb @ directions  # (3,): sum_i beam_i w_i s_i
            vectors[key] = (wb, vec)
            if not wb.any():
                continue
            normals.dot(vec, scratch)
            np.maximum(scratch, 0.0, out=scratch)
            scratch *= lit
            arr += scratch
        # grazing faces: every step is within `reach` of r, so |n.s_i - n.r| <= reach for a unit normal
        reach = float(np.linalg.norm(directions - np.asarray(representative, np.float64), axis=1).max())
        g = np.flatnonzero((cos_rep > 0.0) & (cos_rep <= reach * (1.0 + 1e-9) + 1e-12))
        if not g.size:
            return
        ng = normals.take(g)
        c = ng @ directions.T  # (k, m)
        lg = lit[g]
        self.sun_hours[g] += lg * ((c > 0.0) @ sunshine_hours - hours)
        if hot_total:
            self.hot_sun[g] += lg * ((c > 0.0) @ hot - hot_total)
        cp = np.maximum(c, 0.0)
        for key, arr in self.direct.items():
            wb, vec = vectors[key]
            arr[g] += lg * (cp @ wb - np.maximum(ng @ vec, 0.0))


def variables(full: BeamSums, hot_window_hours: float | None = None) -> dict[str, np.ndarray]:
    """Per-face ``sun_hours`` [h] and ``direct_irradiation`` [Wh m-2] (trees opaque); with a hot-hours
    window (``full.hot_sun`` and ``hot_window_hours`` [h], the window's sunshine hours over the period,
    ``sum_t hot_hours[t]``) also ``hot_hours_shaded`` [h], the part of them in shade."""
    out = {"sun_hours": full.sun_hours, "direct_irradiation": full.direct[BEAM]}
    if full.hot_sun is not None and hot_window_hours is not None:
        out["hot_hours_shaded"] = np.maximum(hot_window_hours - full.hot_sun, 0.0)
    return out
