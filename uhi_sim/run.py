"""The run: a whole run as the composition of the stages, and what it did.

``run(config)``: :func:`~uhi_sim.prepare.prepare` (read and check the inputs), :func:`~uhi_sim.plan.plan_views`
and :func:`~uhi_sim.plan.make_plan` (the renders), a GL check, the results folder's lock
(:mod:`uhi_sim.runfolder`), which results to keep (:mod:`uhi_sim.provenance`), then
:func:`~uhi_sim.compute.compute` (or :mod:`uhi_sim.workers` over several processes), the ranking
and maps, then the run record and ``report.html`` (:mod:`uhi_sim.report`). Nothing is written before
every check passed; each configuration's NetCDF is written as soon as it is done, so a crash loses
only the configurations in progress.
"""

from __future__ import annotations

import contextlib
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from uhi_sim.checks import result_names
from uhi_sim.compute import compute
from uhi_sim.config import RunConfig
from uhi_sim.errors import UhiSimWarning
from uhi_sim.maps import plot_heat, plot_ranking, plot_run
from uhi_sim.passes import PassCounts
from uhi_sim.plan import make_plan, plan_views, run_warnings
from uhi_sim.prepare import Scene, prepare
from uhi_sim.provenance import plan_resume
from uhi_sim.ranking import area_tables, format_rankings, metrics, raise_foreign, rank_table, write_rankings
from uhi_sim.render.context import check_gl
from uhi_sim.report import write_run_report
from uhi_sim.runfolder import (
    claim,
    foreign_files,
    record,
    remove_run_products,
    remove_temporaries,
    remove_tile_parts,
    run_lock,
)
from uhi_sim.tiles import City, assemble, compute_tile, part_done, prepare_city
from uhi_sim.workers import Workers, compute_distributed, compute_tiles_distributed, merge, shards


