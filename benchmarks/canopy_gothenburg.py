"""``python -m benchmarks.canopy_gothenburg``: the Kronenhuset courtyards (Gothenburg) with and without their trees.

Uses SOLWEIG's own validation data (``../shared/real-data/gothenburg-kronenhuset/``, GPL, not shipped;
the command skips when it is absent): the 1 m DSM, the canopy raster CDSM (vegetation height above
ground, float64, nodata -3.4e38), the DEM (to tell ground from roofs) and SOLWEIG's prepared met file
of 2005-10-07 (hourly Kdn, Kdiff, Kdir in UTC+1), turned into an EPW file for the ``weather``
irradiance model.

Two configurations, ``bare`` (no trees) and ``trees`` (the CDSM, trunk zone 25 %), with every effect
(direct, transmission, sky, global) over two days: the measurement day with its measured weather and
a clear-sky midsummer day. The table gives the shade the trees add over the ground (cells where the
DSM is within 0.5 m of the DEM) and at the courtyard station (row 51, col 117), and the station's
hourly modelled irradiance beside the measured Kdown.

Writes ``summary.csv``, ``station_hourly.csv``, ``shade.png``, the runs' NetCDF files and the result
file ``canopy_gothenburg.json`` under ``--out``.
"""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np

from benchmarks._common import GOTHENBURG as DEFAULT_DATA
from benchmarks._common import out_option, quick_option, record
from uhi_sim.scene.treeset import TreeSet

STATION = (51, 117)  # row, col of the courtyard station (poi.geojson)
TZ = 1.0  # the met file and the measurements are in UTC+1
FILES = ("DSM_KRbig.tif", "CDSM_KRbig.tif", "DEM_KRbig.tif", "MetFile_Prepared.txt", "measurements_kr.csv")


def met_to_epw(met: Path, out: Path, latitude: float, longitude: float) -> Path:
    """SOLWEIG's prepared met file -> EPW (DNI = Kdir, DHI = Kdiff).

    The met file's hour ``it`` (UTC+1) is taken as the start of its hour, so it becomes the EPW record
    ending at ``it + 1``: SOLWEIG's Kdn of 2005-10-07 is symmetric about 12:00 UTC+1 (solar noon at
    11:58) only that way.
    """
    import pandas as pd

    from uhi_sim.weather import write_epw

    df = pd.read_csv(met, sep=r"\s+")
    recs = []
    for _, r in df.iterrows():
        day = pd.Timestamp(int(r["%iy"]), 1, 1) + pd.Timedelta(days=int(r["id"]) - 1)
        recs.append((day.year, day.month, day.day, int(r["it"]) + 1, max(float(r["Kdir"]), 0.0),
                     max(float(r["Kdiff"]), 0.0)))
    return write_epw(out, recs, latitude, longitude, TZ, name="Goteborg-Kronenhuset")


def _config(data: Path, out: Path, label: str, start: str, end: str, epw: Path | None, pixel: float,
            directions: int) -> dict:
    cfg = {
        "name": label, "dsm": str(data / "DSM_KRbig.tif"),
        "period": {"start": start, "end": end, "step": "1h", "timezone": "Etc/GMT-1"},
        "configurations": [{"name": "bare"},
                           {"name": "trees", "cdsm": {"path": str(data / "CDSM_KRbig.tif"), "trunk_fraction": 0.25}}],
        "effects": ["direct", "transmission", "sky", "global"],
        "sky": {"directions": directions},
        "render": {"pixel_size": pixel},
        "output": {"dir": str(out / label), "maps": False},
    }
    if epw is not None:
        cfg["irradiance"] = {"model": "weather", "file": str(epw)}
    return cfg


