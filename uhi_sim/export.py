"""Results -> formats a GIS opens as they are: ``uhi-sim export DIR --format geotiff``.

**GeoTIFF** (:func:`export_geotiff`): one Cloud-Optimised GeoTIFF per configuration and grid
variable, ``DIR/geotiff/<configuration>__<variable>.tif`` (two underscores: configuration names may
hold one), written by GDAL's COG driver (512 px tiles, overviews down to one tile, DEFLATE with the
floating-point predictor). Each is on the result's grid: its CRS, the DSM's transform, north up,
float32, nodata NaN. A variable with one more dimension than ``(y, x)`` (``day`` of the daily
values, a category) becomes one band per value of that dimension, each band described by it
(``day 2026-06-15T00:00:00Z``). Band metadata: the unit (GDAL's band unit and the ``units`` tag),
``long_name`` (the description of a single band), ``standard_name`` where the NetCDF has one; the
file's metadata: the result's global attributes (run, configuration, period, software, input hash,
...) and the NetCDF file and variable it came from. Per-face and per-point variables stay in the
NetCDF. Results of the earlier layout (before CF-1.8) export too, their ``Wh m-2`` written ``W h m-2``.

Each file is written atomically (:func:`uhi_sim.runfolder.replacing`) while holding the folder's run
lock, and listed in the folder's manifest; exports of results no longer in the folder that an earlier
export wrote are removed, so that ``geotiff/`` describes the folder's results.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import rasterio
import xarray as xr
from rasterio.crs import CRS
from rasterio.errors import RasterioError

from uhi_sim.areas import Grid
from uhi_sim.errors import ConfigError, InputFileError, WriteError
from uhi_sim.ranking import raise_foreign, result_files
from uhi_sim.runfolder import claim, foreign_files, forget, read_manifest, record, refuse_damaged, replacing, run_lock

#: the subfolder of a results folder each format writes into
FOLDERS = {"geotiff": "geotiff"}
#: GDAL COG creation options (https://gdal.org/drivers/raster/cog.html)
COG_OPTIONS = {"compress": "DEFLATE", "predictor": 3, "blocksize": 512, "overviews": "AUTO", "bigtiff": "IF_SAFER"}
#: units of results written before CF-1.8 (uhi-sim 0.1.0) -> their UDUNITS form
LEGACY_UNITS = {"Wh m-2": "W h m-2"}
#: global attributes not copied into a GeoTIFF's metadata: the NetCDF file's own checksum
SKIP_ATTRS = ("data_checksum",)


def grid_variables(ds: xr.Dataset) -> list[str]:
    """The data variables of a result on its grid: dimensions ``(y, x)``, ``(d, y, x)`` or ``(d1, d2, y,
    x)`` (``heat_stress_hours_daily``: one band per day and category), by name in file order."""
    return [n for n, v in ds.data_vars.items() if v.dims[-2:] == ("y", "x") and v.ndim in (2, 3, 4)]


def band_labels(ds: xr.Dataset, name: str) -> list[str]:
    """One label per band of ``ds[name]``: ``[]`` for a ``(y, x)`` variable, else ``"<dim> <value>"``
    per value of its first dimension (times in ISO 8601, UTC; a 4-D variable: ``"<dim1> <v1>, <dim2> <v2>"``
    per pair, in C order)."""
    var = ds[name]
    if var.ndim == 2:
        return []
    per_dim = []
    for dim, n in zip(var.dims[:-2], var.shape[:-2]):
        values = (ds[dim].values if dim in ds.coords else ds[f"{dim}_name"].values if f"{dim}_name" in ds.coords
                  else np.arange(n))
        per_dim.append([f"{dim} {_label(v)}" for v in values])
    if len(per_dim) == 1:
        return per_dim[0]
    return [f"{a}, {b}" for a in per_dim[0] for b in per_dim[1]]  # the bands in C order of the leading dims


def _label(v) -> str:
    if isinstance(v, np.datetime64):
        return pd.Timestamp(v).strftime("%Y-%m-%dT%H:%M:%SZ")
    if isinstance(v, bytes):
        return v.decode()
    return str(v.item() if isinstance(v, np.generic) else v)


def _units(attrs: dict) -> str:
    units = str(attrs.get("units", "1"))
    return LEGACY_UNITS.get(units, units)


def geotiff_name(configuration: str, variable: str) -> str:
    """``<configuration>__<variable>.tif``."""
    return f"{configuration}__{variable}.tif"


def write_cog(path: Path, data: np.ndarray, grid: Grid, units: str, long_name: str, labels: list[str],
              tags: dict[str, str], band_tags: dict[str, str]) -> Path:
    """Write one Cloud-Optimised GeoTIFF atomically.

    Parameters
    ----------
    path : Path
        The file to write (replaced atomically).
    data : (rows, cols) or (bands, rows, cols) float32
        Values; NaN is nodata. Row 0 is the north edge.
    grid : Grid
        The results' grid (transform, CRS; no CRS: none written).
    units, long_name : str
        The variable's unit (GDAL band unit and ``units`` tag) and description.
    labels : list of str
        One description per band of a 3-D ``data``; empty for 2-D (the band is described by ``long_name``).
    tags, band_tags : dict of str
        File metadata; metadata of every band (``standard_name``, ...).

    Raises
    ------
    WriteError
        GDAL or the file system could not write it: one line naming the file and the reason.
    """
    bands = data[None] if data.ndim == 2 else data
    crs = CRS.from_wkt(grid.crs_wkt) if grid.crs_wkt else None
    profile = dict(driver="COG", width=bands.shape[2], height=bands.shape[1], count=bands.shape[0], dtype="float32",
                   crs=crs, transform=grid.affine, nodata=np.nan, **COG_OPTIONS)
    try:
        with replacing(path) as tmp:
            with rasterio.open(tmp, "w", **profile) as dst:
                dst.write(bands.astype(np.float32))
                dst.update_tags(**tags)
                for b in range(1, bands.shape[0] + 1):
                    dst.set_band_description(b, labels[b - 1] if labels else long_name)
                    dst.set_band_unit(b, units)
                    extra = {"band": labels[b - 1]} if labels else {}
                    dst.update_tags(b, units=units, long_name=long_name, **band_tags, **extra)
    except (OSError, RasterioError) as exc:
        raise WriteError(f"{path}: cannot write the GeoTIFF ({' '.join(str(exc).split()) or type(exc).__name__})"
                         ) from None
    return path


def _contents(path: Path) -> tuple[str, list[str]]:
    """(configuration, grid variables) of a result file."""
    try:
        with xr.open_dataset(path) as ds:
            if "x" not in ds.coords or "y" not in ds.coords or "configuration" not in ds.attrs:
                raise KeyError("no configuration attribute or x, y grid")
            return str(ds.attrs["configuration"]), grid_variables(ds)
    except (OSError, KeyError, ValueError, IndexError, RuntimeError) as exc:
        raise InputFileError(f"{path}: not a uhi-sim result ({str(exc).splitlines()[0] if str(exc) else exc!r})") from None


def export_geotiff(folder: Path, files: list[Path], echo: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``folder/geotiff/<configuration>__<variable>.tif`` for every grid variable of ``files``
    (result NetCDF files of ``folder``); the caller holds the folder's run lock. Returns the paths
    written; removes the earlier exports (listed in the manifest) of results no longer there."""
    sub = FOLDERS["geotiff"]
    contents = [(p, *_contents(p)) for p in files]
    names = [f"{sub}/{geotiff_name(conf, v)}" for _, conf, variables in contents for v in variables]
    foreign = foreign_files(folder, names)
    if foreign:
        raise_foreign(folder, foreign[0])
    (folder / sub).mkdir(exist_ok=True)
    stale = [n for n in read_manifest(folder) if n.startswith(f"{sub}/") and n not in names]
    for n in stale:
        (folder / n).unlink(missing_ok=True)
    forget(folder, stale)
    claim(folder, names)
    written = []
    for p, conf, variables in contents:
        with xr.open_dataset(p) as ds:  # one variable in memory at a time
            grid = Grid.of_result(ds)
            tags = {k: str(v) for k, v in ds.attrs.items() if k not in SKIP_ATTRS}
            for variable in variables:
                attrs, labels = ds[variable].attrs, band_labels(ds, variable)
                band_tags = {"standard_name": str(attrs["standard_name"])} if "standard_name" in attrs else {}
                out = folder / sub / geotiff_name(conf, variable)
                values = ds[variable].values.astype(np.float32)
                values = values.reshape((-1,) + values.shape[-2:]) if values.ndim == 4 else values
                written.append(write_cog(out, values, grid,
                                         _units(attrs), str(attrs.get("long_name", variable)), labels,
                                         {**tags, "source_file": p.name, "variable": variable}, band_tags))
                if echo is not None:
                    echo(f"{out}: {variable} of {conf}" + (f", {len(labels)} bands" if labels else ""))
    record(folder, names)
    return written


#: format name -> the function that writes it
EXPORTERS = {"geotiff": export_geotiff}


def export_folder(folder: Path, fmt: str = "geotiff", echo: Callable[[str], None] | None = None) -> list[Path]:
    """Export every result (``*.nc``) of a results folder to ``fmt`` (:data:`EXPORTERS`), holding the
    folder's run lock; ``echo`` gets a line per file written. Returns the paths written.

    Raises
    ------
    ConfigError
        An unknown format: the message lists the known ones.
    InputFileError
        No such folder, no results in it, a file that is not a uhi-sim result, or a damaged one (its
        data checksum fails): nothing is written.
    OutputError
        A run holds the folder's lock, or an export would replace a file uhi-sim did not write.
    WriteError
        A file could not be written (disk full, permissions).
    """
    if fmt not in EXPORTERS:
        raise ConfigError(f"--format {fmt!r}: unknown format; choose from: {', '.join(EXPORTERS)}")
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such results folder")
    with run_lock(folder, what="export when it is done"):
        files = result_files(folder)
        if not files:
            raise InputFileError(f"{folder}: no uhi-sim results (*.nc) in this folder; run `uhi-sim run CONFIG` first")
        refuse_damaged(files)
        return EXPORTERS[fmt](folder, files, echo)
