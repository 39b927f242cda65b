"""The compute stage: render a plan's configurations in one GL context and write each one's NetCDF
as soon as it is done. ``uhi-sim run`` calls it in its own process; :mod:`uhi_sim.workers` calls it
in each worker process for its shard of the configurations.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from uhi_sim.effects import PERSON_VARIABLES
from uhi_sim.heat import configuration_heat, period_transmissivity
from uhi_sim.output import result_dataset, write_atomic
from uhi_sim.passes import PassCounts, execute
from uhi_sim.plan import Plan, subdata_capacity
from uhi_sim.prepare import Scene
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.render.store import strategy_class


@dataclass
class Computed:
    """What rendering some configurations did: in this process (:func:`compute`) or summed over worker
    processes (:func:`uhi_sim.workers.compute_distributed`)."""

    renderer: str = ""
    renders: int = 0
    tiles: int = 0
    passes: PassCounts | None = None
    #: [s] time per phase (summed over the workers' processes when there are several)
    phases: dict[str, float] = field(default_factory=dict)
    #: strategy, order, share_static, orphans, reallocations, reloads, bytes_uploaded
    buffers: dict = field(default_factory=dict)
    workers: int = 0  # worker processes that rendered (0: this process)
    names: list[str] = field(default_factory=list)  # the configurations written
    #: what the render, probe, count and copy times are (:attr:`~uhi_sim.render.sunview.PhaseTimes.measured`)
    measured: str = ""
    #: configuration -> the thermal march's timings [s], view-factor bytes and largest balance residual
    heat: dict = field(default_factory=dict)


def compute(scene: Scene, plan: Plan, progress=None, profile: bool = False, sink=None, lattice=None,
            ctx=None) -> Computed:
    """Render the configurations of ``plan`` and write each one's NetCDF (atomically) as soon as it
    is done.

    The caller holds the results folder's lock (:func:`uhi_sim.runfolder.run_lock`). One GL context,
    made and released here (:class:`~uhi_sim.render.engine.SunViewEngine`).

    Parameters
    ----------
    scene : Scene
    plan : Plan
        The :func:`~uhi_sim.plan.make_plan` of the configurations to compute.
    progress : tqdm-like, optional
        ``update(n)`` / ``set_description(text)``: counts renders.
    profile : bool
        Time each render pass on its own (the device waited for after each pass,
        :class:`~uhi_sim.render.sunview.PhaseTimes`); off, nothing waits but the readback.
    sink : callable, optional
        ``sink(name, dataset)`` receives each configuration's result instead of it being written to
        ``<output.dir>/<name>.nc`` (a spatial tile's part, :mod:`uhi_sim.tiles`).
    lattice : ((3,), (3,)) float64, optional
        [m] the whole city's box whose views' pixels a spatial tile renders on
        (:class:`~uhi_sim.render.engine.RenderSettings`); None: views fitted to the plan's box.
    ctx : moderngl.Context, optional
        Borrow this GL context (a worker's, kept across tiles); default: one made and released here.
    """
    config = scene.config
    todo = [c for c in config.configurations if c.name in plan.recipes]
    confs = {c.name: c for c in todo}
    out = Computed(names=[c.name for c in todo])

    step_bin = None
    if scene.heat is not None:
        step_bin = np.full(len(scene.sun), -1, np.int64)
        step_bin[plan.rendered] = plan.bins.index

    def write(name: str, faces: dict, result=None) -> None:
        heat = None
        if scene.heat is not None:
            conf = confs[name]
            heat = configuration_heat(gl, scene.heat, scene.dsm, scene.terrain, scene.trees[name], result, step_bin,
                                      period_transmissivity(scene.sun.times, len(scene.sun), config.transmissivity_for(conf)),
                                      scene.canopy_columns(conf), config.sky.directions, daily=config.output.daily,
                                      anisotropic_sky=config.longwave.sky_distribution == "anisotropic",
                                      bin_directions=plan.bins.directions)
            faces = {k: faces[k] if k in faces else heat.faces[k] for k in scene.effects.variables
                     if k not in PERSON_VARIABLES}  # the person's are per ground cell (heat.cells)
            out.heat[name] = {"exchange_s": heat.exchange_s, "march_s": heat.march_s,
                              "operator_bytes": heat.operator_bytes, "max_residual": heat.max_residual,
                              "person_bytes": heat.person_bytes, "person_s": heat.person_s,
                              "utci_invalid": heat.utci_invalid}
        ds = result_dataset(scene, confs[name], faces, scene.trees[name], plan.bins, heat, plan.hot_window_hours)
        if sink is not None:
            sink(name, ds)
        else:
            write_atomic(ds, config.output_dir / f"{name}.nc")

    rcfg = config.render
    capacity = (subdata_capacity(config, scene, list(plan.recipes))
                if strategy_class(rcfg.strategy).needs_capacity else None)
    settings = RenderSettings.from_render(rcfg, all_faces=config.output.faces, walls=scene.heat is not None)
    if lattice is not None:
        settings = dataclasses.replace(settings, lattice=lattice)
    with SunViewEngine(scene.terrain, scene.origin, settings, rcfg.strategy, capacity, ctx=ctx,
                       profile=profile) as gl:
        out.renderer = gl.describe()
        try:
            out.passes = execute(plan, gl, scene, write, progress, order=rcfg.order, share_static=rcfg.share_static)
        finally:
            st = gl.stats
            out.buffers = {"strategy": rcfg.strategy, "order": rcfg.order, "share_static": rcfg.share_static,
                           "orphans": st.orphans, "reallocations": st.reallocations,
                           "reloads": st.reloads, "bytes_uploaded": st.bytes_uploaded}
        t = gl.times
        out.renders, out.tiles, out.phases, out.measured = t.frames, t.tiles, t.phases(), t.measured
        if not rcfg.share_static:
            out.phases.pop("copy")  # only the shared static scene copies buffers
        if out.heat:  # the thermal effects: view factors (rays) and the time march, per configuration
            out.phases["view factors"] = sum(h["exchange_s"] for h in out.heat.values())
            out.phases["march"] = sum(h["march_s"] for h in out.heat.values())
    return out
