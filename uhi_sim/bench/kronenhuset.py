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

Printed: the hourly table of modelled and measured Kdown, Kup, Ldown, Lup and Tmrt at the station
(effect ``tmrt``: the standing person's six-direction Tmrt, :mod:`uhi_sim.thermal.person`), and RMSE
and bias per component, the eight lateral fluxes (Kn ... Lw, grid north, east, south, west as the
instruments were oriented) included, beside SOLWEIG's published values for the same day, for the
default run and for each documented alternative of :data:`VARIANTS` (what each choice changes; none
is fitted to this day). One more row, ``six-direction formula on the measured fluxes``, is the Tmrt
that the same formula gives from the station's own measured fluxes: what a model that reproduced
every measured flux exactly would score against the file's measured Tmrt. The renders and view factors are computed once for all of them. Written:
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
from uhi_sim.thermal import person

#: local standard time of the met file and the measurements [h from UTC]
TZ_HOURS = 1
#: the measured components compared, and the model's point variable of each ([W m-2]; Tmrt [degC])
COMPONENTS = {"Kdown": "point_kdown", "Kup": "point_kup", "Ldown": "point_ldown", "Lup": "point_lup",
              "Tmrt": "point_tmrt"}
#: the lateral sensors (grid north, east, south, west), reported beside the measured ones
LATERAL = {f"{k}{d}": f"point_{k.lower()}{d.lower()}" for k in ("K", "L") for d in ("n", "e", "s", "w")}
#: the four up/down fluxes and Tmrt (the table and the picture), then the lateral ones
ALL = {**COMPONENTS, **LATERAL}
#: SOLWEIG's errors on this day [W m-2] as its current release reports them (RMSE; bias where given):
#: the reference the issue quotes; ``benchmarks/solweig_kronenhuset.py`` reruns SOLWEIG where installed
SOLWEIG_PUBLISHED = {"Kdown": {"rmse": "47-51"}, "Kup": {"rmse": "6.6"},
                     "Ldown": {"rmse": "39-45", "bias": "+39-45"}, "Lup": {"rmse": "13.1", "bias": "+9"},
                     "Tmrt": {"rmse": "6.0-6.7"}}
#: what the thermal model must reach here: issue #20, Lup RMSE <= 10, |Ldown bias| <= 15 W m-2; issue
#: #21, Tmrt RMSE <= 4.8 K (SOLWEIG 1.0's over 7 days at two Gothenburg sites), |bias| <= 2 K
GOALS = {"Lup_rmse": 10.0, "Ldown_abs_bias": 15.0, "Tmrt_rmse": 4.8, "Tmrt_abs_bias": 2.0}
#: the reference row: the six-direction formula on the measured fluxes (module docstring)
FORMULA = "six-direction formula on the measured fluxes"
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
        "effects": ["tmrt"],
        "sky": {"directions": directions},
        "render": {"pixel_size": pixel_size},
        # the station alone: no grid variable of tmrt, so no person is traced at every ground cell
        "output": {"dir": str(out / "run"), "maps": False, "points": str(data / "poi.geojson"),
                   "variables": ["surface_temperature_mean", "surface_temperature_max"]},
    }
    if spinup_days is not None:
        cfg["thermal"]["spinup_days"] = spinup_days
    return cfg


def measured(data: Path) -> pd.DataFrame:
    """The station's hourly measurements, indexed by the UTC start of the interval they go with."""
    m = pd.read_csv(Path(data) / "measurements_kr.csv")
    start = pd.Timestamp("2005-10-07T00:07:00Z") + pd.to_timedelta(m["hour"] - 1 - TZ_HOURS, unit="h")
    return m.set_index(pd.DatetimeIndex(start, name="start"))


def formula_tmrt(meas: pd.DataFrame) -> pd.Series:
    """[degC] the six-direction Tmrt (:func:`uhi_sim.thermal.person.absorbed`, the lateral shortwave
    with its beam, as the flat instruments measured it) of the measured fluxes, hour by hour."""
    k_side = np.array([meas[f"K{d}"] for d in "nesw"])
    l_side = np.array([meas[f"L{d}"] for d in "nesw"])
    s = person.absorbed(meas["Kdown"], meas["Kup"], k_side, meas["Ldown"], meas["Lup"], l_side)
    return pd.Series(person.mean_radiant_temperature(s), index=meas.index, name="Tmrt")


