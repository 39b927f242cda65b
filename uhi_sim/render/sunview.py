"""Render the scene from the sun: a per-face index map (face id + 1 per pixel, 0 = background).

One pass per tile gives, for every face,

* ``visible``: pixels of the read-back index map that hold the face (depth-tested), via ``np.bincount``;
* ``total``: every fragment the face rasterised to, occluded or not (an atomic counter per face id in
  a shader storage buffer, incremented before the depth test);
* ``probe``: for faces that cover no pixel centre at all, whether a point at the face centroid
  (biased toward the sun) passes the depth test against the finished depth buffer.

``visible / total`` is the face's sunlit fraction: an unshaded face gets exactly 1, whatever its
size in pixels, because both counts see the same rasterisation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from uhi_sim.render.buffers import GeometryStore
from uhi_sim.render.projection import SunView, fit_view, gl_matrix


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
    visible, total, probe : (n_ids,) uint32 / int64
        Pixels in the index map; fragments before the depth test; centroid probes that passed.
    view : SunView
    """

    visible: np.ndarray
    total: np.ndarray
    probe: np.ndarray
    view: SunView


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
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"upload_s": self.upload, "setup_s": self.setup, "render_s": self.render,
                "readback_s": self.readback, "accumulate_s": self.accumulate, "frames": self.frames,
                "tiles": self.tiles, "pixels": self.pixels}


class SunViewRenderer:
    """Owns the render target and the counter buffers; renders a :class:`GeometryStore`.

    Parameters
    ----------
    ctx : moderngl.Context
    pixel_size : float
        [m] ground size of a pixel.
    max_tile : int
        [px] largest render target side.
    """

    def __init__(self, ctx, pixel_size: float, max_tile: int = 4096):
        self.ctx = ctx
        self.pixel_size = float(pixel_size)
        self.max_tile = int(max_tile)
        self.programs = make_programs(ctx)
        self._fbo = None
        self._fbo_size = (0, 0)
        self._ids = np.empty(0, dtype=np.uint32)
        self._cap = 0
        self._totals = None
        self._hits = None
        self.times = PhaseTimes()
        self._zero = b""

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

    def view_for(self, store: GeometryStore, sun_local: np.ndarray) -> SunView:
        lo, hi = store.bounds
        return fit_view(lo, hi, sun_local, self.pixel_size, self.max_tile)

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
        import moderngl

        t0 = time.perf_counter()
        ctx = self.ctx
        n_ids = store.n_ids
        view = self.view_for(store, sun_local)
        tw = max(t.width for t in view.tiles)
        th = max(t.height for t in view.tiles)
        self._ensure_target(tw, th)
        self._ensure_counters(n_ids)
        self._totals.clear(size=n_ids * 4)
        self._hits.clear(size=n_ids * 4)
        self._totals.bind_to_storage_buffer(0)
        self._hits.bind_to_storage_buffer(1)
        visible = self._visible[:n_ids]
        visible[:] = 0
        prog, probe_prog = self.programs["sunview"], self.programs["probe"]
        probe_prog["u_sun"].value = tuple(float(v) for v in sun_local)
        probe_prog["u_pixel"].value = self.pixel_size
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        fbo = self._fbo
        t1 = time.perf_counter()
        self.times.setup += t1 - t0
        for tile in view.tiles:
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
                prog["u_id_base"].value = d.id_base
                d.vao.render(moderngl.TRIANGLES, vertices=d.n_indices)
            if probes:
                probe_prog["u_view_proj"].write(mat)
                fbo.color_mask = (False, False, False, False)
                fbo.depth_mask = False
                fbo.use()  # moderngl applies the masks when the framebuffer is bound
                ctx.depth_func = "<="
                for d in store.draws:
                    d.probe_vao.render(moderngl.POINTS, vertices=d.n_faces)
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
            self.times.tiles += 1
            self.times.pixels += tile.pixels
        ta = time.perf_counter()
        fbo.scissor = None
        total = self._total_arr[:n_ids]
        hits = self._hit_arr[:n_ids]
        self._totals.read_into(total, size=n_ids * 4)
        self._hits.read_into(hits, size=n_ids * 4)
        self.times.readback += time.perf_counter() - ta
        self.times.frames += 1
        return FrameCounts(visible, total, hits, view)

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
