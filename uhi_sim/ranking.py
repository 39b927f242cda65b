"""Scenario ranking from the NetCDF files of a run, by a named metric (:mod:`uhi_sim.metrics`), per region.

Every region gets its own table and file: ``all`` (every valid cell: ``ranking.csv``), ``ground`` (the
results' variable ``ground``, written with a ``dem``: ``ranking_ground.csv``) and each area of interest
(``ranking_<area>.csv``). A table's columns (:data:`COLUMNS`): ``rank``, ``name``, ``ranked_by`` (the
metric or change form the rows are sorted by, :data:`uhi_sim.metrics.METRICS`), ``region``, ``metric``
and ``unit`` (the metric whose value the row holds), ``value``, ``change`` and ``change_pct`` against the
configuration named ``baseline``, ``trees`` (the result attribute ``tree_count``) and ``per_tree``
(``change`` / (``trees`` - the baseline's)); then, as before, the mean sun hours and direct irradiation
and their changes (:data:`SUMMARY`), and with the thermal effects the mean surface temperature and its
change (:data:`HEAT_COLUMNS`). Equal values share a rank (1, 2, 2, 4), listed by name; no value ranks
last. The default metric is :func:`uhi_sim.metrics.default_metric`'s (the mean surface temperature with
the thermal effects, else the mean direct irradiation).

Only results of one scene are ranked together (the ``scene_digest`` attribute, :mod:`uhi_sim.provenance`),
and only intact ones (the data checksum, :func:`uhi_sim.runfolder.damage`).
"""

from __future__ import annotations

import contextlib
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from uhi_sim import metrics as registry
from uhi_sim.areas import Grid, area_mask
from uhi_sim.config import VectorFile
from uhi_sim.errors import InputFileError, OutputError
from uhi_sim.runfolder import (
    MANIFEST_NAME,
    claim,
    foreign_files,
    forget,
    record,
    refuse_damaged,
    run_lock,
    write_text_atomic,
)

BASELINE = "baseline"
#: the region of every valid cell (``ranking.csv``) and the one of the variable ``ground`` (``ranking_ground.csv``)
ALL, GROUND = "all", "ground"
#: the metric's columns of a ranking table
METRIC_COLUMNS = ["rank", "name", "ranked_by", "region", "metric", "unit", "value", "change", "change_pct", "trees",
                  "per_tree"]
#: the summary columns every table keeps (the ranking's columns before metrics could be chosen)
SUMMARY = ["mean_sun_hours_h", "mean_direct_irradiation_Wh_m2", "delta_sun_hours_h", "delta_direct_irradiation_Wh_m2",
           "delta_direct_irradiation_pct"]
COLUMNS = METRIC_COLUMNS + SUMMARY


def result_files(folder: Path) -> list[Path]:
    """The configuration NetCDF files of a run folder (written by uhi-sim)."""
    return sorted(p for p in Path(folder).glob("*.nc") if not p.name.startswith("."))


#: global attributes that must agree for two results to be ranked together: the period or design
#: suns, the site, the effects and irradiance source (``sampling``) and the accuracy settings; then
#: the grid, then the scene digest, which covers all of these and the DSM's bytes
COMPARABLE = ("period_start", "period_end", "period_step", "period", "sun_positions", "site_latitude_deg",
              "site_longitude_deg", "site_altitude_m", "effects", "sampling", "pixel_size_m", "refine",
              "sun_bin_deg")
#: the attribute that records the scene a result was computed on (:func:`uhi_sim.provenance.scene_hash`)
SCENE_DIGEST = "scene_digest"
#: with the thermal effects, the tables also hold the cells' mean surface temperature and its change
HEAT_VARIABLE = "surface_temperature_mean"
HEAT_COLUMN = "mean_surface_temperature_C"
HEAT_DELTA = "delta_surface_temperature_K"
HEAT_COLUMNS = [HEAT_COLUMN, HEAT_DELTA]
#: result variable -> the summary column of its mean
MEANS = {"sun_hours": "mean_sun_hours_h", "direct_irradiation": "mean_direct_irradiation_Wh_m2",
         HEAT_VARIABLE: HEAT_COLUMN}