@dataclass
class RunSummary:
    """What a run did: counts, time per phase [s], warnings."""

    configurations: int = 0
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    resumed: list[str] = field(default_factory=list)
    sun_positions: int = 0
    sun_up: int = 0
    renders: int = 0
    tiles: int = 0
    passes: PassCounts | None = None  # of the run
    phases: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    renderer: str = ""
    output_dir: Path | None = None
    buffers: dict = field(default_factory=dict)
    #: (render.sun_bin [deg], steps rendered, sun directions rendered, max deviation [deg]) when binned
    sun_bins: tuple | None = None
    workers: int = 0  # worker processes that rendered (0: this process)
    #: what the render, probe, count and copy times are (``--profile`` waits for each pass)
    measured: str = ""
    #: the thermal effects per configuration: exchange_s, march_s, operator_bytes, max_residual
    heat: dict = field(default_factory=dict)
    #: a tiled run's tasks (:class:`uhi_sim.tiles.TileDone`: time, cells, peak memory per task)
    tile_tasks: list = field(default_factory=list)

    def lines(self) -> list[str]:
        """The summary a run ends with. Warnings were shown once each as they arose; here only their count."""
        out = [f"configurations: {self.configurations} (computed {len(self.computed)}, "
               f"identical geometry reused {len(self.reused)}, kept from an earlier run {len(self.resumed)})",
               f"sun positions: {self.sun_positions} ({self.sun_up} with the sun up), renders: {self.renders} "
               f"({self.tiles} tiles)"]
        if self.passes is not None and self.passes.sky_renders:
            out[-1] += f"; {self.passes.sun_renders} sun + {self.passes.sky_renders} sky"
        if self.sun_bins is not None:
            size, steps, bins, dev = self.sun_bins
            out.append(f"sun bins: {steps} sun steps rendered as {bins} directions (render.sun_bin {size:g} deg, "
                       f"each step at most {dev:.2f} deg from its own)")
        if self.tile_tasks:
            t = self.tile_tasks
            rendered, written = sum(d.rendered_cells for d in t), sum(d.written_cells for d in t)
            out.append(f"tiles: {len(t)} task(s), {sum(d.wall_s for d in t) / len(t):.2f} s each on average, "
                       f"{rendered / max(written, 1):.2f} rendered cells per written cell (halo overhead), "
                       f"peak memory {max(d.peak_rss_mib for d in t):,.0f} MiB per process")
        if self.workers:
            out.append(f"workers: {self.workers} processes rendered the configurations (their render phases "
                       "below are summed over them)")
        if self.phases:
            out.append("time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in self.phases.items())
                       + f"; wall {self.wall_s:.1f}")
        if self.renderer:
            out.append(f"renderer: {self.renderer}" + (f" ({self.measured})" if self.measured else ""))
        if self.heat:
            h = self.heat.values()
            out.append(f"thermal: view factors {max(x['operator_bytes'] for x in h) / 2**20:.1f} MiB per geometry; "
                       f"largest balance residual {max(x['max_residual'] for x in h):.1e} W m-2")
            if any(x.get("person_bytes") for x in h):
                out.append(f"tmrt: the persons' view factors and sun {max(x['person_bytes'] for x in h) / 2**20:.1f} MiB "
                           f"per geometry, their rays {sum(x.get('person_s', 0.0) for x in h):.1f} s of the view factors'")
            bad = sum(x.get("utci_invalid", 0) for x in h)
            if bad:
                out.append(f"utci: {bad:,} cell and point steps outside UTCI's validity (Ta -50..50 degC, Tmrt - Ta "
                           "-30..70 K, wind up to 17 m s-1, vapour pressure up to 5 kPa) are NaN")
        b = self.buffers
        if b and (b["strategy"], b["order"], b["share_static"]) != ("orphan", "configuration-major", False):
            out.append(f"buffers: strategy {b['strategy']}, order {b['order']}"
                       + (" (static scene shared)" if b["share_static"] else "")
                       + f"; {b['bytes_uploaded'] / 2**20:.1f} MiB uploaded, {b['orphans']} orphanings, "
                       f"{b['reallocations']} re-allocations, {b['reloads']} full reloads")
        out.append(f"warnings: {len(self.warnings)}" + (" (shown above as 'uhi-sim: warning:')" if self.warnings else ""))
        if self.output_dir is not None:
            out.append(f"results: {self.output_dir}")
        return out


def _warn_default(message: str) -> None:
    warnings.warn(message, UhiSimWarning, stacklevel=3)


