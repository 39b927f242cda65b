"""Scenario metrics and ranking from the NetCDF files of a run.

Ranked by mean direct irradiation over valid cells, lowest (most shade) first; results of the thermal
effects by mean surface temperature, coolest first (columns ``mean_surface_temperature_C`` and
``delta_surface_temperature_K`` after the others). When a configuration named ``baseline`` exists,
each row also gives the change against it. Only results of one scene are
ranked together (the ``scene_digest`` attribute, :mod:`uhi_sim.provenance`), and only intact ones (the
data checksum, :func:`uhi_sim.runfolder.damage`).
"""

from __future__ import annotations

import contextlib
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from uhi_sim.areas import Grid, area_mask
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
COLUMNS = ["rank", "name", "mean_sun_hours_h", "mean_direct_irradiation_Wh_m2",
           "delta_sun_hours_h", "delta_direct_irradiation_Wh_m2", "delta_direct_irradiation_pct"]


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
#: with the thermal effects, results are ranked by the cells' mean surface temperature (coolest first)
HEAT_VARIABLE = "surface_temperature_mean"
HEAT_COLUMN = "mean_surface_temperature_C"
HEAT_DELTA = "delta_surface_temperature_K"
HEAT_COLUMNS = [HEAT_COLUMN, HEAT_DELTA]


def metrics(path: Path, signature: dict | None = None, areas: dict[str, np.ndarray] | None = None) -> dict:
    """Mean sun hours [h] and direct irradiation [Wh m-2] over the valid cells of one result file.

    ``signature``: when given, filled with what must agree for results to be compared: the
    :data:`COMPARABLE` attributes (durations and times normalised) and the grid (``x``, ``y``).
    ``areas``: name -> (rows, cols) bool masks (:mod:`uhi_sim.areas`); the row then also holds
    ``areas``: name -> the same means over the valid cells inside, and ``area_cells``: name -> the
    number of those cells.
    """
    name, values, sig, _ = _read(path)
    if signature is not None:
        signature.update(sig)
    return _row(path, name, values, areas)


def _read(path: Path):
    """(configuration name, {column: (rows, cols) float64 or None}, signature, Grid or None without
    ``x``, ``y``) of a result file."""
    try:
        with xr.open_dataset(path) as ds:
            name = ds.attrs.get("configuration", path.stem)
            if "configuration" not in ds.attrs and "sun_hours" not in ds:
                raise KeyError("sun_hours")
            values = {col: ds[var].values.astype(np.float64) if var in ds else None
                      for var, col in (("sun_hours", "mean_sun_hours_h"),
                                       ("direct_irradiation", "mean_direct_irradiation_Wh_m2"))}
            if HEAT_VARIABLE in ds:  # the thermal effects: ranked by heat
                values[HEAT_COLUMN] = ds[HEAT_VARIABLE].values.astype(np.float64)
            grid = Grid.of_result(ds) if {"x", "y"} <= set(ds.coords) else None
            return str(name), values, _signature(ds), grid
    except (OSError, KeyError, ValueError, IndexError, RuntimeError) as exc:  # RuntimeError: NetCDF: HDF error
        raise InputFileError(f"{path}: not a uhi-sim result ({str(exc).splitlines()[0] if str(exc) else exc!r})") from None


def _row(path: Path, name: str, values: dict, areas: dict[str, np.ndarray] | None) -> dict:
    def means(mask=None) -> dict:
        # a run without effect 'direct' has no beam variables: NaN, ranked last
        return {col: float("nan") if v is None else float(np.nanmean(v if mask is None else v[mask]))
                for col, v in values.items()}

    row = {"name": name, **means()}
    if areas:
        present = [v for v in values.values() if v is not None]
        for a, mask in areas.items():
            if present and mask.shape != present[0].shape:
                raise InputFileError(f"{path}: its grid ({' x '.join(map(str, present[0].shape))} cells) is not the "
                                     f"area {a!r}'s ({mask.shape[0]} x {mask.shape[1]})")
        row["areas"] = {a: means(mask) for a, mask in areas.items()}
        valid = np.isfinite(present[0]) if present else None
        row["area_cells"] = {a: int((mask & valid).sum()) if valid is not None else int(mask.sum())
                             for a, mask in areas.items()}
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


