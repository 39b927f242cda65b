"""``uhi-sim bench kronenhuset``: the thermal model against the Kronenhuset courtyard's measurements.

SOLWEIG's validation site (Lindberg, Holmer & Thorsson 2008): a courtyard in Gothenburg, measured
on 2005-10-07 with six pyranometers and six pyrgeometers at 1.1 m (station in row 51, col 117 of the
1 m DSM). The data are GPL-3.0 and are not shipped: the command reads them from ``--data`` (the
folder ``gothenburg-kronenhuset`` with the DSM, DEM, CDSM, land cover, the UMEP met file, SOLWEIG's
parameters JSON, ``measurements_kr.csv`` and ``poi.geojson``).

The run: the DSM with the courtyard's trees from the CDSM (trunk zone 25 %, SOLWEIG's), the land
cover for the materials and SOLWEIG's parameters for their properties, the met file in UTC+1, the
station from ``poi.geojson`` at 1.1 m, effects ``surface_temperature`` (with everything it needs).

Time convention: a met-file row stamped ``it:imin`` covers the hour before it (local time, UTC+1),
as SOLWEIG reads it; every row of this file is stamped at minute 7, so the run's steps are the
rows' own hours, ``[it-1:07, it:07)`` local. The measurements carry the hour of the met row they go
with: measured hour ``h`` is compared with the model's interval ``[h-1:07, h:07)`` local,
``[h-2:07, h-1:07)`` UTC.

Printed: the hourly table of modelled and measured Kdown, Kup, Ldown and Lup at the station, and
RMSE and bias per component beside SOLWEIG's published values for the same day, for the default run
and for each documented alternative of :data:`VARIANTS` (what each choice changes; none is fitted
to this day). The renders and view factors are computed once for all of them. Written:
``kronenhuset.csv``, ``kronenhuset.png`` (modelled against measured through the day) and the result
file ``kronenhuset.json`` (:func:`~uhi_sim.bench.results.write_result`).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uhi_sim.bench.results import write_result
from uhi_sim.config import parse_config
from uhi_sim.errors import InputFileError
from uhi_sim.heat import heat_geometry, march_geometry, period_transmissivity, with_configuration
from uhi_sim.met import read_met
from uhi_sim.passes import execute
from uhi_sim.plan import make_plan, plan_views
from uhi_sim.prepare import prepare, thermal_inputs
from uhi_sim.render.engine import RenderSettings, SunViewEngine

#: local standard time of the met file and the measurements [h from UTC]
TZ_HOURS = 1
#: the measured components compared, and the model's point variable of each
COMPONENTS = {"Kdown": "point_kdown", "Kup": "point_kup", "Ldown": "point_ldown", "Lup": "point_lup"}
#: SOLWEIG's errors on this day [W m-2] as its current release reports them (RMSE; bias where given):
#: the reference the issue quotes; ``benchmarks/solweig_kronenhuset.py`` reruns SOLWEIG where installed
SOLWEIG_PUBLISHED = {"Kdown": {"rmse": "47-51"}, "Kup": {"rmse": "6.6"},
                     "Ldown": {"rmse": "39-45", "bias": "+39-45"}, "Lup": {"rmse": "13.1", "bias": "+9"}}
#: what the thermal model must reach here (issue #20): Lup RMSE <= 10, |Ldown bias| <= 15 W m-2
GOALS = {"Lup_rmse": 10.0, "Ldown_abs_bias": 15.0}
FILES = ("DSM_KRbig.tif", "DEM_KRbig.tif", "CDSM_KRbig.tif", "landcover.tif", "MetFile_Prepared.txt",
         "parametersforsolweig_KR.json", "measurements_kr.csv", "poi.geojson")


def config_dict(data: Path, out: Path, directions: int = 145, pixel_size: float = 0.5,
                spinup_days: int | None = None) -> dict:
    """The run configuration (a mapping as read from YAML) of the courtyard day."""
    data = Path(data)
    cfg = {
        "name": "kronenhuset",
        "dsm": str(data / "DSM_KRbig.tif"),
        "dem": str(data / "DEM_KRbig.tif"),
        "landcover": str(data / "landcover.tif"),
        # the met file's day: its rows it=0..23, stamped it:07, cover [it-1:07, it:07) UTC+1
        "period": {"start": "2005-10-06T23:07:00", "end": "2005-10-07T23:07:00", "step": "1h",
                   "timezone": "Etc/GMT-1"},
        "irradiance": {"model": "weather", "file": str(data / "MetFile_Prepared.txt"), "timezone": TZ_HOURS},
        "thermal": {"parameters": str(data / "parametersforsolweig_KR.json")},
        "configurations": [{"name": "courtyard", "cdsm": {"path": str(data / "CDSM_KRbig.tif"),
                                                          "trunk_fraction": 0.25}}],
        "effects": ["surface_temperature"],
        "sky": {"directions": directions},
        "render": {"pixel_size": pixel_size},
        "output": {"dir": str(out / "run"), "maps": False, "points": str(data / "poi.geojson")},
    }
    if spinup_days is not None:
        cfg["thermal"]["spinup_days"] = spinup_days
    return cfg


def measured(data: Path) -> pd.DataFrame:
    """The station's hourly measurements, indexed by the UTC start of the interval they go with."""
    m = pd.read_csv(Path(data) / "measurements_kr.csv")
    start = pd.Timestamp("2005-10-07T00:07:00Z") + pd.to_timedelta(m["hour"] - 1 - TZ_HOURS, unit="h")
    return m.set_index(pd.DatetimeIndex(start, name="start"))


