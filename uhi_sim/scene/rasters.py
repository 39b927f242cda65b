"""Rasters that must lie on the DSM's grid (canopy heights, land cover, ground heights)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.errors import RasterioError
from rasterio.transform import Affine
from rasterio.windows import Window

from uhi_sim.errors import InputFileError
from uhi_sim.scene.dsm import Dsm


def read_on_grid(path: str | Path, dsm: Dsm, band: int | None, key: str, what: str) -> np.ndarray:
    """(rows, cols) float64 values of a raster on the DSM's grid, NaN where it is nodata.

    ``key`` (the config key) and ``what`` ("canopy raster", "land-cover raster", ...) name it in errors.

    Raises
    ------
    InputFileError
        Missing or unreadable file, or a raster not on the DSM's grid (shape, cell, origin, CRS).
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: {what} not found (key '{key}')")
    try:
        with rasterio.open(path) as src:
            if band is None and src.count != 1:
                raise InputFileError(f"{path}: the {what} has {src.count} bands; say which one with "
                                     f"'{key}: {{path: ..., band: N}}' (1..{src.count})")
            band = band or 1
            if not 1 <= band <= src.count:
                raise InputFileError(f"{path}: band {band} does not exist (the raster has {src.count})")
            t = src.transform
            shape = (src.height, src.width)
            crs = src.crs
            win = None
            if dsm.window is not None and shape == dsm.window[2:]:  # on the grid of the DSM's whole file
                r0, c0 = dsm.window[:2]
                win = Window(c0, r0, dsm.shape[1], dsm.shape[0])
                t = t * Affine.translation(c0, r0)
                shape = dsm.shape
            masked = src.read(band, masked=True, window=win)
    except InputFileError:
        raise
    except (RasterioError, OSError, ValueError) as exc:
        raise InputFileError(f"{path}: cannot read the {what} ({str(exc).splitlines()[0]})") from None
    if shape != dsm.shape:
        raise InputFileError(f"{path}: the {what} is {shape[0]} x {shape[1]} cells, the DSM "
                             f"{dsm.shape[0]} x {dsm.shape[1]}; it must be on the DSM's grid (key '{key}')")
    tol = 1e-6 * dsm.cell_size
    shift = 1e-3 * dsm.cell_size
    same = (abs(t.a - dsm.cell_size) < tol and abs(t.e + dsm.cell_size) < tol and abs(t.b) < tol
            and abs(t.d) < tol and abs(t.c - dsm.x0) < shift and abs(t.f - dsm.y0) < shift)
    if not same:
        raise InputFileError(f"{path}: the {what}'s grid (origin {t.c}, {t.f}, cell {t.a} x {-t.e}) is not "
                             f"the DSM's (origin {dsm.x0}, {dsm.y0}, cell {dsm.cell_size}); resample it onto the "
                             f"DSM grid (key '{key}')")
    if crs is not None and dsm.crs_wkt is not None and CRS.from_wkt(dsm.crs_wkt) != crs:
        raise InputFileError(f"{path}: the {what}'s CRS ({crs.to_string()}) is not the DSM's (key '{key}')")
    return np.ma.filled(masked.astype(np.float64), np.nan)