def rank_table(rows: list[dict]) -> pd.DataFrame:
    """Rank configuration metrics (lowest mean direct irradiation first, or with the thermal effects
    lowest mean surface temperature first; equal means share a rank, as 1, 2, 2, 4, listed by name;
    no value ranks last)."""
    df = pd.DataFrame(rows).drop(columns=["areas", "area_cells"], errors="ignore")
    if df.empty:
        return pd.DataFrame(columns=COLUMNS)
    heat = HEAT_COLUMN in df and df[HEAT_COLUMN].notna().any()
    key = HEAT_COLUMN if heat else "mean_direct_irradiation_Wh_m2"
    df = df.sort_values([key, "name"], kind="stable").reset_index(drop=True)
    rank = df[key].rank(method="min", na_option="bottom")
    df.insert(0, "rank", rank.astype(np.int64).to_numpy())
    base = df[df["name"] == BASELINE]
    if len(base):
        b = base.iloc[0]
        df["delta_sun_hours_h"] = df["mean_sun_hours_h"] - b["mean_sun_hours_h"]
        df["delta_direct_irradiation_Wh_m2"] = df["mean_direct_irradiation_Wh_m2"] - b["mean_direct_irradiation_Wh_m2"]
        with np.errstate(divide="ignore", invalid="ignore"):
            df["delta_direct_irradiation_pct"] = (100.0 * df["delta_direct_irradiation_Wh_m2"]
                                                  / b["mean_direct_irradiation_Wh_m2"])
        if heat:
            df[HEAT_DELTA] = df[HEAT_COLUMN] - b[HEAT_COLUMN]
    else:
        for c in COLUMNS[4:] + (HEAT_COLUMNS[1:] if heat else []):
            df[c] = np.nan
    return df[COLUMNS + (HEAT_COLUMNS if heat else [])]


def area_tables(rows: list[dict]) -> dict[str, pd.DataFrame]:
    """name -> the ranking over each area of interest, from :func:`metrics` rows made with ``areas``;
    each table's ``attrs["cells"]`` is the area's number of valid cells."""
    names = list(rows[0].get("areas", {})) if rows else []
    tables = {}
    for a in names:
        tables[a] = rank_table([{"name": r["name"], **r["areas"][a]} for r in rows])
        tables[a].attrs["cells"] = rows[0]["area_cells"][a]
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


def rank_folder(folder: Path, write: bool = True, areas: dict[str, Path] | None = None,
                warn=None, keep_matching: bool = False) -> tuple[pd.DataFrame, dict[str, pd.DataFrame]]:
    """Rank every result in ``folder``, over every valid cell and over each area of ``areas`` (name ->
    GeoJSON or mask raster, :func:`uhi_sim.areas.area_mask` on the results' grid); writes
    ``folder/ranking.csv`` and ``folder/ranking_<area>.csv`` when ``write``, holding the folder's run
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
        or a bad area: nothing is written then.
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
        rows, first, masks = [], None, {}
        for p, name, values, sig, grid in read:
            if first is None:
                first = (p, sig)
                if areas and grid is None:
                    raise InputFileError(f"{p}: not a uhi-sim result (no x, y grid to place the areas on)")
                masks = {a: area_mask(f, grid, f"--area {a}", warn) for a, f in (areas or {}).items()}
            check_comparable(folder, [first, (p, sig)])  # the same grid, among other things, before the areas
            rows.append(_row(p, name, values, masks))
        df, by_area = rank_table(rows), area_tables(rows)
        if write:
            write_rankings(folder, df, by_area)
            for name, old in other_area_files(folder, by_area) if warn is not None else []:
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
    """A fixed-width text table of a ranking."""
    shown = df.rename(columns={
        "mean_sun_hours_h": "sun hours [h]", "mean_direct_irradiation_Wh_m2": "direct [Wh m-2]",
        "delta_sun_hours_h": "d sun hours [h]", "delta_direct_irradiation_Wh_m2": "d direct [Wh m-2]",
        "delta_direct_irradiation_pct": "d direct [%]", HEAT_COLUMN: "surface [degC]", HEAT_DELTA: "d surface [K]"})
    if df["delta_sun_hours_h"].isna().all():
        shown = shown.drop(columns=["d sun hours [h]", "d direct [Wh m-2]", "d direct [%]", "d surface [K]"],
                           errors="ignore")
    return shown.to_string(index=False, float_format=lambda v: f"{v:,.2f}")


def format_rankings(table: pd.DataFrame, areas: dict[str, pd.DataFrame]) -> str:
    """The ranking over every valid cell, then one per area of interest under its name and its number
    of valid cells (the table's ``attrs["cells"]``, :func:`area_tables`)."""
    parts = [format_table(table)]
    for a, df in areas.items():
        count = df.attrs.get("cells")
        n = f", {count:,} cells" if count is not None else ""
        parts.append(f"\narea {a!r}{n}:\n" + format_table(df))
    return "\n".join(parts)
