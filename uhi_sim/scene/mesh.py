"""DSM raster -> triangle mesh: a continuous surface on slopes, vertical walls at height jumps.

The rule
--------
Each valid cell is a *top* quad over its own footprint, split into two triangles along its NW-SE
diagonal. Two edge neighbours belong to one continuous surface (they are *linked*) unless the height
difference ``d`` between them is a wall (:func:`edge_links`):

* ``d > cell_size * tan(wall_angle)``: too steep for a slope (3.7 m at 1 m cells and the default
  75 deg), or
* a *step*: ``d > 0.25 * cell_size`` and ``d`` more than twice both neighbouring differences along
  the same line, i.e. a jump between flatter surfaces (a 2 m garden wall on level ground). A smooth
  slope has equal differences along it, so a 60 deg slope stays smooth, its foot and crest included.

A cell's corner height is the mean height of the cells linked to it around that corner. Linked
neighbours therefore share their corners (a continuous surface); the ground beside a building is not
linked to the roof, stays flat, and the step becomes a vertical *wall* along the shared cell edge.

Wherever the two cells' corner heights along a shared edge differ, a vertical wall closes the gap
(a trapezoid, or two triangles where the two edges cross), oriented towards the lower cell. At the
raster border and around nodata cells a vertical *skirt* runs from the edge down to 1 m below the
lowest valid height, so a building at the edge of the data still casts its shadow; nodata cells
themselves have no geometry, never occlude and get no value.

A cell's value is the area-weighted mean of its own two top triangles; walls and skirts are faces of
their own (per-face results) and are never mixed into cell values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from uhi_sim.scene.dsm import Dsm

#: face kinds
TOP, WALL, SKIRT, TREE = 0, 1, 2, 3
KIND_NAMES = {TOP: "top", WALL: "wall", SKIRT: "skirt", TREE: "tree"}

#: [m2] faces smaller than this (one square millimetre) are degenerate: zero normal, never sunlit
DEGENERATE_AREA = 1e-6


@dataclass
class TriangleMesh:
    """Indexed triangles in scene coordinates.

    Attributes
    ----------
    vertices : (n_vertices, 3) float64
        Positions [m] in the DSM's CRS (x east, y north, z up).
    faces : (n_faces, 3) int64
        Vertex indices, counter-clockwise seen from the side the face's normal points to.
    kind : (n_faces,) uint8
        TOP, WALL, SKIRT or TREE.
    cell : (n_faces,) int64
        Linear raster index (row * cols + col) of the cell a TOP face covers; -1 otherwise.
    material : (n_faces,) int16
        Index into ``material_names`` (trees); -1 where none.
    """

    vertices: np.ndarray
    faces: np.ndarray
    kind: np.ndarray
    cell: np.ndarray
    material: np.ndarray = None  # type: ignore[assignment]
    material_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.material is None:
            self.material = np.full(len(self.faces), -1, dtype=np.int16)

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def vertex_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,) float64 [m]: the box of the vertices."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def triangles(self) -> np.ndarray:
        """(n_faces, 3, 3) float64: corner positions [m].

        Built on each access, not kept: 72 bytes per face is the largest array a mesh would hold (281
        MB for 10,000 trees of 390 faces), and what is derived from it (areas, normals, centroids) is.
        """
        return self.vertices[self.faces]

    @cached_property
    def _area_normals(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.triangles
        c = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n = np.linalg.norm(c, axis=1, keepdims=True)
        ok = 0.5 * n >= DEGENERATE_AREA
        with np.errstate(invalid="ignore", divide="ignore"):
            normals = np.where(ok, c / np.where(ok, n, 1), 0.0)
        return 0.5 * n[:, 0], normals

    @property
    def area(self) -> np.ndarray:
        """(n_faces,) float64: surface area [m2] of each (possibly inclined) face."""
        return self._area_normals[0]

    @property
    def normals(self) -> np.ndarray:
        """(n_faces, 3) float64: unit normals; zero for degenerate faces (area < DEGENERATE_AREA).

        A degenerate face has no direction worth the name (its cross product is rounding noise), so it
        never faces the sun: it gets no sun and no irradiation, and it still occludes.
        """
        return self._area_normals[1]

    @cached_property
    def centroids(self) -> np.ndarray:
        """(n_faces, 3) float64: face centroids [m]."""
        return self.triangles.mean(axis=1)

    @cached_property
    def _welded_faces(self) -> np.ndarray:
        """(n_faces, 3) int64: the faces over vertices welded by position (equal positions, one index)."""
        _, vid = np.unique(self.vertices, axis=0, return_inverse=True)
        return vid.reshape(-1)[self.faces]

    @cached_property
    def duplicate_of(self) -> np.ndarray:
        """(n_faces,) int64: the first face with the same three corner positions in the same cyclic
        order (the same surface, the same side), or the face itself.

        Exact duplicates tie in any depth test; the renderer gives each the first one's counts. Faces
        with the same corners in the opposite order are the two sides of one surface, not duplicates.
        """
        n = self.n_faces
        out = np.arange(n, dtype=np.int64)
        if n < 2:
            return out
        f = self._welded_faces
        k = np.argmin(f, axis=1)  # rotate each face so its smallest corner comes first (keeps the order)
        rot = np.stack([f[np.arange(n), (k + j) % 3] for j in range(3)], axis=1)
        order = np.lexsort((rot[:, 2], rot[:, 1], rot[:, 0]))
        r = rot[order]
        same = np.zeros(n, dtype=bool)
        same[1:] = (r[1:] == r[:-1]).all(axis=1)
        if not same.any():
            return out
        group_start = np.maximum.accumulate(np.where(~same, np.arange(n), 0))
        first = order[group_start]  # lexsort is stable: the group's first entry has the lowest index
        out[order] = first
        return out

    @cached_property
    def closed_outward(self) -> bool:
        """Whether the faces bound solids (or two-sided sheets) seen from outside: back faces can be culled.

        True when, with vertices welded by position, every directed edge ``a -> b`` is used exactly as
        often as ``b -> a`` (the surface has no boundary: a sum of closed, consistently wound
        surfaces), and no connected part encloses negative volume (normals point outward; a part of
        zero volume, such as a double-sided leaf, passes).

        Then every face seen from behind (``n.s <= 0``) has a front face of the same mesh between it and
        the sun: along the ray toward the sun the winding number drops from >= 1 just past the back
        face to 0 far away, and only a front face lowers it. Culling back faces changes no occlusion;
        the culled faces get no fragment and no sun, which they would not get anyway.
        """
        if self.n_faces == 0:
            return False
        f = self._welded_faces
        a = f.ravel()
        b = np.roll(f, -1, axis=1).ravel()
        nv = int(f.max()) + 1
        key = a * nv + b
        rkey = b * nv + a
        keys, counts = np.unique(key, return_counts=True)
        rk, rc = np.unique(rkey, return_counts=True)
        if len(keys) != len(rk) or not (np.array_equal(keys, rk) and np.array_equal(counts, rc)):
            return False

        graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(nv, nv))
        _, label = connected_components(graph, directed=False)
        t = self.triangles - self.vertices.mean(axis=0)
        vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0  # signed, per face
        part = np.bincount(label[f[:, 0]], weights=vol)
        scale = float(np.ptp(self.vertices, axis=0).max()) ** 3
        return bool((part >= -1e-9 * scale).all())

    @classmethod
    def concatenate(cls, meshes: list["TriangleMesh"]) -> "TriangleMesh":
        """Join meshes; vertex indices are rebased, material names merged."""
        if not meshes:
            return empty_mesh()
        names: list[str] = []
        verts, faces, kinds, cells, mats = [], [], [], [], []
        offset = 0
        for m in meshes:
            remap = np.array([_index_of(names, n) for n in m.material_names] + [-1], dtype=np.int16)
            verts.append(m.vertices)
            faces.append(m.faces + offset)
            kinds.append(m.kind)
            cells.append(m.cell)
            mats.append(remap[m.material])  # -1 maps to the appended -1
            offset += len(m.vertices)
        return cls(np.concatenate(verts), np.concatenate(faces), np.concatenate(kinds),
                   np.concatenate(cells), np.concatenate(mats), names)


def _index_of(names: list[str], name: str) -> int:
    if name not in names:
        names.append(name)
    return names.index(name)


def empty_mesh() -> TriangleMesh:
    return TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.uint8),
                        np.zeros(0, dtype=np.int64))


def jump_height(cell_size: float, wall_angle: float) -> float:
    """Height difference [m] above which two neighbouring cells are separated by a wall."""
    return cell_size * math.tan(math.radians(wall_angle))


def edge_links(hp: np.ndarray, cell_size: float, wall_angle: float, step_ratio: float = 2.0,
               min_step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Which edge neighbours belong to one continuous surface.

    Two valid neighbours are linked unless the height difference ``d`` between them is a wall:
    ``d > cell_size * tan(wall_angle)`` (too steep for a slope), or a *step*: ``d > min_step *
    cell_size`` and ``d > step_ratio`` times both neighbouring differences along the same line (a
    jump where the surface on either side is flatter, e.g. a 2 m garden wall on level ground).
    A smooth slope has equal differences along it, so it never counts as a step.

    Parameters
    ----------
    hp : (rows, cols) float64
        Heights [m], NaN = nodata.

    Returns
    -------
    link_x : (rows, cols - 1) bool
        Between (i, j) and (i, j + 1).
    link_y : (rows - 1, cols) bool
        Between (i, j) and (i + 1, j).
    """
    jump = jump_height(cell_size, wall_angle)

    def links(d: np.ndarray) -> np.ndarray:  # d: differences along axis 1
        dn = np.nan_to_num(d, nan=0.0)
        before = np.pad(dn, ((0, 0), (1, 0)))[:, :-1]
        after = np.pad(dn, ((0, 0), (0, 1)))[:, 1:]
        with np.errstate(invalid="ignore"):
            step = (d > min_step * cell_size) & (d > step_ratio * np.maximum(before, after))
            return np.isfinite(d) & (d <= jump) & ~step

    link_x = links(np.abs(np.diff(hp, axis=1)))
    link_y = links(np.abs(np.diff(hp, axis=0)).T).T
    return link_x, link_y