def errors(model: pd.DataFrame, meas: pd.DataFrame) -> dict[str, dict[str, float]]:
    """RMSE and bias (model - measured) [W m-2] per component over the measured hours."""
    both = model.join(meas, how="inner", lsuffix="_model")
    out = {}
    for k in COMPONENTS:
        d = both[f"{k}_model"] - both[k]
        out[k] = {"rmse": float(np.sqrt(np.mean(d**2))), "bias": float(d.mean()), "n": int(d.count())}
    return out


def check_data(data: Path) -> None:
    missing = [f for f in FILES if not (Path(data) / f).is_file()]
    if missing:
        raise InputFileError(f"{data}: the Kronenhuset data are incomplete (missing {', '.join(missing)}); give the "
                             "folder gothenburg-kronenhuset with --data")


#: what each documented choice changes (config overlays on the default run; none is fitted to this day)
VARIANTS = {
    "default": {},
    "longwave.sky_distribution: isotropic": {"longwave": {"sky_distribution": "isotropic"}},
    "longwave.cloud: crawford_duchon": {"longwave": {"cloud": "crawford_duchon"}},
    "longwave.sky_model: brutsaert": {"longwave": {"sky_model": "brutsaert"}},
    "longwave.sky_model: idso": {"longwave": {"sky_model": "idso"}},
    "walls 0.5 m thick": {"thermal": {"materials": {99: {"depth": 0.5}}}},
}


def _merged(base: dict, overlay: dict) -> dict:
    out = dict(base)
    for k, v in overlay.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) else v
    return out


def simulate_variants(data: Path, out: Path, directions: int = 145, variants: dict = VARIANTS, echo=print) -> dict:
    """({variant: point series (DataFrame indexed by interval start, UTC)}, the GL renderer) of the courtyard day.

    The renders and the view factors are computed once (the run's own stages: prepare, plan, passes,
    :func:`uhi_sim.heat.heat_geometry`); each variant re-reads its thermal inputs
    (:func:`uhi_sim.prepare.thermal_inputs`) and marches (:func:`uhi_sim.heat.march_geometry`).
    """
    base = config_dict(data, out, directions=directions)
    cfg = parse_config(base, base_dir=out, source="kronenhuset")
    scene = prepare(cfg)
    plan = make_plan(scene, None, plan_views(scene))
    conf = cfg.configurations[0]
    got = {}
    records = read_met(cfg.irradiance.file, cfg.irradiance.timezone)
    with SunViewEngine(scene.terrain, scene.origin, RenderSettings.from_render(cfg.render, all_faces=False, walls=True)) as gl:
        execute(plan, gl, scene, lambda name, variables, result: got.setdefault("result", result))
        step_bin = np.full(len(scene.sun), -1, np.int64)
        step_bin[plan.rendered] = plan.bins.index
        tau = period_transmissivity(scene.sun.times, len(scene.sun), cfg.transmissivity_for(conf))
        forcing = with_configuration(scene.heat, step_bin, tau)
        geo = heat_geometry(gl, scene.heat, scene.dsm, scene.terrain, forcing, scene.canopy_columns(conf), directions)
        renderer = gl.describe()
    echo(f"renders and view factors done ({geo.seconds:.0f} s for the view factors, "
         f"{geo.operator_bytes / 2**20:.0f} MiB)")
    series = {}
    for name, overlay in variants.items():
        vcfg = parse_config(_merged(base, overlay), base_dir=out, source="kronenhuset")
        setup = thermal_inputs(vcfg, scene.dsm, scene.terrain, scene.site, scene.sun, records, [])
        f = with_configuration(setup, step_bin, tau)
        g = geo
        if vcfg.longwave.sky_distribution == "isotropic":
            g = replace(geo, exchange=replace(geo.exchange, sky_deficit=None),
                        sensors=replace(geo.sensors, up=replace(geo.sensors.up, sky_deficit=None),
                                        down=replace(geo.sensors.down, sky_deficit=None)))
        res = march_geometry(setup, g, f, scene.terrain, got["result"])
        p = res.points
        start = pd.DatetimeIndex(f.start[f.recorded]).tz_localize("UTC")
        series[name] = pd.DataFrame({"Kdown": p.kdown[:, 0], "Kup": p.kup[:, 0], "Ldown": p.ldown[:, 0],
                                     "Lup": p.lup[:, 0], "Tsurf": p.surface_temperature[:, 0],
                                     "sunlit": p.sunlit[:, 0]}, index=pd.DatetimeIndex(start, name="start"))
    return series, renderer


