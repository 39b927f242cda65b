"""Synthetic validation scenes: hilly terrain, buildings and trees, deterministic from a seed.

:func:`synthetic_scene` builds a DSM with smooth hills, flat-roofed and gabled buildings (one with
a courtyard) and a few hundred Kenney trees (``data/trees/kenney``, via :mod:`uhi_sim.demo`) standing
on the bare ground. It is the scene the GL path is compared with the Embree reference on
(:mod:`uhi_sim.validation.compare`) and the one ``uhi-sim bench accuracy`` sweeps.

Everything is float64 in a projected frame [m]: x east, y north, z up, row 0 north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uhi_sim.demo import load_tree_model, place_tree
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TriangleMesh, dsm_to_mesh, empty_mesh
from uhi_sim.scene.obj import mesh_from_triangles

__all__ = ["ValidationScene", "synthetic_scene", "tree_mesh", "scene_origin"]


@dataclass
class ValidationScene:
    """A scene ready for both the GL path and the CPU references.

    Attributes
    ----------
    dsm : Dsm
        Surface heights [m] (buildings included, trees not).
    ground : (rows, cols) float64
        Bare-ground heights [m].
    terrain : TriangleMesh
        ``dsm_to_mesh(dsm)``: the static data.
    trees : TriangleMesh
        All trees merged (TREE faces): the dynamic data.
    origin : (3,) float64
        [m] the scene centre the GL path subtracts before the float32 upload.
    """

    dsm: Dsm
    ground: np.ndarray
    terrain: TriangleMesh
    trees: TriangleMesh
    origin: np.ndarray

    @property
    def mesh(self) -> TriangleMesh:
        """Terrain faces first, then tree faces (the GL path's face order)."""
        return TriangleMesh.concatenate([self.terrain, self.trees]) if self.trees.n_faces else self.terrain

    @property
    def n_faces(self) -> int:
        return self.terrain.n_faces + self.trees.n_faces


def scene_origin(dsm: Dsm) -> np.ndarray:
    """(3,) float64 [m]: the DSM's centre at its mean height (what the pipeline recentres on)."""
    cx, cy = dsm.centre
    return np.array([cx, cy, float(np.nanmean(dsm.heights))])


def tree_mesh(x, y, z, height, rotation) -> TriangleMesh:
    """Kenney trees placed at trunk bases (x, y, z) [m], ``height`` [m], ``rotation`` [deg] CCW about z.

    Parameters
    ----------
    x, y, z, height, rotation : (n,) float64

    Returns
    -------
    TriangleMesh
        TREE faces, 560 per tree, materials ``grass`` (canopy) and ``dirt`` (trunk).
    """
    x, y, z, height, rotation = (np.atleast_1d(np.asarray(a, np.float64)) for a in (x, y, z, height, rotation))
    if not len(x):
        return empty_mesh()
    model = load_tree_model()
    names = list(model.faces)
    tris, mats = [], []
    for i in range(len(x)):
        v = place_tree(model, x[i], y[i], z[i], height[i], rotation[i])
        for k, name in enumerate(names):
            tris.append(v[model.faces[name]])
            mats.append(np.full(len(model.faces[name]), k, np.int16))
    return mesh_from_triangles(np.concatenate(tris), np.concatenate(mats), names)


def _hills(xx: np.ndarray, yy: np.ndarray, size: float, rng: np.random.Generator, relief: float) -> np.ndarray:
    """Smooth terrain: a tilt plus a few gaussian hills and hollows [m]."""
    z = 0.02 * xx + 0.01 * yy
    for _ in range(5):
        cx, cy = rng.uniform(0, size, 2)
        sigma = rng.uniform(0.12, 0.3) * size
        amp = rng.uniform(-0.5, 1.0) * relief
        z += amp * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma**2))
    return z


