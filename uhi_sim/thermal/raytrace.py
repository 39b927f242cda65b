"""The first surface along a ray: a 2.5-D height field of the DSM and the canopy, and a ray caster.

An orthographic index map from direction ``d`` shows the surface nearest the camera; the surface a
face or a point *sees* toward ``d`` is the first one along the ray from it. Rays are traced here
against a representation that is exact for the DSM's buildings:

* the DSM raster as **flat-topped cell columns** ``[base, h]`` (``base`` = 1 m below the lowest
  height, the bottom of :func:`~uhi_sim.scene.mesh.dsm_to_mesh`'s skirts; a nodata cell has no
  column). The DSM mesh's walls are the vertical steps between these columns; on gentle slopes the
  mesh interpolates corner heights and the columns approximate it;
* the tree canopy as per-cell columns ``[bottom, top]`` (:func:`canopy_columns_from_height` from a
  CDSM, :func:`canopy_columns_from_mesh` from tree faces).

The caster (:class:`RayTracer`, a GLSL compute shader, ``shaders/raytrace.comp``) walks the cells a
ray crosses in order (the 2-D DDA of Amanatides & Woo 1987, "A fast voxel traversal algorithm for ray
tracing", Eurographics '87) and compares the ray's height where it enters and leaves each cell with
the cell's columns. Its result per ray (:class:`Hits`):

* ``SKY``: the ray leaves the grid going up or level, or rises above every surface;
* ``DSM``: it hits a DSM column: the cell and the ``side`` (``TOP``, or the vertical side
  ``WEST``/``EAST``/``NORTH``/``SOUTH`` it entered through); :class:`DsmFaceLookup` turns that into
  the DSM mesh face (the TOP face of the cell containing the hit point, or the WALL face on that side
  containing the hit height; a side with no wall face there, a skirt, is ``SKIRT_HIT``);
* ``CANOPY``: it enters a canopy column first (the cell);
* ``OUTSIDE``: a downward ray leaves the grid, or falls below every column in a nodata hole (the
  caller treats it as ground at air temperature).

**Self-hits.** Each origin carries a *start-cell ceiling*: in the cell the ray starts in, the DSM
column counts only up to ``min(h, ceiling)``. A TOP face's rays pass ``-inf`` (they never hit their
own cell, whose column top is the face itself, also where the mesh's sloped face dips below the
raster height); a wall face's rays start in the lower cell in front of the wall and pass their own
height (they see that cell's floor, never from inside it); a point in the air passes ``+inf``.

:func:`trace_reference` is the shader in NumPy, vectorised over rays (float64), for the tests.
Coordinates are recentred on :attr:`HeightField.origin` before the float32 upload.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from uhi_sim.render.programs import shader_source
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TOP as TOP_KIND
from uhi_sim.scene.mesh import WALL as WALL_KIND
from uhi_sim.scene.mesh import TriangleMesh

#: hit kinds (:attr:`Hits.kind`); NONE: a ray not traced (culled: its direction has no weight)
NONE, SKY, DSM, CANOPY, OUTSIDE = -1, 0, 1, 2, 3
#: sides of a DSM column (:attr:`Hits.side`): the top, or the vertical side a ray entered through
TOP, WEST, EAST, NORTH, SOUTH = 0, 1, 2, 3, 4
#: outward normals (x, y) of the sides WEST..SOUTH
SIDE_NORMALS = np.array([[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
#: :meth:`DsmFaceLookup.faces` of a hit on a skirt (the side of a column facing nodata or the border)
SKIRT_HIT = -2
#: start-cell ceilings [m]: no DSM column in the start cell (TOP faces) / the whole column (points)
SKIP_START, WHOLE_START = -1e30, 1e30
#: [m] a big number: "no boundary ahead", and the sentinel for empty columns
_BIG = 1e30
#: [cells] side of the blocks the shader crosses in one step where the ray passes above all of them
BLOCK = 8
#: rays per dispatch (at most 65,535 work groups of 64): 16 MiB of hits
BATCH_RAYS = 1 << 20


@dataclass(frozen=True)
class HeightField:
    """Flat-topped cell columns of the DSM and the canopy on the DSM's grid.

    Attributes
    ----------
    heights : (rows, cols) float64
        DSM height [m]; NaN = no surface (nodata). Row 0 is the north edge.
    canopy_bottom, canopy_top : (rows, cols) float64
        Canopy column [m] (absolute heights); NaN = no canopy in the cell.
    x0, y0 : float
        [m] north-west corner of the grid.
    cell_size : float
        [m] cell side.
    """

    heights: np.ndarray
    canopy_bottom: np.ndarray
    canopy_top: np.ndarray
    x0: float
    y0: float
    cell_size: float

    @classmethod
    def from_dsm(cls, dsm: Dsm, canopy: tuple[np.ndarray, np.ndarray] | None = None) -> "HeightField":
        """The DSM's columns, with optional canopy columns ``(bottom, top)`` (rows, cols) float64 [m], NaN =
        none (:func:`canopy_columns_from_height`, :func:`canopy_columns_from_mesh`, :func:`merge_canopy`)."""
        h = np.asarray(dsm.heights, dtype=np.float64)
        if canopy is None:
            lo = hi = np.full(h.shape, np.nan)
        else:
            lo, hi = (np.asarray(a, dtype=np.float64) for a in canopy)
            if lo.shape != h.shape or hi.shape != h.shape:
                raise ValueError(f"canopy columns {lo.shape} / {hi.shape} are not on the DSM's grid {h.shape}")
        return cls(h, lo, hi, float(dsm.x0), float(dsm.y0), float(dsm.cell_size))

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def base(self) -> float:
        """[m] bottom of every DSM column: 1 m below the lowest height (the DSM mesh's skirt bottom)."""
        return float(np.nanmin(self.heights)) - 1.0

    @property
    def top(self) -> float:
        """[m] the highest surface (DSM or canopy)."""
        return float(np.nanmax(np.concatenate([self.heights.ravel(), self.canopy_top.ravel(), [-np.inf]])))

    @property
    def origin(self) -> np.ndarray:
        """(3,) float64 [m]: the grid's centre at the lowest height, subtracted before any float32 upload."""
        rows, cols = self.shape
        return np.array([self.x0 + cols * self.cell_size / 2, self.y0 - rows * self.cell_size / 2, self.base + 1.0])

    def columns(self) -> np.ndarray:
        """(rows * cols, 4) float64: (h, canopy bottom, canopy top, 0) per cell [m], absolute, with the
        shader's sentinels: ``h = -1e30`` (no column), bottom ``1e30`` > top ``-1e30`` (no canopy)."""
        out = np.zeros((self.heights.size, 4))
        out[:, 0] = np.where(np.isfinite(self.heights), self.heights, -_BIG).ravel()
        has = np.isfinite(self.canopy_bottom) & np.isfinite(self.canopy_top)
        out[:, 1] = np.where(has, self.canopy_bottom, _BIG).ravel()
        out[:, 2] = np.where(has, self.canopy_top, -_BIG).ravel()
        return out

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """(n,) int64: linear cell index (row * cols + col) of points ``xy`` (n, 2) [m]; -1 outside."""
        xy = np.asarray(xy, dtype=np.float64)
        rows, cols = self.shape
        c = np.floor((xy[:, 0] - self.x0) / self.cell_size).astype(np.int64)
        r = np.floor((self.y0 - xy[:, 1]) / self.cell_size).astype(np.int64)
        inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        return np.where(inside, r * cols + c, -1)


def block_tops(heights: np.ndarray, canopy_top: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """(ceil(rows / block) * ceil(cols / block),) float64 [m]: each block's highest surface, row-major
    (the inputs with the shader's sentinels: -1e30 = none)."""
    rows, cols = heights.shape
    pr, pc = -(-rows // block) * block, -(-cols // block) * block
    top = np.full((pr, pc), -_BIG)
    top[:rows, :cols] = np.maximum(heights, canopy_top)
    return top.reshape(pr // block, block, pc // block, block).max(axis=(1, 3)).ravel()


def canopy_columns_from_height(dsm: Dsm, height: np.ndarray, trunk_fraction: float = 0.25
                               ) -> tuple[np.ndarray, np.ndarray]:
    """Canopy columns of a CDSM, as :func:`uhi_sim.scene.canopy.canopy_mesh` builds them.

    Parameters
    ----------
    height : (rows, cols) float64
        [m] vegetation height above the DSM (0 = none).
    trunk_fraction : float
        [1] the open share below the crown (SOLWEIG's 25 %).

    Returns
    -------
    bottom, top : (rows, cols) float64
        [m] ``dsm + trunk_fraction * h`` and ``dsm + h`` where ``h > 0`` on valid cells; NaN elsewhere.
    """
    h = np.asarray(height, dtype=np.float64)
    on = (h > 0) & dsm.valid
    return np.where(on, dsm.heights + trunk_fraction * h, np.nan), np.where(on, dsm.heights + h, np.nan)


def canopy_columns_from_mesh(mesh: TriangleMesh, dsm: Dsm, faces: np.ndarray | None = None,
                             spacing: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Canopy columns of tree faces: per cell, the lowest and highest point of the faces over it.

    Each triangle is sampled on a barycentric grid fine enough that neighbouring samples are at most
    ``spacing`` cells apart (its longest edge / (spacing * cell) steps, at most 64), and the samples'
    heights are pooled per cell (min for the bottom, max for the top). The column fills the crown
    solid between the two (the caller applies the canopy's transmissivity).

    Parameters
    ----------
    mesh : TriangleMesh
        Tree faces [m, DSM CRS] (:attr:`uhi_sim.scene.treeset.TreeSet.mesh`).
    faces : (n_faces,) bool, optional
        The faces that are canopy (e.g. :func:`uhi_sim.effects.transmission.canopy_faces`: trunks left
        out); default every face.
    spacing : float
        [cells] sample spacing.

    Returns
    -------
    bottom, top : (rows, cols) float64
        [m]; NaN where no face lies over the cell.
    """
    rows, cols = dsm.shape
    lo = np.full(rows * cols, np.inf)
    hi = np.full(rows * cols, -np.inf)
    sel = np.flatnonzero(faces) if faces is not None else np.arange(mesh.n_faces)
    step = spacing * dsm.cell_size
    for a in range(0, len(sel), 1 << 18):
        tri = mesh.vertices[mesh.faces[sel[a:a + (1 << 18)]]]
        edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        n_sub = np.clip(np.ceil(edge / step), 1, 64).astype(np.int64)
        for s in np.unique(n_sub):
            i, j = np.mgrid[0:s + 1, 0:s + 1]
            keep = i + j <= s
            u, v = i[keep] / s, j[keep] / s
            t = tri[n_sub == s]
            p = (t[:, None, 0] + u[None, :, None] * (t[:, None, 1] - t[:, None, 0])
                 + v[None, :, None] * (t[:, None, 2] - t[:, None, 0])).reshape(-1, 3)
            c = np.floor((p[:, 0] - dsm.x0) / dsm.cell_size).astype(np.int64)
            r = np.floor((dsm.y0 - p[:, 1]) / dsm.cell_size).astype(np.int64)
            ok = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
            cell = (r * cols + c)[ok]
            np.minimum.at(lo, cell, p[ok, 2])
            np.maximum.at(hi, cell, p[ok, 2])
    has = np.isfinite(lo)
    return (np.where(has, lo, np.nan).reshape(rows, cols), np.where(has, hi, np.nan).reshape(rows, cols))


def merge_canopy(*columns: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """One column per cell spanning the given ones (min of bottoms, max of tops; NaN = none)."""
    lo = np.fmin.reduce([c[0] for c in columns])
    hi = np.fmax.reduce([c[1] for c in columns])
    return lo, hi


@dataclass
class Hits:
    """What each ray hits first.

    Attributes
    ----------
    kind : (n,) int8
        NONE (not traced), SKY, DSM, CANOPY or OUTSIDE.
    cell : (n,) int64
        Linear cell index (row * cols + col) of a DSM or CANOPY hit; -1 otherwise.
    side : (n,) int8
        TOP, WEST, EAST, NORTH or SOUTH for DSM hits (the side of the column); -1 otherwise.
    t : (n,) float64
        [m] distance along the (unit) direction to the hit (to the grid's edge for SKY / OUTSIDE).
    """

    kind: np.ndarray
    cell: np.ndarray
    side: np.ndarray
    t: np.ndarray

    @classmethod
    def from_gpu(cls, raw: np.ndarray) -> "Hits":
        """From the shader's (n, 4) int32 records (kind, cell, side, float bits of t)."""
        return cls(raw[:, 0].astype(np.int8), raw[:, 1].astype(np.int64), raw[:, 2].astype(np.int8),
                   raw[:, 3].copy().view(np.float32).astype(np.float64))


def trace_reference(hf: HeightField, origins: np.ndarray, directions: np.ndarray,
                    ceilings: np.ndarray | float = WHOLE_START, canopy: bool = True) -> Hits:
    """The shader's algorithm in NumPy (float64, vectorised over rays): the reference for the tests.

    Parameters
    ----------
    origins : (n, 3) float64
        [m] ray origins, scene coordinates.
    directions : (n, 3) float64
        Unit directions.
    ceilings : (n,) float64 or float
        [m] start-cell ceilings (module docstring): SKIP_START, WHOLE_START or a height.
    canopy : bool
        Whether the canopy stops rays.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    n = len(o)
    ceil = np.broadcast_to(np.asarray(ceilings, dtype=np.float64), (n,))
    rows, cols = hf.shape
    cs = hf.cell_size
    col = hf.columns()
    base, top = hf.base, hf.top
    g = np.column_stack([(o[:, 0] - hf.x0) / cs, (hf.y0 - o[:, 1]) / cs])
    dg = np.column_stack([d[:, 0], -d[:, 1]]) / cs
    kind = np.where(d[:, 2] < 0, OUTSIDE, SKY).astype(np.int8)
    cell = np.full(n, -1, np.int64)
    side_out = np.full(n, -1, np.int8)

    t = np.zeros(n)
    t1 = np.full(n, _BIG)
    entry = np.full(n, -1, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        for a, lim in ((0, cols), (1, rows)):
            flat = np.abs(dg[:, a]) < 1e-12
            t1[flat & ((g[:, a] < 0) | (g[:, a] > lim))] = -1.0
            ta = -g[:, a] / dg[:, a]
            tb = (lim - g[:, a]) / dg[:, a]
            ta, tb = np.minimum(ta, tb), np.maximum(ta, tb)
            later = ~flat & (ta > t)
            e = (np.where(dg[:, 0] > 0, WEST, EAST) if a == 0 else np.where(dg[:, 1] > 0, NORTH, SOUTH))
            entry = np.where(later, e, entry)
            t = np.where(later, ta, t)
            t1 = np.where(flat, t1, np.minimum(t1, tb))
        active = t < t1
        p = g + t[:, None] * dg
        c = np.clip(np.floor(p[:, 0]), 0, cols - 1).astype(np.int64)
        r = np.clip(np.floor(p[:, 1]), 0, rows - 1).astype(np.int64)
        sc = np.where(dg[:, 0] > 0, 1, -1)
        sr = np.where(dg[:, 1] > 0, 1, -1)
        fx, fy = np.abs(dg[:, 0]) >= 1e-12, np.abs(dg[:, 1]) >= 1e-12
        tdx = np.where(fx, 1.0 / np.abs(dg[:, 0]), _BIG)
        tdy = np.where(fy, 1.0 / np.abs(dg[:, 1]), _BIG)
        tmx = np.where(fx, (np.where(dg[:, 0] > 0, c + 1, c) - g[:, 0]) / dg[:, 0], _BIG)
        tmy = np.where(fy, (np.where(dg[:, 1] > 0, r + 1, r) - g[:, 1]) / dg[:, 1], _BIG)
        first = entry < 0
        t_out = t.copy()
        for _ in range(cols + rows + 2):
            ia = np.flatnonzero(active)
            if not len(ia):
                break
            oz, dz, ti = o[ia, 2], d[ia, 2], t[ia]
            tout = np.minimum(tmx[ia], tmy[ia])
            zin, zout = oz + ti * dz, oz + tout * dz
            gone = np.where(dz >= 0, zin > top, zin < base)
            idx = r[ia] * cols + c[ia]
            cl = col[idx]
            fi = first[ia]
            h = np.where(fi, np.minimum(cl[:, 0], ceil[ia]), cl[:, 0])
            th = np.full(len(ia), _BIG)
            sd = np.full(len(ia), -1, np.int64)
            ok = h >= base
            lo_z = np.minimum(zin, zout)
            s1 = ok & fi & (lo_z <= h)
            th = np.where(s1, np.where(zin <= h, ti, (h - oz) / dz), th)
            sd = np.where(s1, TOP, sd)
            s2 = ok & ~fi & (zin <= h)
            th = np.where(s2, ti, th)
            sd = np.where(s2, entry[ia], sd)
            s3 = ok & ~fi & ~s2 & (zout <= h)
            th = np.where(s3, (h - oz) / dz, th)
            sd = np.where(s3, TOP, sd)
            cb, ct = cl[:, 1], cl[:, 2]
            hc = (canopy & (cb <= ct) & (np.maximum(zin, zout) >= cb) & (lo_z <= ct))
            tc = np.where((zin >= cb) & (zin <= ct), ti, np.where(dz > 0, (cb - oz) / dz, (ct - oz) / dz))
            can = hc & (tc < th) & ~gone
            dsm = ~can & (sd >= 0) & ~gone
            for m, k, tt in ((can, CANOPY, tc), (dsm, DSM, th)):
                j = ia[m]
                kind[j], cell[j], t_out[j] = k, idx[m], tt[m]
            side_out[ia[dsm]] = sd[dsm]
            done = gone | can | dsm
            t_out[ia[gone]] = ti[gone]
            go = ia[~done]
            active[ia[done]] = False
            x = tmx[go] < tmy[go]
            gx, gy = go[x], go[~x]
            c[gx] += sc[gx]
            t[gx] = tmx[gx]
            tmx[gx] += tdx[gx]
            entry[gx] = np.where(sc[gx] > 0, WEST, EAST)
            r[gy] += sr[gy]
            t[gy] = tmy[gy]
            tmy[gy] += tdy[gy]
            entry[gy] = np.where(sr[gy] > 0, NORTH, SOUTH)
            first[go] = False
            out = (c[go] < 0) | (c[go] >= cols) | (r[go] < 0) | (r[go] >= rows)
            active[go[out]] = False
            t_out[go] = t[go]
    return Hits(kind, cell, side_out, t_out)


class RayTracer:
    """The compute-shader caster over one :class:`HeightField`, in a given moderngl context.

    Made by :meth:`uhi_sim.render.engine.SunViewEngine.ray_tracer` (released with the engine) or as
    ``with RayTracer(ctx, hf) as tracer:``. The height field is uploaded once (16 bytes per cell).
    """

    def __init__(self, ctx, heightfield: HeightField, batch_rays: int = BATCH_RAYS):
        self.ctx, self.hf = ctx, heightfield
        self.batch_rays = int(min(batch_rays, 64 * 65535))
        self.origin = heightfield.origin
        col = heightfield.columns()
        empty = col[:, 0] <= -_BIG / 2
        col[:, :3] -= self.origin[2]
        col[empty, 0] = -_BIG
        col[col[:, 1] >= _BIG / 2, 1] = _BIG
        col[col[:, 2] <= -_BIG / 2, 2] = -_BIG
        self.program = ctx.compute_shader(shader_source("raytrace.comp"))
        self._cells = ctx.buffer(col.astype(np.float32).tobytes())
        self._out = ctx.buffer(reserve=self.batch_rays * 16)
        rows, cols = heightfield.shape
        self._block_top = ctx.buffer(block_tops(col[:, 0].reshape(rows, cols), col[:, 2].reshape(rows, cols), BLOCK)
                                     .astype(np.float32).tobytes())
        p = self.program
        p["u_block"].value = BLOCK
        p["u_block_cols"].value = -(-cols // BLOCK)
        p["u_grid"].value = (cols, rows)
        p["u_corner"].value = (heightfield.x0 - self.origin[0], heightfield.y0 - self.origin[1])
        p["u_cell"].value = heightfield.cell_size
        p["u_base"].value = heightfield.base - self.origin[2]
        p["u_top"].value = heightfield.top - self.origin[2]
        self._released = False

    def __enter__(self) -> "RayTracer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        """Release the GL resources (again: nothing). The height field is let go too: an engine keeps
        each tracer it lent until it closes."""
        if not self._released:
            self._released = True
            for r in (self._cells, self._out, self._block_top, self.program):
                r.release()
            self.hf = None

    def _vec4(self, xyz: np.ndarray, w: np.ndarray | float = 0.0, recentre: bool = False):
        a = np.zeros((max(len(xyz), 1), 4), dtype=np.float64)
        a[:len(xyz), :3] = xyz
        if recentre:
            a[:len(xyz), :3] -= self.origin
        w = np.broadcast_to(np.asarray(w, dtype=np.float64), (len(xyz),))
        a[:len(xyz), 3] = np.where(np.abs(w) >= _BIG / 2, w, w - self.origin[2]) if recentre else w
        return self.ctx.buffer(a.astype(np.float32).tobytes())

    def _run(self, origins, directions, ceilings, k: int, batches, canopy: bool = True
             ) -> Iterator[tuple[int, int, np.ndarray | None, Hits]]:
        """Dispatch each batch ``(start, stop, rays)``: rays ``start:stop`` (paired or origin-major
        product), or with ``rays`` (m,) uint32 those rays alone."""
        bufs = [self._vec4(np.asarray(origins, dtype=np.float64), ceilings, recentre=True),
                self._vec4(np.asarray(directions, dtype=np.float64))]
        pairs = None
        p = self.program
        p["u_k"].value = k
        p["u_canopy"].value = int(canopy)
        try:
            for i, b in enumerate(bufs):
                b.bind_to_storage_buffer(1 + i)
            self._cells.bind_to_storage_buffer(0)
            self._out.bind_to_storage_buffer(5)
            self._block_top.bind_to_storage_buffer(6)
            for a, b, rays in batches:
                n = b - a if rays is None else len(rays)
                p["u_list"].value = int(rays is not None)
                if rays is None:
                    bufs[1].bind_to_storage_buffer(3)  # unread: binding 3 always holds a buffer
                else:
                    if pairs is None or pairs.size < 4 * max(n, 1):
                        if pairs is not None:
                            pairs.release()
                        pairs = self.ctx.buffer(reserve=4 * self.batch_rays)
                    else:
                        pairs.orphan()
                    pairs.write(rays.astype(np.uint32).tobytes())
                    pairs.bind_to_storage_buffer(3)
                p["u_first"].value = a
                p["u_n"].value = n
                if n:
                    p.run(-(-n // 64))
                    self.ctx.memory_barrier()
                raw = np.frombuffer(self._out.read(n * 16), dtype=np.int32).reshape(n, 4)
                yield a, b, rays, Hits.from_gpu(raw)
        finally:
            for b in bufs + ([pairs] if pairs is not None else []):
                b.release()

    def trace(self, origins: np.ndarray, directions: np.ndarray, ceilings: np.ndarray | float = WHOLE_START,
              canopy: bool = True) -> Hits:
        """First hits of paired rays.

        Parameters
        ----------
        origins : (n, 3) float64
            [m] scene coordinates.
        directions : (n, 3) float64
            Unit directions.
        ceilings : (n,) float64 or float
            [m] start-cell ceilings (module docstring); default: points in the air.
        canopy : bool
            Whether the canopy stops rays (False: the DSM alone).
        """
        n = len(origins)
        step = self.batch_rays
        batches = ((a, min(a + step, n), None) for a in range(0, n, step))
        return _join([h for *_, h in self._run(origins, directions, ceilings, 0, batches, canopy)], n)

    def trace_product(self, origins: np.ndarray, directions: np.ndarray, ceilings: np.ndarray | float = WHOLE_START,
                      normals: np.ndarray | None = None, moments: np.ndarray | None = None, canopy: bool = True
                      ) -> Iterator[tuple[int, int, Hits]]:
        """First hits of every (origin, direction) pair, batch by batch of origins.

        Parameters
        ----------
        origins : (m, 3) float64
            [m] scene coordinates.
        directions : (k, 3) float64
            Unit directions.
        ceilings : (m,) float64 or float
            [m] start-cell ceilings.
        normals : (m, 3) float64, optional
            With ``moments`` (k, 3): only the pairs with ``normal . moment > 0`` (float64) are traced,
            the others get kind NONE.

        Yields
        ------
        start, stop : int
            The batch's origins ``start:stop`` (at most :data:`BATCH_RAYS` traced rays).
        hits : Hits
            ((stop - start) * k,) records, origin-major (ray ``(i - start) * k + j``).
        """
        m, k = len(origins), len(directions)
        if normals is None:
            per = max(1, self.batch_rays // max(k, 1))
            batches = ((a * k, min(a + per, m) * k, None) for a in range(0, m, per))
            for a, b, _, h in self._run(origins, directions, ceilings, k, batches, canopy):
                yield a // k, b // k, h
            return
        normals = np.asarray(normals, dtype=np.float64)
        moments = np.asarray(moments, dtype=np.float64)
        for a, b, rays, h in self._run(origins, directions, ceilings, k,
                                       _faced_batches(normals, moments, self.batch_rays), canopy):
            full = _join([], (b - a) * k)
            full.kind[:] = NONE
            full.cell[:] = -1
            full.side[:] = -1
            j = rays.astype(np.int64) - a * k
            for f in ("kind", "cell", "side", "t"):
                getattr(full, f)[j] = getattr(h, f)
            yield a, b, full


def _faced_batches(normals: np.ndarray, moments: np.ndarray, batch_rays: int
                   ) -> Iterator[tuple[int, int, np.ndarray]]:
    """Batches ``(start, stop, rays)`` of origins whose faced pairs (``normal . moment > 0``) number at
    most ``batch_rays``; ``rays`` (n,) int64 = origin * k + direction."""
    m, k = len(normals), len(moments)
    chunk = max(1, 2 * batch_rays // k)  # a receiver faces about half the sphere
    a = 0
    while a < m:
        b = min(a + chunk, m)
        faced = (normals[a:b] @ moments.T) > 0
        count = np.cumsum(faced.sum(axis=1))
        stop = max(1, int(np.searchsorted(count, batch_rays, side="right")))
        if stop < b - a:  # more than batch_rays: this chunk's first `stop` origins
            faced = faced[:stop]
        b = a + len(faced)
        rows, cols = np.nonzero(faced)
        yield a, b, (rows + a) * k + cols
        a = b


def _join(parts: list[Hits], n: int) -> Hits:
    if not parts:
        return Hits(np.zeros(n, np.int8), np.zeros(n, np.int64), np.zeros(n, np.int8), np.zeros(n))
    if len(parts) == 1:
        return parts[0]
    return Hits(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("kind", "cell", "side", "t")))


class DsmFaceLookup:
    """DSM hits -> DSM mesh faces (:func:`uhi_sim.scene.mesh.dsm_to_mesh` of the height field's DSM).

    * a TOP hit: the cell's TOP face containing the hit (x, y): the cell is split along its NW-SE
      diagonal, face ``2i`` the south-west half, ``2i + 1`` the north-east half;
    * a side hit: the WALL face on that cell edge, facing the side's way, whose (along-edge, z)
      triangle contains the hit point (the nearest one where none does: the raster's column heights
      are not the mesh's interpolated corners on slopes); where the edge has no such wall (linked
      cells on a slope) the cell's TOP face nearest the hit; a side facing nodata or the grid's
      border (a skirt in the mesh) gives :data:`SKIRT_HIT`.
    """

    def __init__(self, mesh: TriangleMesh, hf: HeightField):
        rows, cols = hf.shape
        self.hf = hf
        cs = hf.cell_size
        top = np.flatnonzero(mesh.kind == TOP_KIND)
        self.top_first = np.full(rows * cols, -1, np.int64)
        self.top_first[mesh.cell[top[0::2]]] = top[0::2]
        if not np.array_equal(mesh.cell[top[0::2]], mesh.cell[top[1::2]]):
            raise ValueError("the mesh's TOP faces are not two per cell (not a dsm_to_mesh mesh)")
        wall = np.flatnonzero(mesh.kind == WALL_KIND)
        nrm = mesh.normals[wall]
        cen = mesh.centroids[wall]
        vertical = np.abs(nrm[:, 0]) > np.abs(nrm[:, 1])  # on a north-south edge (x = const)
        kx = np.rint((cen[:, 0] - hf.x0) / cs).astype(np.int64)
        ky = np.rint((hf.y0 - cen[:, 1]) / cs).astype(np.int64)
        rr = np.floor((hf.y0 - cen[:, 1]) / cs).astype(np.int64)
        cc = np.floor((cen[:, 0] - hf.x0) / cs).astype(np.int64)
        key = np.where(vertical, rr * (cols + 1) + kx, rows * (cols + 1) + ky * cols + cc)
        order = np.argsort(key, kind="stable")
        self.wall = wall[order]
        self.wall_key = key[order]
        n_keys = rows * (cols + 1) + (rows + 1) * cols
        self.ptr = np.searchsorted(self.wall_key, np.arange(n_keys + 1))
        tri = mesh.vertices[mesh.faces[self.wall]]
        v = vertical[order]
        self.wall_sz = np.stack([np.where(v[:, None], tri[:, :, 1], tri[:, :, 0]), tri[:, :, 2]], axis=-1)
        self.wall_normal = nrm[order, :2]
        valid = np.zeros((rows + 2, cols + 2), bool)
        valid[1:-1, 1:-1] = np.isfinite(hf.heights)
        self._valid_pad = valid

    def top_face_at(self, xy: np.ndarray) -> np.ndarray:
        """(n,) int64: the TOP face under each point ``xy`` (n, 2) [m] (the ground under a sensor); -1 off
        the grid or over nodata."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        n = len(xy)
        cell = self.hf.cell_of(xy)
        ok = cell >= 0
        ok[ok] = self.top_first[cell[ok]] >= 0
        hits = Hits(np.where(ok, DSM, SKY).astype(np.int8), cell, np.zeros(n, np.int8), np.zeros(n))
        o = np.column_stack([xy, np.zeros(n)])
        return self.faces(hits, o, o)

    def faces(self, hits: Hits, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(n,) int64: the DSM mesh face of each DSM hit (:data:`SKIRT_HIT` on a skirt); -1 for other kinds.

        ``origins`` (n, 3) and ``directions`` (n, 3) float64: the traced rays (the hit point is
        ``origin + t * direction``).
        """
        hf = self.hf
        rows, cols = hf.shape
        cs = hf.cell_size
        out = np.full(len(hits.kind), -1, np.int64)
        sel = np.flatnonzero(hits.kind == DSM)
        if not len(sel):
            return out
        p = origins[sel] + hits.t[sel, None] * directions[sel]
        cell = hits.cell[sel]
        r, c = np.divmod(cell, cols)
        fu = np.clip((p[:, 0] - hf.x0) / cs - c, 0.0, 1.0)
        fv = np.clip((hf.y0 - p[:, 1]) / cs - r, 0.0, 1.0)
        side = hits.side[sel].astype(np.int64)
        top_face = self.top_first[cell] + (fu > fv)
        face = top_face.copy()
        on_side = side > TOP
        if on_side.any():
            i = np.flatnonzero(on_side)
            s = side[i]
            ri, ci = r[i], c[i]
            # the neighbour across the side: nodata or outside = a skirt
            nr = ri + np.where(s == NORTH, -1, np.where(s == SOUTH, 1, 0))
            nc = ci + np.where(s == WEST, -1, np.where(s == EAST, 1, 0))
            skirt = ~self._valid_pad[nr + 1, nc + 1]
            vert = (s == WEST) | (s == EAST)
            k_line = np.where(s == WEST, ci, np.where(s == EAST, ci + 1, np.where(s == NORTH, ri, ri + 1)))
            key = np.where(vert, ri * (cols + 1) + k_line, rows * (cols + 1) + k_line * cols + ci)
            along = np.where(vert, p[i, 1], p[i, 0])
            z = p[i, 2]
            start, count = self.ptr[key], self.ptr[key + 1] - self.ptr[key]
            best = np.full(len(i), -np.inf)
            pick = np.full(len(i), -1, np.int64)
            want = SIDE_NORMALS[s]
            for j in range(int(count.max()) if len(count) else 0):
                has = count > j
                q = np.where(has, start + j, 0)
                facing = has & ((self.wall_normal[q] * want).sum(axis=1) > 0.5)
                score = np.where(facing, _inside_score(self.wall_sz[q], along, z), -np.inf)
                better = score > best
                best = np.where(better, score, best)
                pick = np.where(better, self.wall[q], pick)
            face[i] = np.where(skirt, SKIRT_HIT, np.where(pick >= 0, pick, top_face[i]))
        out[sel] = face
        return out


def _inside_score(tri: np.ndarray, s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(n,) float64: the smallest barycentric coordinate of points (s, z) in triangles (n, 3, 2):
    >= 0 inside; the larger, the nearer."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1 = b - a, c - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) > 1e-12, den, 1e-12)
    ps, pz = s - a[:, 0], z - a[:, 1]
    l1 = (ps * v1[:, 1] - v1[:, 0] * pz) / den
    l2 = (v0[:, 0] * pz - ps * v0[:, 1]) / den
    return np.minimum(np.minimum(l1, l2), 1.0 - l1 - l2)
