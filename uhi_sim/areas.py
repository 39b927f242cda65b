"""Areas of interest on the results grid (config key ``ranking.areas``, ``uhi-sim rank --area``).

A planner rarely asks which scenario shades the whole tile best, roofs included; more often it is
the streets, a square or a school yard. An area is given as polygons (any vector file GDAL reads,
one layer of it, in its own CRS: :mod:`uhi_sim.scene.vector`) or as a mask raster on the DSM's grid
(non-zero cells are inside). It becomes a (rows, cols) bool mask: a cell is inside when its centre is inside a polygon
(GDAL's rasterisation rule, ``all_touched=False``), so an area follows cell boundaries the way the
NetCDF's cells do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
import shapely
from pyproj.exceptions import CRSError, ProjError
from rasterio.crs import CRS
from rasterio.errors import RasterioIOError
from rasterio.features import geometry_mask
from rasterio.transform import from_origin

from uhi_sim.errors import InputFileError
from uhi_sim.scene.vector import OGR_ERRORS, VECTOR_SUFFIXES, coordinates_crs, layer_names, read_layer, transformer

#: geometry types an area may have
AREA_TYPES = ("Polygon", "MultiPolygon")


@dataclass(frozen=True)
class Grid:
    """A north-up grid of square cells: the DSM's, which is the results'.

    Attributes
    ----------
    shape : (rows, cols)
    x0, y0 : float
        [m] the top-left (north-west) corner.
    cell_size : float
        [m]
    crs_wkt : str or None
    """

    shape: tuple[int, int]
    x0: float
    y0: float
    cell_size: float
    crs_wkt: str | None = None

    @classmethod
    def of_dsm(cls, dsm) -> "Grid":
        return cls(tuple(dsm.shape), dsm.x0, dsm.y0, dsm.cell_size, dsm.crs_wkt)

    @classmethod
    def of_result(cls, ds) -> "Grid":
        """The grid of a result dataset (cell-centre ``x``, ``y``; ``spatial_ref.crs_wkt``)."""
        x, y = ds["x"].values, ds["y"].values
        cell = float(x[1] - x[0]) if len(x) > 1 else float(y[0] - y[1]) if len(y) > 1 else 1.0
        wkt = ds["spatial_ref"].attrs.get("crs_wkt") if "spatial_ref" in ds else None
        return cls((len(y), len(x)), float(x[0]) - cell / 2, float(y[0]) + cell / 2, cell, wkt or None)

    @property
    def affine(self):
        return from_origin(self.x0, self.y0, self.cell_size, self.cell_size)


def area_mask(path: Path, grid: Grid, key: str, warn: Callable[[str], None] | None = None,
              layer: str | None = None) -> np.ndarray:
    """(rows, cols) bool: the cells of ``grid`` inside the area in ``path`` (polygons in a vector file, or
    a mask raster).

    ``key`` names the area in messages (``ranking.areas.streets``); ``layer``: the layer of a vector file
    with several. A file is read as a vector file when its name ends in one of
    :data:`~uhi_sim.scene.vector.VECTOR_SUFFIXES`, else as a raster, else (GDAL reads no raster in it)
    as a vector file.

    Raises
    ------
    InputFileError
        Unreadable file, geometry that is not a polygon, a raster on another grid, an area that
        covers no cell.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{key}: file not found: {path}")
    if path.suffix.lower() in VECTOR_SUFFIXES or layer is not None or _vector_only(path):
        mask = _polygons_mask(path, layer, grid, key, warn)
    else:
        mask = _raster_mask(path, grid, key)
    if not mask.any():
        raise InputFileError(f"{path}: the area {key} covers no cell centre of the DSM (x {grid.x0:.1f}.."
                             f"{grid.x0 + grid.shape[1] * grid.cell_size:.1f}, y "
                             f"{grid.y0 - grid.shape[0] * grid.cell_size:.1f}..{grid.y0:.1f}); check its CRS")
    return mask


def _vector_only(path: Path) -> bool:
    """GDAL reads ``path`` as a vector file and not as a raster."""
    try:
        with rasterio.Env(), rasterio.open(path):
            return False
    except (RasterioIOError, OSError):
        pass
    try:
        return bool(layer_names(path))
    except OGR_ERRORS:
        return False


def _polygons_mask(path: Path, layer: str | None, grid: Grid, key: str, warn) -> np.ndarray:
    what = f"the area {key}"
    vec = read_layer(path, layer, AREA_TYPES, what, key, warn)
    if not len(vec):
        raise InputFileError(f"{path}: {what} has no polygon (layer {vec.name!r})")
    geoms = list(vec.geometries)
    pts = shapely.get_coordinates(geoms)
    if not np.isfinite(pts).all():
        raise InputFileError(f"{path}: {what} has non-finite polygon coordinates")
    crs = coordinates_crs(vec, pts[:, 0], pts[:, 1], warn)
    if crs is not None:
        if grid.crs_wkt is None:
            raise InputFileError(f"{path}: {what} is in {crs}, but the DSM has no CRS to move it into; give its "
                                 "coordinates in the DSM's grid")
        try:
            move = transformer(crs, grid.crs_wkt)
        except (CRSError, ProjError) as exc:
            raise InputFileError(f"{path}: cannot place {what} on the DSM's grid ({exc}); check its CRS") from None
        if move is not None:
            geoms = list(shapely.transform(geoms, lambda xy: np.column_stack(move.transform(xy[:, 0], xy[:, 1]))))
            if not np.isfinite(shapely.get_coordinates(geoms)).all():
                raise InputFileError(f"{path}: {what} cannot be moved from {crs} into the DSM's CRS; check its CRS")
    try:
        with rasterio.Env():  # GDAL's errors as exceptions only, not also on stderr
            return geometry_mask(geoms, out_shape=grid.shape, transform=grid.affine, invert=True)
    except Exception as exc:  # GDAL's errors (rasterio._err.CPLE_*) have no public class
        raise InputFileError(f"{path}: cannot place {what} on the DSM's grid ({exc}); check its CRS") from None


def _raster_mask(path: Path, grid: Grid, key: str) -> np.ndarray:
    try:
        with rasterio.Env(), rasterio.open(path) as src:
            data = src.read(1, masked=True)
            t, crs = src.transform, src.crs
    except (RasterioIOError, OSError) as exc:
        raise InputFileError(f"{path}: cannot read the area {key} as a raster or a vector file ({exc})") from None
    same = (data.shape == grid.shape and np.allclose([t.a, t.b, t.c, t.d, t.e, t.f],
                                                     [grid.cell_size, 0, grid.x0, 0, -grid.cell_size, grid.y0],
                                                     rtol=0, atol=1e-6 * grid.cell_size))
    if same and crs is not None and grid.crs_wkt is not None:
        same = CRS.from_wkt(grid.crs_wkt) == crs
    if not same:
        r, c = grid.shape
        raise InputFileError(
            f"{path}: the area {key} is a raster on another grid than the DSM's ({data.shape[0]} x {data.shape[1]} "
            f"cells from ({t.c:.2f}, {t.f:.2f}) at {t.a:g} m vs {r} x {c} from ({grid.x0:.2f}, {grid.y0:.2f}) at "
            f"{grid.cell_size:g} m); warp it onto the DSM's grid (gdalwarp -te ... -tr ...) or give polygons")
    values = np.ma.filled(data.astype(np.float64), np.nan)
    return np.isfinite(values) & (values != 0)
