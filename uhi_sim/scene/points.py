"""Points in the air where the thermal effects write time series (config key ``output.points``).

A point is given by name and ``x, y`` in the DSM's CRS (a list in the YAML), or as the Point
features of a vector file (GeoJSON, GeoPackage, Shapefile, FlatGeobuf) with a ``name`` attribute,
moved into the DSM's CRS from the file's own (:mod:`uhi_sim.scene.vector`). Its
height is ``output.height`` above the ground of the cell under it: the DEM's height where a DEM is
given, else the DSM's (the DSM is the ground wherever there is no building).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyproj.exceptions import CRSError, ProjError

from uhi_sim.errors import InputFileError
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.vector import coordinates_crs, point_xyz, read_layer, transformer

#: UMEP land-cover code of buildings: a point there stands on a roof
BUILDING = 2
#: [m] a cell whose DSM stands this much above the DEM is a building (without a land-cover raster)
BUILDING_STEP = 2.0


@dataclass(frozen=True)
class Points:
    """Named points above the ground.

    Attributes
    ----------
    names : tuple of str
    xyz : (p, 3) float64
        [m] position in the DSM's CRS; z is ``ground + height``.
    row, col : (p,) int64
        The DSM cell under each point (row 0 = north edge).
    ground : (p,) float64
        [m] ground height under each point.
    height : float
        [m] above the ground.
    """

    names: tuple[str, ...]
    xyz: np.ndarray
    row: np.ndarray
    col: np.ndarray
    ground: np.ndarray
    height: float

    def __len__(self) -> int:
        return len(self.names)


def ground_cells(dsm: Dsm, dem: np.ndarray | None = None, landcover: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Where people walk: the DSM's valid cells that are not buildings, and the ground's height there.

    A building is land-cover code :data:`BUILDING`; without a land-cover raster, a cell whose DSM stands
    more than :data:`BUILDING_STEP` above the DEM; with neither, no cell is (the DSM is the ground).
    Cells under a tree crown are ground (crowns are not in the DSM).

    Returns
    -------
    ground : (rows, cols) bool
    height : (rows, cols) float64
        [m] the DEM's height where it is finite, else the DSM's; NaN off the ground.
    """
    h = dsm.heights
    valid = np.isfinite(h)
    demv = np.asarray(dem, np.float64) if dem is not None else None
    if landcover is not None:
        roof = np.asarray(landcover) == BUILDING
    elif demv is not None:
        with np.errstate(invalid="ignore"):
            roof = np.isfinite(demv) & (h - demv > BUILDING_STEP)
    else:
        roof = np.zeros(h.shape, bool)
    ground = valid & ~roof
    z = np.where(np.isfinite(demv), demv, h) if demv is not None else h.astype(np.float64)
    return ground, np.where(ground, z, np.nan)


def read_points(spec: Path | Sequence, dsm: Dsm, height: float, dem: np.ndarray | None = None,
                landcover: np.ndarray | None = None, key: str = "output.points",
                warn: Callable[[str], None] | None = None, layer: str | None = None) -> Points:
    """The points of ``output.points`` on the DSM's grid.

    Parameters
    ----------
    spec : Path or sequence of objects with ``name``, ``x``, ``y``
        A vector file of Point features (attribute ``name``), or the YAML list.
    dsm : Dsm
    height : float
        [m] above the ground (``output.height``).
    dem : (rows, cols) float64, optional
        Ground heights [m] (config key ``dem``).
    landcover : (rows, cols) int, optional
        UMEP land-cover codes; a point on code 2 (buildings) is an error.
    layer : str, optional
        The layer of a vector file with several.

    Raises
    ------
    InputFileError
        A point outside the DSM, on nodata or on a building, naming it; a feature that is not a point.
    """
    if isinstance(spec, (str, Path)):
        names, x, y = _read_file(Path(spec), layer, dsm, key, warn)
        where = str(spec)
    else:
        names = [p.name for p in spec]
        x = np.array([p.x for p in spec], np.float64)
        y = np.array([p.y for p in spec], np.float64)
        where = key
    cs = dsm.cell_size
    col = np.floor((x - dsm.x0) / cs).astype(np.int64)
    row = np.floor((dsm.y0 - y) / cs).astype(np.int64)
    rows, cols = dsm.shape
    ground = np.zeros(len(names))
    walk, walk_z = ground_cells(dsm, dem, landcover)
    for i, n in enumerate(names):
        if not (0 <= row[i] < rows and 0 <= col[i] < cols):
            raise InputFileError(f"{where}: point {n!r} at x={x[i]:.2f}, y={y[i]:.2f} is outside the DSM "
                                 f"(x {dsm.x0:.1f}..{dsm.x0 + cols * cs:.1f}, y {dsm.y0 - rows * cs:.1f}..{dsm.y0:.1f})")
        h = dsm.heights[row[i], col[i]]
        if not np.isfinite(h):
            raise InputFileError(f"{where}: point {n!r} is on a nodata cell of the DSM (row {row[i]}, col {col[i]})")
        if not walk[row[i], col[i]]:
            raise InputFileError(f"{where}: point {n!r} (row {row[i]}, col {col[i]}) is on a building; points are "
                                 "where people walk")
        ground[i] = walk_z[row[i], col[i]]
    xyz = np.column_stack([x, y, ground + height])
    return Points(tuple(names), xyz, row, col, ground, float(height))


def _read_file(path: Path, layer: str | None, dsm: Dsm, key: str, warn) -> tuple[list[str], np.ndarray, np.ndarray]:
    what = key
    vec = read_layer(path, layer, ("Point",), what, key, warn)
    raw = vec.attributes.get("name")
    names = []
    for i in range(len(vec)):
        name = raw[i] if raw is not None else None
        if not isinstance(name, str) or not name:
            raise InputFileError(f"{vec.feature(i, what)} has no 'name' attribute")
        names.append(name)
    if not names:
        raise InputFileError(f"{path}: {key} has no point (layer {vec.name!r})")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputFileError(f"{path}: duplicate point name {dup[0]!r} in {key}")
    xyz = point_xyz(vec.geometries)
    x, y = xyz[:, 0], xyz[:, 1]
    crs = coordinates_crs(vec, x, y, warn)
    if crs is not None:
        if dsm.crs_wkt is None:
            raise InputFileError(f"{path}: {key} is in {crs}, but the DSM has no CRS to move it into")
        try:
            move = transformer(crs, dsm.crs_wkt)
            if move is not None:
                x, y = (np.asarray(a, np.float64) for a in move.transform(x, y))
        except (CRSError, ProjError) as exc:
            raise InputFileError(f"{path}: {key} cannot be moved from {crs} into the DSM's CRS ({exc})") from None
    return names, x, y
