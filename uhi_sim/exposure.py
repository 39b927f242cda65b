"""Index-map counts -> sunlit fraction per face -> sums per face and per cell.

Per face and sun position (see README, "Sampling conventions"):

* ``lit_fraction`` in [0, 1]: visible pixels / all fragments of the face (0 when the sun is down or
  behind the face, n.s <= 0; a face covering no pixel centre is counted by its probe points, see
  :mod:`uhi_sim.render.sunview`);
* ``sun_hours += lit_fraction * step`` [h];
* ``direct_irradiation += DNI * max(0, n.s) * lit_fraction * step`` [Wh m-2], per m2 of the face's own
  (inclined) surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uhi_sim.scene.mesh import TOP, TriangleMesh


class FaceNormals:
    """A geometry's unit face normals as consecutive parts (the DSM's, then the trees'), never joined.

    Every configuration shares the DSM's normals and has its own trees'; a joined (n, 3) float64 copy
    per configuration would cost 24 bytes per face (144 MB for 6 M faces) and hold nothing new.

    Parameters
    ----------
    parts : sequence of (n_i, 3) float64
        Empty parts are dropped.
    """

    def __init__(self, parts):
        self.parts = [np.asarray(p) for p in parts if len(p)]
        self.starts = np.cumsum([0] + [len(p) for p in self.parts])

    @classmethod
    def of(cls, normals) -> "FaceNormals":
        """``normals`` itself, or one part holding an (n, 3) array."""
        return normals if isinstance(normals, cls) else cls([normals])

    def __len__(self) -> int:
        return int(self.starts[-1])

    def dot(self, vector: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``normals @ vector`` into ``out`` (n,) float64, part by part."""
        for p, a, b in zip(self.parts, self.starts[:-1], self.starts[1:]):
            np.matmul(p, vector, out=out[a:b])
        return out

    def take(self, rows: np.ndarray) -> np.ndarray:
        """(k, 3) float64: the normals of faces ``rows`` (sorted, as from ``np.flatnonzero``)."""
        if len(self.parts) <= 1:
            return self.parts[0][rows] if self.parts else np.zeros((len(rows), 3))
        cut = np.searchsorted(rows, self.starts[1:-1])
        return np.concatenate([p[r - a] for p, a, r in zip(self.parts, self.starts[:-1], np.split(rows, cut))])

    def component(self, axis: int) -> np.ndarray:
        """(n,) float64: one component of every normal (a new array)."""
        return np.concatenate([p[:, axis] for p in self.parts]) if self.parts else np.zeros(0)


def lit_fraction(visible: np.ndarray, total: np.ndarray, probe: np.ndarray, cos_incidence: np.ndarray,
                 out: np.ndarray | None = None, mask: np.ndarray | None = None) -> np.ndarray:
    """Sunlit fraction of each face.

    Parameters
    ----------
    visible, total, probe : (n,) integer
        Counts for the faces (background slot already dropped).
    cos_incidence : (n,) float64
        n.s per face; faces with n.s <= 0 get 0.
    out : (n,) float64, optional
        Written in place.
    mask : (>= n,) bool, optional
        Scratch; with ``out`` given, nothing is allocated per call.

    Returns
    -------
    (n,) float64 in [0, 1]
    """
    n = len(total)
    if out is None:
        out = np.empty(n, dtype=np.float64)
    mask = np.empty(n, dtype=bool) if mask is None else mask[:n]
    np.greater(total, 0, out=mask)
    np.divide(visible, total, out=out, where=mask)
    np.logical_not(mask, out=mask)  # faces that cover no pixel centre: the centroid probe
    np.copyto(out, probe, where=mask, casting="unsafe")
    np.minimum(out, 1.0, out=out, where=mask)
    np.less_equal(cos_incidence, 0.0, out=mask)
    np.copyto(out, 0.0, where=mask)
    return out


@dataclass
class FaceAccumulator:
    """Running per-face sums for one configuration.

    Attributes
    ----------
    sun_hours : (n,) float64
        [h]
    direct : (n,) float64
        [Wh m-2] direct irradiation per m2 of the face's own surface.
    """

    sun_hours: np.ndarray
    direct: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> "FaceAccumulator":
        return cls(np.zeros(n), np.zeros(n))

    def add(self, lit: np.ndarray, cos_incidence: np.ndarray, dni: float, hours: float,
            scratch: np.ndarray | None = None) -> None:
        """Add one sun position: ``lit`` and ``cos_incidence`` (n,) float64, dni [W m-2], hours [h].

        ``scratch`` (>= n,) float64 avoids any allocation (same operations, same rounding).
        """
        n = len(lit)
        tmp = np.empty(n) if scratch is None else scratch[:n]
        np.multiply(lit, hours, out=tmp)
        self.sun_hours += tmp
        np.maximum(cos_incidence, 0.0, out=tmp)
        np.multiply(lit, tmp, out=tmp)
        np.multiply(tmp, dni * hours, out=tmp)
        self.direct += tmp


def cell_values(mesh: TriangleMesh, per_face: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Area-weighted mean of a per-face quantity over each cell's own TOP faces.

    Parameters
    ----------
    mesh : TriangleMesh
        The DSM mesh (faces ``0 .. mesh.n_faces-1`` of ``per_face``).
    per_face : (n_faces_total,) float64
        Values for the DSM's faces first (tree faces after them are ignored).
    shape : (rows, cols)

    Returns
    -------
    (rows, cols) float64, NaN where the cell has no TOP face (nodata).
    """
    top = mesh.kind == TOP
    cells = mesh.cell[top]
    w = mesh.area[top]
    vals = per_face[: mesh.n_faces][top]
    n = shape[0] * shape[1]
    num = np.bincount(cells, weights=w * vals, minlength=n)
    den = np.bincount(cells, weights=w, minlength=n)
    out = np.full(n, np.nan)
    ok = den > 0
    out[ok] = num[ok] / den[ok]
    return out.reshape(shape)
