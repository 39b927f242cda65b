"""Render the scene from the sun: a per-face index map (face id + 1 per pixel, 0 = background).

One pass per tile gives, for every face,

* ``visible``: pixels of the read-back index map that hold the face (depth-tested), via ``np.bincount``;
* ``total``: every fragment the face rasterised to, occluded or not (an atomic counter per face id in
  a shader storage buffer, incremented before the depth test);
* ``probe``: for faces without a fragment in the view, how many of their ``PROBE_POINTS`` probe
  points (spread over the face, each moved in the face's plane to its nearest pixel centre, see
  ``shaders/probe.vert``) pass the depth test against the finished depth buffer.

``visible / total`` is the face's sunlit fraction: an unshaded face gets exactly 1, whatever its
size in pixels, because both counts see the same rasterisation. A face without a fragment gets
``total = PROBE_POINTS`` and ``visible = probe``, so :func:`~uhi_sim.exposure.lit_fraction` needs no
special case.

Three rules keep the counts right where the index map alone would not:

* **front faces win depth ties**: fragments of faces seen from behind are pushed back by
  ``BACK_FACE_BIAS``, so a sun-facing face coincident with a back face (a double-sided leaf) is the
  one the sun sees;
* **exact duplicates share counts**: a face that repeats an earlier one corner for corner gets the
  earlier one's counts (they tie in the depth test, the first drawn takes every pixel);
* **small faces are counted in a finer view**: sun-facing faces whose projection covers fewer than
  ``refine_below`` pixels are counted again in a view with pixels ``refine`` times smaller, rendered
  only around them (the whole scene is drawn into those rectangles, so every occluder is there).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from uhi_sim.render.buffers import GeometryStore
from uhi_sim.render.projection import GRID_ANGLE, SunView, Tile, fit_view, gl_matrix, refine_view


#: probe points per face (the pattern in probe.vert); a face with no fragment gets total = PROBE_POINTS
#: and visible = the points that passed
PROBE_POINTS = 7

#: [px of the finer view] the finer view is rendered as the bounding rectangle of the refined faces
#: in each block of this size (smaller blocks: fewer pixels, more draws)
REFINE_BLOCK = 1024

#: [-] tangent of the angle to the image plane beyond which a face counts as edge-on to the sun
#: (n.s below 0.001): its fragments are sent to the far plane (shaders/sunview.frag)
EDGE_ON_SLOPE = 1000.0

#: [depth units, 0..1] how far fragments of faces seen from behind are pushed back: 2**-20, sixteen
#: steps of a 24-bit depth buffer (about 0.1 mm per 100 m of scene depth)
BACK_FACE_BIAS = 2.0**-20


def shader_source(name: str) -> str:
    """Text of ``uhi_sim/render/shaders/<name>``."""
    return resources.files("uhi_sim.render").joinpath("shaders", name).read_text(encoding="utf-8")


def make_programs(ctx) -> dict:
    """The sun-view and probe programs (one shader file per stage)."""
    return {
        "sunview": ctx.program(vertex_shader=shader_source("sunview.vert"),
                               fragment_shader=shader_source("sunview.frag")),
        "probe": ctx.program(vertex_shader=shader_source("probe.vert"),
                             fragment_shader=shader_source("probe.frag")),
    }


@dataclass
class FrameCounts:
    """Per-id counts of one sun view (index 0 = background).

    Attributes
    ----------
    visible, total, probe : (n_ids,) int64 / uint32 / uint32
        Pixels in the index map; fragments before the depth test; probe points that passed. For a
        face without a fragment, ``total`` is ``PROBE_POINTS`` and ``visible`` the points that passed.
    view : SunView
    refined : (m,) int64
        Ids whose three counts come from the finer view (small faces, see ``SunViewRenderer.refine``).
    """

    visible: np.ndarray
    total: np.ndarray
    probe: np.ndarray
    view: SunView
    refined: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


@dataclass
class PhaseTimes:
    """Accumulated wall time [s] per phase of the frame loop."""

    upload: float = 0.0
    setup: float = 0.0
    render: float = 0.0
    readback: float = 0.0
    accumulate: float = 0.0
    frames: int = 0
    tiles: int = 0
    pixels: int = 0
    refined_faces: int = 0
    fine_tiles: int = 0
    fine_pixels: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"upload_s": self.upload, "setup_s": self.setup, "render_s": self.render,
                "readback_s": self.readback, "accumulate_s": self.accumulate, "frames": self.frames,
                "tiles": self.tiles, "pixels": self.pixels, "refined_faces": self.refined_faces,
                "fine_tiles": self.fine_tiles, "fine_pixels": self.fine_pixels}


def _edge_on(view: SunView) -> float:
    """[depth units per pixel] the depth slope of a face at EDGE_ON_SLOPE to the image plane."""
    metres = max(view.pixel_u, view.pixel_w) * float(np.linalg.norm(view.plane_axes(), axis=1).max())
    return EDGE_ON_SLOPE * metres / (view.s_near - view.s_far)


def _extent(edges: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (m,) float32: the span of a triangle's corners along ``axis``, relative to corner v0."""
    a = axis.astype(np.float32)
    e1 = edges[:, 0, 0] * a[0] + edges[:, 0, 1] * a[1] + edges[:, 0, 2] * a[2]
    e2 = edges[:, 1, 0] * a[0] + edges[:, 1, 1] * a[1] + edges[:, 1, 2] * a[2]
    zero = np.float32(0.0)
    return np.minimum(np.minimum(e1, e2), zero), np.maximum(np.maximum(e1, e2), zero)


