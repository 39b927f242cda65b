"""Areas of interest on the results grid (config key ``ranking.areas``, ``uhi-sim rank --area``).

A planner rarely asks which scenario shades the whole tile best, roofs included; more often it is
the streets, a square or a school yard. An area is given as polygons (GeoJSON; its CRS as
:mod:`uhi_sim.scene.geojson` reads it) or as a mask raster on the DSM's grid (non-zero cells are
inside). It becomes a (rows, cols) bool mask: a cell is inside when its centre is inside a polygon
(GDAL's rasterisation rule, ``all_touched=False``), so an area follows cell boundaries the way the
NetCDF's cells do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.errors import RasterioIOError
from rasterio.features import geometry_mask
from rasterio.transform import from_origin
from rasterio.warp import transform_geom

from uhi_sim.errors import InputFileError
from uhi_sim.scene.geojson import coordinates_crs, is_geojson, parse_crs, read_features

#: GeoJSON geometry types an area may have
AREA_TYPES = ("Polygon", "MultiPolygon")
#: vector formats GDAL reads but uhi-sim does not (no OGR binding among its dependencies)
VECTOR_SUFFIXES = (".shp", ".gpkg", ".kml", ".kmz", ".gml", ".fgb", ".sqlite", ".tab", ".mif", ".dxf")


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


def area_mask(path: Path, grid: Grid, key: str, warn: Callable[[str], None] | None = None) -> np.ndarray:
    """(rows, cols) bool: the cells of ``grid`` inside the area in ``path`` (GeoJSON or a raster).

    ``key`` names the area in messages (``ranking.areas.streets``).

    Raises
    ------
    InputFileError
        Unreadable file, geometry that is not a polygon, a raster on another grid, an area that
        covers no cell.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{key}: file not found: {path}")
    if path.suffix.lower() in VECTOR_SUFFIXES:
        raise InputFileError(f"{path}: the area {key} is a {path.suffix} vector file; give it as GeoJSON "
                             f"(ogr2ogr -f GeoJSON {path.stem}.geojson {path.name}, or QGIS: Export > Save "
                             "Features As > GeoJSON) or as a mask raster on the DSM's grid")
    mask = _polygons_mask(path, grid, key, warn) if is_geojson(path) else _raster_mask(path, grid, key)
    if not mask.any():
        raise InputFileError(f"{path}: the area {key} covers no cell centre of the DSM (x {grid.x0:.1f}.."
                             f"{grid.x0 + grid.shape[1] * grid.cell_size:.1f}, y "
                             f"{grid.y0 - grid.shape[0] * grid.cell_size:.1f}..{grid.y0:.1f}); check its CRS")
    return mask


def _polygons_mask(path: Path, grid: Grid, key: str, warn) -> np.ndarray:
    try:
        feats, named = read_features(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the area {key} ({exc})") from None
    geoms = []
    for i, f in enumerate(feats):
        g = f.get("geometry")
        if not isinstance(g, dict) or g.get("type") not in AREA_TYPES:
            what = f"is a {g.get('type')!r}" if isinstance(g, dict) else "has no geometry"
            raise InputFileError(f"{path}: feature {i + 1} of the area {key} {what}, not a Polygon or MultiPolygon")
        geoms.append(g)
    if not geoms:
        raise InputFileError(f"{path}: the area {key} has no polygon")
    try:
        pts = np.array([p[:2] for g in geoms for p in _points(g["coordinates"])], np.float64)
    except (TypeError, ValueError, IndexError):
        raise InputFileError(f"{path}: the area {key} has malformed polygon coordinates") from None
    if pts.size == 0 or not np.isfinite(pts).all():
        raise InputFileError(f"{path}: the area {key} has empty or non-finite polygon coordinates")
    crs = coordinates_crs(named, pts[:, 0], pts[:, 1], path, warn)
    try:
        with rasterio.Env():  # GDAL's errors as exceptions only, not also on stderr
            if crs is not None:
                if grid.crs_wkt is None:
                    raise InputFileError(f"{path}: the area {key} is in {crs}, but the DSM has no CRS to move it "
                                         "into; give its coordinates in the DSM's grid")
                src, dst = parse_crs(crs), CRS.from_wkt(grid.crs_wkt)
                if src != dst:
                    geoms = [transform_geom(src, dst, g) for g in geoms]
            return geometry_mask(geoms, out_shape=grid.shape, transform=grid.affine, invert=True)
    except InputFileError:
        raise
    except Exception as exc:  # PROJ's and GDAL's errors (rasterio._err.CPLE_*) have no public class
        raise InputFileError(f"{path}: cannot place the area {key} on the DSM's grid ({exc}); check its CRS") from None


def _points(coords):
    """Every position of a Polygon's or MultiPolygon's nested coordinate lists."""
    if coords and isinstance(coords[0], (int, float)):
        yield coords
        return
    for c in coords:
        yield from _points(c)


def _raster_mask(path: Path, grid: Grid, key: str) -> np.ndarray:
    try:
        with rasterio.Env(), rasterio.open(path) as src:
            data = src.read(1, masked=True)
            t, crs = src.transform, src.crs
    except (RasterioIOError, OSError) as exc:
        raise InputFileError(f"{path}: cannot read the area {key} as GeoJSON or a raster ({exc})") from None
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
