"""``python -m benchmarks.heat_speed``: Tmrt and UTCI at 1.1 m over every ground cell, per time step,
beside SOLWEIG on the same DSM.

The scene: the north-west ``--cells`` x ``--cells`` crop of the bench city of
:mod:`benchmarks.throughput` (1 m, flat-roofed blocks, 10,000 Quaternius trees per km2, land cover
roofs / asphalt / grass as :func:`benchmarks.thermal.bench_city`). SOLWEIG (the PyPI package
``solweig``, the ``bench`` extra, GPL-3.0, never a dependency of uhi-sim) gets the same DSM, the
terrain as its DEM, the trees as its canopy rasters (CDSM: the crowns' tops, TDSM: their bottoms,
both the columns uhi-sim's own thermal model uses) and the land cover. One clear June day at
51.5 N, hourly, the same weather for both.

Costs, side by side in one process:

* **one-off** (per geometry): SOLWEIG's ``SurfaceData.prepare`` (walls, sky view factors, shadow
  matrices) against uhi-sim's view factors of the balance faces and the people's operators;
* **per step**: SOLWEIG's ``calculate`` over the day divided by its steps (Tmrt and UTCI for every
  cell) against uhi-sim's sun-view render of a step plus the thermal march's step with Tmrt and UTCI.

Writes ``heat_speed.csv`` and the result file ``heat_speed.json`` under ``--out``
(``outputs/bench/heat_speed``).
"""

from __future__ import annotations

import datetime as dt
import logging
import tempfile
import time
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace

import click
import numpy as np
import pandas as pd
import rasterio
from rasterio.transform import from_origin

from benchmarks._common import out_option, quick_option, record, reports_errors
from benchmarks.thermal import (
    LATITUDE,
    LONGITUDE,
    MAX_TILE,
    PIXEL_SIZE,
    SKY_DIRECTIONS,
    balance_surfaces,
    bench_city,
    day_forcing,
    day_suns,
    march_exchange,
    render_steps,
)
from benchmarks.throughput import urban_ground
from uhi_sim import heat
from uhi_sim.config import Transmissivity
from uhi_sim.render.context import describe
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.thermal import exchange, person, raytrace
from uhi_sim.thermal.march import march

#: the projected CRS the rasters are written in (the bench city's coordinates are British National Grid)
CRS = "EPSG:27700"
PRESETS = {"quick": {"cells": (150,)}, "full": {"cells": (150, 300)}}
#: [m] the people's height (output.height's default)
HEIGHT = 1.1
#: sun positions of the day rendered for the render step's median (benchmarks.thermal's choice)
SUNS = 4


def solweig_version() -> str | None:
    """The installed ``solweig`` version, or None when it is not installed."""
    try:
        return metadata.version("solweig")
    except metadata.PackageNotFoundError:
        return None


def _write(path: Path, array: np.ndarray, dsm) -> str:
    """``array`` (rows, cols) as a float32 GeoTIFF on the DSM's grid; returns the path."""
    rows, cols = array.shape
    with rasterio.open(path, "w", driver="GTiff", height=rows, width=cols, count=1, dtype="float32", crs=CRS,
                       transform=from_origin(dsm.x0, dsm.y0, dsm.cell_size, dsm.cell_size)) as dst:
        dst.write(array.astype(np.float32), 1)
    return str(path)


def solweig_inputs(cells: int, folder: Path) -> dict:
    """The bench city crop as SOLWEIG's rasters (absolute heights [m]): DSM, DEM, CDSM, TDSM, land cover."""
    dsm, terrain, trees, _origin, landcover = bench_city(cells)
    ground = urban_ground(1000)[:cells, :cells]
    columns = heat.canopy_columns(dsm, trees, None, 0.0, Transmissivity().trunk_materials)
    bottom, top = columns if columns is not None else (np.zeros_like(ground), np.zeros_like(ground))
    crowned = top > bottom
    cdsm = np.where(crowned, top, 0.0)
    tdsm = np.where(crowned, bottom, 0.0)
    folder.mkdir(parents=True, exist_ok=True)
    return {"dsm": _write(folder / "dsm.tif", dsm.heights, dsm), "dem": _write(folder / "dem.tif", ground, dsm),
            "cdsm": _write(folder / "cdsm.tif", cdsm, dsm), "tdsm": _write(folder / "tdsm.tif", tdsm, dsm),
            "land_cover": _write(folder / "landcover.tif", landcover, dsm),
            "crowned_cells": int(crowned.sum()), "trees": int(trees.instances.n)}


