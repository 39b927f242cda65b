"""Polygon triangulation in a polygon's own plane (pure NumPy).

PyWavefront fan-triangulates every OBJ polygon; a fan covers the wrong area of a polygon that is not
convex. :func:`is_convex` tells the two apart, :func:`triangulate_polygon` tiles a simple polygon
with well-shaped triangles, and :class:`ConcavePolygon` carries one such polygon from
:func:`~uhi_sim.scene.obj.scan_obj` to where :func:`~uhi_sim.scene.obj.read_obj` replaces its fan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ConcavePolygon:
    """A non-convex OBJ polygon and the triangulation that replaces PyWavefront's fan of it.

    Attributes
    ----------
    line : int
        Its ``f`` line.
    material : str or None
        Its ``usemtl`` name (None: before any ``usemtl``).
    offset : int
        Triangles of that material before it, in file order (where its fan starts in PyWavefront's list).
    corners : (k, 3) float64
        Corner positions in file order.
    triangles : (k - 2, 3) int64
        Its triangles (:func:`triangulate_polygon`) as corner indices, each turning like the polygon.
    """

    line: int
    material: str | None
    offset: int
    corners: np.ndarray
    triangles: np.ndarray

    def fan(self) -> np.ndarray:
        """(k - 2, 3, 3) PyWavefront's triangles of the polygon: (p0 p1 p2), then (p_j p0 p_j-1)."""
        p, k = self.corners, len(self.corners)
        rest = [(j, 0, j - 1) for j in range(3, k)]
        return p[np.array([(0, 1, 2), *rest])]



def newell_normal(p: np.ndarray) -> np.ndarray:
    """(3,) Newell normal of the (k, 3) polygon ``p``: twice its area vector, along the way it turns.
    Computed about the corners' mean (CRS-sized coordinates would cancel away its digits)."""
    p = p - p.mean(axis=0)
    nxt = np.roll(p, -1, axis=0)
    return np.array([np.sum((p[:, 1] - nxt[:, 1]) * (p[:, 2] + nxt[:, 2])),
                     np.sum((p[:, 2] - nxt[:, 2]) * (p[:, 0] + nxt[:, 0])),
                     np.sum((p[:, 0] - nxt[:, 0]) * (p[:, 1] + nxt[:, 1]))])


def is_convex(p: np.ndarray) -> bool:
    """Every fan triangle of the (k, 3) polygon turns the same way as the polygon (Newell normal).
    A polygon with area but no net area (a figure eight) is not convex."""
    normal = newell_normal(p)
    p = p - p.mean(axis=0)
    fan = np.cross(p[1:-1] - p[0], p[2:] - p[0])
    nn = float(normal @ normal)
    if nn <= 1e-24 * float((fan * fan).sum(axis=1).max()):
        return not fan.any()
    return bool((fan @ normal >= -1e-12 * nn).all())



OPTIMAL_CORNERS = 32  # polygons up to this many corners get the best-shaped triangulation (O(k^3))


def triangulate_polygon(p: np.ndarray, optimal_up_to: int = OPTIMAL_CORNERS) -> np.ndarray | None:
    """Triangulate a simple, possibly non-convex polygon, in the plane of its Newell normal.

    Polygons of up to :data:`OPTIMAL_CORNERS` corners get, among all their triangulations, one whose
    worst triangle is best shaped (dynamic programming over the diagonals inside the polygon); larger
    ones are ear-clipped, the best-shaped ear first. Slivers matter here: a sun view resolves a thin
    face's share of sun worst.

    Parameters
    ----------
    p : (k, 3) float64
        Corners [any length unit] in order; planar or nearly so (a non-planar polygon is triangulated
        as its projection on that plane).
    optimal_up_to : int
        Most corners for the best-shaped triangulation; more are ear-clipped.

    Returns
    -------
    (k - 2, 3) int64 or None
        Corner indices of triangles that tile the polygon, each turning the way the polygon turns
        (so the faces' normals keep the file's winding); None when the polygon is not simple (its
        edges cross, or it has no area), where no triangulation covers it.
    """
    k = len(p)
    p = p - p.mean(axis=0)
    normal = newell_normal(p)
    size = float(np.linalg.norm(normal))  # twice the polygon's area
    if size == 0.0 or not np.isfinite(size):
        return None
    n = normal / size
    e1 = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)  # e1 x e2 = n: the polygon turns counter-clockwise in (e1, e2)
    q = p @ np.column_stack([e1, e2])  # an orthonormal frame of its plane: shapes kept
    tol = 1e-12 * float(np.ptp(q, axis=0).max()) ** 2
    tris = _optimal_triangles(q, tol) if k <= optimal_up_to else None
    if tris is None:
        tris = _ear_triangles(q, tol)
    if tris is None:
        return None
    area = np.array([_turn(q, *t) for t in tris])
    # a simple polygon's triangles tile it: none turns back, and they add up to its (projected) area
    if (area < -tol).any() or not math.isclose(float(area.sum()), size, rel_tol=1e-9, abs_tol=tol):
        return None
    return np.array(tris, dtype=np.int64)


def _turn(q: np.ndarray, a, b, c):
    """Twice the signed area of the 2-D triangle (a b c) of corners ``q`` (``c`` may be an index array);
    > 0 counter-clockwise."""
    return (q[b, 0] - q[a, 0]) * (q[c, 1] - q[a, 1]) - (q[b, 1] - q[a, 1]) * (q[c, 0] - q[a, 0])


def _shape(q: np.ndarray, a: int, b: int, c: int) -> float:
    """1 for an equilateral triangle, 0 for a sliver, < 0 turned over."""
    d2 = sum(float(((q[x] - q[y]) ** 2).sum()) for x, y in ((a, b), (b, c), (c, a)))
    return 2.0 * math.sqrt(3.0) * _turn(q, a, b, c) / d2 if d2 > 0 else 0.0


