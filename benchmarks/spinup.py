"""``python -m benchmarks.spinup``: how many spin-up days the thermal demo's surfaces need.

The thermal demo (``configs/demo_heat.yaml``: the demo block, its land cover, the synthetic design
month, 2026-06-15 to -18 at 1 h), baseline configuration only, is marched with
``thermal.spinup_days`` = 0, 1, 2, 3, 5, 7, 10 (quick: 0, 1, 2, 3, 5). One prepared scene and one
set of renders (the sun views and the sky view factors) serve every length; each length gets its
own forcing (:func:`uhi_sim.prepare.thermal_inputs`, i.e. :func:`uhi_sim.heat.setup_heat` with that
``spinup_days``) and its own march (:func:`uhi_sim.heat.march_geometry`) over the one geometry's view
factors (:func:`uhi_sim.heat.heat_geometry`), the pipeline's own two steps.

Per length: the largest change of any balance face's period-mean and period-max surface temperature
[K] against the next longer length and against every longer one. The chosen default is the smallest
length ``n`` such that no longer length measured changes any face by more than
:data:`TOLERANCE` (the issue's criterion).

Writes ``spinup.csv`` and the result file ``spinup.json`` under ``--out``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import click
import numpy as np
import pandas as pd

from benchmarks._common import REPO, out_option, quick_option, record
from uhi_sim.config import duration_text, load_config
from uhi_sim.heat import heat_geometry, march_geometry, period_transmissivity, with_configuration
from uhi_sim.met import read_met
from uhi_sim.passes import execute
from uhi_sim.plan import make_plan, subdata_capacity
from uhi_sim.prepare import prepare, thermal_inputs
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.render.store import strategy_class
from uhi_sim.scene.mesh import TOP

LENGTHS = (0, 1, 2, 3, 5, 7, 10, 14, 21, 30, 45, 60)
QUICK = (0, 1, 2, 3, 5, 7, 10)
#: [K] the issue's criterion: a longer spin-up changes no face by more than this
TOLERANCE = 0.1
DEMO = REPO / "configs" / "demo_heat.yaml"
VARIABLES = ("surface_temperature_mean", "surface_temperature_max")


def with_spinup(cfg, days: int):
    """``cfg`` with ``thermal.spinup_days`` = ``days``."""
    return cfg.model_copy(update={"thermal": cfg.thermal.model_copy(update={"spinup_days": days})})


def march_lengths(cfg, lengths) -> tuple[dict[int, dict[str, np.ndarray]], dict]:
    """{length: {variable: (n_faces,) float64}} of the first configuration of ``cfg``, one render set for all."""
    scene = prepare(with_spinup(cfg, max(lengths)))
    records = read_met(cfg.irradiance.file)
    plan = make_plan(scene)
    step_bin = np.full(len(scene.sun), -1, np.int64)
    step_bin[plan.rendered] = plan.bins.index
    conf = cfg.configurations[0]
    tau = period_transmissivity(scene.sun.times, len(scene.sun), cfg.transmissivity_for(conf))
    out: dict[int, dict[str, np.ndarray]] = {}
    info = {"march_s": {}, "exchange_s": {}, "max_residual": {}}
    rcfg = cfg.render
    capacity = subdata_capacity(cfg, scene, list(plan.recipes)) if strategy_class(rcfg.strategy).needs_capacity else None
    settings = RenderSettings.from_render(rcfg, all_faces=False, walls=True)

    with SunViewEngine(scene.terrain, scene.origin, settings, rcfg.strategy, capacity) as gl:
        def on_ready(name: str, faces: dict, result) -> None:
            geo = None
            for n in lengths:
                setup = thermal_inputs(with_spinup(cfg, n), scene.dsm, scene.terrain, scene.site, scene.sun, records,
                                       [])
                forcing = with_configuration(setup, step_bin, tau)
                if geo is None:  # the view factors: one geometry, every length
                    geo = heat_geometry(gl, setup, scene.dsm, scene.terrain, forcing, scene.canopy_columns(conf),
                                        cfg.sky.directions, cfg.longwave.sky_distribution == "anisotropic")
                t0 = time.perf_counter()
                res = march_geometry(setup, geo, forcing, scene.terrain, result)
                out[n] = {v: res.variables[v] for v in VARIABLES}
                info["march_s"][n], info["exchange_s"][n] = time.perf_counter() - t0, geo.seconds
                info["max_residual"][n] = res.max_residual
                info.setdefault("faces", setup.faces)
                info.setdefault("kind", np.where(scene.terrain.kind[setup.faces] == TOP, "top", "wall"))
                info.setdefault("material", np.array([setup.materials[i].name for i in setup.material_index]))
        t0 = time.perf_counter()
        execute(plan, gl, scene, on_ready)
        info["wall_s"] = time.perf_counter() - t0
        info["renderer"] = gl.describe()
    info["n_renders"] = plan.n_renders
    return out, info


def changes(out: dict[int, dict[str, np.ndarray]], info: dict) -> tuple[list[dict], int | None]:
    """Rows per length (the largest |change| against the next longer length and against any longer one, and
    where it is) and the smallest length that meets :data:`TOLERANCE` against every longer one."""
    lengths = sorted(out)
    rows, chosen = [], None
    for i, n in enumerate(lengths):
        row = {"spinup_days": n, "march_s": info["march_s"][n], "max_residual": info["max_residual"][n]}
        worst_any = 0.0
        for v in VARIABLES:
            short = v.replace("surface_temperature_", "")
            if i + 1 < len(lengths):
                d = out[lengths[i + 1]][v] - out[n][v]
                j = int(np.nanargmax(np.abs(d)))
                row[f"{short}_vs_next_K"] = float(d[j])
                row[f"{short}_vs_next_face"] = f"{info['kind'][j]} {info['material'][j]}"
            longer = [float(np.nanmax(np.abs(out[k][v] - out[n][v]))) for k in lengths[i + 1:]]
            row[f"{short}_vs_longer_K"] = max(longer) if longer else 0.0
            worst_any = max(worst_any, row[f"{short}_vs_longer_K"])
        if chosen is None and worst_any <= TOLERANCE and i + 1 < len(lengths):
            chosen = n
        rows.append(row)
    return rows, chosen


@click.command("spinup")
@out_option("spinup")
@quick_option("0, 1, 2, 3, 5, 7 and 10 spin-up days")
@click.option("--lengths", default=None, help="comma-separated spin-up days (quick 0,1,2,3,5,7,10; default "
              f"{','.join(map(str, LENGTHS))})")
def command(out: Path, quick: bool, lengths: str | None) -> None:
    """The largest change of any face's period-mean and -max surface temperature per spin-up length (demo)."""
    counts = sorted({int(v) for v in (lengths or ",".join(map(str, QUICK if quick else LENGTHS))).split(",")})
    cfg = load_config(DEMO)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = cfg.model_copy(update={"configurations": cfg.configurations[:1],
                                     "output": cfg.output.model_copy(update={"dir": Path(tmp), "points": None,
                                                                             "daily": False, "maps": False})})
        values, info = march_lengths(cfg, counts)
    rows, chosen = changes(values, info)
    out.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "spinup.csv", index=False, float_format="%.5g")
    p = cfg.period
    params = {"config": "configs/demo_heat.yaml", "configuration": cfg.configurations[0].name, "lengths": counts,
              "period": f"{p.start:%Y-%m-%d %H:%M} .. {p.end:%Y-%m-%d %H:%M} UTC at {duration_text(p.step)}", "tolerance_K": TOLERANCE,
              "faces": int(len(info["faces"]))}
    record(out, "spinup", params, {"rows": rows, "chosen": chosen, "wall_s": info["wall_s"],
                                   "n_renders": info["n_renders"]}, gl_renderer=info["renderer"])
    click.echo(f"spin-up days vs the largest change of any face's period surface temperature [K] "
               f"({len(info['faces']):,} faces, {cfg.configurations[0].name})")
    click.echo(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    click.echo(f"smallest length within {TOLERANCE:g} K of every longer one: "
               + (f"{chosen} day(s)" if chosen is not None else "none of those measured"))
    click.echo(f"wrote {out}/spinup.csv, spinup.json")


if __name__ == "__main__":
    command()