def solweig_weather():
    """The day's hourly weather for SOLWEIG (its own sun positions and decomposition from the global
    irradiance), from :func:`benchmarks.thermal.day_forcing`'s clear day."""
    import solweig  # optional dependency (the bench extra): imported only when the benchmark runs

    forcing, _sun = day_forcing(1, np.array([[0.0, 0.0, 1.0]]))
    out = []
    for t in range(len(forcing)):
        when = pd.Timestamp(forcing.start[t]).to_pydatetime().replace(tzinfo=dt.timezone.utc)
        out.append(solweig.Weather(datetime=when + dt.timedelta(hours=1), ta=float(forcing.ta[t]), rh=60.0,
                                   global_rad=float(forcing.ghi[t]), ws=float(forcing.wind[t])))
    return out


def solweig_costs(cells: int, work: Path) -> dict:
    """SOLWEIG's one-off and per-step costs [s] on the crop (isotropic sky, the default person)."""
    import solweig  # optional dependency (the bench extra): imported only when the benchmark runs

    logging.getLogger("solweig").setLevel(logging.WARNING)
    paths = solweig_inputs(cells, work / "inputs")
    t0 = time.perf_counter()
    surface = solweig.SurfaceData.prepare(dsm=paths["dsm"], dem=paths["dem"], cdsm=paths["cdsm"],
                                          tdsm=paths["tdsm"], land_cover=paths["land_cover"],
                                          working_dir=str(work / "prepare"), cdsm_relative=False,
                                          tdsm_relative=False)
    prepare = time.perf_counter() - t0
    weather = solweig_weather()
    location = solweig.Location(latitude=LATITUDE, longitude=LONGITUDE, altitude=20.0, utc_offset=0)
    t1 = time.perf_counter()
    summary = solweig.calculate(surface=surface, weather=weather, location=location, output_dir=work / "out",
                                outputs=["tmrt"], use_anisotropic_sky=False)
    calc = time.perf_counter() - t1
    tmrt_mean = np.asarray(summary.tmrt_mean, dtype=np.float64)
    return {"cells": cells, "prepare_s": prepare, "calculate_s": calc, "steps": len(weather),
            "step_s": calc / len(weather), "tmrt_mean_C": float(np.nanmean(tmrt_mean)),
            "gpu": bool(solweig.is_gpu_available()), "crowned_cells": paths["crowned_cells"]}


def uhi_costs(cells: int) -> dict:
    """uhi-sim's one-off and per-step costs [s] of Tmrt and UTCI at every ground cell of the crop.

    One-off: the balance faces' view factors and the people's (each person's sphere traced once into
    the six hemispheres' combined operator, the sun seen from each person at each rendered sun).
    Per step: the sun-view render (median over :data:`SUNS` suns; sun-up steps only), the surfaces'
    march, and the people's Tmrt and UTCI (the march with the person grid minus the march without),
    over the day's 24 hourly steps."""
    dsm, terrain, trees, origin, landcover = bench_city(cells)
    faces, surfaces = balance_surfaces(dsm, terrain, landcover)
    hf = raytrace.HeightField.from_dsm(dsm, heat.canopy_columns(dsm, trees, None, 0.0,
                                                                 Transmissivity().trunk_materials))
    persons = heat.Persons.on_ground(dsm, HEIGHT, None, landcover)
    dirs = day_suns(SUNS)
    with SunViewEngine(terrain, origin, RenderSettings(PIXEL_SIZE, MAX_TILE), "instanced") as gl:
        renderer = describe(gl.ctx)
        tracer = gl.ray_tracer(hf)
        render_s, lit = render_steps(gl, terrain, trees, dirs, [])
        t0 = time.perf_counter()
        op = exchange.build_face_operator(tracer, terrain, hf, SKY_DIRECTIONS, faces)
        vf_s = time.perf_counter() - t0
        setup = SimpleNamespace(persons=persons, faces=faces, utci=True)
        t0 = time.perf_counter()
        grid = heat.person_grid(tracer, terrain, hf, setup, SKY_DIRECTIONS, True, dirs)
        person_s = time.perf_counter() - t0
    forcing, sun = day_forcing(1, dirs)
    forcing = replace(forcing, rh=np.full(len(forcing), 60.0))
    args = (forcing, surfaces, terrain.normals[faces], op.sky, lit[:, faces], np.arange(len(faces)),
            march_exchange(op, faces))
    person.utci(20.0, 25.0, 2.0, 50.0)  # pythermalcomfort's numba compile, once per process, not timed
    t0 = time.perf_counter()
    march(*args)
    march_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    march(*args, persons=grid)
    with_s = time.perf_counter() - t0
    steps = len(forcing)
    up = int((sun[:, 2] > 0).sum())
    render_step = float(np.median(render_s))
    per_step = (render_step * up + with_s) / steps
    return {"cells": cells, "persons": int(len(persons.cells)), "balance_faces": int(len(faces)),
            "trees": int(trees.instances.n), "view_factors_s": vf_s, "person_rays_s": person_s,
            "one_off_s": vf_s + person_s, "render_step_s": render_step, "sun_up_steps": up, "steps": steps,
            "march_step_s": march_s / steps, "person_step_s": (with_s - march_s) / steps, "step_s": per_step,
            "person_bytes": int(grid.nbytes), "renderer": renderer}