def run(config: RunConfig, resume: bool = False, progress: bool = True, scene: Scene | None = None,
        echo=print, warn=None, workers: Workers | None = None, profile: bool = False) -> RunSummary:
    """Run a whole configuration file: every configuration, every sun position; write results.

    Nothing is written before every check passed: :func:`~uhi_sim.prepare.prepare` and
    :func:`~uhi_sim.plan.plan_views`, then a GL context is tried, then the results folder is created
    and locked (:func:`~uhi_sim.runfolder.run_lock`).

    Parameters
    ----------
    config : RunConfig
    resume : bool
        Keep finished configurations whose recorded input hash matches; recompute the rest.
    progress : bool
        Show a progress bar (configurations x sun positions, with ETA) on stderr.
    scene : Scene, optional
        From :func:`~uhi_sim.prepare.prepare` (the caller has shown its warnings); default: prepared
        here, its warnings passed to ``warn`` once GL works and the folder is locked.
    echo : callable
        Receives the lines a user reads (resume decisions, the ranking).
    warn : callable, optional
        Receives each warning once, when it arises; default :class:`UhiSimWarning` via :mod:`warnings`.
    workers : Workers, optional
        Render in worker processes (a local Dask cluster, or the workers of a running Dask
        scheduler), the configurations split between them; default: in this process.
    profile : bool
        Time each render pass on its own: the device is waited for after every pass (slower; for
        finding where the time goes). Off, nothing waits for the device but the readback.
    """
    t_start = time.perf_counter()
    warn = warn or _warn_default
    if config.render.tile is not None:
        return run_tiled(config, resume, progress, echo, warn, workers)
    own_scene = scene is None
    scene = scene or prepare(config)
    views = plan_views(scene)
    notes = run_warnings(scene, views)
    shown = set(scene.warnings) if not own_scene else set()
    pending = [w for w in notes if w not in shown]
    summary = RunSummary(configurations=len(config.configurations), sun_positions=len(scene.sun),
                         sun_up=int(scene.sun.up.sum()), warnings=list(notes))
    out_dir = config.output_dir
    summary.output_dir = out_dir

    def note(message: str) -> None:
        summary.warnings.append(message)
        warn(message)

    first = plan_resume(config, scene.hashes, resume).todo
    any_todo = bool(first)
    software = False
    if any_todo and (workers is None or workers.local):
        # before anything is created: no GL, no folder (a remote cluster's workers check their own)
        software = "llvmpipe" in check_gl(config.render.max_tile, strategy=config.render.strategy)
    # the workers too: a cluster that cannot start, or a scheduler out of reach, leaves nothing behind
    pool = contextlib.nullcontext()
    if workers is not None and any_todo:
        needed = len(shards(make_plan(scene, first, views), workers.n)) if workers.local else None
        pool = workers.connect(needed=needed)
    t_pool = time.perf_counter()
    with pool as client, run_lock(out_dir):
        pool_s = time.perf_counter() - t_pool  # starting (or reaching) the workers
        for w in pending:  # shown once the run is sure to go ahead (a refused run prints its error alone)
            warn(w)
        if software and workers is not None and workers.n > 1:
            note(f"--workers {workers.n} on llvmpipe, a CPU renderer that already uses every core: expect no "
                 "speed-up (on 2 cores `python -m benchmarks.workers` measured 2 workers slower than one process); "
                 "worker processes pay off with a GPU each (--gl-devices), or on several machines (--scheduler)")
        foreign = foreign_files(out_dir, result_names(config))  # again, under the lock
        if foreign:
            raise_foreign(out_dir, foreign[0])
        stale = remove_temporaries(out_dir)
        if stale:
            echo(f"removed {len(stale)} unfinished temporary file(s) of an interrupted run")
        rp = plan_resume(config, scene.hashes, resume)  # again, under the lock
        todo = rp.todo
        summary.resumed = rp.kept
        for name in rp.changed:
            note(f"configuration {name!r}: {name}.nc was made from other inputs (config, DSM, OBJ or uhi-sim "
                 "version changed); recomputing it")
        for name in rp.unreadable:
            note(f"configuration {name!r}: {name}.nc is damaged ({rp.why[name]}); recomputing it")
        if resume:
            echo(f"resuming: keeping {len(rp.kept)} finished configuration(s)"
                 + (f" ({', '.join(rp.kept)})" if rp.kept else "") + f", computing {len(todo)}"
                 + (f" ({', '.join(c.name for c in todo)})" if todo else ""))
        elif rp.overwritten:
            echo(f"overwriting {len(rp.overwritten)} earlier result(s) in {out_dir} "
                 "(--resume keeps finished ones)")
        if todo:  # the ranking and maps describe a complete run: none until this one is complete
            remove_run_products(out_dir)
        # the names this run may write, before it writes them: a killed run's temporaries are its own
        claim(out_dir, [f"{c.name}.nc" for c in todo] + result_names(config)[len(config.configurations):])
        plan = make_plan(scene, todo, views)
        summary.computed += [r.name for r in plan.recipes.values() if r.new]
        summary.reused += [r.name for r in plan.recipes.values() if not r.new]

        if config.render.sun_bin and plan.n_sun_renders:
            summary.sun_bins = (config.render.sun_bin, len(plan.rendered), len(plan.bins), plan.bins.max_deviation)

        if todo:
            if client is None:
                bar = tqdm(total=plan.n_renders, unit="render", disable=not progress, dynamic_ncols=True,
                           desc="uhi-sim", mininterval=0.1 if sys.stderr.isatty() else 5.0)
                try:
                    done = compute(scene, plan, bar, profile=profile)
                finally:
                    bar.close()
            else:
                done = compute_distributed(scene, plan, client, workers, progress=progress, echo=echo, warn=note,
                                           profile=profile)
            summary.renderer = done.renderer
            summary.renders, summary.tiles, summary.passes = done.renders, done.tiles, done.passes
            summary.phases, summary.buffers, summary.workers = done.phases, done.buffers, done.workers
            summary.measured = done.measured
            summary.heat = done.heat
            if done.buffers["reallocations"]:
                note(f"render.strategy {config.render.strategy}: {done.buffers['reallocations']} configuration(s) "
                     "were larger than the reserved capacity and re-allocated the buffers (check render.capacity)")
        t0 = time.perf_counter()
        table, by_area = rank_and_draw(out_dir, config, scene.areas, scene.effects.variables)
        start = {"workers start": pool_s} if client is not None else {}
        summary.phases = {"prepare": scene.prepare_s, **start, **summary.phases,
                          "ranking+maps": time.perf_counter() - t0}
        summary.wall_s = time.perf_counter() - t_start + (0.0 if own_scene else scene.prepare_s)
        write_run_report(out_dir, config, summary, {a: df.attrs.get("cells") for a, df in by_area.items()})
        record(out_dir, result_names(config))
    summary.wall_s = time.perf_counter() - t_start + (0.0 if own_scene else scene.prepare_s)
    echo(format_rankings(table, by_area))
    return summary