#: metric -> the summary column that holds its value (for rows made before metrics could be chosen)
_SAME = {"sun_hours_mean": "mean_sun_hours_h", "direct_mean": "mean_direct_irradiation_Wh_m2",
         "surface_temperature_mean": HEAT_COLUMN}


def metrics(path: Path, signature: dict | None = None, areas: dict[str, np.ndarray] | None = None,
            metric: str | None = None) -> dict:
    """One result file's row: ``name``, ``trees``, the metric's ``value`` and the summary means over
    the valid cells; ``regions``: region -> the same over its cells, ``region_cells``: region -> its
    number of valid cells, for ``ground`` (when the result holds it) and each of ``areas``.

    ``signature``: when given, filled with what must agree for results to be compared: the
    :data:`COMPARABLE` attributes (durations and times normalised) and the grid (``x``, ``y``).
    ``areas``: name -> (rows, cols) bool masks (:mod:`uhi_sim.areas`). ``metric``: a name of
    :data:`uhi_sim.metrics.METRICS` (default: :func:`uhi_sim.metrics.default_metric` of the file).
    """
    name, data, sig, grid = _read(path)
    if signature is not None:
        signature.update(sig)
    return _row(path, name, data, grid, areas, resolve_metric(metric, [(path, data)]))


def resolve_metric(metric: str | None, results: list[tuple[Path, xr.Dataset]]) -> registry.Metric:
    """The metric to rank ``results`` by: ``metric``, or the default for their variables.

    Raises
    ------
    InputFileError
        A named metric one of the results lacks a variable for (naming the file, the metric and the
        variable).
    """
    if metric is None:
        first = results[0][1] if results else {}
        return registry.METRICS[registry.default_metric(first)]
    m = registry.get(metric)
    for path, data in results:
        missing = [v for v in m.needs if v not in data]
        if missing:
            raise InputFileError(f"{path}: cannot rank by {m.name!r}: it needs the variable {missing[0]!r}, which this "
                                 "result does not hold (computed without the effect or the period it needs, or by an "
                                 "older uhi-sim); choose another metric or recompute")
    return m


def _read(path: Path) -> tuple[str, xr.Dataset, dict, Grid | None]:
    """(configuration name, the result's grid variables and attributes, loaded; signature; Grid or
    None without ``x``, ``y``) of a result file."""
    try:
        with xr.open_dataset(path) as ds:
            name = ds.attrs.get("configuration", path.stem)
            if "configuration" not in ds.attrs and "sun_hours" not in ds:
                raise KeyError("sun_hours")
            grid_vars = [v for v in ds.data_vars if ds[v].dims[-2:] == ("y", "x")]
            data = ds[grid_vars].load()
            grid = Grid.of_result(ds) if {"x", "y"} <= set(ds.coords) else None
            return str(name), data, _signature(ds), grid
    except (OSError, KeyError, ValueError, IndexError, RuntimeError) as exc:  # RuntimeError: NetCDF: HDF error
        raise InputFileError(f"{path}: not a uhi-sim result ({str(exc).splitlines()[0] if str(exc) else exc!r})") from None


def _values(data: xr.Dataset, mask: np.ndarray | None, cell_area: float, metric: registry.Metric) -> dict:
    """The metric's value and the summary means over the cells of ``mask`` (None: every cell)."""
    region = registry.RegionData(data, mask, cell_area)
    base = registry.METRICS[metric.base]
    if all(v in data for v in base.needs):
        value = base.fn(region)
    else:  # the default metric of results without its variables (a run without 'direct'): ranked last
        value = float("nan")
    row = {"value": value}
    for var, col in MEANS.items():
        if var in data:
            v = region.values(var)
            row[col] = float(np.mean(v)) if v.size else float("nan")
        elif var != HEAT_VARIABLE:
            row[col] = float("nan")
    return row


