"""Render the scene from the sun: a per-face index map (face id + 1 per pixel, 0 = background).

One pass per tile gives, for every face,

* ``visible``: pixels of the index map that hold the face (depth-tested), counted on the GPU by a
  compute shader (``count.comp``) into a storage buffer: the map never leaves the GPU;
* ``total``: every fragment the face rasterised to, occluded or not (an atomic counter per face id in
  a shader storage buffer, incremented before the depth test);
* ``probe``: for faces without a fragment in the view (fewer than ``probe_below``), how many of their
  ``PROBE_POINTS`` probe points (spread over the face, each moved in the face's plane to its nearest
  pixel centre) pass the depth test against the finished depth buffer (a compute shader,
  ``shaders/probe.comp``, one invocation per face: no point is rasterised).

Only the three counter arrays come back to the CPU, into preallocated arrays.

``visible / total`` is the face's sunlit fraction: an unshaded face gets exactly 1, whatever its
size in pixels, because both counts see the same rasterisation. A face without a fragment gets
``total = PROBE_POINTS`` and ``visible = probe``, so :func:`~uhi_sim.exposure.lit_fraction` needs no
special case.

The DSM is drawn with back faces culled (a height field seen from above: its back faces are hidden
behind its front faces and get no sun). Trees are drawn two-sided, and three rules keep the counts
right where the index map alone would not:

* **front faces win depth ties**: fragments of faces seen from behind are pushed back by
  ``BACK_FACE_BIAS``, so a sun-facing face coincident with a back face (a double-sided leaf) is the
  one the sun sees;
* **exact duplicates share counts**: a face that repeats an earlier one corner for corner gets the
  earlier one's counts (they tie in the depth test, the first drawn takes every pixel);
* **small faces are counted in a finer view**: sun-facing faces whose projection covers fewer than
  ``refine_below`` pixels are counted again in a view with pixels ``refine`` times smaller, rendered
  only around them (the whole scene is drawn into those rectangles, so every occluder is there, but
  only the refined faces' fragments, pixels and probes are counted: a bit mask, ``_set_wanted``).

:meth:`SunViewRenderer.render_shared` (``render.share_static``) draws the DSM once per sun position
and every configuration over a copy of its depth and index buffers; each configuration's counts then
go through the same three rules, so it gives what :meth:`SunViewRenderer.render` gives.

With ``count_trees`` off (a run that writes cell values only) the trees still write their depths but
leave background (0) in the index map and count nothing: the counts cover the DSM's ids alone, and
are the ones a renderer counting every face gives them.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import moderngl
import numpy as np

from uhi_sim.render.buffers import Draw, FaceTable
from uhi_sim.render.programs import COUNT_RUN, make_programs, release_programs
from uhi_sim.render.projection import GRID_ANGLE, SunView, Tile, fit_view, fit_view_on, gl_matrix, refine_view
from uhi_sim.render.store import GeometryStore
from uhi_sim.render.targets import Counters, Target, copy_whole, cpu_counters, grown
from uhi_sim.render.tiling import REFINE_BLOCK, REFINE_PASS_PX_PER_FACE, block_rects, extent, merge_blocks
from uhi_sim.scene.mesh import TREE

#: probe points per face (the pattern in probe.comp); a face with no fragment gets total = PROBE_POINTS
#: and visible = the points that passed
PROBE_POINTS = 7

#: [-] tangent of the angle to the image plane beyond which a face counts as edge-on to the sun
#: (n.s below 0.001): its fragments are sent to the far plane (shaders/sunview.frag)
EDGE_ON_SLOPE = 1000.0

#: probe dispatches per frame whose headers are reset together (more: another reset, which waits)
PROBE_HEADERS = 1024
#: the last header is kept for the DSM's probe selection, shared by the configurations of a tile
#: (:meth:`SunViewRenderer.render_shared`); the others serve one dispatch each
STATIC_HEADER = PROBE_HEADERS - 1
#: the probe selections' headers before a frame: count 0, then the indirect dispatch size (0, 1, 1)
_HEADERS_RESET = np.tile(np.array([0, 0, 1, 1], dtype=np.uint32), PROBE_HEADERS).tobytes()

#: [depth units, 0..1] how far fragments of faces seen from behind are pushed back: 2**-20, sixteen
#: steps of a 24-bit depth buffer (about 0.1 mm per 100 m of scene depth)
BACK_FACE_BIAS = 2.0**-20




@dataclass
class FrameCounts:
    """Per-id counts of one sun view (index 0 = background).

    Attributes
    ----------
    visible, total, probe : (n_ids,) uint32
        Pixels in the index map; fragments before the depth test; probe points that passed (faces
        with fragments read 0: their counts come from the index map). For a face
        without a fragment, ``total`` is ``PROBE_POINTS`` and ``visible`` the points that passed.
        Views into the renderer's preallocated arrays: valid until the next frame. ``1 + n_static``
        long instead when the renderer does not count the trees (``SunViewRenderer.count_trees``).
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
    """Accumulated wall time [s] per phase of the frame loop.

    ``render`` is the triangle draw, ``probe`` the centroid-probe pass, ``count`` the visible-pixel
    count over the index map, ``copy`` (shared static scene) the copy of the DSM's depth and index
    buffers, ``readback`` the counters' trip to the CPU and the count rules applied to them (the
    finer view's counts, probes, duplicates); ``setup`` the view, matrices, clears and the refine plan.

    ``profiled`` (the renderer's ``profile``): the device is waited for after each pass, so
    ``render``, ``probe``, ``count`` and ``copy`` are the passes' own times. Without it (production:
    CPU and GPU never wait for each other mid-frame) they are the CPU's time to issue the passes,
    and the device's work is measured where the CPU waits for it anyway: in ``readback``.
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
    refined_faces: int = 0
    fine_tiles: int = 0
    fine_pixels: int = 0
    extra: dict = field(default_factory=dict)
    profiled: bool = False

    PHASES = ("upload", "setup", "render", "probe", "count", "copy", "readback", "accumulate")

    def as_dict(self) -> dict:
        out = {f"{k}_s": getattr(self, k) for k in self.PHASES}
        out.update(frames=self.frames, tiles=self.tiles, pixels=self.pixels, refined_faces=self.refined_faces,
                   fine_tiles=self.fine_tiles, fine_pixels=self.fine_pixels)
        return out

    def phases(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.PHASES}

    @property
    def measured(self) -> str:
        """What the pass times are, in words (for a summary)."""
        if self.profiled:
            return "render, probe, count, copy: each pass waited for (--profile)"
        return "render, probe, count, copy: time to issue the passes; the GPU's work is in readback"


def _edge_on(view: SunView) -> float:
    """[depth units per pixel] the depth slope of a face at EDGE_ON_SLOPE to the image plane."""
    metres = max(view.pixel_u, view.pixel_w) * float(np.linalg.norm(view.plane_axes(), axis=1).max())
    return EDGE_ON_SLOPE * metres / (view.s_near - view.s_far)


class SunViewRenderer:
    """Owns the render targets and the counter buffers; renders a :class:`GeometryStore`.

    Parameters
    ----------
    ctx : moderngl.Context
    pixel_size : float
        [m] ground size of a pixel.
    max_tile : int
        [px] largest render target side.
    grid_angle : float
        [rad] rotation of the pixel grid about the sun direction (:data:`GRID_ANGLE`).
    refine : int
        Faces smaller than ``refine_below`` pixels are counted again in a view with pixels ``refine``
        times smaller (rendered only where such faces are); 1 = off.
    refine_below : float
        [px] projected area (in pixels of the normal view) below which a sun-facing face is refined.
    refine_kinds : tuple of int, optional
        Refine only faces of these kinds (``TOP``...: the faces whose values are written); default all.
    probe_below : int
        Faces with fewer fragments than this are probed (1: faces without a fragment; larger values
        only cost time, for benchmarks: the counts of faces with fragments come from the index map).
    count_trees : bool
        Count the trees' faces too (default). False: the trees only occlude (a run whose tree faces'
        values are not written, only the DSM's cells): they are drawn into the depth buffer as
        always, but their fragments are not counted, they leave background in the index map and
        are not probed, and a frame's counts cover the DSM's ids only (``1 + n_static`` long). The
        DSM's counts are the same either way.
    profile : bool
        Wait for the device after every pass, so that :attr:`times` holds each pass's own time
        (benchmarks, calibration). Off (production): no wait but the counters' readback.
    lattice : ((3,), (3,)) float64, optional
        [m] a spatial tile's whole scene box (local frame): each view is the part of that box's view
        over the render's box (:func:`~uhi_sim.render.projection.fit_view_on`), on its pixel lattice.

    Notes
    -----
    One frame: per tile, clear; draw the triangles (the DSM with back faces culled, trees without),
    each fragment counted into ``totals[id]``; probe the faces that are still below ``probe_below``;
    count the index map into ``visible[id]`` on the GPU; after the last tile read the three counter
    arrays into preallocated CPU arrays. Then the small faces are refined (a second, finer set of
    tiles into their own counters, which count only the refined faces) and the probe and duplicate
    rules applied in place. No array that
    scales with the scene is allocated per frame, except for the refined faces' bookkeeping.
    """

    def __init__(self, ctx, pixel_size: float, max_tile: int = 4096, grid_angle: float = GRID_ANGLE, *,
                 refine: int = 1, refine_below: float = 1.0, probe_below: int = 1,
                 refine_kinds: tuple[int, ...] | None = None, count_trees: bool = True, profile: bool = False,
                 lattice: tuple[np.ndarray, np.ndarray] | None = None):
        self.ctx = ctx
        #: ((3,), (3,)) float64 [m] or None: the whole scene's box whose view's pixels every view uses
        #: (a spatial tile, :func:`~uhi_sim.render.projection.fit_view_on`); None: each view fitted to its box
        self.lattice = lattice
        self.profile = bool(profile)
        self.grid_angle = float(grid_angle)
        self.pixel_size = float(pixel_size)
        self.max_tile = int(max_tile)
        self.refine = int(refine)
        self.refine_below = float(refine_below)
        self.refine_kinds = None if refine_kinds is None else tuple(int(k) for k in refine_kinds)
        self.probe_below = int(probe_below)
        self.count_trees = bool(count_trees)
        self.programs = make_programs(ctx)
        self._target: Target | None = None
        self._stash: Target | None = None
        self.counters = Counters(ctx)
        self._static_counters = Counters(ctx)
        self._fine_counters = Counters(ctx)
        self._shared: list[Counters] = []
        self._shared_cpu: list[np.ndarray] | None = None  # render_shared(on_frame=): one set for all
        self._last_tile = None
        self._selected: object = None  # probe list (probe_select.comp), grown as needed
        self._static_selected: object = None  # the DSM's probe list in render_shared, shared per tile
        self._headers = ctx.buffer(_HEADERS_RESET)  # one per probe dispatch of a frame
        self._header = 0  # the next unused header
        self._wanted = ctx.buffer(reserve=4096)  # bit mask of the faces counted in the finer view (_set_wanted)
        self._kinds_of: tuple | None = None  # (weak reference to a face table, its refine_kinds mask)
        self.times = PhaseTimes(profiled=self.profile)

    # -- resources -------------------------------------------------------------------------
    def _ensure_target(self, width: int, height: int, stash: bool = False) -> None:
        cur = self._target.size if self._target is not None else (0, 0)
        size = (max(width, cur[0]), max(height, cur[1]))
        if size != cur:
            new = Target(self.ctx, size)
            new.fbo.use()  # bind the new target before the old one goes (GL keeps no binding to a deleted name)
            for t in (self._target, self._stash):
                if t is not None:
                    t.release()
            self._target, self._stash = new, None
        if stash and self._stash is None:
            self._stash = Target(self.ctx, self._target.size)

    def view_for(self, box: tuple[np.ndarray, np.ndarray], sun_local: np.ndarray) -> SunView:
        """The sun view along ``sun_local`` (3,) fitted to ``box`` ((3,), (3,)) float64 [m] (local frame)."""
        if self.lattice is not None:  # a spatial tile: the pixels of the whole scene's view over the box
            return fit_view_on(self.lattice, box, sun_local, self.pixel_size, self.max_tile, self.grid_angle)
        lo, hi = box
        return fit_view(lo, hi, sun_local, self.pixel_size, self.max_tile, self.grid_angle)

    # -- passes ------------------------------------------------------------------------------
    def _sync(self) -> None:
        """Wait for the device, only when profiling (a pass's time then is its own)."""
        if self.profile:
            self.ctx.finish()

    def _begin_tile(self, target: Target, tile) -> None:
        fbo = target.fbo
        fbo.use()
        fbo.viewport = (0, 0, tile.width, tile.height)
        fbo.scissor = (0, 0, tile.width, tile.height)
        self._last_tile = tile

    def _set_view(self, view: SunView, sun: tuple, pixel: tuple[float, float], edge_on: float) -> None:
        """Uniforms that hold for every tile of a view (``pixel`` [m] along the two image axes)."""
        du, dw = view.plane_axes()  # world displacement per metre along each image axis
        for name in ("sunview", "sunview_instanced"):
            prog = self.programs[name]
            prog["u_back_bias"].value = BACK_FACE_BIAS
            prog["u_edge_on"].value = edge_on
        self.programs["probe_select"]["u_sun"].value = sun
        prog = self.programs["probe"]
        prog["u_sun"].value = sun
        prog["u_axis_u"].value = tuple(float(v) for v in du)
        prog["u_axis_w"].value = tuple(float(v) for v in dw)
        prog["u_pixel"].value = tuple(float(p) for p in pixel)

    def _counted(self, d: Draw) -> bool:
        """Whether draw ``d``'s fragments are counted (every draw, or the DSM's alone: ``count_trees``)."""
        return self.count_trees or d.static

    def n_counted(self, n_static: int, n_ids: int) -> int:
        """Length of a frame's counts: ``n_ids``, or ``1 + n_static`` when the trees only occlude."""
        return n_ids if self.count_trees else 1 + n_static

    def _draw(self, draws: list[Draw], mat: bytes) -> None:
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
            prog["u_count"].value = int(self._counted(d))
            d.vao.render(moderngl.TRIANGLES, vertices=d.n_indices, first=d.first, instances=max(d.instances, 1))
        ctx.disable(moderngl.CULL_FACE)

    def _probe(self, target: Target, draws: list[Draw], mat: bytes, tile, selected: Draw | None = None) -> None:
        """Probe the sun-facing faces still below ``probe_below`` fragments against the depth buffer.

        Per draw, ``probe_select.comp`` lists those faces (one invocation per face, most return after
        reading their fragment count) and sizes an indirect dispatch of ``probe.comp``, which tests
        the listed faces' probe points against the depth texture. No point is rasterised, nothing
        comes back to the CPU, and the heavy work scales with the faces probed, not with the scene.

        ``selected``: a draw (one of ``draws``) whose list :meth:`_select_static` already made for
        this tile; it is probed from that list, without a selection of its own. Draws that only
        occlude (``count_trees`` False) are not probed.
        """
        draws = [d for d in draws if self._counted(d)]
        ctx = self.ctx
        ctx.memory_barrier()  # the fragment counts and the depth buffer are read by the probes
        prog = self.programs["probe"]
        target.depth.use(location=0)
        prog["u_view_proj"].write(mat)
        prog["u_viewport"].value = (tile.width, tile.height)
        self._selected = grown(ctx, self._selected, 4 * max((d.n_ids for d in draws if d is not selected), default=1))
        self._headers.bind_to_storage_buffer(6)
        for d in draws:
            if d is selected:
                self._static_selected.bind_to_storage_buffer(5)
                self._probe_uniforms(d, (prog,), STATIC_HEADER)
                prog.run_indirect(self._headers, offset=16 * STATIC_HEADER + 4)
                continue
            if self._header == STATIC_HEADER:  # a frame of very many tiles: reset (waits for the device)
                self._reset_headers()
            h = self._header
            self._header += 1
            self._selected.bind_to_storage_buffer(5)
            self._run_select(d, h)
            ctx.memory_barrier()  # the list and the dispatch size are read next
            self._probe_uniforms(d, (prog,), h)
            prog.run_indirect(self._headers, offset=16 * h + 4)

    def _probe_uniforms(self, d: Draw, programs: tuple, header: int) -> None:
        """Bind draw ``d``'s probe records and placements and set its uniforms in ``programs``."""
        d.probes.bind_to_storage_buffer(3)
        if d.placements is not None:
            d.placements.bind_to_storage_buffer(4)
        first, fpi = (0, d.n_faces) if d.instances else (d.probe_first, 0)
        for p in programs:
            p["u_header"].value = header
            p["u_first"].value = first
            p["u_faces_per_instance"].value = fpi
            p["u_id_base"].value = d.id_base

    def _run_select(self, d: Draw, header: int) -> None:
        """List draw ``d``'s faces that need probes into the bound selection buffer, under ``header``."""
        select = self.programs["probe_select"]
        select["u_probe_below"].value = self.probe_below
        self._probe_uniforms(d, (select,), header)
        n = d.n_ids
        select["u_n"].value = n
        groups = -(-n // 256)
        gx = min(groups, 65535)
        select.run(gx, -(-groups // gx))

    def _select_static(self, d: Draw) -> None:
        """List the faces of the DSM's draw ``d`` that need probes in this tile, for every configuration.

        A DSM face's fragment count does not depend on the trees, so neither does the selection
        (:meth:`render_shared`): it is made once per tile, under the reserved header
        ``STATIC_HEADER``, from the DSM's fragment counts (bound), and each configuration's
        :meth:`_probe` dispatches from it. Issued after the DSM's draw (GL orders the header write after it).
        """
        ctx = self.ctx
        self._headers.write(_HEADERS_RESET[:16], offset=16 * STATIC_HEADER)
        self._static_selected = grown(ctx, self._static_selected, 4 * max(d.n_ids, 1))
        self._static_selected.bind_to_storage_buffer(5)
        self._headers.bind_to_storage_buffer(6)
        ctx.memory_barrier()  # the DSM's fragment counts are read
        self._run_select(d, STATIC_HEADER)

    def _set_wanted(self, ids: np.ndarray | None, n_ids: int = 0) -> None:
        """Count and probe only faces ``ids`` (slots), through a bit mask on the device; None: every face.

        The finer view uses only the refined faces' counts: the other faces' fragments, pixels and
        probes are skipped there (``u_use_wanted`` in the draw, count and probe shaders).
        """
        on = ids is not None
        if on:
            bits = np.zeros(-(-n_ids // 32) * 32, dtype=bool)
            bits[ids] = True
            words = np.packbits(bits, bitorder="little").view(np.uint32)
            self._wanted = grown(self.ctx, self._wanted, words.nbytes)
            self._wanted.write(words)
        self._wanted.bind_to_storage_buffer(7)  # on or off: binding 7 always holds a buffer
        for name in ("sunview", "sunview_instanced", "count", "probe_select"):
            self.programs[name]["u_use_wanted"].value = int(on)

    def _reset_headers(self) -> None:
        """Zero every probe header but ``STATIC_HEADER`` (at a frame's start the device is idle:
        nothing waits); the shared DSM list's header is reset where it is made (:meth:`_select_static`)."""
        if self._header:
            self._headers.write(_HEADERS_RESET[:16 * STATIC_HEADER])
            self._header = 0

    def _count(self, target: Target, tile) -> None:
        ctx = self.ctx
        ctx.memory_barrier()  # the index map is read as an image
        target.color.bind_to_image(0, read=True, write=False)
        prog = self.programs["count"]
        prog["u_size"].value = (tile.width, tile.height)
        prog.run(-(-tile.width // (16 * COUNT_RUN)), -(-tile.height // 16))

    def _frame_passes(self, target: Target, draws: list[Draw], tile, mat: bytes, probes: bool,
                      clear: bool = True) -> None:
        """Draw, probe and count one tile into ``target`` with the bound counters (times per phase, see
        :class:`PhaseTimes`)."""
        t = self.times
        ta = time.perf_counter()
        if clear:
            target.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._draw(draws, mat)
        self._sync()
        tb = time.perf_counter()
        if probes:
            self._probe(target, draws, mat, tile)
            self._sync()
        tc = time.perf_counter()
        self._count(target, tile)
        self._sync()
        td = time.perf_counter()
        t.render += tb - ta
        t.probe += tc - tb
        t.count += td - tc

    def _draw_tiles(self, counters: Counters, draws: list[Draw], tiles: list[Tile], n_ids: int,
                    probes: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render ``tiles`` of the whole of ``draws`` into ``counters``; (visible, total, hits) views."""
        ta = time.perf_counter()
        counters.clear(n_ids)
        counters.bind()
        self._ensure_target(max(t.width for t in tiles), max(t.height for t in tiles))
        self.times.setup += time.perf_counter() - ta
        for tile in tiles:
            ta = time.perf_counter()
            self._begin_tile(self._target, tile)
            mat = gl_matrix(tile.matrix)
            self.times.setup += time.perf_counter() - ta
            self._frame_passes(self._target, draws, tile, mat, probes)
        ta = time.perf_counter()
        self._target.fbo.scissor = None
        self.ctx.memory_barrier()
        out = counters.read(n_ids)
        self.times.readback += time.perf_counter() - ta
        return out

    def _finish(self, counts: FrameCounts, faces: FaceTable, draws: list[Draw], sun_local: np.ndarray,
                probes: bool) -> FrameCounts:
        """Refine the small faces, then the probe and duplicate rules, in place on ``counts``."""
        visible, total, hits, view = counts.visible, counts.total, counts.probe, counts.view
        n_ids = len(total)
        if self.refine > 1:
            ta = time.perf_counter()
            refined, fine = self._refine_plan(faces, view, sun_local, 1 + sum(d.n_ids for d in draws))
            self.times.setup += time.perf_counter() - ta
            if refined.size:
                k = self.refine
                self._set_view(view, tuple(float(v) for v in sun_local), (view.pixel_u / k, view.pixel_w / k),
                               _edge_on(view) / k)
                # only the refined faces' counts are taken from the finer view: only they are probed there
                self._set_wanted(refined, n_ids)
                try:
                    fv, ft, fh = self._draw_tiles(self._fine_counters, draws, fine, n_ids, probes)
                finally:
                    self._set_wanted(None)
                ta = time.perf_counter()
                visible[refined], total[refined], hits[refined] = fv[refined], ft[refined], fh[refined]
                self.times.readback += time.perf_counter() - ta
                counts.refined = refined
                self.times.refined_faces += int(refined.size)
                self.times.fine_tiles += len(fine)
                self.times.fine_pixels += sum(t.pixels for t in fine)
        ta = time.perf_counter()
        none = total == 0  # faces without a fragment: their probe points stand in for fragments
        np.copyto(visible, hits, where=none)
        np.copyto(total, PROBE_POINTS, where=none)
        # faces with fragments are counted by the index map; probe points of theirs that passed in a
        # tile drawn before their fragments (totals still 0 there) are dropped: tiling changes nothing
        np.multiply(hits, none, out=hits)
        dup, first = faces.duplicates + 1
        if dup.size:  # exact duplicates tie in the depth test: each gets its first copy's counts
            visible[dup], total[dup], hits[dup] = visible[first], total[first], hits[first]
        self.times.readback += time.perf_counter() - ta
        return counts

    # -- the frame ---------------------------------------------------------------------------
    def _start_frame(self, box: tuple, sun_local: np.ndarray, stash: bool) -> tuple[SunView, tuple]:
        self._reset_headers()
        view = self.view_for(box, sun_local)
        self._ensure_target(max(t.width for t in view.tiles), max(t.height for t in view.tiles), stash=stash)
        self.ctx.enable(moderngl.DEPTH_TEST)
        sun = tuple(float(v) for v in sun_local)
        self._set_view(view, sun, (view.pixel_u, view.pixel_w), _edge_on(view))
        self.times.tiles += len(view.tiles)
        self.times.pixels += sum(t.pixels for t in view.tiles)
        return view, sun

    def render(self, store: GeometryStore, sun_local: np.ndarray, box: tuple[np.ndarray, np.ndarray],
               probes: bool = True) -> FrameCounts:
        """Render one sun view of everything in ``store``.

        Parameters
        ----------
        store : GeometryStore
            Static and current dynamic geometry.
        sun_local : (3,) float64
            Unit vector toward the sun (grid frame).
        box : ((3,), (3,)) float64
            [m] (min, max) of the box the view is fitted to, local frame (the camera).
        probes : bool
            Run the probe pass for faces that cover no pixel centre.
        """
        t0 = time.perf_counter()
        n_ids = self.n_counted(store.n_static, store.n_ids)
        view, _ = self._start_frame(box, sun_local, stash=False)
        draws = store.draws
        self.times.setup += time.perf_counter() - t0
        visible, total, hits = self._draw_tiles(self.counters, draws, view.tiles, n_ids, probes)
        faces = store.faces if self.count_trees else store.static_faces
        counts = self._finish(FrameCounts(visible, total, hits, view), faces, draws, sun_local, probes)
        self.times.frames += 1
        return counts

    def render_shared(self, store: GeometryStore, configurations: list, sun_local: np.ndarray,
                      box: tuple[np.ndarray, np.ndarray], probes: bool = True, faces: list[FaceTable] | None = None,
                      on_frame=None) -> list[FrameCounts] | None:
        """One sun view per configuration, the DSM drawn once for all of them.

        Per tile the DSM is drawn into a stash target (its fragment counts into shared counters);
        each configuration then starts from a copy of the stash's depth and index buffers and of the
        DSM's fragment counts, and adds its own trees, probes and visible counts. Small faces are then
        refined per configuration (the whole scene drawn into the finer view), and the probe and
        duplicate rules applied, so the result is the same as :meth:`render` of each configuration.

        Parameters
        ----------
        store : GeometryStore
            The DSM (its dynamic part is not drawn).
        configurations : list of TreeBuffers
            Resident trees of every configuration (ids after the DSM's).
        sun_local : (3,) float64
        box : ((3,), (3,)) float64
            [m] the box the view is fitted to (local frame).
        faces : list of FaceTable, optional
            Each configuration's face table (:meth:`GeometryStore.faces_with`); needed for the
            refinement and duplicate rules; default: built once per configuration from its
            ``TreeBuffers.trees`` and kept in ``TreeBuffers.faces`` (the DSM's alone when the trees
            are not counted: ``count_trees``).
        on_frame : callable(i, FrameCounts), optional
            Called with each configuration's counts in turn, which are valid only during the call:
            the configurations share one set of CPU arrays (without it every configuration keeps its
            own, 12 bytes per face id). Then nothing is returned.

        Returns
        -------
        list of FrameCounts, one per configuration (None with ``on_frame``)
        """
        t0 = time.perf_counter()
        ctx = self.ctx
        n_static_ids = 1 + store.n_static
        view, sun = self._start_frame(box, sun_local, stash=True)
        while len(self._shared) < len(configurations):
            self._shared.append(Counters(ctx))
        self._static_counters.clear(n_static_ids)
        for c, counters in zip(configurations, self._shared):
            counters.clear(self.n_counted(store.n_static, n_static_ids + c.n_faces))
        static_draws = store.static_draws
        self.times.setup += time.perf_counter() - t0
        for tile in view.tiles:
            ta = time.perf_counter()
            mat = gl_matrix(tile.matrix)
            self._static_counters.bind()
            self._begin_tile(self._stash, tile)
            self._stash.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self._draw(static_draws, mat)
            self._sync()
            self.times.render += time.perf_counter() - ta
            shared = static_draws[0] if probes and len(static_draws) == 1 else None
            if shared is not None:  # the DSM's faces that need probes: the same for every configuration
                tb = time.perf_counter()
                self._select_static(shared)
                self._sync()
                self.times.probe += time.perf_counter() - tb
            for c, counters in zip(configurations, self._shared):
                tb = time.perf_counter()
                copy_whole(ctx, self._target, self._stash)
                ctx.memory_barrier()
                ctx.copy_buffer(counters.bufs[0], self._static_counters.bufs[0], size=n_static_ids * 4)
                counters.bind()
                self._begin_tile(self._target, tile)
                self._sync()
                self.times.copy += time.perf_counter() - tb
                self._frame_passes(self._target, c.draws, tile, mat, False, clear=False)
                if probes:  # the DSM's faces and the trees', against this configuration's depth
                    tc = time.perf_counter()
                    self._probe(self._target, static_draws + c.draws, mat, tile, selected=shared)
                    self._sync()
                    self.times.probe += time.perf_counter() - tc
        self._target.fbo.scissor = None
        ctx.memory_barrier()
        n_max = self.n_counted(store.n_static, n_static_ids + max((c.n_faces for c in configurations), default=0))
        if on_frame is not None and (self._shared_cpu is None or len(self._shared_cpu[0]) < n_max):
            self._shared_cpu = cpu_counters(n_max)
        out = []
        for i, (c, counters) in enumerate(zip(configurations, self._shared)):
            ta = time.perf_counter()
            arrays = self._shared_cpu if on_frame is not None else None
            visible, total, hits = counters.read(self.n_counted(store.n_static, n_static_ids + c.n_faces), arrays)
            self.times.readback += time.perf_counter() - ta
            if not self.count_trees:
                table = store.static_faces
            elif faces is not None:
                table = faces[i]
            else:  # built once per resident configuration
                if c.faces is None:
                    c.faces = store.faces_with(c.trees)
                table = c.faces
            counts = self._finish(FrameCounts(visible, total, hits, view), table, static_draws + c.draws,
                                  sun_local, probes)
            if on_frame is not None:
                on_frame(i, counts)
            else:
                out.append(counts)
        self.times.frames += len(configurations)
        return None if on_frame is not None else out

    # -- refinement of small faces ------------------------------------------------------------
    def _refine_plan(self, faces: FaceTable, view: SunView, sun_local: np.ndarray, n_drawn: int
                     ) -> tuple[np.ndarray, list[Tile]]:
        """Ids of the faces to re-render in the finer view, and the tiles of that view that hold them.

        A sun-facing face (of ``refine_kinds``) is refined when its projection covers less than
        ``refine_below`` pixels of the normal view. The finer view (pixels ``refine`` times
        smaller) is rendered only over the bounding rectangles of those faces, one per
        ``REFINE_BLOCK``-sized block of it, blocks merged where that is cheaper
        (:func:`~uhi_sim.render.tiling.merge_blocks`); a face that crosses a block edge is counted in both rectangles,
        which together hold all of it. ``n_drawn``: the face ids each pass draws (1 + every draw's
        faces, counted or not), which sets what a merge that saves a pass is worth.
        """
        if self.refine_kinds is not None and TREE not in self.refine_kinds:
            # tree faces are never refined then, and the DSM's faces lead every table
            # (GeometryStore.faces_with): its own table will do, without joining the trees'
            faces = faces.parts[0]
        cos = faces.normals @ np.asarray(sun_local, dtype=np.float64)
        px = cos * faces.area  # over every face: cheaper than gathering the sun-facing ones first
        px /= view.pixel_area
        small = px < self.refine_below
        small &= cos > 0
        if self.refine_kinds is not None:
            small &= self._kind_mask(faces)
        idx = np.flatnonzero(small)
        if not idx.size:
            return idx, []
        au, aw = view.image_axes
        e = faces.edges[idx]
        lo_u, hi_u = extent(e, au)  # corners relative to v0 along the image axes [m]
        lo_w, hi_w = extent(e, aw)
        fine = refine_view(view, self.refine)
        c = faces.centroids[idx]
        e = e.sum(axis=1, dtype=np.float64) / 3.0
        v0u, v0w = c @ au - e @ au, c @ aw - e @ aw  # corner v0 along the image axes [m]
        x0 = np.floor((v0u + lo_u - fine.u0) / fine.pixel_u).astype(np.int64) - 1
        x1 = np.ceil((v0u + hi_u - fine.u0) / fine.pixel_u).astype(np.int64) + 1
        y0 = np.floor((v0w + lo_w - fine.w0) / fine.pixel_w).astype(np.int64) - 1
        y1 = np.ceil((v0w + hi_w - fine.w0) / fine.pixel_w).astype(np.int64) + 1
        x0, y0 = np.maximum(x0, 0), np.maximum(y0, 0)
        x1, y1 = np.minimum(x1, fine.width), np.minimum(y1, fine.height)
        inside = (x1 > x0) & (y1 > y0)  # a spatial tile's view holds only part of its scene (uhi_sim.tiles)
        if not inside.all():
            idx, x0, y0, x1, y1 = idx[inside], x0[inside], y0[inside], x1[inside], y1[inside]
            if not idx.size:
                return idx, []
        t = min(self.max_tile, REFINE_BLOCK)
        nbx = -(-fine.width // t)
        rects = block_rects(x0, y0, x1, y1, t, nbx)
        merged = merge_blocks(rects, t, self.max_tile, REFINE_PASS_PX_PER_FACE * n_drawn)
        tiles = [fine.tile(rx0, ry0, rx1 - rx0, ry1 - ry0) for rx0, ry0, rx1, ry1 in merged]
        return idx + 1, tiles

    def _kind_mask(self, faces: FaceTable) -> np.ndarray:
        """(n,) bool: the faces of ``faces`` whose kind is refined (kept while the table is the same)."""
        kept = self._kinds_of
        if kept is None or kept[0]() is not faces:
            kept = self._kinds_of = (weakref.ref(faces), np.isin(faces.kind, self.refine_kinds))
        return kept[1]

    def last_index_map(self, tile) -> np.ndarray:
        """(height, width) uint32 copy of the last tile's index map, row 0 = top of the image (+w).

        Valid right after :meth:`render` for its last tile (``view.tiles[-1]``, or the last tile of
        the finer view when faces were refined).
        """
        ids = np.empty(tile.width * tile.height, dtype=np.uint32)
        self._target.fbo.read_into(ids, viewport=(0, 0, tile.width, tile.height), components=1, dtype="u4")
        return ids.reshape(tile.height, tile.width)[::-1].copy()

    def release(self) -> None:
        for b in (self._selected, self._static_selected, self._headers, self._wanted):
            if b is not None:
                b.release()
        self._selected = self._static_selected = self._headers = self._wanted = None
        release_programs(self.programs)
        for c in [self.counters, self._static_counters, self._fine_counters] + self._shared:
            c.release()
        ours = [t.fbo for t in (self._target, self._stash) if t is not None]
        if any(self.ctx.fbo is f for f in ours):  # never leave a deleted framebuffer bound (moderngl re-binds it)
            self.ctx.detect_framebuffer(0).use()
        for t in (self._target, self._stash):
            if t is not None:
                t.release()
        self._target = self._stash = None