def run_bench(data: Path, out: Path, echo=print, command: str = "uhi-sim bench kronenhuset",
              directions: int = 145) -> dict:
    """The courtyard day, its documented variants, and the station's fluxes against the measurements
    (see the module docstring)."""
    data, out = Path(data).resolve(), Path(out).resolve()
    check_data(data)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    series, renderer = simulate_variants(data, out, directions, echo=echo)
    wall = time.perf_counter() - t0
    meas = measured(data)
    err = {name: errors(m, meas) for name, m in series.items()}
    model = series["default"]
    table = model.join(meas[list(COMPONENTS)], how="inner", lsuffix="_model")
    table.index = (table.index + pd.Timedelta(hours=TZ_HOURS + 1)).hour  # the measured hour label (local)
    table.index.name = "hour"
    table.to_csv(out / "kronenhuset.csv", float_format="%.1f")
    echo("Kronenhuset courtyard, 2005-10-07: the station at 1.1 m, modelled against measured [W m-2]")
    echo("(measured hour h = the met row stamped h:07 = the interval [h-1:07, h:07) local, UTC+1)")
    cols = [c for k in COMPONENTS for c in (f"{k}_model", k)]
    echo(table[cols].round(1).to_string())
    echo("")
    echo(f"{'RMSE / bias [W m-2]':42}" + "".join(f"{k:>15}" for k in COMPONENTS))
    for name, e in err.items():
        echo(f"{name:42}" + "".join(f"{e[k]['rmse']:7.1f} {e[k]['bias']:+7.1f}" for k in COMPONENTS))
    echo(f"{'SOLWEIG (published, same day)':42}" + "".join(
        f"{SOLWEIG_PUBLISHED[k]['rmse'] + ' ' + SOLWEIG_PUBLISHED[k].get('bias', ''):>15}" for k in COMPONENTS))
    e = err["default"]
    goals = {"Lup_rmse": e["Lup"]["rmse"] <= GOALS["Lup_rmse"],
             "Ldown_abs_bias": abs(e["Ldown"]["bias"]) <= GOALS["Ldown_abs_bias"]}
    echo(f"goals: Lup RMSE <= {GOALS['Lup_rmse']:g}: {'met' if goals['Lup_rmse'] else 'NOT met'}; "
         f"|Ldown bias| <= {GOALS['Ldown_abs_bias']:g}: {'met' if goals['Ldown_abs_bias'] else 'NOT met'}")
    _figure(table, e, out / "kronenhuset.png")
    results = {"errors": err, "goals_met": goals, "solweig_published": SOLWEIG_PUBLISHED, "wall_s": wall,
               "hourly": {str(h): {c: float(v) for c, v in row.items()} for h, row in table[cols].iterrows()}}
    write_result(out / "kronenhuset.json", "kronenhuset",
                 {"sky_directions": directions, "pixel_size_m": 0.5, "period": "2005-10-07 (UTC+1), 1 h steps",
                  "variants": {k: str(v) for k, v in VARIANTS.items()}}, results, gl_renderer=renderer,
                 command=command)
    return results


def _figure(table: pd.DataFrame, err: dict, path: Path) -> None:
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for ax, k in zip(axes.ravel(), COMPONENTS):
        ax.plot(table.index, table[k], "o-", color="black", label="measured")
        ax.plot(table.index, table[f"{k}_model"], "s--", color="tab:red", label="uhi-sim")
        e = err[k]
        ax.set_title(f"{k}: RMSE {e['rmse']:.1f}, bias {e['bias']:+.1f} W m-2 (SOLWEIG RMSE "
                     f"{SOLWEIG_PUBLISHED[k]['rmse']})", fontsize=9)
        ax.set_ylabel("W m-2")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("hour (UTC+1; the hour the measurement ends)")
    axes[0, 0].legend()
    fig.suptitle("Kronenhuset courtyard, Gothenburg, 2005-10-07: station at 1.1 m")
    fig.savefig(path, dpi=110)