def _day_stats(folder: Path, ground: np.ndarray) -> tuple[dict, np.ndarray]:
    """Shade the trees add: ground means [Wh m-2, h, 1] and at the station; the beam they remove per cell."""
    import xarray as xr

    with xr.open_dataset(folder / "bare.nc") as b, xr.open_dataset(folder / "trees.nc") as t:
        v = {k: (b[k].values.astype(np.float64), t[k].values.astype(np.float64))
             for k in ("sun_hours", "direct_irradiation", "transmitted_irradiation", "sky_view_factor",
                       "diffuse_irradiation", "global_irradiation")}
    d_bare, d_trees = v["direct_irradiation"]
    shaded = ground & (d_trees < 0.9 * d_bare)  # ground cells losing > 10 % of their beam to the trees
    out = {"ground_cells": int(ground.sum()), "cells_losing_10pct_beam": int(shaded.sum())}
    for k, (a, c) in v.items():
        out[f"ground_{k}_bare"] = float(np.nanmean(a[ground]))
        out[f"ground_{k}_trees"] = float(np.nanmean(c[ground]))
        out[f"station_{k}_bare"] = float(a[STATION])
        out[f"station_{k}_trees"] = float(c[STATION])
    out["shaded_cells_direct_bare"] = float(np.nanmean(d_bare[shaded])) if shaded.any() else float("nan")
    out["shaded_cells_direct_trees"] = float(np.nanmean(d_trees[shaded])) if shaded.any() else float("nan")
    return out, d_bare - d_trees


def _station_hourly(cfg, data: Path, svf_bare: float, svf_trees: float) -> list[dict]:
    """Per hour at the station: modelled direct (bare/trees), diffuse and global (trees), measured Kdown.

    One sun render per step and geometry, each step's direct kept apart (a one-hot step weighting);
    the station's sky view factors come from the day's run.
    """
    import pandas as pd

    from uhi_sim.effects.transmission import transmissivity_series
    from uhi_sim.passes import run_geometry
    from uhi_sim.prepare import prepare
    from uhi_sim.plan import TERRAIN, Geometry, make_plan
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.scene.mesh import TOP, empty_mesh

    scene = prepare(cfg)
    plan = make_plan(scene)
    n = len(scene.sun)
    hot = {f"s{i}": (np.arange(n) == i).astype(np.float64) for i in plan.steps.indices}  # one sum per step
    geoms = [Geometry(TERRAIN, "bare", TreeSet(empty_mesh()), sun=True, beam_weights=hot),
             Geometry("trees", "trees", scene.trees["trees"], sun=True, beam_weights=hot)]
    res = {}
    with SunViewEngine(scene.terrain, scene.origin, RenderSettings.from_render(cfg.render)) as gl:
        renderer_name = gl.describe()
        for g in geoms:
            gl.load(g.trees)
            res[g.key] = run_geometry(gl, scene, plan, g)
    t = scene.terrain
    faces = np.flatnonzero((t.kind == TOP) & (t.cell == STATION[0] * scene.dsm.shape[1] + STATION[1]))
    w = t.area[faces] / t.area[faces].sum()

    def at(arr):
        return float(w @ arr[faces])

    s = cfg.transmissivity_for(cfg.configurations[1])
    tau = transmissivity_series(scene.sun.times, n, s.leaf_on, s.leaf_off, s.first_leaf_day, s.last_leaf_day, s.evergreen)
    measured = pd.read_csv(data / "measurements_kr.csv").set_index("hour")["Kdown"]
    rows = []
    for i in range(n):
        start = scene.sun.times[i] - cfg.period.step / 2 + pd.Timedelta(hours=TZ)
        key = f"s{i}"
        bare = at(res[TERRAIN].beam.direct[key]) / scene.sun.hours[i] if key in hot else 0.0
        trees = at(res["trees"].beam.direct[key]) / scene.sun.hours[i] if key in hot else 0.0
        direct = trees + tau[i] * max(bare - trees, 0.0)
        diffuse = (svf_trees + tau[i] * max(svf_bare - svf_trees, 0.0)) * scene.sun.dhi[i]
        hour = start.hour
        rows.append({"hour_utc1_start": hour, "sun_elevation_deg": float(scene.sun.elevation[i]),
                     "dni_W_m2": float(scene.sun.dni[i]), "dhi_W_m2": float(scene.sun.dhi[i]),
                     "direct_bare_W_m2": bare, "direct_trees_W_m2": direct, "diffuse_trees_W_m2": diffuse,
                     "global_trees_W_m2": direct + diffuse,
                     "measured_kdown_hour_start_W_m2": float(measured.get(hour, np.nan)),
                     "measured_kdown_hour_end_W_m2": float(measured.get(hour + 1, np.nan))})
    return rows, renderer_name