class SunViewRenderer:
    """Owns the render target and the counter buffers; renders a :class:`GeometryStore`.

    Parameters
    ----------
    ctx : moderngl.Context
    pixel_size : float
        [m] ground size of a pixel.
    max_tile : int
        [px] largest render target side.
    refine : int
        Faces smaller than ``refine_below`` pixels are counted again in a view with pixels ``refine``
        times smaller (rendered only where such faces are); 1 = off.
    refine_below : float
        [px] projected area (in pixels of the normal view) below which a sun-facing face is refined.
    refine_kinds : tuple of int, optional
        Refine only faces of these kinds (``TOP``...: the faces whose values are written); default all.
    """

    def __init__(self, ctx, pixel_size: float, max_tile: int = 4096, grid_angle: float = GRID_ANGLE, *,
                 refine: int = 1, refine_below: float = 1.0, refine_kinds: tuple[int, ...] | None = None):
        self.ctx = ctx
        self.grid_angle = float(grid_angle)
        self.pixel_size = float(pixel_size)
        self.max_tile = int(max_tile)
        self.refine = int(refine)
        self.refine_below = float(refine_below)
        self.refine_kinds = None if refine_kinds is None else tuple(int(k) for k in refine_kinds)
        self.programs = make_programs(ctx)
        self._fbo = None
        self._fbo_size = (0, 0)
        self._ids = np.empty(0, dtype=np.uint32)
        self._cap = 0
        self._totals = None
        self._hits = None
        self.times = PhaseTimes()
        self._zero = b""

    @classmethod
    def from_config(cls, ctx, render, all_faces: bool = True) -> "SunViewRenderer":
        """A renderer with a run's ``render`` settings (:class:`uhi_sim.config.Render`).

        ``all_faces`` False refines only the DSM's top faces (the ones cell values come from: a run
        without ``output.faces``); trees, walls and skirts then only occlude, at the normal pixel size.
        """
        from uhi_sim.scene.mesh import TOP

        return cls(ctx, render.pixel_size, render.max_tile, refine=render.refine, refine_below=render.refine_below,
                   refine_kinds=None if all_faces else (TOP,))

    # -- resources -------------------------------------------------------------------------
    def _ensure_target(self, width: int, height: int) -> None:
        w, h = max(width, self._fbo_size[0]), max(height, self._fbo_size[1])
        if (w, h) == self._fbo_size:
            return
        color = self.ctx.renderbuffer((w, h), components=1, dtype="u4")
        depth = self.ctx.depth_renderbuffer((w, h))
        fbo = self.ctx.framebuffer(color_attachments=[color], depth_attachment=depth)
        old, self._fbo = self._fbo, None
        fbo.use()  # bind the new target before the old one goes (GL keeps no binding to a deleted name)
        self._fbo = old
        self._release_target()
        self._fbo = fbo
        self._fbo_size = (w, h)
        self._ids = np.empty(w * h, dtype=np.uint32)

    def _release_target(self) -> None:
        if self._fbo is not None:
            if self.ctx.fbo is self._fbo:  # never leave a deleted framebuffer bound
                self.ctx.detect_framebuffer(0).use()
            attachments = (*self._fbo.color_attachments, self._fbo.depth_attachment)
            self._fbo.release()  # the framebuffer first, then what was attached to it
            for a in attachments:
                a.release()
            self._fbo = None

    def _ensure_counters(self, n_ids: int) -> None:
        if n_ids <= self._cap:
            return
        cap = max(n_ids, int(self._cap * 1.25))
        for b in (self._totals, self._hits):
            if b is not None:
                b.release()
        self._totals = self.ctx.buffer(reserve=cap * 4)
        self._hits = self.ctx.buffer(reserve=cap * 4)
        self._cap = cap
        self._total_arr = np.empty(cap, dtype=np.uint32)
        self._hit_arr = np.empty(cap, dtype=np.uint32)
        self._visible = np.zeros(cap, dtype=np.int64)
        self._fine_arrays = (np.zeros(cap, dtype=np.int64), np.empty(cap, dtype=np.uint32),
                             np.empty(cap, dtype=np.uint32))

    def view_for(self, store: GeometryStore, sun_local: np.ndarray) -> SunView:
        lo, hi = store.bounds
        return fit_view(lo, hi, sun_local, self.pixel_size, self.max_tile, self.grid_angle)

    # -- the frame ---------------------------------------------------------------------------
    def render(self, store: GeometryStore, sun_local: np.ndarray, probes: bool = True) -> FrameCounts:
        """Render one sun view of everything in ``store``.

        Parameters
        ----------
        store : GeometryStore
            Static and current dynamic geometry.
        sun_local : (3,) float64
            Unit vector toward the sun (grid frame).
        probes : bool
            Run the centroid probe pass for faces that cover no pixel centre.
        """
        t0 = time.perf_counter()
        n_ids = store.n_ids
        view = self.view_for(store, sun_local)
        self._ensure_counters(n_ids)
        prog, probe_prog = self.programs["sunview"], self.programs["probe"]
        probe_prog["u_sun"].value = tuple(float(v) for v in sun_local)
        prog["u_back_bias"].value = BACK_FACE_BIAS
        visible = self._visible[:n_ids]
        total = self._total_arr[:n_ids]
        hits = self._hit_arr[:n_ids]
        self.times.setup += time.perf_counter() - t0
        du, dw = view.plane_axes()  # world displacement per metre along each image axis
        probe_prog["u_axis_u"].value = tuple(float(v) for v in du)
        probe_prog["u_axis_w"].value = tuple(float(v) for v in dw)
        prog["u_edge_on"].value = _edge_on(view)
        self._draw_tiles(store, view.tiles, (view.pixel_u, view.pixel_w), probes, visible, total, hits)
        self.times.tiles += len(view.tiles)
        self.times.pixels += sum(t.pixels for t in view.tiles)
        refined = np.zeros(0, dtype=np.int64)
        if self.refine > 1:
            ta = time.perf_counter()
            refined, fine = self._refine_plan(store, view, sun_local, total)
            self.times.setup += time.perf_counter() - ta
            if refined.size:
                fv, ft, fh = (a[:n_ids] for a in self._fine_arrays)
                k = self.refine
                prog["u_edge_on"].value = _edge_on(view) / k
                self._draw_tiles(store, fine, (view.pixel_u / k, view.pixel_w / k), probes, fv, ft, fh)
                visible[refined], total[refined], hits[refined] = fv[refined], ft[refined], fh[refined]
                self.times.refined_faces += int(refined.size)
                self.times.fine_tiles += len(fine)
                self.times.fine_pixels += sum(t.pixels for t in fine)
        none = total == 0  # faces without a fragment: their probe points stand in for fragments
        visible[none], total[none] = hits[none], PROBE_POINTS
        dup, first = store.faces.duplicates + 1
        if dup.size:  # exact duplicates tie in the depth test: each gets its first copy's counts
            visible[dup], total[dup], hits[dup] = visible[first], total[first], hits[first]
        self.times.frames += 1
        return FrameCounts(visible, total, hits, view, refined)

    def _draw_tiles(self, store: GeometryStore, tiles: list[Tile], pixel: tuple[float, float], probes: bool,
                    visible: np.ndarray, total: np.ndarray, hits: np.ndarray) -> None:
        """Render ``tiles``; fill ``visible`` (index-map pixels), ``total`` (fragments), ``hits`` (probes)."""
        import moderngl

        t0 = time.perf_counter()
        ctx = self.ctx
        n_ids = len(visible)
        self._ensure_target(max(t.width for t in tiles), max(t.height for t in tiles))
        self._totals.clear(size=n_ids * 4)
        self._hits.clear(size=n_ids * 4)
        self._totals.bind_to_storage_buffer(0)
        self._hits.bind_to_storage_buffer(1)
        visible[:] = 0
        prog, probe_prog = self.programs["sunview"], self.programs["probe"]
        probe_prog["u_pixel"].value = tuple(float(p) for p in pixel)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        fbo = self._fbo
        self.times.setup += time.perf_counter() - t0
        for tile in tiles:
            ta = time.perf_counter()
            fbo.use()
            fbo.viewport = (0, 0, tile.width, tile.height)
            fbo.scissor = (0, 0, tile.width, tile.height)
            fbo.color_mask = (True, True, True, True)
            fbo.depth_mask = True
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            mat = gl_matrix(tile.matrix)
            prog["u_view_proj"].write(mat)
            ctx.depth_func = "<"
            for d in store.draws:
                (ctx.enable if d.cull else ctx.disable)(moderngl.CULL_FACE)
                prog["u_id_base"].value = d.id_base
                d.vao.render(moderngl.TRIANGLES, vertices=d.n_indices)
            ctx.disable(moderngl.CULL_FACE)
            if probes:
                probe_prog["u_view_proj"].write(mat)
                probe_prog["u_viewport"].value = (float(tile.width), float(tile.height))
                fbo.color_mask = (False, False, False, False)
                fbo.depth_mask = False
                fbo.use()  # moderngl applies the masks when the framebuffer is bound
                ctx.depth_func = "<="
                ctx.memory_barrier()  # the probes read the totals the geometry pass just wrote
                for d in store.draws:
                    d.probe_vao.render(moderngl.POINTS, vertices=d.n_faces, instances=PROBE_POINTS)
                fbo.color_mask = (True, True, True, True)
                fbo.depth_mask = True
            ctx.finish()
            tb = time.perf_counter()
            ids = self._ids[: tile.width * tile.height]
            fbo.read_into(ids, viewport=(0, 0, tile.width, tile.height), components=1, dtype="u4")
            tc = time.perf_counter()
            visible += np.bincount(ids, minlength=n_ids)[:n_ids]
            td = time.perf_counter()
            self.times.render += tb - ta
            self.times.readback += tc - tb
            self.times.accumulate += td - tc
        ta = time.perf_counter()
        fbo.scissor = None
        self._totals.read_into(total, size=n_ids * 4)
        self._hits.read_into(hits, size=n_ids * 4)
        self.times.readback += time.perf_counter() - ta

    # -- refinement of small faces ------------------------------------------------------------
    def _refine_plan(self, store: GeometryStore, view: SunView, sun_local: np.ndarray, total: np.ndarray
                     ) -> tuple[np.ndarray, list[Tile]]:
        """Ids of the faces to re-render in the finer view, and the tiles of that view that hold them.

        A sun-facing face (of ``refine_kinds``) is refined when its projection covers less than
        ``refine_below`` pixels of the normal view. The finer view (pixels ``refine`` times
        smaller) is rendered only over the bounding rectangles of those faces, one per
        ``REFINE_BLOCK``-sized block of it; a face that crosses a block edge is counted in both
        rectangles, which together hold all of it.
        """
        faces = store.faces
        cos = faces.normals @ np.asarray(sun_local, dtype=np.float64)
        wanted = cos > 0
        if self.refine_kinds is not None:
            wanted &= np.isin(faces.kind, self.refine_kinds)
        idx = np.flatnonzero(wanted)
        au, aw = view.image_axes
        e = faces.edges[idx]
        lo_u, hi_u = _extent(e, au)  # corners relative to v0 along the image axes [m]
        lo_w, hi_w = _extent(e, aw)
        px = faces.area[idx] * cos[idx] / view.pixel_area
        small = px < self.refine_below
        if not small.any():
            return idx[:0], []
        idx, lo_u, hi_u, lo_w, hi_w = idx[small], lo_u[small], hi_u[small], lo_w[small], hi_w[small]
        fine = refine_view(view, self.refine)
        c = faces.centroids[idx]
        e = faces.edges[idx].astype(np.float64).sum(axis=1) / 3.0
        v0u, v0w = c @ au - e @ au, c @ aw - e @ aw  # corner v0 along the image axes [m]
        x0 = np.floor((v0u + lo_u - fine.u0) / fine.pixel_u).astype(np.int64) - 1
        x1 = np.ceil((v0u + hi_u - fine.u0) / fine.pixel_u).astype(np.int64) + 1
        y0 = np.floor((v0w + lo_w - fine.w0) / fine.pixel_w).astype(np.int64) - 1
        y1 = np.ceil((v0w + hi_w - fine.w0) / fine.pixel_w).astype(np.int64) + 1
        x0, y0 = np.maximum(x0, 0), np.maximum(y0, 0)
        x1, y1 = np.minimum(x1, fine.width), np.minimum(y1, fine.height)
        t = min(self.max_tile, REFINE_BLOCK)
        nbx = -(-fine.width // t)
        bx0, bx1, by0, by1 = x0 // t, (x1 - 1) // t, y0 // t, (y1 - 1) // t
        one = (bx0 == bx1) & (by0 == by1)
        keys = [by0[one] * nbx + bx0[one]]
        for i in np.flatnonzero(~one & (x1 > x0) & (y1 > y0)):  # faces over several blocks (long slivers)
            gy, gx = np.mgrid[by0[i]:by1[i] + 1, bx0[i]:bx1[i] + 1]
            keys.append((gy * nbx + gx).ravel())
        keys = np.unique(np.concatenate(keys))
        tiles = []
        for by, bx in zip(*np.divmod(keys, nbx)):  # the blocks a face's box touches, row-major
            ax0, ax1, ay0, ay1 = bx * t, (bx + 1) * t, by * t, (by + 1) * t
            m = (x0 < ax1) & (x1 > ax0) & (y0 < ay1) & (y1 > ay0)
            if not m.any():
                continue
            rx0, rx1 = max(int(x0[m].min()), ax0), min(int(x1[m].max()), ax1)
            ry0, ry1 = max(int(y0[m].min()), ay0), min(int(y1[m].max()), ay1)
            if rx1 > rx0 and ry1 > ry0:
                tiles.append(fine.tile(rx0, ry0, rx1 - rx0, ry1 - ry0))
        return idx + 1, tiles

    def last_index_map(self, tile) -> np.ndarray:
        """(height, width) uint32 copy of the last tile's index map, row 0 = top of the image (+w).

        Valid right after :meth:`render` for its last tile (``view.tiles[-1]``).
        """
        ids = self._ids[: tile.width * tile.height].reshape(tile.height, tile.width)
        return ids[::-1].copy()

    def release(self) -> None:
        for p in self.programs.values():
            p.release()
        for b in (self._totals, self._hits):
            if b is not None:
                b.release()
        self._release_target()
