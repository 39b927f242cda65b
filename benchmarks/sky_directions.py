"""``python -m benchmarks.sky_directions``: sky view factor error and cost against ``sky.directions``.

Synthetic DSMs with closed-form answers (:mod:`uhi_sim.validation.sky_closed_forms`): street canyons
(W = 10 m, H/W = 0.5, 1, 2; 100 m long, errors taken over its middle 20 m) and square pits
(20 x 20 m, depth/half-width 0.5 and 1). Per case and direction count: the largest error of the
canyon's floor cells against the closed form at their centres, the error of the floor mean (canyons)
or of the four centre cells (pits), and the render time.

Writes ``sky_directions.csv`` and the result file ``sky_directions.json`` under ``--out``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import click
import numpy as np

from benchmarks._common import out_option, quick_option, record

DIRECTIONS = (16, 64, 145, 400, 1000)
QUICK = (16, 64, 145)


def _cases() -> list[tuple[str, np.ndarray, dict]]:
    out = []
    for ratio in (0.5, 1.0, 2.0):
        h = np.zeros((100, 40))
        h[:, :15] = h[:, 25:] = 10.0 * ratio
        out.append((f"canyon H/W={ratio:g}", h, {"kind": "canyon", "H": 10.0 * ratio, "W": 10}))
    for ratio in (0.5, 1.0):
        h = np.full((40, 40), 10.0 * ratio)
        h[10:30, 10:30] = 0.0
        out.append((f"pit D/a={ratio:g}", h, {"kind": "pit", "D": 10.0 * ratio}))
    return out


def _errors(svf: np.ndarray, case: dict) -> tuple[float, float]:
    from uhi_sim.validation.sky_closed_forms import canyon_floor, canyon_floor_mean, pit_floor

    if case["kind"] == "canyon":
        W = case["W"]
        floor = svf[40:60, 15:15 + W].mean(axis=0)
        profile = canyon_floor(np.arange(W) + 0.5, case["H"], W)
        return float(np.abs(floor - profile).max()), float(floor.mean() - canyon_floor_mean(case["H"], W))
    centre = np.mean([pit_floor(x, y, 10.0, case["D"]) for x in (-0.5, 0.5) for y in (-0.5, 0.5)])
    err = float(svf[19:21, 19:21].mean() - centre)
    return abs(err), err


@click.command("sky-directions")
@out_option("sky_directions")
@quick_option("16, 64 and 145 directions")
@click.option("--directions", default=None, help="comma-separated sky.directions values "
              f"(quick 16,64,145; default {','.join(map(str, DIRECTIONS))})")
@click.option("--pixel-size", type=float, default=0.5, show_default=True, help="[m] render.pixel_size")
def command(out: Path, quick: bool, directions: str | None, pixel_size: float) -> None:
    """Sky view factor error against closed forms, and time, per number of sky directions."""
    directions = directions or ",".join(map(str, QUICK if quick else DIRECTIONS))
    import rasterio
    import xarray as xr
    from rasterio.transform import Affine

    from uhi_sim.config import parse_config
    from uhi_sim.run import run

    counts = [int(v) for v in directions.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, h, case in _cases():
            dsm = Path(tmp) / "dsm.tif"
            with rasterio.open(dsm, "w", driver="GTiff", width=h.shape[1], height=h.shape[0], count=1,
                               dtype="float32", transform=Affine(1.0, 0, 0.0, 0, -1.0, float(h.shape[0]))) as ds:
                ds.write(h.astype("float32"), 1)
            for n in counts:
                cfg = parse_config({"name": "sky", "dsm": str(dsm), "site": {"latitude": 0.0, "longitude": 0.0},
                                    "sun": {"positions": [{"azimuth": 180.0, "elevation": 60.0}]},
                                    "configurations": [{"name": "c"}], "effects": ["sky"], "sky": {"directions": n},
                                    "render": {"pixel_size": pixel_size},
                                    "output": {"dir": str(Path(tmp) / "out"), "maps": False}}, source=name)
                t0 = time.perf_counter()
                summary = run(cfg, progress=False, echo=lambda *a: None)
                renderer = summary.renderer
                wall = time.perf_counter() - t0
                with xr.open_dataset(Path(tmp) / "out" / "c.nc") as ds:
                    svf = ds["sky_view_factor"].values.astype(np.float64)
                worst, mean_err = _errors(svf, case)
                rows.append({"case": name, "directions": n, "max_abs_error": worst, "mean_error": mean_err,
                             "render_s": summary.phases.get("render", 0.0), "wall_s": wall})
    out.mkdir(parents=True, exist_ok=True)
    import pandas as pd

    df = pd.DataFrame(rows)
    df.to_csv(out / "sky_directions.csv", index=False, float_format="%.5g")
    record(out, "sky_directions", {"directions": counts, "pixel_size": pixel_size}, {"rows": rows},
           gl_renderer=renderer)
    click.echo(f"sky view factor error vs sky.directions (pixel {pixel_size} m); max |error| over the canyon floor "
               "cells or the pit's centre cells, signed error of the floor mean / centre")
    table = df.pivot(index="case", columns="directions", values="max_abs_error")
    click.echo("max |error| [1]:\n" + table.to_string(float_format=lambda v: f"{v:.4f}"))
    table = df.pivot(index="case", columns="directions", values="mean_error")
    click.echo("mean error [1]:\n" + table.to_string(float_format=lambda v: f"{v:+.4f}"))
    click.echo("render time per case [s]:\n"
               + df.groupby("directions")["render_s"].mean().to_frame().T.to_string(float_format=lambda v: f"{v:.2f}"))
    click.echo(f"wrote {out}/sky_directions.csv, sky_directions.json")


if __name__ == "__main__":
    command()