def run_bench(out_dir: Path, cells: tuple[int, ...], echo=print) -> dict:
    """Both models' costs on each crop; writes the CSV and the result file."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in cells:
        ours = uhi_costs(n)
        renderer = ours.pop("renderer")
        with tempfile.TemporaryDirectory(prefix="heat-speed-") as work:
            theirs = solweig_costs(n, Path(work))
        row = {"cells": n, **{f"uhi_{k}": v for k, v in ours.items() if k != "cells"},
               **{f"solweig_{k}": v for k, v in theirs.items() if k != "cells"}}
        row["step_ratio_uhi_over_solweig"] = row["uhi_step_s"] / row["solweig_step_s"]
        rows.append(row)
        echo(f"{n} x {n} m ({ours['persons']:,} people, {ours['trees']:,} trees): per step uhi-sim "
             f"{row['uhi_step_s']:.3f} s (render {ours['render_step_s']:.3f} s x {ours['sun_up_steps']}/"
             f"{ours['steps']} steps, march {ours['march_step_s']:.3f} s, Tmrt + UTCI {ours['person_step_s']:.3f} s) "
             f"against SOLWEIG {row['solweig_step_s']:.3f} s = {row['step_ratio_uhi_over_solweig']:.2f} x; one-off "
             f"uhi-sim {ours['one_off_s']:.1f} s (view factors {ours['view_factors_s']:.1f} s, people "
             f"{ours['person_rays_s']:.1f} s) against SOLWEIG {theirs['prepare_s']:.1f} s; "
             f"{ours['person_bytes'] / ours['persons']:.0f} B per person")
    pd.DataFrame(rows).to_csv(out_dir / "heat_speed.csv", index=False, float_format="%.4f")
    parameters = {"cells": list(cells), "latitude": LATITUDE, "solweig": solweig_version(), "day": "clear June day",
                  "sky_directions": SKY_DIRECTIONS, "pixel_size": PIXEL_SIZE, "height_m": HEIGHT,
                  "solweig_sky": "isotropic", "solweig_gpu": rows[0]["solweig_gpu"] if rows else None}
    return record(out_dir, "heat_speed", parameters, {"rows": rows}, gl_renderer=renderer,
                  module="benchmarks.heat_speed")["results"]


@click.command("heat_speed")
@quick_option("one 150-cell crop")
@out_option("heat_speed")
@reports_errors
def command(quick: bool, out: Path) -> None:
    """Tmrt and UTCI per ground cell and step: uhi-sim beside SOLWEIG on the bench city."""
    if solweig_version() is None:
        click.echo("benchmarks.heat_speed: skipped: solweig is not installed (pip install 'uhi-sim[bench]')")
        return
    run_bench(out, PRESETS["quick" if quick else "full"]["cells"], echo=click.echo)


if __name__ == "__main__":
    command()
