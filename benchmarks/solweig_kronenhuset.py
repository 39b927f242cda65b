"""``python -m benchmarks.solweig_kronenhuset``: SOLWEIG itself on the Kronenhuset courtyard day.

Runs SOLWEIG (the PyPI package ``solweig``, UMEP-dev's Rust/Python port of UMEP's SOLWEIG; GPL-3.0,
the ``bench`` extra, never a dependency of uhi-sim) on the data of
``../shared/real-data/gothenburg-kronenhuset/`` (GPL-3.0, not shipped) the way the package's own
field validation does (UMEP-dev/umep-rust, ``tests/validation/test_validation_kronenhuset.py``): the
DSM, DEM, CDSM and land cover through ``SurfaceData.prepare`` (walls, sky view factors and shadow
matrices computed by SOLWEIG; trunk zone ``Trunk_ratio`` of the CDSM), the UMEP met file, the site's
``parametersforsolweig_KR.json`` as the materials, a standing person with that file's ``absK`` and
``absL``, location 57.7 N 12.0 E, 10 m, UTC+1; isotropic and anisotropic (Perez) sky. It records,
per hour, SOLWEIG's Kdown, Kup, Ldown, Lup [W m-2] and Tmrt [degC] at the station cell beside the
measured ones (Lindberg, Holmer & Thorsson 2008, Int J Biometeorol 52:697-713), and the RMSE, MAE
and bias of each over the measured hours, so that uhi-sim's thermal model can be put beside it.

Time convention: measurement hour ``h`` (07-18, UTC+1) goes with met-file row ``it = h`` (its
``imin`` is 7: SOLWEIG's timestamp ``h:07``), which SOLWEIG treats as the mean of the preceding
hour: the sun is taken half a time step earlier, at ``(h-1):37`` UTC+1. This is the pairing of
SOLWEIG's validation script and of :mod:`benchmarks.gothenburg` (hour ``h`` = the hour ending at
``h``:00).

The station's lateral fluxes (Kn, Ke, Ks, Kw, Ln, Le, Ls, Lw) are in the table as measured only:
``solweig.calculate`` (0.1.0b96) returns Tmrt, shadow, Kdown, Kup, Ldown and Lup, not the side
fluxes it computes Tmrt from.

Writes ``station.csv`` (hourly, one row per sky model and hour) and the result file
``solweig_kronenhuset.json`` under ``outputs/bench/solweig_kronenhuset/``.
"""

from __future__ import annotations

import json
import logging
import tempfile
import time
from importlib import metadata
from pathlib import Path

import click
import numpy as np
import pandas as pd
import rasterio

from benchmarks._common import GOTHENBURG as DATA
from benchmarks._common import out_option, quick_option, record, reports_errors
from benchmarks.gothenburg import DAY, STATION

FILES = ("DSM_KRbig.tif", "DEM_KRbig.tif", "CDSM_KRbig.tif", "landcover.tif", "MetFile_Prepared.txt",
         "parametersforsolweig_KR.json", "measurements_kr.csv")
#: the site as SOLWEIG's validation script gives it: latitude, longitude [deg], altitude [m], UTC offset [h]
SITE = {"latitude": 57.7, "longitude": 12.0, "altitude": 10.0, "utc_offset": 1}
#: (measured column, SOLWEIG output): the components both have [W m-2, Tmrt degC]
COMPONENTS = (("Kdown", "kdown"), ("Kup", "kup"), ("Ldown", "ldown"), ("Lup", "lup"), ("Tmrt", "tmrt"))
LATERAL = ("Kn", "Ke", "Ks", "Kw", "Ln", "Le", "Ls", "Lw")  #: measured side fluxes [W m-2] (SOLWEIG returns none)
SKIES = {"isotropic": False, "anisotropic": True}  #: sky model -> ``use_anisotropic_sky``
#: hour 07's measured Kdown is negative (-0.9 W m-2, a sensor offset): SOLWEIG's report leaves it out of Kdown
WITHOUT_07 = "08-18"


def find_data(path: Path | None = None) -> Path | None:
    """The data folder if every file is there, else None."""
    folder = Path(path) if path is not None else DATA
    return folder if all((folder / f).is_file() for f in FILES) else None


def solweig_version() -> str | None:
    """The installed ``solweig`` version, or None when it is not installed."""
    try:
        return metadata.version("solweig")
    except metadata.PackageNotFoundError:
        return None


def read_measurements(path: Path) -> pd.DataFrame:
    """The station's hourly measurements, by hour (07-18, UTC+1): fluxes [W m-2], Tmrt and Ta [degC], RH [%]."""
    return pd.read_csv(path).astype({"hour": int}).set_index("hour")


