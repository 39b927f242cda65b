"""Render the scene from the sun: a per-face index map (face id + 1 per pixel, 0 = background).

One pass per tile gives, for every face,

* ``visible``: pixels of the index map that hold the face (depth-tested), counted on the GPU by a
  compute shader (``count.comp``) into a storage buffer: the map never leaves the GPU;
* ``total``: every fragment the face rasterised to, occluded or not (an atomic counter per face id in
  a shader storage buffer, incremented before the depth test);
* ``probe``: for faces that cover no pixel centre at all, whether a point at the face centroid
  (biased toward the sun) passes the depth test against the finished depth buffer.

Only the three counter arrays come back to the CPU, into preallocated arrays.

``visible / total`` is the face's sunlit fraction: an unshaded face gets exactly 1, whatever its
size in pixels, because both counts see the same rasterisation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from uhi_sim.render.buffers import Draw, GeometryStore
from uhi_sim.render.projection import SunView, fit_view, gl_matrix


def shader_source(name: str) -> str:
    """Text of ``uhi_sim/render/shaders/<name>``."""
    return resources.files("uhi_sim.render").joinpath("shaders", name).read_text(encoding="utf-8")


def make_programs(ctx) -> dict:
    """The sun-view, probe and counting programs (one shader file per stage)."""
    return {
        "sunview": ctx.program(vertex_shader=shader_source("sunview.vert"),
                               fragment_shader=shader_source("sunview.frag")),
        "probe": ctx.program(vertex_shader=shader_source("probe.vert"),
                             fragment_shader=shader_source("probe.frag")),
        "sunview_instanced": ctx.program(vertex_shader=shader_source("sunview_instanced.vert"),
                                         fragment_shader=shader_source("sunview_instanced.frag")),
        "probe_instanced": ctx.program(vertex_shader=shader_source("probe_instanced.vert"),
                                       fragment_shader=shader_source("probe.frag")),
        "count": ctx.compute_shader(shader_source("count.comp")),
    }


@dataclass
class FrameCounts:
    """Per-id counts of one sun view (index 0 = background).

    Attributes
    ----------
    visible, total, probe : (n_ids,) uint32
        Pixels in the index map; fragments before the depth test; centroid probes that passed (only
        faces with fewer than ``probe_below`` fragments are probed; the others read 0).
        Views into the renderer's preallocated arrays: valid until the next frame.
    view : SunView
    """

    visible: np.ndarray
    total: np.ndarray
    probe: np.ndarray
    view: SunView


@dataclass
class PhaseTimes:
    """Accumulated wall time [s] per phase of the frame loop.

    ``render`` is the triangle draw, ``probe`` the centroid-probe pass, ``count`` the visible-pixel
    count over the index map, ``copy`` (shared static scene) the copy of the DSM's depth and index
    buffers, ``readback`` the counters' trip to the CPU; ``setup`` the view, matrices and clears.
    """

    upload: float = 0.0
    setup: float = 0.0
    render: float = 0.0
    probe: float = 0.0
    count: float = 0.0
    copy: float = 0.0
    readback: float = 0.0
    accumulate: float = 0.0
    frames: int = 0
    tiles: int = 0
    pixels: int = 0
    extra: dict = field(default_factory=dict)

    PHASES = ("upload", "setup", "render", "probe", "count", "copy", "readback", "accumulate")

    def as_dict(self) -> dict:
        out = {f"{k}_s": getattr(self, k) for k in self.PHASES}
        out.update(frames=self.frames, tiles=self.tiles, pixels=self.pixels)
        return out

    def phases(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.PHASES}


class Counters:
    """Per-face-id counters on the GPU (totals, hits, visible) and their preallocated CPU copies."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.cap = 0
        self.bufs = None

    def ensure(self, n_ids: int) -> None:
        if n_ids <= self.cap:
            return
        cap = max(n_ids, int(self.cap * 1.25))
        self.release()
        self.bufs = [self.ctx.buffer(reserve=cap * 4) for _ in range(3)]  # totals, hits, visible
        self.arrays = [np.empty(cap, dtype=np.uint32) for _ in range(3)]
        self.cap = cap

    def clear(self, n_ids: int) -> None:
        self.ensure(n_ids)
        for b in self.bufs:
            b.clear(size=n_ids * 4)

    def bind(self) -> None:
        for i, b in enumerate(self.bufs):
            b.bind_to_storage_buffer(i)

    def read(self, n_ids: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(visible, total, hits) (n_ids,) uint32 views, read into the preallocated arrays."""
        out = []
        for b, a in zip(self.bufs, self.arrays):
            v = a[:n_ids]
            b.read_into(v, size=n_ids * 4)
            out.append(v)
        total, hits, visible = out
        return visible, total, hits

    def release(self) -> None:
        for b in self.bufs or []:
            b.release()
        self.bufs = None
        self.cap = 0


class _Target:
    """A framebuffer: R32UI index texture (readable by the counting shader) + 24-bit depth."""

    def __init__(self, ctx, size: tuple[int, int]):
        self.color = ctx.texture(size, 1, dtype="u4")
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer(color_attachments=[self.color], depth_attachment=self.depth)
        self.size = size

    def release(self) -> None:
        self.fbo.release()  # the framebuffer first, then what was attached to it
        self.color.release()
        self.depth.release()


class SunViewRenderer:
    """Owns the render targets and the counter buffers; renders a :class:`GeometryStore`.

    Parameters
    ----------
    ctx : moderngl.Context
    pixel_size : float
        [m] ground size of a pixel.
    max_tile : int
        [px] largest render target side.
    probe_below : int
        Faces with fewer fragments than this get a centroid probe (1: faces covering no pixel centre).

    Notes
    -----
    One frame: per tile, clear; draw the triangles (the DSM with back faces culled, trees without),
    each fragment counted into ``totals[id]``; probe the faces that are still below ``probe_below``;
    count the index map into ``visible[id]`` on the GPU; after the last tile read the three counter
    arrays into preallocated CPU arrays. No array scales with the scene is allocated per frame.
    """

    def __init__(self, ctx, pixel_size: float, max_tile: int = 4096, probe_below: int = 1):
        self.ctx = ctx
        self.pixel_size = float(pixel_size)
        self.max_tile = int(max_tile)
        self.probe_below = int(probe_below)
        self.programs = make_programs(ctx)
        self._target: _Target | None = None
        self._stash: _Target | None = None
        self.counters = Counters(ctx)
        self._static_counters = Counters(ctx)
        self._shared: list[Counters] = []
        self.times = PhaseTimes()

    # -- resources -------------------------------------------------------------------------
    def _ensure_target(self, width: int, height: int, stash: bool = False) -> None:
        cur = self._target.size if self._target is not None else (0, 0)
        size = (max(width, cur[0]), max(height, cur[1]))
        if size != cur:
            new = _Target(self.ctx, size)
            new.fbo.use()  # bind the new target before the old one goes (GL keeps no binding to a deleted name)
            for t in (self._target, self._stash):
                if t is not None:
                    t.release()
            self._target, self._stash = new, None
        if stash and self._stash is None:
            self._stash = _Target(self.ctx, self._target.size)

    def view_for(self, store: GeometryStore, sun_local: np.ndarray) -> SunView:
        lo, hi = store.bounds
        return fit_view(lo, hi, sun_local, self.pixel_size, self.max_tile)

    # -- passes ------------------------------------------------------------------------------
    def _begin_tile(self, target: _Target, tile) -> None:
        fbo = target.fbo
        fbo.use()
        fbo.viewport = (0, 0, tile.width, tile.height)
        fbo.scissor = (0, 0, tile.width, tile.height)

    def _draw(self, draws: list[Draw], mat: bytes) -> None:
        import moderngl

        ctx = self.ctx
        ctx.depth_func = "<"
        culled = None
        for d in draws:
            if d.cull != culled:
                (ctx.enable if d.cull else ctx.disable)(moderngl.CULL_FACE)
                culled = d.cull
            if d.instances:
                prog = self.programs["sunview_instanced"]
                prog["u_faces_per_instance"].value = d.n_faces
            else:
                prog = self.programs["sunview"]
            prog["u_view_proj"].write(mat)
            prog["u_id_base"].value = d.id_base
            d.vao.render(moderngl.TRIANGLES, vertices=d.n_indices, first=d.first, instances=max(d.instances, 1))
        ctx.disable(moderngl.CULL_FACE)

    def _probe(self, target: _Target, draws: list[Draw], mat: bytes, sun: tuple) -> None:
        import moderngl

        ctx = self.ctx
        fbo = target.fbo
        ctx.memory_barrier()  # the fragment counts are read by the probe vertex shader
        fbo.color_mask = (False, False, False, False)
        fbo.depth_mask = False
        fbo.use()  # moderngl applies the masks when the framebuffer is bound
        ctx.depth_func = "<="
        for d in draws:
            prog = self.programs["probe_instanced" if d.instances else "probe"]
            prog["u_view_proj"].write(mat)
            prog["u_sun"].value = sun
            prog["u_pixel"].value = self.pixel_size
            prog["u_probe_below"].value = self.probe_below
            if d.instances:
                prog["u_id_base"].value = d.id_base
                prog["u_faces_per_instance"].value = d.n_faces
            d.probe_vao.render(moderngl.POINTS, vertices=d.n_faces, first=d.probe_first,
                               instances=max(d.instances, 1))
        fbo.color_mask = (True, True, True, True)
        fbo.depth_mask = True
        fbo.use()

    def _count(self, target: _Target, tile) -> None:
        ctx = self.ctx
        ctx.memory_barrier()  # the index map is read as an image
        target.color.bind_to_image(0, read=True, write=False)
        prog = self.programs["count"]
        prog["u_size"].value = (tile.width, tile.height)
        prog.run((tile.width + 15) // 16, (tile.height + 15) // 16)

    def _frame_passes(self, target: _Target, draws: list[Draw], tile, mat: bytes, sun: tuple, probes: bool,
                      clear: bool = True) -> None:
        """Draw, probe and count one tile into ``target`` with the bound counters (times per phase)."""
        t = self.times
        ta = time.perf_counter()
        if clear:
            target.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._draw(draws, mat)
        self.ctx.finish()
        tb = time.perf_counter()
        if probes:
            self._probe(target, draws, mat, sun)
            self.ctx.finish()
        tc = time.perf_counter()
        self._count(target, tile)
        self.ctx.finish()
        td = time.perf_counter()
        t.render += tb - ta
        t.probe += tc - tb
        t.count += td - tc
        t.tiles += 1
        t.pixels += tile.pixels

    # -- the frame ---------------------------------------------------------------------------
    def _start_frame(self, store: GeometryStore, sun_local: np.ndarray, stash: bool) -> tuple[SunView, tuple]:
        import moderngl

        view = self.view_for(store, sun_local)
        self._ensure_target(max(t.width for t in view.tiles), max(t.height for t in view.tiles), stash=stash)
        self.ctx.enable(moderngl.DEPTH_TEST)
        return view, tuple(float(v) for v in sun_local)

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
        ctx = self.ctx
        n_ids = store.n_ids
        view, sun = self._start_frame(store, sun_local, stash=False)
        self.counters.clear(n_ids)
        self.counters.bind()
        draws = store.draws
        self.times.setup += time.perf_counter() - t0
        for tile in view.tiles:
            ta = time.perf_counter()
            self._begin_tile(self._target, tile)
            mat = gl_matrix(tile.matrix)
            self.times.setup += time.perf_counter() - ta
            self._frame_passes(self._target, draws, tile, mat, sun, probes)
        ta = time.perf_counter()
        self._target.fbo.scissor = None
        ctx.memory_barrier()
        visible, total, hits = self.counters.read(n_ids)
        self.times.readback += time.perf_counter() - ta
        self.times.frames += 1
        return FrameCounts(visible, total, hits, view)

    def render_shared(self, store: GeometryStore, configurations: list, sun_local: np.ndarray,
                      probes: bool = True) -> list[FrameCounts]:
        """One sun view per configuration, the DSM drawn once for all of them.

        Per tile the DSM is drawn into a stash target (its fragment counts into shared counters);
        each configuration then starts from a copy of the stash's depth and index buffers and of the
        DSM's fragment counts, and adds its own trees, probes and visible counts. The result is the
        same as :meth:`render` of each configuration in turn.

        Parameters
        ----------
        store : GeometryStore
            The DSM (its dynamic part is not drawn).
        configurations : list of TreeBuffers
            Resident trees of every configuration (ids after the DSM's).
        sun_local : (3,) float64
        """
        t0 = time.perf_counter()
        ctx = self.ctx
        n_static_ids = 1 + store.n_static
        view, sun = self._start_frame(store, sun_local, stash=True)
        while len(self._shared) < len(configurations):
            self._shared.append(Counters(ctx))
        self._static_counters.clear(n_static_ids)
        for c, counters in zip(configurations, self._shared):
            counters.clear(n_static_ids + c.n_faces)
        static_draws = store.static_draws
        self.times.setup += time.perf_counter() - t0
        for tile in view.tiles:
            ta = time.perf_counter()
            mat = gl_matrix(tile.matrix)
            self._static_counters.bind()
            self._begin_tile(self._stash, tile)
            self._stash.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self._draw(static_draws, mat)
            ctx.finish()
            self.times.render += time.perf_counter() - ta
            for c, counters in zip(configurations, self._shared):
                tb = time.perf_counter()
                ctx.copy_framebuffer(self._target.fbo, self._stash.fbo)
                ctx.memory_barrier()
                ctx.copy_buffer(counters.bufs[0], self._static_counters.bufs[0], size=n_static_ids * 4)
                counters.bind()
                self._begin_tile(self._target, tile)
                ctx.finish()
                self.times.copy += time.perf_counter() - tb
                self._frame_passes(self._target, c.draws, tile, mat, sun, False, clear=False)
                if probes:  # the DSM's faces and the trees', against this configuration's depth
                    tc = time.perf_counter()
                    self._probe(self._target, static_draws + c.draws, mat, sun)
                    ctx.finish()
                    self.times.probe += time.perf_counter() - tc
                self.times.tiles -= 1  # one tile, whatever the configurations
                self.times.pixels -= tile.pixels
            self.times.tiles += 1
            self.times.pixels += tile.pixels
        ta = time.perf_counter()
        self._target.fbo.scissor = None
        ctx.memory_barrier()
        out = []
        for c, counters in zip(configurations, self._shared):
            visible, total, hits = counters.read(n_static_ids + c.n_faces)
            out.append(FrameCounts(visible, total, hits, view))
        self.times.readback += time.perf_counter() - ta
        self.times.frames += len(configurations)
        return out

    def release(self) -> None:
        for p in self.programs.values():
            p.release()
        for c in [self.counters, self._static_counters] + self._shared:
            c.release()
        if self.ctx.screen is not None:  # moderngl re-binds its bound framebuffer later: not a deleted one
            self.ctx.screen.use()
        for t in (self._target, self._stash):
            if t is not None:
                t.release()
        self._target = self._stash = None
