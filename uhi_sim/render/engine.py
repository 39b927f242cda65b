"""The one GL context manager: context, programs, targets and buffers of the sun views, behind ``with``.

::

    with SunViewEngine(terrain, origin, RenderSettings.from_render(config.render, all_faces)) as gl:
        gl.load(trees)                          # a configuration's trees into the dynamic buffers
        counts = gl.render(direction, box)      # box: ((3,), (3,)) float64 [m], local frame
        with gl.resident(loads) as buffers:     # render.share_static: every configuration on the GPU
            gl.render_shared(buffers, direction, box, on_frame=...)
        gl.describe(), gl.times, gl.stats       # renderer name, PhaseTimes, BufferStats
        tracer = gl.ray_tracer(heightfield)     # first-surface rays (uhi_sim.thermal), released on exit

``ctx=None`` creates the context (:func:`uhi_sim.render.context.create_context`, the one place that
creates one) and releases it on exit; a given ``ctx`` (a test's session context) is borrowed and left
open. The camera is an argument of each render: the engine keeps no view box.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from uhi_sim.render.buffers import FaceTable, TreeBuffers, geometry_box
from uhi_sim.render.context import create_context, describe
from uhi_sim.render.projection import GRID_ANGLE
from uhi_sim.render.store import BufferStats, GeometryStore, strategy_class
from uhi_sim.render.sunview import FrameCounts, PhaseTimes, SunViewRenderer
from uhi_sim.scene.mesh import TOP, WALL, TriangleMesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.thermal.raytrace import HeightField, RayTracer


@dataclass(frozen=True)
class RenderSettings:
    """What a sun view is rendered with (the renderer's part of config key ``render``).

    Attributes
    ----------
    pixel_size : float
        [m] ground size of a pixel.
    max_tile : int
        [px] largest render target side.
    refine : int
        Faces smaller than ``refine_below`` pixels are counted again in a view with pixels ``refine``
        times smaller; 1 = off.
    refine_below : float
        [px] projected area below which a sun-facing face is refined.
    refine_kinds : tuple of int, optional
        Refine only faces of these kinds (``TOP``, ...); None: every kind.
    count_trees : bool
        Count the trees' faces too; False: they only occlude (counts cover the DSM's ids).
    grid_angle : float
        [rad] rotation of the pixel grid about the sun direction.
    probe_below : int
        Faces with fewer fragments than this are probed (1: faces without a fragment).
    lattice : ((3,), (3,)) float64, optional
        [m] a spatial tile's whole scene box: every view is cut from that box's view, on its pixel
        lattice (:func:`~uhi_sim.render.projection.fit_view_on`); None: each view fitted to its box.
    """

    pixel_size: float
    max_tile: int = 4096
    refine: int = 1
    refine_below: float = 1.0
    refine_kinds: tuple[int, ...] | None = None
    count_trees: bool = True
    grid_angle: float = GRID_ANGLE
    probe_below: int = 1
    lattice: tuple | None = None

    @classmethod
    def from_render(cls, render, all_faces: bool = True, walls: bool = False) -> "RenderSettings":
        """A run's ``render`` settings (:class:`uhi_sim.config.Render`).

        ``all_faces`` False refines only the DSM's top faces (the ones cell values come from: a run
        without ``output.faces``); trees, walls and skirts then only occlude, at the normal pixel size,
        and the trees' faces are not counted at all (``count_trees``). ``walls``: the walls are refined
        too (the thermal effects: every wall carries an energy balance).
        """
        kinds = None if all_faces else ((TOP, WALL) if walls else (TOP,))
        return cls(render.pixel_size, render.max_tile, refine=render.refine, refine_below=render.refine_below,
                   refine_kinds=kinds, count_trees=all_faces)


class SunViewEngine:
    """The GL side of a run: one context, the renderer (programs, targets, counters) and the geometry
    store (static DSM buffers, the strategy's dynamic buffers), released together on exit.

    Parameters
    ----------
    terrain : TriangleMesh
        The DSM mesh (static data), scene coordinates.
    origin : (3,) float64
        [m] the scene centre subtracted before upload (the local frame's origin).
    settings : RenderSettings
    strategy : str
        ``render.strategy``: a key of :data:`uhi_sim.render.store.STRATEGIES`.
    capacity : (int, int), optional
        (vertices, faces) of the largest configuration, for the strategies that take one
        (``needs_capacity``: subdata, persistent).
    ctx : moderngl.Context, optional
        Borrow this context; default: create one and release it on exit.
    profile : bool
        Time each pass on its own (the device waited for after each; benchmarks, calibration);
        default off: the device is waited for only at the counters' readback (:class:`PhaseTimes`).

    Attributes
    ----------
    renderer : SunViewRenderer
    store : GeometryStore
    static_upload_s : float
        [s] the DSM's upload when the engine was entered (also in ``times.upload``).
    """

    def __init__(self, terrain: TriangleMesh, origin: np.ndarray, settings: RenderSettings, strategy: str = "orphan",
                 capacity: tuple[int, int] | None = None, ctx=None, profile: bool = False):
        strategy_class(strategy)  # an unknown name fails here, before a context is made
        self.terrain, self.origin = terrain, np.asarray(origin, dtype=np.float64)
        self.settings, self.strategy, self.capacity, self.profile = settings, strategy, capacity, bool(profile)
        self._given_ctx = ctx
        self.ctx = None
        self.renderer: SunViewRenderer | None = None
        self.store: GeometryStore | None = None
        self.static_upload_s = 0.0
        self._stack: contextlib.ExitStack | None = None

    def __enter__(self) -> "SunViewEngine":
        stack = contextlib.ExitStack()
        try:
            if self._given_ctx is None:
                self.ctx = create_context()
                stack.callback(self.ctx.release)
            else:
                self.ctx = self._given_ctx
            s = self.settings
            self.renderer = SunViewRenderer(self.ctx, s.pixel_size, s.max_tile, s.grid_angle, refine=s.refine,
                                            refine_below=s.refine_below, probe_below=s.probe_below,
                                            refine_kinds=s.refine_kinds, count_trees=s.count_trees,
                                            profile=self.profile, lattice=s.lattice)
            stack.callback(self.renderer.release)
            t0 = time.perf_counter()
            self.store = GeometryStore(self.ctx, self.renderer.programs, self.terrain, self.origin, self.strategy,
                                       self.capacity)
            stack.callback(self.store.release)
            self.static_upload_s = time.perf_counter() - t0
            self.renderer.times.upload += self.static_upload_s
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    def __exit__(self, *exc) -> None:
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()  # the store, then the renderer, then an own context
        self.store = self.renderer = None
        self.ctx = None

    # -- geometry ---------------------------------------------------------------------------------
    def load(self, trees: TreeSet) -> None:
        """Bring one configuration's trees into the dynamic buffers (time in ``times.upload``)."""
        t0 = time.perf_counter()
        self.store.load_configuration(trees)
        self.renderer.times.upload += time.perf_counter() - t0

    @contextlib.contextmanager
    def resident(self, loads: list) -> Iterator[list[TreeBuffers]]:
        """``with gl.resident(loads) as buffers:`` each configuration of ``loads`` (TreeSet)
        in tree buffers of its own, kept on the GPU for :meth:`render_shared` and
        released on exit (time in ``times.upload``, bytes in ``stats``)."""
        store, out = self.store, []
        try:
            t0 = time.perf_counter()
            for trees in loads:
                tb = store.resident()
                out.append(tb)
                store.stats.bytes_uploaded += tb.load(trees, store.origin, 1 + store.n_static)
            self.renderer.times.upload += time.perf_counter() - t0
            yield out
        finally:
            for tb in out:
                tb.release()

    def geometry_box(self, trees: TreeSet | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,) float64 [m]: the box of the DSM and ``trees``, local frame (a view fitted to
        this geometry alone; a run fits every view to its plan's box instead)."""
        return geometry_box(self.terrain, self.origin, trees)

    def ray_tracer(self, heightfield: HeightField) -> RayTracer:
        """A ray caster over ``heightfield`` in this engine's context (:mod:`uhi_sim.thermal.raytrace`),
        released when the engine closes."""
        tracer = RayTracer(self.ctx, heightfield)
        self._stack.callback(tracer.release)
        return tracer

    # -- renders ----------------------------------------------------------------------------------
    def render(self, direction: np.ndarray, box: tuple[np.ndarray, np.ndarray], probes: bool = True) -> FrameCounts:
        """Counts of one sun view along ``direction`` (3,) float64 (unit, toward the sun, local frame)
        of the DSM and the trees loaded last, fitted to ``box`` ((3,), (3,)) float64 [m]."""
        return self.renderer.render(self.store, direction, box, probes)

    def render_shared(self, resident: list[TreeBuffers], direction: np.ndarray, box: tuple[np.ndarray, np.ndarray],
                      on_frame: Callable[[int, FrameCounts], None] | None = None,
                      faces: list[FaceTable] | None = None, probes: bool = True) -> list[FrameCounts] | None:
        """One sun view per resident configuration, the DSM drawn once for all of them
        (:meth:`SunViewRenderer.render_shared`)."""
        return self.renderer.render_shared(self.store, resident, direction, box, probes, faces, on_frame)

    # -- what it did --------------------------------------------------------------------------------
    def describe(self) -> str:
        """One line naming the renderer (:func:`uhi_sim.render.context.describe`)."""
        return describe(self.ctx)

    @property
    def times(self) -> PhaseTimes:
        """The renderer's accumulated phase times."""
        return self.renderer.times

    def reset_times(self) -> None:
        """Start the phase times again from zero."""
        self.renderer.times = PhaseTimes(profiled=self.profile)

    @property
    def stats(self) -> BufferStats:
        """The store's buffer counters (bytes uploaded, orphanings, re-allocations, reloads)."""
        return self.store.stats

    @property
    def count_trees(self) -> bool:
        return self.settings.count_trees

    @property
    def n_dynamic(self) -> int:
        """Tree faces loaded now (:meth:`load`)."""
        return self.store.n_dynamic

    @property
    def n_static(self) -> int:
        """Faces of the DSM (ids ``1 .. n_static``)."""
        return self.terrain.n_faces