@click.command("canopy-gothenburg")
@click.option("--data", type=click.Path(path_type=Path), default=DEFAULT_DATA, show_default=True,
              help="The gothenburg-kronenhuset folder of ../shared/real-data.")
@out_option("canopy_gothenburg")
@quick_option("1 m pixels, 32 sky directions")
@click.option("--pixel-size", type=float, default=None, help="[m] render.pixel_size (quick 1, default 0.5).")
@click.option("--directions", type=int, default=None, help="sky.directions (quick 32, default 145).")
def command(data: Path, out: Path, quick: bool, pixel_size: float | None, directions: int | None) -> None:
    """Gothenburg courtyards with and without their CDSM trees: the shade the trees add."""
    pixel_size = pixel_size or (1.0 if quick else 0.5)
    directions = directions or (32 if quick else 145)
    import pandas as pd
    import rasterio

    from uhi_sim.config import parse_config
    from uhi_sim.errors import UhiSimError
    from uhi_sim.run import run

    missing = [f for f in FILES if not (data / f).is_file()]
    if missing:
        click.echo(f"canopy-gothenburg: skipped: {data} lacks {', '.join(missing)} (the GPL data does not ship; "
                   "see ../shared/real-data/README.md)")
        return
    out.mkdir(parents=True, exist_ok=True)
    with rasterio.open(data / "DSM_KRbig.tif") as a, rasterio.open(data / "DEM_KRbig.tif") as b:
        dsm, dem = a.read(1).astype(np.float64), b.read(1).astype(np.float64)
    ground = np.isfinite(dsm) & np.isfinite(dem) & (np.abs(dsm - dem) < 0.5) & (dsm > -1e30)
    epw = met_to_epw(data / "MetFile_Prepared.txt", out / "kronenhuset_2005-10-07.epw", 57.7, 11.97)
    days = {"2005-10-07_measured_weather": ("2005-10-07T00:00:00", "2005-10-08T00:00:00", epw),
            "2005-06-21_clear_sky": ("2005-06-21T00:00:00", "2005-06-22T00:00:00", None)}
    rows, deltas, timings = [], {}, {}
    try:
        for label, (start, end, weather) in days.items():
            cfg = parse_config(_config(data, out, label, start, end, weather, pixel_size, directions), source=label)
            t0 = time.perf_counter()
            summary = run(cfg, progress=False, echo=lambda *a: None)
            timings[label] = {"wall_s": time.perf_counter() - t0, "renders": summary.renders}
            stats, delta = _day_stats(out / label, ground)
            rows.append({"day": label, **stats, **timings[label]})
            deltas[label] = delta
        svf_b, svf_t = rows[0]["station_sky_view_factor_bare"], rows[0]["station_sky_view_factor_trees"]
        station_cfg = parse_config(_config(data, out, "station", *list(days.values())[0][:2], epw, pixel_size,
                                           directions))
        hourly, renderer_name = _station_hourly(station_cfg, data, svf_b, svf_t)
    except UhiSimError as exc:
        raise click.ClickException(str(exc)) from None
    table = pd.DataFrame(rows)
    table.to_csv(out / "summary.csv", index=False, float_format="%.6g")
    record(out, "canopy_gothenburg", {"pixel_size": pixel_size, "directions": directions, "days": list(days),
                                      "station": STATION, "trunk_fraction": 0.25},
           {"days": rows, "station_hourly": hourly}, gl_renderer=renderer_name)
    pd.DataFrame(hourly).to_csv(out / "station_hourly.csv", index=False, float_format="%.4g")
    _plot(deltas, out / "shade.png")

    click.echo(f"Gothenburg Kronenhuset, DSM 223 x 234 at 1 m, CDSM trees (trunk zone 25 %), pixel {pixel_size} m, "
               f"{directions} sky directions; ground = {rows[0]['ground_cells']} cells (|DSM - DEM| < 0.5 m)")
    for r in rows:
        click.echo(f"\n{r['day']} ({r['renders']} renders, {r['wall_s']:.1f} s)")
        click.echo(f"  {'ground mean':<34s}{'bare':>10s}{'trees':>10s}{'change':>10s}")
        for k, unit in (("sun_hours", "h"), ("direct_irradiation", "Wh m-2"), ("transmitted_irradiation", "Wh m-2"),
                        ("diffuse_irradiation", "Wh m-2"), ("global_irradiation", "Wh m-2"), ("sky_view_factor", "1")):
            a, b = r[f"ground_{k}_bare"], r[f"ground_{k}_trees"]
            click.echo(f"  {k + ' [' + unit + ']':<34s}{a:>10.3f}{b:>10.3f}{b - a:>+10.3f}")
        click.echo(f"  ground cells losing > 10 % of their beam to the trees: {r['cells_losing_10pct_beam']} "
                   f"(their direct: {r['shaded_cells_direct_bare']:.0f} -> "
                   f"{r['shaded_cells_direct_trees']:.0f} Wh m-2)")
        st = {k: (r[f"station_{k}_bare"], r[f"station_{k}_trees"])
              for k in ("direct_irradiation", "sky_view_factor", "global_irradiation")}
        click.echo(f"  station (row {STATION[0]}, col {STATION[1]}): direct {st['direct_irradiation'][0]:.0f} -> "
                   f"{st['direct_irradiation'][1]:.0f} Wh m-2, SVF {st['sky_view_factor'][0]:.3f} -> "
                   f"{st['sky_view_factor'][1]:.3f}, global {st['global_irradiation'][0]:.0f} -> "
                   f"{st['global_irradiation'][1]:.0f} Wh m-2")
    click.echo(f"\nstation hourly, 2005-10-07 (UTC+1; SVF bare {svf_b:.3f}, trees {svf_t:.3f}) [W m-2]")
    click.echo(f"  {'hour':>5s}{'sun el':>8s}{'DNI':>7s}{'DHI':>6s}{'dir bare':>10s}{'dir trees':>10s}"
               f"{'global':>8s}{'Kdown meas (h / h+1)':>22s}")
    for h in hourly:
        if h["sun_elevation_deg"] <= 0 and not h["dhi_W_m2"]:
            continue
        click.echo(f"  {h['hour_utc1_start']:>5d}{h['sun_elevation_deg']:>8.1f}{h['dni_W_m2']:>7.0f}"
                   f"{h['dhi_W_m2']:>6.0f}{h['direct_bare_W_m2']:>10.1f}{h['direct_trees_W_m2']:>10.1f}"
                   f"{h['global_trees_W_m2']:>8.1f}"
                   f"{h['measured_kdown_hour_start_W_m2']:>11.1f}{h['measured_kdown_hour_end_W_m2']:>11.1f}")
    click.echo(f"\nwrote {out}/summary.csv, station_hourly.csv, shade.png, canopy_gothenburg.json")


def _plot(deltas: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(deltas), figsize=(5.2 * len(deltas), 4.6), squeeze=False, constrained_layout=True)
    for ax, (label, d) in zip(axes[0], deltas.items()):
        im = ax.imshow(d / 1000.0, cmap="viridis", vmin=0)
        ax.plot(STATION[1], STATION[0], "r+", ms=10)
        ax.set_title(f"{label}: beam the trees remove [kWh m-2]", fontsize=8)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    command()