def station_series(folder: Path, outputs: tuple[str, ...], cell: tuple[int, int] = STATION) -> pd.DataFrame:
    """SOLWEIG's per-step GeoTIFFs (``folder/NAME/NAME_YYYYMMDD_HHMM.tif``) at one cell, by hour of the timestamp.

    Returns
    -------
    DataFrame
        Index ``hour`` (int, the met row's ``it``), one column per output (float64).
    """
    values: dict[str, dict[int, float]] = {}
    for name in outputs:
        for path in sorted((Path(folder) / name).glob(f"{name}_*.tif")):
            hour = int(path.stem.rsplit("_", 1)[1][:2])
            with rasterio.open(path) as src:
                values.setdefault(name, {})[hour] = float(src.read(1)[cell])
    return pd.DataFrame(values).rename_axis("hour").sort_index()


def error_stats(model: pd.Series, measured: pd.Series) -> dict:
    """RMSE, MAE and bias (model - measured) over the hours both have, and how many hours that is.

    >>> error_stats(pd.Series([1.0, 3.0]), pd.Series([0.0, 0.0]))
    {'rmse': 2.23606797749979, 'mae': 2.0, 'bias': 2.0, 'hours': 2}
    """
    d = (model - measured).dropna()
    return {"rmse": float(np.sqrt((d ** 2).mean())), "mae": float(d.abs().mean()), "bias": float(d.mean()),
            "hours": int(d.size)}


def hourly_table(model: pd.DataFrame, measured: pd.DataFrame) -> pd.DataFrame:
    """One row per measured hour: SOLWEIG's components (``*_model``) beside the measured ones (``*_measured``),
    the measured side fluxes, SOLWEIG's shadow flag (1 sunlit) and the measured Ta."""
    rows = []
    for h in measured.index:
        m = model.loc[h] if h in model.index else pd.Series(dtype=float)
        row = {"hour": int(h)}
        for obs, out in COMPONENTS:
            row[f"{out}_model"] = float(m.get(out, np.nan))
            row[f"{out}_measured"] = float(measured.loc[h, obs])
        row.update({f"{k}_measured": float(measured.loc[h, k]) for k in LATERAL})
        row["shadow_model"] = float(m.get("shadow", np.nan))
        row["ta_measured"] = float(measured.loc[h, "Ta"])
        rows.append(row)
    return pd.DataFrame(rows)


def statistics(table: pd.DataFrame) -> dict:
    """{component: {hour window: :func:`error_stats`}} over all measured hours (07-18) and without hour 07."""
    out = {}
    for obs, name in COMPONENTS:
        later = table["hour"] >= 8
        out[obs] = {"07-18": error_stats(table[f"{name}_model"], table[f"{name}_measured"]),
                    WITHOUT_07: error_stats(table[f"{name}_model"][later], table[f"{name}_measured"][later])}
    return out


def run_solweig(data: Path, work: Path, skies: tuple[str, ...]) -> tuple[dict[str, pd.DataFrame], dict]:
    """SOLWEIG on the day, once per sky model; the station's series and what ran, with timings [s].

    Returns
    -------
    series : dict
        Sky model -> :func:`station_series` DataFrame (hours 00-23 of the met file).
    run : dict
        ``prepare_s``, ``calculate_s`` (per sky model) [s], the settings SOLWEIG recorded in its
        ``run_metadata.json`` (person, tree settings) and the ``prepare`` options.
    """
    import solweig  # optional dependency (the bench extra): imported only when the benchmark runs
    from solweig.loaders import load_params  # (the same extra)
    from solweig.models.config import HumanParams  # (the same extra)

    logging.getLogger("solweig").setLevel(logging.WARNING)  # its INFO lines would bury the table (progress bars stay)

    params = load_params(str(data / "parametersforsolweig_KR.json"))
    trunk_ratio = float(params.Tree_settings.Value.Trunk_ratio)
    t0 = time.perf_counter()
    surface = solweig.SurfaceData.prepare(dsm=str(data / "DSM_KRbig.tif"), dem=str(data / "DEM_KRbig.tif"),
                                          cdsm=str(data / "CDSM_KRbig.tif"), land_cover=str(data / "landcover.tif"),
                                          working_dir=str(work / "prepare"), trunk_ratio=trunk_ratio)
    run = {"prepare_s": time.perf_counter() - t0, "calculate_s": {}, "gpu": bool(solweig.is_gpu_available()),
           "prepare": {"dem": True, "land_cover": True, "cdsm": True, "trunk_ratio": trunk_ratio,
                       "cdsm_relative": True, "min_object_height_m": 1.0}}
    location = solweig.Location(**SITE)
    weather = solweig.Weather.from_umep_met(data / "MetFile_Prepared.txt", resample_hourly=False)  # imin is 7
    tmrt = params.Tmrt_params.Value
    human = HumanParams(posture=tmrt.posture.lower(), abs_k=float(tmrt.absK), abs_l=float(tmrt.absL))
    outputs = ("tmrt", "kdown", "kup", "ldown", "lup", "shadow")
    series = {}
    for sky in skies:
        out = work / sky
        t = time.perf_counter()
        solweig.calculate(surface=surface, weather=weather, location=location, output_dir=out, outputs=list(outputs),
                          use_anisotropic_sky=SKIES[sky], materials=params, human=human)
        run["calculate_s"][sky] = time.perf_counter() - t
        series[sky] = station_series(out, outputs)
        meta = json.loads((out / "run_metadata.json").read_text())
        run["human"] = {**meta["human"], "height_m": float(human.height)}  # the height goes to the ground view factor
        run["tree_settings"] = meta["physics"]["full_params"]["Tree_settings"]["Value"]
        run["posture"] = meta["physics"]["full_params"]["Posture"][tmrt.posture]["Value"]
    run["weather_timestamps"] = [f"{w.datetime:%H:%M}" for w in weather]
    run["sun_times"] = [f"{w.datetime - pd.Timedelta(minutes=w.timestep_minutes / 2):%H:%M}" for w in weather]
    return series, run