#: a tiled run's task whose worker dies is run again this many times (a part is written atomically)
TILE_RETRIES = 3


def run_tiled(config: RunConfig, resume: bool = False, progress: bool = True, echo=print, warn=None,
              workers: Workers | None = None, city: City | None = None) -> RunSummary:
    """A run in spatial tiles (config key ``render.tile``, :mod:`uhi_sim.tiles`): the city prepared
    without reading the DSM whole, tiles x configurations rendered here or on the workers (each
    writes its parts), each configuration's result assembled on the full grid once all its parts are
    there, then the ranking and maps. ``resume``: also the parts already written for the same inputs
    are kept. Arguments as :func:`run`; ``city``: from :func:`~uhi_sim.tiles.prepare_city`."""
    t_start = time.perf_counter()
    warn = warn or _warn_default
    city = city or prepare_city(config)
    summary = RunSummary(configurations=len(config.configurations), sun_positions=len(city.sun),
                         sun_up=int(city.sun.up.sum()), warnings=list(city.warnings))
    out_dir = config.output_dir
    summary.output_dir = out_dir
    any_todo = bool(plan_resume(config, city.hashes, resume).todo)
    if any_todo and (workers is None or workers.local):
        check_gl(config.render.max_tile, strategy=config.render.strategy)
    pool = contextlib.nullcontext()
    if workers is not None and any_todo:
        pool = workers.connect(needed=len(city.tiles) * len(config.configurations), retries=TILE_RETRIES)
    t_pool = time.perf_counter()
    with pool as client, run_lock(out_dir):
        pool_s = time.perf_counter() - t_pool
        for w in city.warnings:
            warn(w)
        foreign = foreign_files(out_dir, result_names(config))
        if foreign:
            raise_foreign(out_dir, foreign[0])
        remove_temporaries(out_dir)
        rp = plan_resume(config, city.hashes, resume)
        todo = [c.name for c in rp.todo]
        summary.resumed = rp.kept
        if todo:
            remove_run_products(out_dir)
        claim(out_dir, [f"{n}.nc" for n in todo] + result_names(config)[len(config.configurations):])
        if resume:
            remove_tile_parts(out_dir, todo, temporaries_only=True)
        else:
            remove_tile_parts(out_dir)  # parts of an earlier run are not this one's
        tasks, kept = [], 0
        for tile in city.tiles:
            names = [n for n in todo if not (resume and part_done(city, n, tile))]
            kept += len(todo) - len(names)
            if not names:
                continue
            tasks += [(tile, names)] if client is None else [(tile, [n]) for n in names]
        if resume and todo:
            echo(f"resuming: keeping {len(rp.kept)} finished configuration(s) and {kept} finished tile part(s); "
                 f"{len(tasks)} tile task(s) to compute")
        t0 = time.perf_counter()
        if client is None:
            bar = tqdm(total=len(tasks), unit="tile", disable=not progress, dynamic_ncols=True, desc="uhi-sim tiles",
                       mininterval=0.1 if sys.stderr.isatty() else 5.0)
            done = []
            try:
                for tile, names in tasks:
                    done.append(compute_tile(city, tile, names))
                    bar.update(1)
            finally:
                bar.close()
        else:
            done = compute_tiles_distributed(city, tasks, client, workers, progress=progress, echo=echo)
        render_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for name in todo:
            assemble(city, name)
            record(out_dir, [f"{name}.nc"])
        remove_tile_parts(out_dir, todo)
        assemble_s = time.perf_counter() - t0
        parts = [d.computed for d in done if d.computed is not None]
        if parts:
            m = merge(parts)
            summary.renderer, summary.renders, summary.tiles, summary.passes = m.renderer, m.renders, m.tiles, m.passes
            summary.buffers, summary.measured = m.buffers, m.measured
            summary.workers = len({d.pid for d in done}) if client is not None else 0
        summary.computed = todo
        summary.tile_tasks = done
        t0 = time.perf_counter()
        table, by_area = rank_and_draw(out_dir, config, city.areas, city.effects.variables)
        start = {"workers start": pool_s} if client is not None else {}
        summary.phases = {"prepare": city.prepare_s, **start, "tiles": render_s, "assemble": assemble_s,
                          "ranking+maps": time.perf_counter() - t0}
        summary.wall_s = time.perf_counter() - t_start
        write_run_report(out_dir, config, summary, {a: df.attrs.get("cells") for a, df in by_area.items()})
        record(out_dir, result_names(config))
    summary.wall_s = time.perf_counter() - t_start
    echo(format_rankings(table, by_area))
    return summary