def _row(path: Path, name: str, data: xr.Dataset, grid: Grid | None, areas: dict[str, np.ndarray] | None,
         metric: registry.Metric) -> dict:
    shape = tuple(data.sizes[d] for d in ("y", "x")) if {"y", "x"} <= set(data.dims) else None
    cell_area = grid.cell_size ** 2 if grid is not None else 1.0
    regions: dict[str, np.ndarray] = {}
    if "ground" in data:
        regions[GROUND] = data["ground"].values == 1
    for a, mask in (areas or {}).items():
        if shape is not None and mask.shape != shape:
            raise InputFileError(f"{path}: its grid ({' x '.join(map(str, shape))} cells) is not the "
                                 f"area {a!r}'s ({mask.shape[0]} x {mask.shape[1]})")
        regions[a] = mask
    trees = data.attrs.get("tree_count")
    row = {"name": name, "metric": metric.name, "trees": float(trees) if trees is not None else float("nan"),
           **_values(data, None, cell_area, metric)}
    present = [v for v in ("sun_hours", "direct_irradiation") if v in data]
    valid = np.isfinite(data[present[0]].values) if present else None
    row["regions"] = {a: _values(data, mask, cell_area, metric) for a, mask in regions.items()}
    row["region_cells"] = {a: int((mask & valid).sum()) if valid is not None else int(mask.sum())
                           for a, mask in regions.items()}
    return row


#: the weather file's path in ``sampling`` (before it had its own attribute, ``irradiance_file``, and
#: the ``(attribute irradiance_file; `` since): not what makes results comparable (its bytes are in the
#: scene digest)
_WEATHER_FILE = re.compile(r"the weather file .*?\(?(?:attribute irradiance_file; )?EPW,")


def _signature(ds: xr.Dataset) -> dict:
    sig = {}
    for key in COMPARABLE:
        v = ds.attrs.get(key)
        if key == "period_step" and v is not None:
            v = pd.Timedelta(v)  # '0 days 01:00:00' (before) and 'P0DT1H0M0S' are the same step
        elif key in ("period_start", "period_end") and v is not None:
            v = pd.Timestamp(v)
        elif key == "sampling" and isinstance(v, str):
            v = _WEATHER_FILE.sub("the weather file (EPW,", v)
        elif isinstance(v, np.generic):
            v = v.item()
        sig[key] = v
    for axis in ("y", "x"):
        c = ds[axis].values if axis in ds.coords else np.array([])
        sig[f"grid {axis}"] = (len(c), float(c[0]) if len(c) else None, float(c[-1]) if len(c) else None)
    sig[SCENE_DIGEST] = ds.attrs.get(SCENE_DIGEST)  # last: a difference above names what differs
    return sig


def difference(ref: dict, sig: dict) -> str | None:
    """What differs between two result signatures (:func:`metrics`), as ``key: a vs b``; None when
    they were computed alike."""
    for key, want in ref.items():
        got = sig.get(key)
        if got != want:
            why = (": another DSM, site, period, effect or setting" if key == SCENE_DIGEST else "")
            return f"{key}: {_show(want, key)} vs {_show(got, key)}{why}"
    return None


def check_comparable(folder: Path, signatures: list[tuple[Path, dict]]) -> None:
    """Refuse to rank results that were not computed alike (another period, site, grid, effect,
    accuracy setting or scene digest): their means would not compare scenarios."""
    if not signatures:
        return
    first, ref = signatures[0]
    for path, sig in signatures[1:]:
        what = difference(ref, sig)
        if what is not None:
            raise InputFileError(
                f"{folder}: {first.name} and {path.name} were not computed alike ({what}); rank the results of "
                "one run together, move the others out of the folder, or leave them out with rank --keep-matching")


