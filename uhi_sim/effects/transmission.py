"""Effect ``transmission``: trees that let light through.

A tree face is *canopy* unless its OBJ material is one of ``trunk_materials`` (opaque trunks and
branches); canopy-raster (CDSM) faces are all canopy. The canopy lets a share ``tau`` of the light
through: ``leaf_on`` in leaf, ``leaf_off`` out of leaf, by day of year (SOLWEIG's defaults, see
:class:`uhi_sim.config.Transmissivity`).

With ``lit_all`` the lit fraction of a face in the whole scene (canopy opaque) and ``lit_opaque`` in
the scene of the opaque parts only (DSM + trunks), the beam reaching the face through canopy is

    transmitted = tau * (lit_opaque - lit_all) * max(0, n.s) * DNI * hours        [Wh m-2]

so a point behind a canopy gets ``tau`` of the beam and a point behind a building or a trunk none,
whatever the canopy. Light crossing two crowns still counts once (``tau``, not ``tau**2``), as in
SOLWEIG. The sky is treated the same way (SOLWEIG's ``svf - (1 - svf_veg) * (1 - tau)``):
``svf_effective = svf_all + tau * (svf_opaque - svf_all)``.

When no canopy face exists or every ``tau`` is 0 the effect adds no render; the opaque-only scene of
a configuration without trunks is the DSM alone, shared by every configuration of the run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from uhi_sim.scene.mesh import TREE, TriangleMesh

NAME = "transmission"


def leaf_on(day_of_year: np.ndarray, first_leaf_day: int, last_leaf_day: int, evergreen: bool = False) -> np.ndarray:
    """(n,) bool: trees in leaf on these days (SOLWEIG: first_leaf_day < day < last_leaf_day).

    ``day_of_year`` (n,) int [day of year]. A first day after the last day (southern hemisphere) wraps
    around the year end; ``evergreen`` trees are always in leaf.
    """
    d = np.asarray(day_of_year)
    if evergreen:
        return np.ones(d.shape, dtype=bool)
    if first_leaf_day > last_leaf_day:
        return (d > first_leaf_day) | (d < last_leaf_day)
    return (d > first_leaf_day) & (d < last_leaf_day)


def transmissivity_series(times: pd.DatetimeIndex | None, n: int, tau_leaf_on: float, tau_leaf_off: float,
                          first_leaf_day: int, last_leaf_day: int, evergreen: bool = False) -> np.ndarray:
    """(n,) float64 [1]: canopy transmissivity per sun step.

    ``times`` are the steps' UTC midpoints; design-sun positions (``times`` None) count as in leaf.
    ``tau_leaf_on``, ``tau_leaf_off`` [1]: transmissivity in and out of leaf; the leaf days as in
    :func:`leaf_on`.
    """
    if times is None:
        return np.full(n, float(tau_leaf_on))
    on = leaf_on(times.day_of_year.to_numpy(), first_leaf_day, last_leaf_day, evergreen)
    return np.where(on, tau_leaf_on, tau_leaf_off).astype(np.float64)


def canopy_faces(trees: TriangleMesh, trunk_materials: Sequence[str]) -> np.ndarray:
    """(n_faces,) bool: tree faces that are canopy (not one of ``trunk_materials``, case-insensitive)."""
    trunk = {m.lower() for m in trunk_materials}
    is_trunk = np.array([n.lower() in trunk for n in trees.material_names] + [False], dtype=bool)
    return (trees.kind == TREE) & ~is_trunk[trees.material]  # material -1 picks the appended False


def opaque_part(trees: TriangleMesh, canopy: np.ndarray) -> tuple[TriangleMesh, np.ndarray]:
    """The tree faces that are not canopy, and their indices (k,) int64 in ``trees``."""
    keep = np.flatnonzero(~canopy)
    used, inverse = np.unique(trees.faces[keep].ravel(), return_inverse=True)
    mesh = TriangleMesh(trees.vertices[used], inverse.reshape(-1, 3).astype(np.int64), trees.kind[keep],
                        trees.cell[keep], trees.material[keep], list(trees.material_names))
    return mesh, keep


def opaque_in_full(n_static: int, opaque_tree_index: np.ndarray) -> np.ndarray:
    """(n_static + k,) int64: where each face of the opaque-only scene sits in the whole scene."""
    return np.concatenate([np.arange(n_static), n_static + opaque_tree_index])


def through_canopy(full: np.ndarray, opaque: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Per face: what the opaque-only scene sees and the whole scene does not (canopy in the way).

    Parameters
    ----------
    full : (n,) float64
        A per-face sum over the whole scene: the beam ``sum_t tau[t] * f_all * max(0, n.s) * DNI *
        hours`` [Wh m-2], or the sky view factor [1].
    opaque : (k,) float64
        The same quantity in the opaque-only scene.
    index : (k,) int64
        Faces of the opaque-only scene in the whole scene (canopy faces themselves get 0). Where
        only the DSM's faces were summed (a run that writes cell values only: ``full`` and
        ``opaque`` both ``n_static`` long), its first ``len(opaque)`` entries are used.

    Returns
    -------
    (n,) float64, >= 0: the transmitted beam [Wh m-2] (already times ``tau``), or the sky behind
    canopy [1] (to be multiplied by ``tau``).
    """
    out = np.zeros_like(full)
    index = index[: len(opaque)]
    out[index] = np.maximum(opaque - full[index], 0.0)
    return out