def station_land_cover(data: Path) -> str:
    """The land-cover class of the station cell, by its name in the parameter file."""
    with rasterio.open(data / "landcover.tif") as src:
        code = int(src.read(1)[STATION])
    names = json.loads((data / "parametersforsolweig_KR.json").read_text())["Names"]["Value"]
    return f"{code} ({names.get(str(code), 'unknown')})"


def run_bench(data: Path, out_dir: Path, skies: tuple[str, ...] = tuple(SKIES), echo=print) -> dict:
    """SOLWEIG's day at the station against the measurements; writes ``station.csv`` and the result file."""
    out_dir.mkdir(parents=True, exist_ok=True)
    measured = read_measurements(data / "measurements_kr.csv")
    with tempfile.TemporaryDirectory(prefix="solweig-") as work:
        series, run = run_solweig(data, Path(work), skies)
    tables = {sky: hourly_table(series[sky], measured) for sky in skies}
    stats = {sky: statistics(tables[sky]) for sky in skies}
    pd.concat([t.assign(sky=sky) for sky, t in tables.items()]).to_csv(out_dir / "station.csv", index=False,
                                                                      float_format="%.3f")
    echo(f"SOLWEIG {solweig_version()} at the station (row {STATION[0]}, col {STATION[1]}), {DAY}; measured hour h "
         f"(UTC+1) = met row it=h, sun at (h-1):37; prepare {run['prepare_s']:.1f} s")
    for sky in skies:
        t = tables[sky]
        echo(f"\n{sky} sky: calculate {run['calculate_s'][sky]:.1f} s (24 steps)")
        echo(f"{'hour':>4} {'sun':>3} " + " ".join(f"{obs + ' mod/obs':>15}" for obs, _ in COMPONENTS))
        for r in t.itertuples():
            d = r._asdict()
            echo(f"{r.hour:>4d} {int(r.shadow_model):>3d} "
                 + " ".join(f"{d[f'{n}_model']:>7.1f}/{d[f'{n}_measured']:<7.1f}" for _, n in COMPONENTS))
        for window in ("07-18", WITHOUT_07):
            echo(f"hours {window}: " + "; ".join(
                f"{obs} RMSE {s[window]['rmse']:.1f} bias {s[window]['bias']:+.1f}" for obs, s in stats[sky].items()))
    echo(f"wrote {out_dir}/station.csv")
    summary = {"runtime_s": {"prepare": run["prepare_s"], **run["calculate_s"]},
               "stats": stats, "hourly": {sky: t.to_dict(orient="records") for sky, t in tables.items()}}
    parameters = {"day": DAY, "station": STATION, "solweig": solweig_version(), "site": SITE, "skies": list(skies),
                  "time_convention": "measured hour h (UTC+1) = met row it=h (timestamp h:07); SOLWEIG's sun at "
                                     "(h-1):37, half a step before",
                  "parameters_file": "parametersforsolweig_KR.json (materials)", "human": run["human"],
                  "posture": run["posture"], "tree_settings": run["tree_settings"], "prepare": run["prepare"],
                  "station_land_cover": station_land_cover(data), "gpu": run["gpu"],
                  "lateral": "measured only: solweig.calculate returns no side fluxes"}
    return record(out_dir, "solweig_kronenhuset", parameters, summary)["results"]


@click.command("solweig_kronenhuset")
@click.option("--data", type=click.Path(path_type=Path), default=None,
              help="Folder with the Kronenhuset files (default: ../shared/real-data/gothenburg-kronenhuset).")
@quick_option("the isotropic sky only")
@out_option("solweig_kronenhuset")
@reports_errors
def command(data: Path | None, quick: bool, out: Path) -> None:
    """SOLWEIG (the solweig package) on the Kronenhuset day: station fluxes and Tmrt against the measurements."""
    found = find_data(data)
    if found is None:
        click.echo(f"benchmarks.solweig_kronenhuset: skipped: the Kronenhuset data is not in "
                   f"{data if data is not None else DATA} (needs {', '.join(FILES)}; see its SOURCE.md)")
        return
    if solweig_version() is None:
        click.echo("benchmarks.solweig_kronenhuset: skipped: solweig is not installed (pip install 'uhi-sim[bench]')")
        return
    run_bench(found, out, ("isotropic",) if quick else tuple(SKIES), echo=click.echo)


if __name__ == "__main__":
    command()