def _show(v, key: str = "") -> str:
    if key == SCENE_DIGEST:
        return str(v)[:12] if v else "none recorded"
    if isinstance(v, pd.Timedelta):
        return v.isoformat()
    if isinstance(v, pd.Timestamp):
        return v.isoformat()
    if isinstance(v, tuple) and len(v) == 3:
        return f"{v[0]} cells from {v[1]:.2f} to {v[2]:.2f}" if v[1] is not None else "none"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def rank_table(rows: list[dict], metric: str | None = None, region: str = ALL) -> pd.DataFrame:
    """Rank configurations by a metric (:data:`uhi_sim.metrics.METRICS`) over one region.

    Parameters
    ----------
    rows : list of dict
        One per configuration: ``name``, ``value`` (the metric's, or of the metric a change form is
        of), ``trees``, the summary means (:data:`MEANS`); rows without ``value`` take it from the
        summary column of the same quantity.
    metric : str, optional
        The metric or change form to sort by (default: the rows' ``metric``, else
        :func:`uhi_sim.metrics.default_metric`).
    region : str
        Written into the ``region`` column.

    Returns
    -------
    DataFrame
        :data:`COLUMNS` (and :data:`HEAT_COLUMNS` when the rows have surface temperatures); sorted by
        the metric, best first (``better``), equal values sharing a rank (1, 2, 2, 4) listed by name,
        no value last. ``attrs``: ``metric``, ``unit``, ``description``, ``better``, ``region``.
    """
    df = pd.DataFrame(rows).drop(columns=["regions", "region_cells"], errors="ignore")
    heat = HEAT_COLUMN in df and df[HEAT_COLUMN].notna().any()
    if metric is None:
        named = df["metric"].dropna() if "metric" in df else pd.Series([], dtype=object)
        metric = named.iloc[0] if len(named) else registry.default_metric([HEAT_VARIABLE] if heat else [])
    m = registry.get(metric)
    base = registry.METRICS[m.base]
    if df.empty:
        out = pd.DataFrame(columns=COLUMNS)
    else:
        if "value" not in df:
            df["value"] = df[_SAME[base.name]] if base.name in _SAME and _SAME[base.name] in df else np.nan
        df["trees"] = df["trees"].astype(np.float64) if "trees" in df else np.nan
        for col in MEANS.values():
            if col not in df and col != HEAT_COLUMN:
                df[col] = np.nan
        ref = df[df["name"] == BASELINE]
        b = ref.iloc[0] if len(ref) else None
        forms = registry.changes(df["value"].to_numpy(np.float64), float(b["value"]) if b is not None else np.nan,
                                 df["trees"].to_numpy(), float(b["trees"]) if b is not None else np.nan)
        for k, v in forms.items():
            df[k] = v
        pairs = [("mean_sun_hours_h", "delta_sun_hours_h"), ("mean_direct_irradiation_Wh_m2", "delta_direct_irradiation_Wh_m2")]
        for col, delta in pairs + ([(HEAT_COLUMN, HEAT_DELTA)] if heat else []):
            df[delta] = df[col] - b[col] if b is not None else np.nan
        with np.errstate(divide="ignore", invalid="ignore"):
            df["delta_direct_irradiation_pct"] = (100.0 * df["delta_direct_irradiation_Wh_m2"]
                                                  / b["mean_direct_irradiation_Wh_m2"]) if b is not None else np.nan
        key = m.form if m.form != "value" else "value"
        order = df[key] if m.better == "lower" else -df[key]
        df = df.assign(_order=order).sort_values(["_order", "name"], kind="stable", na_position="last")
        df.insert(0, "rank", df["_order"].rank(method="min", na_option="bottom").astype(np.int64).to_numpy())
        df = df.reset_index(drop=True)
        df["ranked_by"], df["region"], df["metric"], df["unit"] = m.name, region, base.name, base.unit
        out = df[COLUMNS + (HEAT_COLUMNS if heat else [])]
    out.attrs.update(metric=m.name, unit=m.unit, description=m.description, better=m.better, region=region)
    return out


def area_tables(rows: list[dict], metric: str | None = None) -> dict[str, pd.DataFrame]:
    """region -> its ranking (:func:`rank_table`), for ``ground`` and each area of :func:`metrics` rows;
    each table's ``attrs["cells"]`` is the region's number of valid cells."""
    names = list(rows[0].get("regions", {})) if rows else []
    tables = {}
    for a in names:
        tables[a] = rank_table([{"name": r["name"], "metric": r.get("metric"), "trees": r.get("trees"),
                                 **r["regions"][a]} for r in rows], metric, a)
        tables[a].attrs["cells"] = rows[0]["region_cells"][a]
    return tables