def rank_and_draw(out_dir: Path, config: RunConfig, areas: dict[str, np.ndarray], variables) -> tuple:
    """The ranking (CSV) and, with ``output.maps``, the maps of a complete run, recorded in the
    manifest with every result: (table, {area: table})."""
    table, by_area = rank_folder_for(out_dir, config, areas)
    write_rankings(out_dir, table, by_area, prune=True)
    names = [c.name for c in config.configurations]
    tz = config.period.timezone if config.period is not None else None
    if config.output.maps and {"sun_hours", "direct_irradiation"} <= set(variables):
        plot_run(out_dir, names=names, areas=areas, timezone=tz)
        plot_ranking(out_dir, table, by_area)
    if config.output.maps and {"surface_temperature_mean", "surface_temperature_max"} <= set(variables):
        plot_heat(out_dir, names=names, areas=areas, timezone=tz)
    record(out_dir, result_names(config))
    return table, by_area


def rank_folder_for(out_dir: Path, config: RunConfig, areas: dict[str, np.ndarray] | None = None):
    """Rank exactly this run's configurations (other .nc files in the folder are left out) by
    ``ranking.metric``, over every valid cell, the ground (with a ``dem``) and each area of interest:
    (table, {region: table})."""
    m = config.ranking.metric
    rows = [metrics(out_dir / f"{c.name}.nc", areas=areas, metric=m) for c in config.configurations]
    return rank_table(rows, m), area_tables(rows, m)
