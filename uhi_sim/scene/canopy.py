"""Canopy height rasters (SOLWEIG's CDSM) -> canopy geometry with an open trunk zone.

A CDSM holds the vegetation height ``h`` [m] above the ground on the DSM's own grid (0 or nodata =
no vegetation). As in SOLWEIG the ground under a tree is the DSM itself (the DSM carries buildings
and terrain, not trees), and the trunk zone is the lowest ``trunk_fraction`` of the height (default
25 %, SOLWEIG's): the canopy of a cell fills ``dsm + trunk_fraction * h`` .. ``dsm + h`` and light
passes freely below it.

Geometry, kept small: the canopy top is one continuous surface over all canopy cells (each corner
at the mean top height of the canopy cells around it, so neighbouring cells share vertices and no
wall stands between them), the canopy bottom likewise; vertical walls close the volume only along
canopy edges (a canopy cell next to a cell without canopy or the raster border). That is 4
triangles per canopy cell plus 2 per edge side, against 12 for a box per cell. Every face is a
TREE face of material ``canopy`` (transmissive, see :mod:`uhi_sim.effects.transmission`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uhi_sim.errors import InputFileError
from uhi_sim.scene.dsm import TREE_HEIGHT_MAX, Dsm
from uhi_sim.scene.mesh import TREE, TriangleMesh, empty_mesh
from uhi_sim.scene.rasters import read_on_grid

MATERIAL = "canopy"


def read_canopy_height(path: str | Path, dsm: Dsm, band: int | None = None, key: str = "cdsm") -> np.ndarray:
    """Vegetation height [m] above ground, (rows, cols) float64 on the DSM's grid; 0 where none.

    Nodata (the Gothenburg CDSM's -3.4e38), non-finite and negative values mean no vegetation. On a
    DSM cropped to its valid cells (:attr:`~uhi_sim.scene.dsm.Dsm.window`), a raster on the grid of
    the DSM's whole file is read over the same window.

    Raises
    ------
    InputFileError
        Missing or unreadable file, or a raster not on the DSM's grid (shape, cell, origin, CRS).
    """
    h = read_on_grid(path, dsm, band, key, "canopy raster")
    h[~np.isfinite(h) | (h < 0) | (np.abs(h) > 1e30)] = 0.0
    tall = h > TREE_HEIGHT_MAX
    if tall.any():
        r, c = (int(v[0]) for v in np.nonzero(tall))
        raise InputFileError(f"{path}: {int(tall.sum())} cells have canopy heights over {TREE_HEIGHT_MAX:g} m (e.g. "
                             f"{h[r, c]:g} at row {r}, column {c}); a canopy raster holds vegetation heights [m] above "
                             f"the ground, not elevations (key '{key}')")
    return h


def canopy_mesh(dsm: Dsm, height: np.ndarray, trunk_fraction: float = 0.25) -> TriangleMesh:
    """Canopy volume of a vegetation-height raster, trunk zone open (see the module docstring).

    Parameters
    ----------
    dsm : Dsm
        The ground under the trees and the grid.
    height : (rows, cols) float64
        [m] vegetation height above the DSM; cells with ``height > 0`` on valid DSM cells are canopy.
    trunk_fraction : float
        [1] share of the height below the canopy that stays open.

    Returns
    -------
    TriangleMesh
        TREE faces, material ``canopy``: top faces (normals up), bottom faces (normals down), edge walls.
    """
    h = np.asarray(height, dtype=np.float64)
    canopy = (h > 0) & dsm.valid
    if not canopy.any():
        return empty_mesh()
    rows, cols = h.shape
    cs = dsm.cell_size
    top = np.where(canopy, dsm.heights + h, np.nan)
    bottom = np.where(canopy, dsm.heights + trunk_fraction * h, np.nan)

    def corners(z: np.ndarray) -> np.ndarray:
        p = np.full((rows + 2, cols + 2), np.nan)
        p[1:-1, 1:-1] = z
        around = np.stack([p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]])
        n = np.isfinite(around).sum(axis=0)
        with np.errstate(invalid="ignore"):
            return np.where(n > 0, np.nansum(np.nan_to_num(around, nan=0.0), axis=0) / np.maximum(n, 1), np.nan)

    zt, zb = corners(top), corners(bottom)  # (rows+1, cols+1)
    used = np.isfinite(zt)
    n_used = int(used.sum())
    vid = np.full(used.shape, -1, dtype=np.int64)
    vid[used] = np.arange(n_used)
    ci, cj = np.nonzero(used)
    xy = np.column_stack([dsm.x0 + cj * cs, dsm.y0 - ci * cs])
    vertices = np.concatenate([np.column_stack([xy, zt[used]]), np.column_stack([xy, zb[used]])])
    r, c = np.nonzero(canopy)
    nw, ne, sw, se = vid[r, c], vid[r, c + 1], vid[r + 1, c], vid[r + 1, c + 1]
    b = n_used  # bottom vertex = top vertex + n_used
    faces = [np.column_stack([nw, sw, se]), np.column_stack([nw, se, ne]),  # top, CCW from above
             np.column_stack([nw, se, sw]) + b, np.column_stack([nw, ne, se]) + b]  # bottom, CCW from below
    pad = np.zeros((rows + 2, cols + 2), dtype=bool)
    pad[1:-1, 1:-1] = canopy
    # (neighbour offset, the side's two corners as (row, col) offsets, outward direction)
    sides = (((0, -1), ((0, 0), (1, 0)), (-1.0, 0.0)), ((0, 1), ((0, 1), (1, 1)), (1.0, 0.0)),
             ((-1, 0), ((0, 0), (0, 1)), (0.0, 1.0)), ((1, 0), ((1, 0), (1, 1)), (0.0, -1.0)))
    walls, outward = [], []
    for (dr, dc), ((a0, b0), (a1, b1)), (ox, oy) in sides:
        edge = canopy & ~pad[1 + dr:rows + 1 + dr, 1 + dc:cols + 1 + dc]
        er, ec = np.nonzero(edge)
        t0, t1 = vid[er + a0, ec + b0], vid[er + a1, ec + b1]
        walls += [np.column_stack([t0, t1, t1 + b]), np.column_stack([t0, t1 + b, t0 + b])]
        outward += [np.tile([ox, oy, 0.0], (2 * len(er), 1))]
    w = np.concatenate(walls)
    p = vertices[w]
    flip = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), np.concatenate(outward)) < 0
    w[flip] = w[flip][:, [0, 2, 1]]
    f = np.concatenate(faces + [w])
    n = len(f)
    return TriangleMesh(vertices, f, np.full(n, TREE, np.uint8), np.full(n, -1, np.int64),
                        np.zeros(n, np.int16), [MATERIAL])


def canopy_from_raster(path: str | Path, dsm: Dsm, trunk_fraction: float = 0.25, band: int | None = None,
                       key: str = "cdsm") -> TriangleMesh:
    """Read a CDSM and build its canopy mesh (:func:`read_canopy_height` + :func:`canopy_mesh`)."""
    return canopy_mesh(dsm, read_canopy_height(path, dsm, band, key), trunk_fraction)