def area_file(folder: Path, area: str) -> Path:
    return Path(folder) / f"ranking_{area}.csv"


def other_area_files(folder: Path, areas) -> list[tuple[str, Path]]:
    """(area, path) of the ``ranking_<area>.csv`` files in ``folder`` whose area is not in ``areas``,
    by name."""
    found = ((old.stem[len("ranking_"):], old) for old in sorted(Path(folder).glob("ranking_*.csv")))
    return [(name, old) for name, old in found if name not in areas]


def write_rankings(folder: Path, table: pd.DataFrame, areas: dict[str, pd.DataFrame], prune: bool = False) -> None:
    """``ranking.csv`` and one ``ranking_<area>.csv`` per area, each written atomically. ``prune`` (a
    run): the area rankings of areas no longer asked for are removed, so that the folder describes
    the run just made."""
    folder = Path(folder)
    names = ranking_names(areas)
    foreign = foreign_files(folder, names)
    if foreign:
        raise_foreign(folder, foreign[0])
    if prune:  # only the ones uhi-sim wrote (the manifest's, or an earlier uhi-sim's)
        ours = [old.name for _, old in other_area_files(folder, areas) if not foreign_files(folder, [old.name])]
        for name in ours:
            (folder / name).unlink(missing_ok=True)
        forget(folder, ours)
    claim(folder, names)
    write_text_atomic(table.to_csv(index=False, float_format="%.6g"), folder / "ranking.csv")
    for a, df in areas.items():
        write_text_atomic(df.to_csv(index=False, float_format="%.6g"), area_file(folder, a))
    record(folder, names)


def ranking_names(areas) -> list[str]:
    """The files a ranking writes: ``ranking.csv`` and one ``ranking_<area>.csv`` per area."""
    return ["ranking.csv", *(area_file(".", a).name for a in areas)]


def raise_foreign(folder: Path, name: str) -> None:
    """Refuse to replace a file uhi-sim did not write (:func:`uhi_sim.runfolder.foreign_files`)."""
    raise OutputError(f"{Path(folder) / name}: a file uhi-sim did not write (not in the folder's manifest "
                      f"{MANIFEST_NAME}) would be replaced; move it, or choose another folder")