def _inside_diagonals(q: np.ndarray, tol: float) -> np.ndarray:
    """(k, k) bool: which corner pairs the polygon's edges or a diagonal inside it join. A diagonal
    crosses no edge, passes through no other corner, and its midpoint is inside (even-odd rule)."""
    k = len(q)
    ok = np.zeros((k, k), bool)
    e0 = np.arange(k)
    e1 = (e0 + 1) % k
    ok[e0, e1] = ok[e1, e0] = True
    ii, jj = np.triu_indices(k, 2)
    keep = ~((ii == 0) & (jj == k - 1))  # that pair is an edge
    ii, jj = ii[keep], jj[keep]
    if not len(ii):
        return ok
    a, b = q[ii], q[jj]  # (P, 2)
    d = b - a

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    c0 = q[e0][None] - a[:, None]  # (P, k): corners relative to each diagonal's start
    s0 = cross(d[:, None], c0)  # which side of the diagonal each corner lies on
    s1 = s0[:, e1]
    edge = (q[e1] - q[e0])[None]
    t0 = cross(edge, a[:, None] - q[e0][None])  # which side of each edge the diagonal's ends lie on
    t1 = cross(edge, b[:, None] - q[e0][None])
    apart = (e0[None] != ii[:, None]) & (e0[None] != jj[:, None])
    others = apart & (e1[None] != ii[:, None]) & (e1[None] != jj[:, None])
    crosses = (others & (s0 * s1 < 0) & (t0 * t1 < 0)).any(axis=1)
    dd = (d * d).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        along = (c0 * d[:, None]).sum(axis=2) / dd[:, None]
    through = (apart & (np.abs(s0) <= tol) & (along > 0) & (along < 1)).any(axis=1)
    mid = 0.5 * (a + b)
    y0, y1 = q[e0, 1][None], q[e1, 1][None]
    span = (y0 > mid[:, 1:2]) != (y1 > mid[:, 1:2])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = q[e0, 0][None] + (mid[:, 1:2] - y0) * (q[e1, 0] - q[e0, 0])[None] / (y1 - y0)
    inside = np.count_nonzero(span & (mid[:, 0:1] < x_at), axis=1) % 2 == 1
    good = ~crosses & ~through & inside & (dd > 0)
    ok[ii, jj] = ok[jj, ii] = good
    return ok


def _optimal_triangles(q: np.ndarray, tol: float) -> list[tuple[int, int, int]] | None:
    """The triangulation whose worst-shaped triangle is best (None if the diagonals allow none)."""
    k = len(q)
    ok = _inside_diagonals(q, tol)
    # every triangle (i, m, j): twice its signed area and its shape
    u = q[None, :, None] - q[:, None, None]  # m - i
    v = q[None, None, :] - q[:, None, None]  # j - i
    turn = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    d2 = (u ** 2).sum(-1) + (v ** 2).sum(-1) + ((v - u) ** 2).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        shape = np.where(d2 > 0, 2.0 * math.sqrt(3.0) * turn / d2, 0.0)
    best = np.full((k, k), -np.inf)
    pick = np.full((k, k), -1)
    best[np.arange(k - 1), np.arange(1, k)] = np.inf
    for span in range(2, k):
        for i in range(k - span):
            j = i + span
            if not ok[i, j]:
                continue
            m = np.arange(i + 1, j)
            usable = ok[i, m] & ok[m, j] & (turn[i, m, j] >= -tol)
            if not usable.any():
                continue
            score = np.where(usable, np.minimum(np.minimum(best[i, m], best[m, j]), shape[i, m, j]), -np.inf)
            at = int(np.argmax(score))
            if score[at] > -np.inf:
                best[i, j], pick[i, j] = score[at], m[at]
    if pick[0, k - 1] < 0:
        return None
    tris, todo = [], [(0, k - 1)]
    while todo:
        i, j = todo.pop()
        if j - i < 2:
            continue
        m = int(pick[i, j])
        tris.append((i, m, j))
        todo += [(i, m), (m, j)]
    return tris


def _ear_triangles(q: np.ndarray, tol: float) -> list[tuple[int, int, int]] | None:
    """Ear clipping, the best-shaped ear first; None when no ear can be cut (edges cross)."""

    def holds_another(a, b, c, idx):  # a corner other than a, b, c (and not on one of them) in or on (a b c)
        o = np.asarray(idx)
        o = o[~((q[o] == q[a]).all(axis=1) | (q[o] == q[b]).all(axis=1) | (q[o] == q[c]).all(axis=1))]
        return bool(((_turn(q, a, b, o) >= -tol) & (_turn(q, b, c, o) >= -tol) & (_turn(q, c, a, o) >= -tol)).any())

    idx = list(range(len(q)))
    tris = []
    while len(idx) > 3:
        m = len(idx)
        ears = [j for j in range(m) if _turn(q, idx[j - 1], idx[j], idx[(j + 1) % m]) > tol
                and not holds_another(idx[j - 1], idx[j], idx[(j + 1) % m], idx)]
        ear = max(ears, key=lambda j: _shape(q, idx[j - 1], idx[j], idx[(j + 1) % m]), default=None)
        if ear is None:  # only straight corners left to cut (collinear runs): a zero-area triangle
            ear = next((j for j in range(m) if abs(_turn(q, idx[j - 1], idx[j], idx[(j + 1) % m])) <= tol), None)
        if ear is None:
            return None
        tris.append((idx[ear - 1], idx[ear], idx[(ear + 1) % m]))
        del idx[ear]
    tris.append(tuple(idx))
    return tris

