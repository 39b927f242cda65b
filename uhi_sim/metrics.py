"""The ranking's metrics: named functions of one result over one region's cells, each with a unit.

A metric (:class:`Metric`) reads the result variables it ``needs`` over a region's cells
(:class:`RegionData`) and returns one number; ``better`` says which way the ranking sorts. Every metric
also has three *change forms*, computed by the ranking from the metric's values (not by a function of
their own), named with a suffix:

* ``<name>_change``: the value minus the baseline's (the configuration named ``baseline``) [unit, or
  ``change_unit``: K for a temperature in degC];
* ``<name>_change_pct``: that change as a percentage of the baseline's value [%];
* ``<name>_per_tree``: the change divided by the configuration's trees minus the baseline's (the
  result attribute ``tree_count``) [unit per tree]; NaN where the counts are equal.

The change forms sort as their metric does (``better``): a lower ``direct_mean_change`` is better,
and so is a lower ``direct_mean_per_tree`` (a larger drop per tree).

Regions (:mod:`uhi_sim.ranking`): ``all`` (every valid cell), ``ground`` (cells whose DSM is within
``ranking.ground_tolerance`` of the DEM, :func:`ground_cells`, kept in the results as the variable
``ground``) and each area of ``ranking.areas``.

A new metric (e.g. a thermal one) joins with :func:`register`; its name must be new and must not end
in a change form's suffix.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import xarray as xr

from uhi_sim.effects import heat_stress

#: the change forms every metric has: suffix -> their description, from the metric's (``{d}``)
FORMS: dict[str, str] = {
    "change": "{d}, minus the baseline's",
    "change_pct": "{d}, minus the baseline's, as a percentage of the baseline's",
    "per_tree": "{d}, minus the baseline's, per tree added (the configuration's trees minus the baseline's)",
}
#: [m] default of ``ranking.ground_tolerance``: a cell is ground when its DSM height is within this of the
#: DEM. A documented default: it keeps kerbs, steps, grass and the DSM/DEM noise of one airborne-LiDAR
#: survey (about 0.1-0.2 m vertical error) and leaves out cars, walls, hedges, crowns and roofs. SOLWEIG's
#: building mask uses 2 m (``buildings = dsm - dem < 2``, Lindberg et al. 2008), for a DSM without
#: vegetation; give 2 to reproduce it.
GROUND_TOLERANCE = 0.5
#: default of ``ranking.hot_hours``: [start, end) [h] of local apparent solar time, the afternoon hours
#: around the day's highest air and radiant temperatures (a documented default)
HOT_HOURS = (12.0, 16.0)
#: a cell is *shaded in the hot hours* when it is in shade for at least this share of the window's
#: sunshine hours (a documented default: more often shaded than not)
SHADED_SHARE = 0.5


@dataclass(frozen=True)
class RegionData:
    """One result over one region: what a metric function reads.

    Attributes
    ----------
    dataset : xarray.Dataset
        The result file, open (read only what you need).
    mask : (rows, cols) bool or None
        The region's cells (None: every cell).
    cell_area : float
        [m2] the horizontal area of one cell (``|dx * dy|`` of the grid).
    """

    dataset: xr.Dataset
    mask: np.ndarray | None
    cell_area: float

    def values(self, name: str) -> np.ndarray:
        """A variable over the region's valid cells, float64.

        For a ``(y, x)`` variable: ``(k,)``, only the finite values (nodata cells dropped). For a
        variable with leading dimensions (``(day, y, x)``, ``(time, y, x)``): ``(..., k)`` over the
        region's cells, NaN kept.
        """
        var = self.dataset[name]
        v = var.values.astype(np.float64)
        if v.ndim < 2:
            raise ValueError(f"{name}: not a grid variable (dimensions {var.dims})")
        flat = v.reshape(v.shape[:-2] + (-1,))
        sel = flat if self.mask is None else flat[..., self.mask.ravel()]
        return sel[np.isfinite(sel)] if v.ndim == 2 else sel

    def attrs(self, name: str | None = None) -> dict:
        """The attributes of variable ``name`` (None: the file's global attributes)."""
        return dict(self.dataset.attrs if name is None else self.dataset[name].attrs)


@dataclass(frozen=True)
class Metric:
    """A named metric of one result over one region.

    Attributes
    ----------
    name : str
        Lower case, ``[a-z0-9_]``; ``ranking.metric`` and ``uhi-sim rank --metric`` take it.
    unit : str
        UDUNITS form (``W h m-2``, ``h``, ``m2``, ``degC``).
    description : str
        One line for people (the ``--help`` list, the ranking's header).
    needs : tuple of str
        The result variables ``fn`` reads; a result without one of them cannot be ranked by it.
    better : {"lower", "higher"}
        Which values rank first.
    fn : callable(RegionData) -> float, or None
        The metric's value; None for a change form (computed by the ranking from ``of``).
    of : str or None
        A change form's metric.
    form : {"value", "change", "change_pct", "per_tree"}
    change_unit : str or None
        The unit of a difference of two values when it is not ``unit`` (``K`` for ``degC``).
    """

    name: str
    unit: str
    description: str
    needs: tuple[str, ...]
    better: Literal["lower", "higher"]
    fn: Callable[[RegionData], float] | None
    of: str | None = None
    form: Literal["value", "change", "change_pct", "per_tree"] = "value"
    change_unit: str | None = None

    @property
    def base(self) -> str:
        """The metric whose values this one is computed from (its own name for a value)."""
        return self.of or self.name


#: every metric by name, the change forms included (:func:`register`)
METRICS: dict[str, Metric] = {}


def register(metric: Metric) -> Metric:
    """Add ``metric`` (a value, ``fn`` given) and its three change forms to :data:`METRICS`.

    Raises
    ------
    ValueError
        The name is taken, ends in a change form's suffix, or the metric has no function.
    """
    if metric.fn is None or metric.form != "value":
        raise ValueError(f"metric {metric.name!r}: register a value (with fn); its change forms follow")
    if any(metric.name.endswith("_" + s) for s in FORMS):
        raise ValueError(f"metric {metric.name!r}: the suffixes {', '.join('_' + s for s in FORMS)} are the change forms'")
    names = [metric.name] + [f"{metric.name}_{s}" for s in FORMS]
    taken = [n for n in names if n in METRICS]
    if taken:
        raise ValueError(f"metric {taken[0]!r} exists already")
    METRICS[metric.name] = metric
    delta = metric.change_unit or metric.unit
    units = {"change": delta, "change_pct": "%", "per_tree": f"{delta} per tree"}
    for s, text in FORMS.items():
        METRICS[f"{metric.name}_{s}"] = Metric(f"{metric.name}_{s}", units[s], text.format(d=metric.description),
                                               metric.needs, metric.better, None, metric.name, s)
    return metric


def get(name: str) -> Metric:
    """The metric ``name``.

    Raises
    ------
    KeyError
        One line: the unknown name, the closest name ("did you mean") and the metrics (values; each
        has the change forms).
    """
    if name in METRICS:
        return METRICS[name]
    hint = difflib.get_close_matches(name, list(METRICS), n=1)
    hint_text = f" (did you mean {hint[0]!r}?)" if hint else ""
    raise KeyError(f"unknown metric {name!r}{hint_text}; metrics: {', '.join(values())} (each also as "
                   f"{', '.join('NAME_' + s for s in FORMS)})")


def values() -> list[str]:
    """The names of the metrics that are values (not change forms), in registration order."""
    return [n for n, m in METRICS.items() if m.form == "value"]


def help_text() -> str:
    """``name [unit]: description`` of every value metric, one per line (the CLI's ``--help``)."""
    return "\n".join(f"{m.name} [{m.unit}]: {m.description}" for m in (METRICS[n] for n in values()))


# ----------------------------------------------------------------------------------------------
# the metrics


def _mean(name: str) -> Callable[[RegionData], float]:
    def mean(data: RegionData) -> float:
        v = data.values(name)
        return float(np.mean(v)) if v.size else float("nan")

    mean.__doc__ = f"Mean of ``{name}`` over the region's valid cells (each cell weighs the same)."
    return mean


def _p95(name: str) -> Callable[[RegionData], float]:
    def p95(data: RegionData) -> float:
        v = data.values(name)
        return float(np.percentile(v, 95.0)) if v.size else float("nan")

    p95.__doc__ = (f"95th percentile of ``{name}`` over the region's valid cells (numpy's linear interpolation "
                   "between the closest ranks).")
    return p95


def hot_shade_area(data: RegionData) -> float:
    """[m2] The region's area shaded in the hot hours: cells whose ``hot_hours_shaded`` [h] is at least
    :data:`SHADED_SHARE` of the window's sunshine hours (the variable's attribute
    ``window_sunshine_hours``), times the cell area. No sunshine in the window: 0."""
    total = float(data.attrs("hot_hours_shaded").get("window_sunshine_hours", np.nan))
    v = data.values("hot_hours_shaded")
    if not np.isfinite(total):
        return float("nan")
    if total <= 0:
        return 0.0
    return float(np.count_nonzero(v >= SHADED_SHARE * total)) * data.cell_area


register(Metric("direct_mean", "W h m-2", "mean direct (beam) irradiation of the cells' top surfaces",
                ("direct_irradiation",), "lower", _mean("direct_irradiation")))
register(Metric("direct_p95", "W h m-2", "95th percentile of the cells' direct irradiation",
                ("direct_irradiation",), "lower", _p95("direct_irradiation")))
register(Metric("global_mean", "W h m-2", "mean global irradiation (direct + diffuse; effect global)",
                ("global_irradiation",), "lower", _mean("global_irradiation")))
register(Metric("global_p95", "W h m-2", "95th percentile of the cells' global irradiation (effect global)",
                ("global_irradiation",), "lower", _p95("global_irradiation")))
register(Metric("sun_hours_mean", "h", "mean hours of direct sun of the cells' top surfaces",
                ("sun_hours",), "lower", _mean("sun_hours")))
register(Metric("hot_shade_area", "m2", "area in shade for at least half of the hot hours' sunshine "
                "(ranking.hot_hours, local solar time)", ("hot_hours_shaded",), "higher", hot_shade_area))
register(Metric("surface_temperature_mean", "degC", "mean over the period of the cells' top-surface temperature "
                "(thermal effects)", ("surface_temperature_mean",), "lower", _mean("surface_temperature_mean"),
                change_unit="K"))



def _heat(fn, name: str, area: bool = False) -> Callable[[RegionData], float]:
    """A metric of :mod:`uhi_sim.effects.heat_stress` over the region: ``fn(variable, [cell area,] mask)``."""
    def metric(data: RegionData) -> float:
        values = data.dataset[name].values
        return fn(values, data.cell_area, data.mask) if area else fn(values, data.mask)
    return metric


# the heat a person feels (effects tmrt and utci): over the people's ground cells in the region
register(Metric("tmrt_mean", "degC", "mean over the period of the mean radiant temperature at output.height (effect "
                "tmrt)", ("tmrt_mean",), "lower", _heat(heat_stress.tmrt_mean, "tmrt_mean"), change_unit="K"))
register(Metric("tmrt_max", "degC", "the cells' mean of each cell's highest Tmrt of the period (effect tmrt)",
                ("tmrt_max",), "lower", _heat(heat_stress.tmrt_max, "tmrt_max"), change_unit="K"))
register(Metric("utci_mean", "degC", "mean over the period of the UTCI at output.height (effect utci)", ("utci_mean",),
                "lower", _heat(heat_stress.utci_mean, "utci_mean"), change_unit="K"))
register(Metric("strong_heat_stress_hours", "h", "the cells' mean of the hours with UTCI above 32 degC (strong heat "
                "stress or worse; effect utci)", ("heat_stress_hours",), "lower",
                _heat(heat_stress.strong_heat_stress_hours, "heat_stress_hours")))
register(Metric("heat_stress_area", "m2", "ground with at least one hour of UTCI above 32 degC (effect utci)",
                ("heat_stress_hours",), "lower", _heat(heat_stress.heat_stress_area, "heat_stress_hours", area=True)))

def default_metric(variables) -> str:
    """The metric a ranking uses when none is named: the heat people feel where the results hold it
    (``strong_heat_stress_hours`` with UTCI, else ``tmrt_mean``), else with the thermal effects' results
    the mean surface temperature, else the mean direct irradiation."""
    have = set(variables)
    for name, needs in (("strong_heat_stress_hours", "heat_stress_hours"), ("tmrt_mean", "tmrt_mean"),
                        ("surface_temperature_mean", "surface_temperature_mean")):
        if needs in have:
            return name
    return "direct_mean"


def ground_cells(dsm: np.ndarray, dem: np.ndarray, tolerance: float = GROUND_TOLERANCE) -> np.ndarray:
    """(rows, cols) bool: the cells whose top surface is the ground, ``|dsm - dem| <= tolerance``.

    Parameters
    ----------
    dsm, dem : (rows, cols) float64
        [m] surface and ground heights on one grid; NaN (nodata) in either is not ground.
    tolerance : float
        [m] (``ranking.ground_tolerance``, default :data:`GROUND_TOLERANCE`).
    """
    with np.errstate(invalid="ignore"):
        return np.abs(np.asarray(dsm, np.float64) - np.asarray(dem, np.float64)) <= tolerance


def changes(value: np.ndarray, baseline: float, trees: np.ndarray, baseline_trees: float) -> dict[str, np.ndarray]:
    """The change forms of a metric's values.

    Parameters
    ----------
    value : (n,) float64
        The metric per configuration [unit].
    baseline : float
        The baseline's value [unit].
    trees : (n,) float64
        Each configuration's tree count (NaN: not recorded).
    baseline_trees : float

    Returns
    -------
    dict with ``change`` [unit], ``change_pct`` [%] and ``per_tree`` [unit per tree] (n,) float64;
    ``change_pct`` is NaN where the baseline's value is 0, ``per_tree`` where the counts are equal.
    """
    value = np.asarray(value, np.float64)
    change = value - baseline
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = np.where(baseline != 0, 100.0 * change / baseline, np.nan)
        added = np.asarray(trees, np.float64) - baseline_trees
        per_tree = np.where(added != 0, change / added, np.nan)
    return {"change": change, "change_pct": pct, "per_tree": per_tree}