def rank_folder(folder: Path, write: bool = True, areas: dict[str, VectorFile] | None = None,
                warn=None, keep_matching: bool = False, metric: str | None = None
                ) -> tuple[pd.DataFrame, dict[str, pd.DataFrame]]:
    """Rank every result in ``folder`` by ``metric`` (a name of :data:`uhi_sim.metrics.METRICS`;
    default :func:`uhi_sim.metrics.default_metric`), over every valid cell, over the region ``ground``
    when the results hold it, and over each area of ``areas`` (name -> polygons in a vector file, its
    layer, or a mask raster: :func:`uhi_sim.areas.area_mask` on the results' grid); writes
    ``folder/ranking.csv`` and ``folder/ranking_<region>.csv`` when ``write``, holding the folder's run
    lock (:func:`uhi_sim.runfolder.run_lock`). ``warn`` gets one-line notes.

    ``keep_matching``: instead of refusing results of different scenes (``scene_digest``), rank those
    of the scene most of the files share (on a tie: the newest file's) and leave out every other file,
    each with a warning.

    Returns
    -------
    (table, {area: table})

    Raises
    ------
    InputFileError
        No such folder, no results, a file that is not a uhi-sim result or is damaged (its data
        checksum fails), results not computed alike (:data:`COMPARABLE`, the grid, the scene digest),
        a bad area, or a metric whose variables a result lacks: nothing is written then.
    OutputError
        A run holds the folder's lock, or ``ranking.csv`` is a file uhi-sim did not write.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such results folder")
    lock = run_lock(folder, what="rank when it is done") if write else contextlib.nullcontext()
    with lock:
        files = result_files(folder)
        if not files:
            raise InputFileError(f"{folder}: no uhi-sim results (*.nc) in this folder")
        refuse_damaged(files)
        read = [(p, *_read(p)) for p in files]  # (path, name, values, signature, grid)
        if keep_matching:
            read = _matching(read, warn)
        chosen = resolve_metric(metric, [(r[0], r[2]) for r in read])
        rows, first, masks = [], None, {}
        for p, name, data, sig, grid in read:
            if first is None:
                first = (p, sig)
                if areas and grid is None:
                    raise InputFileError(f"{p}: not a uhi-sim result (no x, y grid to place the areas on)")
                masks = {a: area_mask(f.path, grid, f"--area {a}", warn, layer=f.layer) for a, f in (areas or {}).items()}
            check_comparable(folder, [first, (p, sig)])  # the same grid, among other things, before the areas
            rows.append(_row(p, name, data, grid, masks, chosen))
        df, by_area = rank_table(rows, chosen.name), area_tables(rows, chosen.name)
        if write:
            write_rankings(folder, df, by_area)
            for name, old in other_area_files(folder, by_area) if warn is not None else []:
                if name == GROUND:
                    continue  # the results hold no ground now: left as it was, said below

                # left as they were: they may rank other results
                warn(f"{old}: not updated (an earlier ranking of area {name!r}); rank with --area {name}=FILE "
                     "to update it, or delete it")
    return df, by_area


def _matching(read: list[tuple], warn) -> list[tuple]:
    """The results of the scene most files share (on a tie, the newest file's scene); a warning for
    each file left out, naming what differs."""
    count = Counter(sig[SCENE_DIGEST] for _, _, _, sig, _ in read)
    newest = max(read, key=lambda r: r[0].stat().st_mtime_ns)[3][SCENE_DIGEST]
    top = max(count.values())
    want = newest if count[newest] == top else next(d for d, n in count.items() if n == top)
    ref = next(r for r in read if r[3][SCENE_DIGEST] == want)
    kept = []
    for r in read:
        if r[3][SCENE_DIGEST] == want:
            kept.append(r)
        elif warn is not None:
            warn(f"{r[0]}: left out of the ranking (--keep-matching): not computed like {ref[0].name} and "
                 f"{count[want] - 1} other(s) ({difference(ref[3], r[3])})")
    return kept


def format_table(df: pd.DataFrame) -> str:
    """A fixed-width text table of a ranking: rank, name, the metric's value, its changes against the
    baseline (when there is one), the trees and the change per tree."""
    unit = df["unit"].iloc[0] if len(df) else df.attrs.get("unit", "")
    delta = registry.METRICS[df["metric"].iloc[0]].change_unit or unit if len(df) else unit
    shown = df[["rank", "name", "value", "change", "change_pct", "trees", "per_tree"]].rename(columns={
        "value": f"value [{unit}]", "change": f"change [{delta}]", "change_pct": "change [%]",
        "per_tree": f"per tree [{delta}]"})
    if df["change"].isna().all():
        shown = shown.drop(columns=[f"change [{delta}]", "change [%]", f"per tree [{delta}]"])
    if df["trees"].isna().all():
        shown = shown.drop(columns=["trees"], errors="ignore")
    else:
        shown["trees"] = df["trees"].round().astype("Int64")
    return shown.to_string(index=False, float_format=lambda v: f"{v:,.2f}", na_rep="-")


def format_rankings(table: pd.DataFrame, areas: dict[str, pd.DataFrame]) -> str:
    """What the ranking is by (the metric, its unit and which way is better), the ranking over every
    valid cell, then the ground's and each area's under its name and its number of valid cells (the
    table's ``attrs["cells"]``, :func:`area_tables`)."""
    m = registry.get(table.attrs.get("metric", registry.default_metric([])))
    parts = [f"ranked by {m.name} [{m.unit}], {m.better} first: {m.description}", "every valid cell:",
             format_table(table)]
    for a, df in areas.items():
        count = df.attrs.get("cells")
        n = f", {count:,} cells" if count is not None else ""
        label = "ground (the DSM near the DEM)" if a == GROUND else f"area {a!r}"
        parts.append(f"\n{label}{n}:\n" + format_table(df))
    return "\n".join(parts)