def synthetic_scene(size: float = 120.0, cell: float = 1.0, n_buildings: int = 8, n_trees: int = 300,
                    seed: int = 0, x0: float = 500000.0, y0: float = 6400000.0, relief: float = 6.0,
                    tree_height: tuple[float, float] = (5.0, 12.0)) -> ValidationScene:
    """A deterministic scene of hilly terrain, buildings and trees.

    Parameters
    ----------
    size : float
        [m] side of the square scene.
    cell : float
        [m] DSM cell size.
    n_buildings : int
        Buildings: flat roofs 6-24 m, every third one gabled, the first one a courtyard block.
    n_trees : int
        Kenney trees on open ground (not on roofs, not within 1.5 m of a building).
    seed : int
        Everything (terrain, buildings, trees) follows from it.
    x0, y0 : float
        [m] projected coordinates of the north-west corner (large, like a real CRS).
    relief : float
        [m] amplitude of the hills.
    tree_height : (float, float)
        [m] range of tree heights.
    """
    rng = np.random.default_rng(seed)
    n = int(round(size / cell))
    e = (np.arange(n) + 0.5) * cell  # east of the west edge
    s = (np.arange(n) + 0.5) * cell  # south of the north edge
    xx, ss = np.meshgrid(e, s)
    yy = size - ss  # north of the south edge
    ground = _hills(xx, yy, size, rng, relief)
    dsm = ground.copy()
    taken = np.zeros((n, n), bool)
    margin = max(2, int(round(4.0 / cell)))
    for b in range(n_buildings):
        for _ in range(200):
            w, h = (int(round(v / cell)) for v in rng.uniform(0.1, 0.22, 2) * size)
            r0 = int(rng.integers(margin, n - h - margin))
            c0 = int(rng.integers(margin, n - w - margin))
            pad = max(1, int(round(3.0 / cell)))
            if not taken[max(r0 - pad, 0):r0 + h + pad, max(c0 - pad, 0):c0 + w + pad].any():
                break
        else:
            continue
        foot = np.zeros((n, n), bool)
        foot[r0:r0 + h, c0:c0 + w] = True
        if b == 0 and min(w, h) * cell >= 14:  # courtyard block
            k = max(1, int(round(0.3 * min(w, h))))
            foot[r0 + k:r0 + h - k, c0 + k:c0 + w - k] = False
        roof = float(ground[foot].max()) + float(rng.uniform(6.0, 24.0))
        if b % 3 == 2:  # gabled roof, ridge along the longer side
            if w >= h:
                t = np.abs((ss - s[r0]) - 0.5 * (h - 1) * cell) / max(0.5 * h * cell, cell)
            else:
                t = np.abs((xx - e[c0]) - 0.5 * (w - 1) * cell) / max(0.5 * w * cell, cell)
            roof_z = roof + 0.35 * 0.5 * min(w, h) * cell * (1.0 - t)
            dsm[foot] = roof_z[foot]
        else:
            dsm[foot] = roof
        taken |= foot
    clear = int(math.ceil(1.5 / cell))
    near = np.zeros_like(taken)
    for dr in range(-clear, clear + 1):
        for dc in range(-clear, clear + 1):
            near |= np.roll(np.roll(taken, dr, 0), dc, 1)
    free = np.argwhere(~near[margin:-margin, margin:-margin]) + margin
    pick = free[rng.choice(len(free), size=min(n_trees, len(free)), replace=False)] if n_trees else free[:0]
    jitter = rng.uniform(-0.5, 0.5, (len(pick), 2)) * cell
    tx = x0 + (pick[:, 1] + 0.5) * cell + jitter[:, 0]
    ty = y0 - (pick[:, 0] + 0.5) * cell + jitter[:, 1]
    tz = ground[pick[:, 0], pick[:, 1]] - 0.05  # the trunk base slightly into the ground
    th = rng.uniform(*tree_height, len(pick))
    rot = rng.uniform(0.0, 360.0, len(pick))
    d = Dsm.from_array(dsm, x0=x0, y0=y0, cell_size=cell)
    terrain = dsm_to_mesh(d)
    trees = tree_mesh(tx, ty, tz, th, rot)
    return ValidationScene(d, ground, terrain, trees, scene_origin(d))
