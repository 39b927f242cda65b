"""Run a plan's passes: upload each geometry once, render its sun steps and sky directions, and hand
each configuration's per-face variables over as soon as every geometry it needs is done.

The pipeline calls :func:`execute` with the plan and an open :class:`~uhi_sim.render.engine.SunViewEngine`;
the plan (:mod:`uhi_sim.plan`) decided everything, the view box included (``plan.bounds``: every
render is fitted to it).
A sun render stands for every step of its bin (``render.sun_bin``; one step per bin by default): its
lit fractions are added once per step, with the step's own incidence cosine and weights.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from uhi_sim.effects import THERMAL
from uhi_sim.effects.direct import BEAM, BeamSums
from uhi_sim.effects.sky import SkySums
from uhi_sim.exposure import FaceNormals, lit_fraction
from uhi_sim.render.engine import SunViewEngine


@dataclass
class GeometryResult:
    """Per-face sums of one geometry (DSM faces first, then its tree faces).

    Attributes
    ----------
    beam : BeamSums or None
        Sun hours and direct sums (None when the geometry renders no sun step).
    svf : (n,) float64 or None
        Sky view factor [1] (None when it renders no sky direction).
    lit : (n_bins, n_dsm_faces) uint8 or None
        The thermal effects' time march: each sun bin's lit fraction of every DSM face, in 1/255
        (:data:`LIT_SCALE`); None without a thermal effect.
    """

    beam: BeamSums | None
    svf: np.ndarray | None
    lit: np.ndarray | None = None


#: a stored lit fraction ``f`` in [0, 1] is ``round(f * LIT_SCALE)`` in a uint8 (error <= 0.002)
LIT_SCALE = 255


@dataclass
class PassCounts:
    """What :func:`execute` did."""

    sun_renders: int = 0
    sky_renders: int = 0
    tree_renders: int = 0  # renders that drew tree faces
    uploads: int = 0  # tree geometries streamed into the dynamic buffers
    resident_bytes: int = 0  # [B] GL buffers of the geometries kept resident (time-major, share_static)

    @property
    def renders(self) -> int:
        return self.sun_renders + self.sky_renders


def work_arrays(n: int) -> dict[str, np.ndarray]:
    """The per-frame work arrays of :class:`_Sums` for up to ``n`` faces: float64 ``lit``, ``cos``,
    ``scratch``, ``work`` and bool ``mask``."""
    return {k: np.empty(n, dtype=bool if k == "mask" else np.float64) for k in ("lit", "cos", "scratch", "work", "mask")}


def _take_arrays(sums, scene, trees, work: dict | None) -> None:
    """Give ``sums`` the geometry's face ``normals`` (a :class:`FaceNormals`: the DSM's, then ``trees``';
    the DSM's alone for ``trees`` None: a renderer that does not count the trees) and its views of the
    per-frame work arrays (``work``, or its own when None): ``lit``, ``cos``, ``scratch``, ``work``, ``mask``."""
    tree_normals = [trees.normals] if trees is not None and trees.n_faces else []
    sums.normals = FaceNormals([scene.terrain.normals] + tree_normals)
    n = len(sums.normals)
    work = work_arrays(n) if work is None else work  # at least n long
    sums.lit, sums.cos, sums.scratch, sums.work = (work[k][:n] for k in ("lit", "cos", "scratch", "work"))
    sums.mask = work["mask"][:n]


class _Sums:
    """One geometry's per-face sums, filled frame by frame (the arrays are allocated once).

    ``work`` (optional, :func:`work_arrays` at least as long as the geometry) holds the per-frame work
    arrays shared by every geometry of a time-major run (one frame is summed at a time), so they exist
    once per run, not once per configuration. ``trees_counted`` False (the renderer's
    ``count_trees``): only the DSM's faces are summed, as only theirs are counted.
    """

    def __init__(self, scene, plan, geometry, work: dict | None = None, trees_counted: bool = True):
        self.geometry = geometry
        _take_arrays(self, scene, geometry.trees if trees_counted else None, work)
        n = len(self.normals)
        hot = plan.steps.hot_hours is not None
        self.beam = BeamSums.zeros(n, geometry.beam_weights, hot) if geometry.sun else None
        self.sky = SkySums.zeros(self.normals) if geometry.sky else None
        self.plan = plan
        self._single = plan.bins.exact
        n_dsm = scene.terrain.n_faces
        # only a configuration's whole geometry is marched (not the opaque part transmission renders)
        keep = (geometry.sun and bool(plan.effects.effects & THERMAL)
                and any(r.whole == geometry.key for r in plan.recipes.values()))
        self.lit_bins = np.zeros((len(plan.sun_views), n_dsm), np.uint8) if keep else None

    def add(self, kind: str, k: int, c, direction: np.ndarray) -> None:
        """Add frame ``k`` of pass ``kind`` ("sun": bin ``k``; "sky": direction ``k``) from its counts ``c``."""
        lit, cos, scratch = self.lit, self.cos, self.scratch
        self.normals.dot(direction, cos)
        lit_fraction(c.visible[1:], c.total[1:], c.probe[1:], cos, out=lit, mask=self.mask)
        plan = self.plan
        if kind == "sun":
            if self.lit_bins is not None:  # the time march's copy, 1 byte per face and bin
                part = scratch[: self.lit_bins.shape[1]]
                np.multiply(lit[: len(part)], LIT_SCALE, out=part)
                np.rint(part, out=part)
                self.lit_bins[k] = part
            members = plan.bins.members(k)
            if self._single[k]:  # rendered at the step's own direction
                self._add_step(plan.rendered[members[0]], lit, cos)
                return
            # the bin's lit fractions, each step's own cosine (none where n.s <= 0): summed per bin in
            # two matrix products, step by step only for grazing faces (BeamSums.add_bin)
            i = plan.rendered[members]
            steps = plan.steps
            self.beam.add_bin(lit, cos, self.normals, direction, plan.sun_directions[i], steps.sunshine_hours[i],
                              steps.beam_wh[i], {key: w[i] for key, w in self.geometry.beam_weights.items()},
                              scratch, None if steps.hot_hours is None else steps.hot_hours[i])
        else:
            self.normals.dot(plan.sky_moments[k], scratch)
            self.sky.add(lit, cos, scratch)

    def _add_step(self, i: int, lit: np.ndarray, cos: np.ndarray) -> None:
        """Add sun step ``i`` (an index into the sun path) with its per-face lit fraction and n.s."""
        steps = self.plan.steps
        self.beam.add(lit, cos, float(steps.sunshine_hours[i]), float(steps.beam_wh[i]),
                      {key: float(w[i]) for key, w in self.geometry.beam_weights.items()}, self.scratch, self.work,
                      0.0 if steps.hot_hours is None else float(steps.hot_hours[i]))

    def result(self) -> GeometryResult:
        return GeometryResult(self.beam, self.sky.svf() if self.sky is not None else None, self.lit_bins)


class FrameSums:
    """Sun hours and direct sums of one geometry, one sun direction at a time, without a plan (the
    benchmarks' frames: any direction): the per-step arithmetic of a run (:meth:`BeamSums.add`).

    Parameters
    ----------
    scene : Scene
        Only ``scene.terrain.normals`` is read.
    trees : TriangleMesh
        The geometry's tree faces (after the DSM's); only ``normals`` and ``n_faces`` are read.
    work : dict, optional
        :func:`work_arrays` at least as long as the geometry, shared between geometries.

    Attributes
    ----------
    beam : BeamSums
        ``sun_hours`` [h] and ``direct[BEAM]`` [Wh m-2] per face.
    """

    def __init__(self, scene, trees, work: dict | None = None):
        _take_arrays(self, scene, trees, work)
        self.beam = BeamSums.zeros(len(self.normals), (BEAM,))
        self._weights = {BEAM: 1.0}

    def add(self, counts, sun_dir: np.ndarray, dni: float, hours: float) -> None:
        """Add one sun direction's counts (:class:`~uhi_sim.render.sunview.FrameCounts`): ``dni``
        [W m-2] for ``hours`` [h]."""
        self.normals.dot(sun_dir, self.cos)
        lit_fraction(counts.visible[1:], counts.total[1:], counts.probe[1:], self.cos, out=self.lit, mask=self.mask)
        self.beam.add(self.lit, self.cos, hours, dni * hours, self._weights, self.scratch, self.work)


def _passes(plan, geometries) -> list[tuple[str, np.ndarray, list]]:
    """(kind, directions, the geometries that render them) for the sun steps, then the sky directions."""
    out = []
    sun = [g for g in geometries if g.sun]
    if sun:
        out.append(("sun", plan.sun_views, sun))
    sky = [g for g in geometries if g.sky]
    if sky:
        out.append(("sky", plan.sky_directions, sky))
    return out


def _count(counts: PassCounts, kind: str, n: int) -> None:
    if kind == "sun":
        counts.sun_renders += n
    else:
        counts.sky_renders += n


def run_geometry(gl: SunViewEngine, scene, plan, geometry, progress=None, counts: PassCounts | None = None,
                 timings: list | None = None) -> GeometryResult:
    """Render one geometry, already loaded into ``gl``, for every sun step and sky direction it needs,
    each view fitted to the plan's box (``plan.bounds``).

    ``timings`` (optional) collects the wall time [s] of each render including its accumulation.
    """
    box = plan.bounds
    counts = counts if counts is not None else PassCounts()
    sums = _Sums(scene, plan, geometry, trees_counted=gl.count_trees)
    times = gl.times
    for kind, directions, _ in _passes(plan, [geometry]):
        for k, direction in enumerate(directions):
            t0 = time.perf_counter()
            c = gl.render(direction, box)
            t1 = time.perf_counter()
            sums.add(kind, k, c, direction)
            t2 = time.perf_counter()
            times.accumulate += t2 - t1
            if gl.n_dynamic:
                counts.tree_renders += 1
            if timings is not None:
                timings.append(t2 - t0)
            if progress is not None:
                progress.update(1)
        _count(counts, kind, len(directions))
    return sums.result()


def _hand_over(plan, results: dict, pending: list, on_ready) -> None:
    """Call ``on_ready`` for every configuration (in order) whose geometries are all done."""
    while pending and all(k in results for k in pending[0].keys):
        r = pending.pop(0)
        on_ready(r.name, plan.assemble(r.name, results), results[r.whole])
        needed = {k for p in pending for k in p.keys}
        for k in [k for k in results if k not in needed]:
            del results[k]


def execute(plan, gl: SunViewEngine, scene, on_ready: Callable[[str, dict], None], progress=None,
            order: str = "configuration-major", share_static: bool = False) -> PassCounts:
    """Run every pass of ``plan`` through ``gl``, each view fitted to the plan's box (``plan.bounds``).

    Parameters
    ----------
    on_ready : callable(name, variables, result)
        Called once per configuration, in the plan's order, as soon as its geometries are done, with
        its per-face variables (``plan.assemble``) and its whole geometry's :class:`GeometryResult`
        (what the thermal march reads).
    order : {"configuration-major", "time-major"}
        ``render.order``: each geometry loaded once and all its directions rendered (the paper's
        Algorithm 2), or every geometry per direction (Algorithm 1; results handed over at the end).
    share_static : bool
        ``render.share_static`` (time-major): every geometry stays resident in its own buffers and the
        DSM is drawn once per direction (:meth:`~uhi_sim.render.engine.SunViewEngine.render_shared`).

    Returns
    -------
    PassCounts
    """
    if order == "time-major":
        return _execute_time_major(plan, gl, scene, on_ready, progress, share_static)
    counts = PassCounts()
    results: dict[str, GeometryResult] = {}
    pending = list(plan.recipes.values())
    for g in plan.geometries.values():
        gl.load(g.trees)
        if g.trees.n_faces:
            counts.uploads += 1
        if progress is not None:
            progress.set_description(g.label)
        results[g.key] = run_geometry(gl, scene, plan, g, progress, counts)
        _hand_over(plan, results, pending, on_ready)
    return counts


def _execute_time_major(plan, gl: SunViewEngine, scene, on_ready, progress, share_static: bool) -> PassCounts:
    """Every geometry per direction (the paper's Algorithm 1); see :func:`execute`."""
    counts = PassCounts()
    results = run_time_major(plan, gl, scene, list(plan.geometries.values()), progress, share_static, counts)
    _hand_over(plan, results, list(plan.recipes.values()), on_ready)
    return counts


def run_time_major(plan, gl: SunViewEngine, scene, geometries: list, progress=None, share_static: bool = False,
                   counts: PassCounts | None = None) -> dict[str, GeometryResult]:
    """Render ``geometries`` (:class:`~uhi_sim.plan.Geometry`) per direction: all of them at each
    of the plan's sun steps and sky directions, before the next direction (the paper's Algorithm 1).

    Without ``share_static`` each geometry is loaded into ``gl`` before each of its renders (the
    paper's experiment). With it, every geometry stays resident in its own buffers and the DSM is
    drawn once per direction (:meth:`~uhi_sim.render.engine.SunViewEngine.render_shared`);
    ``counts.resident_bytes`` gets their GL buffer bytes.

    Returns
    -------
    dict of geometry key -> GeometryResult
    """
    counts = counts if counts is not None else PassCounts()
    # shared by every geometry: one frame is summed at a time
    work = work_arrays(scene.terrain.n_faces + max((g.trees.n_faces for g in geometries), default=0))
    sums = {g.key: _Sums(scene, plan, g, work, gl.count_trees) for g in geometries}
    box = plan.bounds
    t = gl.times
    with gl.resident([g.trees for g in geometries] if share_static else []) as buffers:
        resident = {g.key: tb for g, tb in zip(geometries, buffers)}
        if share_static:
            counts.uploads += sum(int(g.trees.n_faces > 0) for g in geometries)
            counts.resident_bytes = sum(tb.nbytes for tb in buffers)
        for kind, directions, users in _passes(plan, geometries):
            for k, direction in enumerate(directions):
                def add(i, c, kind=kind, k=k, direction=direction):
                    """Sum geometry ``users[i]``'s counts ``c`` as soon as they are read."""
                    t0 = time.perf_counter()
                    sums[users[i].key].add(kind, k, c, direction)
                    t.accumulate += time.perf_counter() - t0

                if share_static:
                    gl.render_shared([resident[g.key] for g in users], direction, box, on_frame=add)
                else:
                    for i, g in enumerate(users):
                        gl.load(g.trees)
                        counts.uploads += int(g.trees.n_faces > 0)
                        add(i, gl.render(direction, box))
                counts.tree_renders += sum(1 for g in users if g.trees.n_faces)
                if progress is not None:
                    progress.update(len(users))
            _count(counts, kind, len(directions) * len(users))
    return {key: s.result() for key, s in sums.items()}