def errors(model: pd.DataFrame, meas: pd.DataFrame, components=ALL) -> dict[str, dict[str, float]]:
    """RMSE and bias (model - measured) [W m-2; Tmrt K] per component over the measured hours (the
    components ``model`` has)."""
    both = model.join(meas, how="inner", lsuffix="_model")
    out = {}
    for k in [c for c in components if c in model]:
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
                                        down=replace(geo.sensors.down, sky_deficit=None),
                                        lateral=tuple(replace(x, sky_deficit=None) for x in geo.sensors.lateral)))
        res = march_geometry(setup, g, f, scene.terrain, got["result"])
        p = res.points
        start = pd.DatetimeIndex(f.start[f.recorded]).tz_localize("UTC")
        cols = {k: getattr(p, v[len("point_"):])[:, 0] for k, v in ALL.items()}
        series[name] = pd.DataFrame({**cols, "Tsurf": p.surface_temperature[:, 0], "sunlit": p.sunlit[:, 0]},
                                    index=pd.DatetimeIndex(start, name="start"))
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
    err[FORMULA] = errors(formula_tmrt(meas).to_frame(), meas, ("Tmrt",))
    model = series["default"]
    table = model.join(meas[list(ALL)], how="inner", lsuffix="_model")
    formula = formula_tmrt(meas).reindex(table.index).to_numpy()  # the reference row's Tmrt, hour by hour
    table.index = (table.index + pd.Timedelta(hours=TZ_HOURS + 1)).hour  # the measured hour label (local)
    table.index.name = "hour"
    table.to_csv(out / "kronenhuset.csv", float_format="%.1f")
    echo("Kronenhuset courtyard, 2005-10-07: the station at 1.1 m, modelled against measured [W m-2; Tmrt degC]")
    echo("(measured hour h = the met row stamped h:07 = the interval [h-1:07, h:07) local, UTC+1)")
    cols = [c for k in ALL for c in (f"{k}_model", k)]
    echo(table[[c for k in COMPONENTS for c in (f"{k}_model", k)]].round(1).to_string())
    echo("")
    def show(e: dict, keys) -> str:
        return "".join(f"{e[k]['rmse']:7.1f} {e[k]['bias']:+7.1f}" if k in e else f"{'':15}" for k in keys)

    echo(f"{'RMSE / bias [W m-2; Tmrt K]':46}" + "".join(f"{k:>15}" for k in COMPONENTS))
    for name, e in err.items():
        echo(f"{name:46}" + show(e, COMPONENTS))
    echo(f"{'SOLWEIG (published, same day)':46}" + "".join(
        f"{SOLWEIG_PUBLISHED[k]['rmse'] + ' ' + SOLWEIG_PUBLISHED[k].get('bias', ''):>15}" for k in COMPONENTS))
    echo("")
    echo(f"{'lateral RMSE / bias [W m-2]':46}" + "".join(f"{k:>15}" for k in LATERAL))
    echo(f"{'default':46}" + show(err["default"], LATERAL))
    e = err["default"]
    goals = {"Lup_rmse": e["Lup"]["rmse"] <= GOALS["Lup_rmse"],
             "Ldown_abs_bias": abs(e["Ldown"]["bias"]) <= GOALS["Ldown_abs_bias"],
             "Tmrt_rmse": e["Tmrt"]["rmse"] <= GOALS["Tmrt_rmse"],
             "Tmrt_abs_bias": abs(e["Tmrt"]["bias"]) <= GOALS["Tmrt_abs_bias"]}
    echo("goals: " + "; ".join(f"{k} {'met' if v else 'NOT met'} ({GOALS[k]:g})" for k, v in goals.items()))
    _figure(table, e, out / "kronenhuset.png", formula)
    results = {"errors": err, "goals_met": goals, "solweig_published": SOLWEIG_PUBLISHED, "wall_s": wall,
               "hourly": {str(h): {c: float(v) for c, v in row.items()} for h, row in table[cols].iterrows()}}
    write_result(out / "kronenhuset.json", "kronenhuset",
                 {"sky_directions": directions, "pixel_size_m": 0.5, "period": "2005-10-07 (UTC+1), 1 h steps",
                  "variants": {k: str(v) for k, v in VARIANTS.items()}}, results, gl_renderer=renderer,
                 command=command)
    return results


def _figure(table: pd.DataFrame, err: dict, path: Path, formula: np.ndarray) -> None:
    """Modelled against measured through the day: the four up/down fluxes, Tmrt (with the formula's Tmrt
    of the measured fluxes), and the four lateral shortwave fluxes."""
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    for ax, k in zip(axes.ravel(), COMPONENTS):
        unit = "degC" if k == "Tmrt" else "W m-2"
        ax.plot(table.index, table[k], "o-", color="black", label="measured")
        ax.plot(table.index, table[f"{k}_model"], "s--", color="tab:red", label="uhi-sim")
        if k == "Tmrt":
            ax.plot(table.index, formula, ":", color="tab:blue", label="formula, measured fluxes")
            ax.legend(fontsize=7)
        e = err[k]
        ax.set_title(f"{k}: RMSE {e['rmse']:.1f}, bias {e['bias']:+.1f} {'K' if k == 'Tmrt' else unit} (SOLWEIG RMSE "
                     f"{SOLWEIG_PUBLISHED[k]['rmse']})", fontsize=8)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    ax = axes[1, 2]
    for d, colour in zip("nesw", ("tab:blue", "tab:orange", "tab:green", "tab:purple")):
        ax.plot(table.index, table[f"K{d}"], "o-", color=colour, label=f"K{d} measured", ms=3)
        ax.plot(table.index, table[f"K{d}_model"], "s--", color=colour, label=f"K{d} uhi-sim", ms=3, alpha=0.7)
    ax.set_title("lateral shortwave (grid N, E, S, W)", fontsize=9)
    ax.set_ylabel("W m-2")
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("hour (UTC+1; the hour the measurement ends)")
    axes[0, 0].legend()
    fig.suptitle("Kronenhuset courtyard, Gothenburg, 2005-10-07: station at 1.1 m")
    fig.savefig(path, dpi=110)
