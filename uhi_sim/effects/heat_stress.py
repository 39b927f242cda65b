"""Ranking metrics of the heat a person feels, over the grid variables of effects ``tmrt`` and ``utci``.

Plain functions of arrays (a result file's variables, :data:`uhi_sim.output.VARIABLES`), each over
the ground cells (finite values) inside an optional boolean cell mask (the whole grid, or a
``ranking.areas`` region); lower is better for every one of them. :data:`METRICS` names them with
the variable each reads and its unit, for a ranking to register.

* ``tmrt_mean`` [degC]: the cells' mean of the period's mean Tmrt;
* ``tmrt_max`` [degC]: the cells' mean of each cell's highest Tmrt of the period (the hottest hour
  where each person stands, not the single hottest cell, which one sunlit corner would decide);
* ``utci_mean`` [degC]: the cells' mean of the period's mean UTCI;
* ``strong_heat_stress_hours`` [h]: the cells' mean of the hours with UTCI above 32 degC (strong heat
  stress or worse, Broede et al. 2012), the default when UTCI is computed;
* ``heat_stress_area`` [m2]: the ground with at least one hour of strong heat stress;
* :func:`per_tree_change`: a metric's change against the baseline per tree planted.
"""

from __future__ import annotations

import numpy as np

from uhi_sim.thermal.person import UTCI_CATEGORIES

#: the category of ``heat_stress_hours`` the strong-heat-stress metrics read (UTCI > 32 degC)
STRONG = UTCI_CATEGORIES.index("strong")


def _over(values: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """(k,) float64: the finite values (the ground cells) inside ``mask`` (rows, cols) bool."""
    v = np.asarray(values, dtype=np.float64)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != v.shape[-2:]:
            raise ValueError(f"the mask's grid {m.shape} is not the variable's {v.shape[-2:]}")
        v = v[..., m]
    v = v.ravel()
    return v[np.isfinite(v)]


def _mean(values: np.ndarray, mask: np.ndarray | None) -> float:
    v = _over(values, mask)
    return float(v.mean()) if len(v) else float("nan")


def tmrt_mean(tmrt_mean_cells: np.ndarray, mask: np.ndarray | None = None) -> float:
    """[degC] the mean over the ground cells of ``tmrt_mean`` (rows, cols) [degC]; NaN without ground."""
    return _mean(tmrt_mean_cells, mask)


def tmrt_max(tmrt_max_cells: np.ndarray, mask: np.ndarray | None = None) -> float:
    """[degC] the mean over the ground cells of each cell's highest Tmrt, ``tmrt_max`` (rows, cols) [degC]."""
    return _mean(tmrt_max_cells, mask)


def utci_mean(utci_mean_cells: np.ndarray, mask: np.ndarray | None = None) -> float:
    """[degC] the mean over the ground cells of ``utci_mean`` (rows, cols) [degC]."""
    return _mean(utci_mean_cells, mask)


def strong_heat_stress_hours(heat_stress_hours: np.ndarray, mask: np.ndarray | None = None) -> float:
    """[h] the mean over the ground cells of the hours with strong heat stress or worse (UTCI > 32 degC).

    ``heat_stress_hours`` (4, rows, cols) [h]: the variable of that name (categories moderate, strong,
    very strong, extreme)."""
    return _mean(np.asarray(heat_stress_hours)[STRONG], mask)


def heat_stress_area(heat_stress_hours: np.ndarray, cell_area: float, mask: np.ndarray | None = None) -> float:
    """[m2] the ground with at least one hour of strong heat stress (UTCI > 32 degC).

    ``heat_stress_hours`` (4, rows, cols) [h]; ``cell_area`` [m2] of one cell."""
    return float((_over(np.asarray(heat_stress_hours)[STRONG], mask) > 0).sum() * float(cell_area))


def per_tree_change(value: float, baseline: float, n_trees: int) -> float:
    """A metric's change against the baseline per tree, ``(value - baseline) / n_trees`` (in the metric's
    unit per tree; negative: each tree lowers it); NaN without trees."""
    return float((value - baseline) / n_trees) if n_trees > 0 else float("nan")


#: metric -> (the variable it reads, its unit, the function); ``heat_stress_area`` also takes the cell area
METRICS: dict[str, tuple[str, str, object]] = {
    "tmrt_mean": ("tmrt_mean", "degC", tmrt_mean),
    "tmrt_max": ("tmrt_max", "degC", tmrt_max),
    "utci_mean": ("utci_mean", "degC", utci_mean),
    "strong_heat_stress_hours": ("heat_stress_hours", "h", strong_heat_stress_hours),
    "heat_stress_area": ("heat_stress_hours", "m2", heat_stress_area),
}
#: the ranking's default metric when a result holds UTCI
DEFAULT_WITH_UTCI = "strong_heat_stress_hours"
