"""``python -m benchmarks.tiles``: a whole city in spatial tiles (``render.tile``) on 2 Dask workers, at
several city sizes, to measure how memory and time grow with the city.

Each size is :mod:`benchmarks.throughput`'s synthetic city (1 m cells, blocks of 6-30 m on a 60 m
street grid, 5-15 m of terrain relief) of ``--sizes`` metres a side, ``--density`` trees per km2 (the
issue's 40,000 trees on 16 km2: 2,500) in each of ``--configs`` configurations (instanced Quaternius
trees, different placements), over ``--days`` days hourly from 21 June, tiles of ``--tile`` cells
with the auto halo capped at ``--max-halo`` m. The city is written by a separate process, then the
run is made by a fresh process per size (``uhi_sim.run.run`` with ``Workers(n=--workers)``), so the
coordinator's peak resident memory is the run's own.

Per size it reports: the peak resident memory (``ru_maxrss``) of the coordinator and of every worker
process, the time per task (one tile x one configuration) and per render, the halo overhead (cells
rendered over cells written), the wall time. Writes ``tiles.json`` under ``--out``.
"""

from __future__ import annotations

import json
import multiprocessing
import resource
import subprocess
import sys
import time
from pathlib import Path

import click

from benchmarks._common import REPO, out_option, record, reports_errors

FULL = dict(sizes="1000,2000", density=2500, configs=2, days=2, tile=500, max_halo=100.0, workers=2)


def _write_city(work: Path, cells: int, trees: int, configs: int, days: int, tile: int, max_halo: float) -> Path:
    import pandas as pd
    import yaml

    from benchmarks.throughput import write_city_project

    start = "2026-06-21T00:00:00Z"
    end = (pd.Timestamp(start) + pd.Timedelta(days=days)).strftime("%Y-%m-%dT%H:%M:%SZ")
    render = {"pixel_size": 0.5, "refine": 1, "max_tile": 4096,
              "tile": {"size": tile, "halo": "auto", "max_halo": max_halo}}
    path = write_city_project(work, cells, trees, configs, {"start": start, "end": end, "step": "1h"}, render, "tiles")
    cfg = yaml.safe_load(path.read_text())
    cfg["output"]["maps"] = False
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def one_size(config: Path, workers: int) -> dict:
    """Run one tiled city (in this process as coordinator) and return its measurements."""
    from uhi_sim.config import load_config
    from uhi_sim.run import run
    from uhi_sim.workers import Workers

    t0 = time.perf_counter()
    s = run(load_config(config), progress=False, echo=lambda *a: None, warn=lambda *a: None,
            workers=Workers(n=workers))
    wall = time.perf_counter() - t0
    tasks = s.tile_tasks
    per_pid: dict[int, float] = {}
    for d in tasks:
        per_pid[d.pid] = max(per_pid.get(d.pid, 0.0), d.peak_rss_mib)
    renders = sum(d.computed.renders for d in tasks if d.computed is not None)
    render_s = sum(sum(v for k, v in d.computed.phases.items() if k in ("upload", "setup", "render", "probe", "count",
                                                                        "readback", "accumulate"))
                   for d in tasks if d.computed is not None)
    return {"wall_s": wall, "tasks": len(tasks), "renders": renders,
            "task_s_mean": sum(d.wall_s for d in tasks) / max(1, len(tasks)),
            "task_s_max": max((d.wall_s for d in tasks), default=0.0),
            "render_s_per_render": render_s / max(1, renders),
            "rendered_cells": sum(d.rendered_cells for d in tasks), "written_cells": sum(d.written_cells for d in tasks),
            "halo_overhead": sum(d.rendered_cells for d in tasks) / max(1, sum(d.written_cells for d in tasks)),
            "coordinator_peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "worker_peak_rss_mib": sorted(per_pid.values()), "renderer": s.renderer,
            "phases": s.phases}


@click.command("tiles")
@click.option("--sizes", default=FULL["sizes"], show_default=True, help="City sides [m], comma-separated.")
@click.option("--density", type=int, default=FULL["density"], show_default=True, help="Trees per km2 and configuration.")
@click.option("--configs", type=int, default=FULL["configs"], show_default=True)
@click.option("--days", type=int, default=FULL["days"], show_default=True)
@click.option("--tile", type=int, default=FULL["tile"], show_default=True, help="Tile side [cells].")
@click.option("--max-halo", type=float, default=FULL["max_halo"], show_default=True, help="[m]")
@click.option("--workers", type=int, default=FULL["workers"], show_default=True)
@click.option("--quick", is_flag=True, help="The small preset: a 500 m city, 1 day, tiles of 250.")
@click.option("--one", type=click.Path(path_type=Path), default=None, hidden=True)
@out_option("tiles")
@reports_errors
def main(sizes, density, configs, days, tile, max_halo, workers, quick, one, out):
    if one is not None:  # the child: one size's run, its numbers as JSON on stdout
        print(json.dumps(one_size(one, workers)))
        return
    if quick:
        sizes, days, tile = "500", 1, 250
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for size in [int(s) for s in sizes.split(",")]:
        trees = int(round(density * (size / 1000.0) ** 2))
        work = out / f"city{size}"
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(1) as pool:  # the synthetic city is made in a process of its own
            config = pool.apply(_write_city, (work, size, trees, configs, days, tile, max_halo))
        click.echo(f"benchmarks.tiles: {size} x {size} m, {trees} trees x {configs} configurations, {days} days "
                   f"hourly, tiles of {tile}, max_halo {max_halo:g} m, {workers} workers ...")
        r = subprocess.run([sys.executable, "-m", "benchmarks.tiles", "--one", str(config), "--workers", str(workers)],
                           cwd=REPO, capture_output=True, text=True, check=True)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        res.update(size_m=size, cells=size * size, trees=trees)
        rows.append(res)
        click.echo(f"  wall {res['wall_s']:.0f} s; {res['tasks']} tasks, {res['task_s_mean']:.1f} s each (max "
                   f"{res['task_s_max']:.1f}), {res['render_s_per_render']:.3f} s per render; halo overhead "
                   f"{res['halo_overhead']:.2f}; peak RSS coordinator {res['coordinator_peak_rss_mib']:.0f} MiB, "
                   f"workers {', '.join(f'{m:.0f}' for m in res['worker_peak_rss_mib'])} MiB")
    params = dict(sizes=sizes, density=density, configs=configs, days=days, tile=tile, max_halo=max_halo,
                  workers=workers)
    record(out, "tiles", params, {"sizes": rows}, gl_renderer=rows[0]["renderer"] if rows else None)


if __name__ == "__main__":
    main()