def dsm_to_mesh(dsm: Dsm, wall_angle: float = 75.0) -> TriangleMesh:
    """Triangulate a DSM (see the module docstring for the rule).

    Parameters
    ----------
    dsm : Dsm
        Heights [m], NaN = nodata.
    wall_angle : float
        [deg] slope above which a step between neighbouring cells becomes a vertical wall.

    Returns
    -------
    TriangleMesh
        TOP faces first (two per valid cell, in row-major cell order), then WALL, then SKIRT faces.
    """
    h = dsm.heights
    rows, cols = h.shape
    cs = dsm.cell_size
    valid = np.isfinite(h)
    hp = np.full((rows + 2, cols + 2), np.nan)
    hp[1:-1, 1:-1] = h

    # continuity of each pair of edge neighbours, on the NaN-padded grid
    link_x, link_y = edge_links(hp, cs, wall_angle)
    # corner heights per cell: index 0 NW, 1 NE, 2 SW, 3 SE  ->  corner grid (rows+1, cols+1).
    # Around corner (i, j) the padded cells a=(i, j), b=(i, j+1), c=(i+1, j), d=(i+1, j+1) are linked
    # by ab, cd (east-west) and ac, bd (north-south); a cell's corner height is the mean over the
    # cells connected to it around that corner (itself included).
    ci_, cj_ = np.mgrid[0:rows + 1, 0:cols + 1]
    hq = [hp[ci_, cj_], hp[ci_, cj_ + 1], hp[ci_ + 1, cj_], hp[ci_ + 1, cj_ + 1]]
    ab, cd = link_x[ci_, cj_], link_x[ci_ + 1, cj_]
    ac, bd = link_y[ci_, cj_], link_y[ci_, cj_ + 1]
    true = np.ones_like(ab)
    member = {  # member[p][q]: the cell at position q is in the component of the cell at position p
        0: (true, ab, ac, (ab & bd) | (ac & cd)),
        1: (ab, true, (ab & ac) | (bd & cd), bd),
        2: (ac, (ac & ab) | (cd & bd), true, cd),
        3: ((bd & ab) | (cd & ac), bd, cd, true),
    }
    corner_height = {}
    for pos, m in member.items():
        num = np.zeros(ab.shape)
        den = np.zeros(ab.shape)
        for q in range(4):  # fixed order -> identical sums for identical components
            num += np.where(m[q], np.nan_to_num(hq[q]), 0.0)
            den += m[q]
        with np.errstate(invalid="ignore", divide="ignore"):
            corner_height[pos] = num / den
    # a cell's NW corner is corner (r, c), where the cell sits at position d (3); its NE corner is
    # (r, c+1), position c (2); SW (r+1, c), position b (1); SE (r+1, c+1), position a (0)
    cz = np.stack([corner_height[3][:-1, :-1], corner_height[2][:-1, 1:],
                   corner_height[1][1:, :-1], corner_height[0][1:, 1:]], axis=-1)
    cz[~valid] = np.nan
    r_idx, c_idx = np.mgrid[0:rows, 0:cols]
    corner_id = np.stack([r_idx * (cols + 1) + c_idx, r_idx * (cols + 1) + c_idx + 1,
                          (r_idx + 1) * (cols + 1) + c_idx, (r_idx + 1) * (cols + 1) + c_idx + 1], axis=-1)

    # ---- vertices: unique (corner, z) pairs of valid cells
    vcell = valid.ravel()
    cid = corner_id.reshape(-1, 4)[vcell].ravel()
    zz = cz.reshape(-1, 4)[vcell].ravel()
    order = np.lexsort((zz, cid))
    cid_s, zz_s = cid[order], zz[order]
    new = np.ones(len(cid_s), dtype=bool)
    new[1:] = (cid_s[1:] != cid_s[:-1]) | (zz_s[1:] != zz_s[:-1])
    uniq = np.cumsum(new) - 1
    inverse = np.empty(len(cid), dtype=np.int64)
    inverse[order] = uniq
    vert_corner = cid_s[new]
    vert_z = zz_s[new]
    cell_vert = np.full((rows * cols, 4), -1, dtype=np.int64)
    cell_vert[vcell] = inverse.reshape(-1, 4)

    def corner_xy(corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ci, cj = np.divmod(corner, cols + 1)
        return dsm.x0 + cj * cs, dsm.y0 - ci * cs

    vx, vy = corner_xy(vert_corner)
    vertices = [np.column_stack([vx, vy, vert_z])]
    n_vert = len(vert_z)

    # ---- top faces: (NW, SW, SE) and (NW, SE, NE), CCW seen from above
    cv = cell_vert[vcell]
    top = np.empty((len(cv) * 2, 3), dtype=np.int64)
    top[0::2] = cv[:, [0, 2, 3]]
    top[1::2] = cv[:, [0, 3, 1]]
    top_cell = np.repeat(np.flatnonzero(vcell), 2)
    faces = [top]
    kinds = [np.full(len(top), TOP, np.uint8)]
    cells = [top_cell]

    # ---- walls between valid neighbours whose shared edge heights differ
    cvg = cell_vert.reshape(rows, cols, 4)
    wall_tris: list[np.ndarray] = []
    wall_dirs: list[np.ndarray] = []
    extra_vertices: list[np.ndarray] = []

    def add_walls(a_ok, b_ok, a_v0, a_v1, b_v0, b_v1, za0, za1, zb0, zb1, p0, p1, face_dir):
        """Walls along edges p0->p1 between cell a (corner verts a_v0, a_v1) and cell b."""
        nonlocal n_vert
        m = a_ok & b_ok
        d0 = (za0 - zb0)[m]
        d1 = (za1 - zb1)[m]
        a0, a1, b0, b1 = a_v0[m], a_v1[m], b_v0[m], b_v1[m]
        q0, q1 = p0[m], p1[m]
        s0, s1 = np.sign(d0), np.sign(d1)
        # same side (or one end closed): a quad, dropped where fully closed
        same = (s0 * s1 >= 0) & ((s0 != 0) | (s1 != 0))
        sgn = np.where(s0 != 0, s0, s1)[same]
        for tri, keep in (((a0, a1, b1), s1 != 0), ((a0, b1, b0), s0 != 0)):
            sel = same & keep
            wall_tris.append(np.column_stack([t[sel] for t in tri]))
            wall_dirs.append(face_dir[None, :] * np.where(s0 != 0, s0, s1)[sel][:, None])
        del sgn
        # crossing: two triangles meeting where the corner heights are equal
        cross = s0 * s1 < 0
        if cross.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (d0 / (d0 - d1))[cross]
            za0c, za1c = za0[m][cross], za1[m][cross]
            xp = q0[cross] + t[:, None] * (q1[cross] - q0[cross])
            zx = za0c + t * (za1c - za0c)
            ids = n_vert + np.arange(cross.sum())
            n_vert += int(cross.sum())
            extra_vertices.append(np.column_stack([xp, zx]))
            wall_tris.append(np.column_stack([a0[cross], b0[cross], ids]))
            wall_dirs.append(face_dir[None, :] * s0[cross][:, None])
            wall_tris.append(np.column_stack([a1[cross], b1[cross], ids]))
            wall_dirs.append(face_dir[None, :] * s1[cross][:, None])

    # east-west neighbours: a = (r, c), b = (r, c+1); edge from corner (r, c+1) [N] to (r+1, c+1) [S]
    if cols > 1:
        a = (slice(None), slice(0, -1))
        b = (slice(None), slice(1, None))
        rr, cc = np.mgrid[0:rows, 0:cols - 1]
        ex = dsm.x0 + (cc + 1) * cs
        p0 = np.stack([ex, dsm.y0 - rr * cs], -1).reshape(-1, 2)
        p1 = np.stack([ex, dsm.y0 - (rr + 1) * cs], -1).reshape(-1, 2)
        add_walls(valid[a].ravel(), valid[b].ravel(),
                  cvg[a][..., 1].ravel(), cvg[a][..., 3].ravel(), cvg[b][..., 0].ravel(), cvg[b][..., 2].ravel(),
                  cz[a][..., 1].ravel(), cz[a][..., 3].ravel(), cz[b][..., 0].ravel(), cz[b][..., 2].ravel(),
                  p0, p1, np.array([1.0, 0.0, 0.0]))
    # north-south neighbours: a = (r, c) north, b = (r+1, c); edge from corner (r+1, c) [W] to (r+1, c+1) [E]
    if rows > 1:
        a = (slice(0, -1), slice(None))
        b = (slice(1, None), slice(None))
        rr, cc = np.mgrid[0:rows - 1, 0:cols]
        ey = dsm.y0 - (rr + 1) * cs
        p0 = np.stack([dsm.x0 + cc * cs, ey], -1).reshape(-1, 2)
        p1 = np.stack([dsm.x0 + (cc + 1) * cs, ey], -1).reshape(-1, 2)
        add_walls(valid[a].ravel(), valid[b].ravel(),
                  cvg[a][..., 2].ravel(), cvg[a][..., 3].ravel(), cvg[b][..., 0].ravel(), cvg[b][..., 1].ravel(),
                  cz[a][..., 2].ravel(), cz[a][..., 3].ravel(), cz[b][..., 0].ravel(), cz[b][..., 1].ravel(),
                  p0, p1, np.array([0.0, -1.0, 0.0]))

    # ---- skirts on open edges (raster border, nodata neighbours)
    base = float(np.nanmin(h)) - 1.0
    skirt_tris: list[np.ndarray] = []
    skirt_dirs: list[np.ndarray] = []
    vpad = np.zeros((rows + 2, cols + 2), dtype=bool)
    vpad[1:-1, 1:-1] = valid
    # (neighbour offset, corner pair along the edge, outward direction)
    sides = (((0, -1), (0, 2), (-1.0, 0.0)), ((0, 1), (1, 3), (1.0, 0.0)),
             ((-1, 0), (0, 1), (0.0, 1.0)), ((1, 0), (2, 3), (0.0, -1.0)))
    for (dr, dc), (k0, k1), (ox, oy) in sides:
        open_edge = valid & ~vpad[1 + dr:rows + 1 + dr, 1 + dc:cols + 1 + dc]
        if not open_edge.any():
            continue
        v0 = cvg[..., k0][open_edge]
        v1 = cvg[..., k1][open_edge]
        c0 = corner_id[..., k0][open_edge]
        c1 = corner_id[..., k1][open_edge]
        n = len(v0)
        x0_, y0_ = corner_xy(c0)
        x1_, y1_ = corner_xy(c1)
        bottom = np.column_stack([np.concatenate([x0_, x1_]), np.concatenate([y0_, y1_]), np.full(2 * n, base)])
        ids0 = n_vert + np.arange(n)
        ids1 = n_vert + n + np.arange(n)
        n_vert += 2 * n
        extra_vertices.append(bottom)
        skirt_tris.append(np.column_stack([v0, v1, ids1]))
        skirt_tris.append(np.column_stack([v0, ids1, ids0]))
        d = np.array([ox, oy, 0.0])
        skirt_dirs.append(np.tile(d, (2 * n, 1)))

    all_vertices = np.concatenate(vertices + extra_vertices) if extra_vertices else vertices[0]
    for tris, dirs, kind in ((wall_tris, wall_dirs, WALL), (skirt_tris, skirt_dirs, SKIRT)):
        if not tris:
            continue
        t = np.concatenate(tris).astype(np.int64)
        d = np.concatenate(dirs)
        p = all_vertices[t]
        nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        area2 = np.linalg.norm(nrm, axis=1)
        keep = area2 > 1e-12 * cs * cs
        flip = np.einsum("ij,ij->i", nrm, d) < 0
        t[flip] = t[flip][:, [0, 2, 1]]
        t = t[keep]
        faces.append(t)
        kinds.append(np.full(len(t), kind, np.uint8))
        cells.append(np.full(len(t), -1, np.int64))

    return TriangleMesh(all_vertices, np.concatenate(faces), np.concatenate(kinds), np.concatenate(cells))
