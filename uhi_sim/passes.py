"""Run a plan's passes: upload each geometry once, render its sun steps and sky directions, and hand
each configuration's per-face variables over as soon as every geometry it needs is done.

The pipeline calls :func:`execute` with the plan; the plan (:mod:`uhi_sim.plan`) decided everything.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from uhi_sim.effects.direct import BeamSums
from uhi_sim.effects.sky import SkySums
from uhi_sim.exposure import lit_fraction


@dataclass
class GeometryResult:
    """Per-face sums of one geometry (DSM faces first, then its tree faces).

    Attributes
    ----------
    beam : BeamSums or None
        Sun hours and direct sums (None when the geometry renders no sun step).
    svf : (n,) float64 or None
        Sky view factor [1] (None when it renders no sky direction).
    """

    beam: BeamSums | None
    svf: np.ndarray | None


@dataclass
class PassCounts:
    """What :func:`execute` did."""

    sun_renders: int = 0
    sky_renders: int = 0
    tree_renders: int = 0  # renders that drew tree faces
    uploads: int = 0  # tree geometries streamed into the dynamic buffers

    @property
    def renders(self) -> int:
        return self.sun_renders + self.sky_renders


class _FixedView:
    """The store seen through the plan's view box: every geometry is rendered with the same pixels."""

    def __init__(self, store, bounds):
        self._store = store
        self.bounds = bounds

    def __getattr__(self, name):
        return getattr(self._store, name)


def run_geometry(renderer, store, scene, plan, geometry, progress=None, counts: PassCounts | None = None,
                 timings: list | None = None) -> GeometryResult:
    """Render one geometry, already in ``store``, for every sun step and sky direction it needs.

    ``timings`` (optional) collects the wall time [s] of each render including its accumulation.
    """
    trees = geometry.trees
    normals = np.concatenate([scene.terrain.normals, trees.normals]) if trees.n_faces else scene.terrain.normals
    n = len(normals)
    view = _FixedView(store, plan.bounds)
    lit, cos, scratch = np.empty(n), np.empty(n), np.empty(n)
    counts = counts if counts is not None else PassCounts()

    def frames(directions, accumulate) -> None:
        """Render each direction, then ``accumulate(k)`` with ``lit`` and ``cos`` filled in."""
        for k, direction in enumerate(directions):
            t0 = time.perf_counter()
            c = renderer.render(view, direction)
            t1 = time.perf_counter()
            np.matmul(normals, direction, out=cos)
            lit_fraction(c.visible[1:], c.total[1:], c.probe[1:], cos, out=lit)
            accumulate(k)
            t2 = time.perf_counter()
            renderer.times.accumulate += t2 - t1
            if store.n_dynamic:
                counts.tree_renders += 1
            if timings is not None:
                timings.append(t2 - t0)
            if progress is not None:
                progress.update(1)

    beam = svf = None
    if geometry.sun:
        beam = BeamSums.zeros(n, geometry.beam_weights)
        steps = plan.steps
        idx = steps.indices

        def add_step(k: int) -> None:
            i = idx[k]
            beam.add(lit, cos, float(steps.sunshine_hours[i]), float(steps.beam_wh[i]),
                     {key: float(w[i]) for key, w in geometry.beam_weights.items()}, scratch)

        frames(plan.sun_directions[idx], add_step)
        counts.sun_renders += len(idx)
    if geometry.sky:
        sums = SkySums.zeros(normals)

        def add_direction(k: int) -> None:
            np.matmul(normals, plan.sky_moments[k], out=scratch)
            sums.add(lit, cos, scratch)

        frames(plan.sky_directions, add_direction)
        counts.sky_renders += len(plan.sky_directions)
        svf = sums.svf()
    return GeometryResult(beam, svf)


def execute(plan, renderer, store, scene, on_ready: Callable[[str, dict], None], progress=None) -> PassCounts:
    """Run every pass of ``plan`` in order.

    Parameters
    ----------
    on_ready : callable(name, variables)
        Called once per configuration, in the plan's order, as soon as its geometries are done, with
        its per-face variables (``plan.assemble``).

    Returns
    -------
    PassCounts
    """
    counts = PassCounts()
    results: dict[str, GeometryResult] = {}
    pending = list(plan.recipes.values())
    for g in plan.geometries.values():
        t0 = time.perf_counter()
        store.load_configuration(g.trees)
        renderer.times.upload += time.perf_counter() - t0
        if g.trees.n_faces:
            counts.uploads += 1
        if progress is not None:
            progress.set_description(g.label)
        results[g.key] = run_geometry(renderer, store, scene, plan, g, progress, counts)
        while pending and all(k in results for k in pending[0].keys):
            r = pending.pop(0)
            on_ready(r.name, plan.assemble(r.name, results))
            needed = {k for p in pending for k in p.keys}
            for k in [k for k in results if k not in needed]:
                del results[k]
    return counts
