"""The ``uhi-sim`` command: run | validate | plan | rank | report | export | bench.

Every :class:`~uhi_sim.errors.UhiSimError` becomes one line on stderr and exit status 2, no traceback
(an I/O error part-way through a run, :class:`~uhi_sim.errors.WriteError`: exit status 1).
"""

from __future__ import annotations

import functools
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

import click

from uhi_sim import __version__
from uhi_sim.bench import accuracy, kronenhuset
from uhi_sim.config import RESERVED_REGIONS, Configuration, VectorFile, load_config
from uhi_sim.errors import ConfigError, UhiSimError, WriteError
from uhi_sim.estimate import calibrate
from uhi_sim.export import EXPORTERS, FOLDERS, export_folder
from uhi_sim.metrics import get as metric_named
from uhi_sim.metrics import help_text as metrics_help
from uhi_sim.plan import make_plan, plan_views, run_warnings
from uhi_sim.prepare import prepare
from uhi_sim.ranking import format_rankings, rank_folder
from uhi_sim.render.context import check_gl
from uhi_sim.report import read_record, write_report
from uhi_sim.run import run as run_all
from uhi_sim.scene.vector import LAYER_SEPARATOR, split_layer
from uhi_sim.tiles import plan_lines, prepare_city, tile_scene, tile_views
from uhi_sim.workers import Workers, parse_devices, shard_renders


def _fail(message: str) -> None:
    click.echo(f"uhi-sim: error: {message}", err=True)
    sys.exit(2)


#: set by Ctrl-C: an error that follows it (a write interrupted inside the NetCDF library) is the interrupt
_INTERRUPTED = threading.Event()


def _on_sigint(signum, frame) -> None:
    _INTERRUPTED.set()
    raise KeyboardInterrupt


def _interrupted() -> None:
    click.echo("\nuhi-sim: interrupted; finished configurations are kept, `uhi-sim run CONFIG --resume` "
               "computes the rest", err=True)
    sys.exit(130)


def reports_errors(fn):
    """Turn package errors into one line and exit status 2; an I/O error part-way through (disk full,
    permissions) into one line naming the file and the reason, exit status 1; Ctrl-C: one line, exit
    status 130 (also when it breaks a write that then fails: the error is the interrupt's)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, _on_sigint) if main else None
        try:
            return fn(*args, **kwargs)
        except KeyboardInterrupt:
            _interrupted()
        except (UhiSimError, OSError, RuntimeError) as exc:
            if _INTERRUPTED.is_set():
                _interrupted()
            if isinstance(exc, WriteError):  # part-way through: what is finished is kept
                click.echo(f"uhi-sim: error: {' '.join(str(exc).split())}", err=True)
                sys.exit(1)
            if isinstance(exc, UhiSimError):
                _fail(" ".join(str(exc).split("\n")))
            if isinstance(exc, OSError):  # an I/O error no stage named (a full disk while drawing the maps, ...)
                where = f"{exc.filename}: " if exc.filename else ""
                click.echo(f"uhi-sim: error: {where}{exc.strerror or exc}", err=True)
                sys.exit(1)
            raise
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)

    return wrapper


def _warn(message: str) -> None:
    """Show one warning, once, on stderr."""
    click.echo(f"uhi-sim: warning: {message}", err=True)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    _warn(str(message))


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="uhi-sim")
def cli() -> None:
    """Rank tree-planting scenarios by the shade they cast (pvlib sun, moderngl sun views, NetCDF)."""
    warnings.showwarning = _show_warning
    # library deprecation notices are for developers, not for the people running simulations
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=FutureWarning)


config_arg = click.argument("config", type=click.Path(path_type=Path))


@cli.command()
@config_arg
@click.option("--resume", is_flag=True, help="Keep finished configurations whose inputs are unchanged.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@click.option("--workers", type=int, default=None, metavar="N",
              help="Render in N local worker processes, the configurations split between them (Dask).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Render on the workers of a running Dask scheduler (tcp://host:8786); the input files "
                   "and output.dir must be at the same paths on every worker.")
@click.option("--gl-devices", default=None, metavar="LIST",
              help="EGL device indices for the --workers processes, in turn (e.g. 0,1,2,3: one per GPU).")
@click.option("--profile", is_flag=True,
              help="Time each render pass on its own (waits for the GPU after every pass: slower).")
@reports_errors
def run(config: Path, resume: bool, no_progress: bool, workers: int | None, scheduler: str | None,
        gl_devices: str | None, profile: bool) -> None:
    """Simulate every configuration of CONFIG (YAML) and write NetCDF results plus a ranking."""
    pool = None
    if workers is not None or scheduler is not None or gl_devices is not None:
        pool = Workers(n=workers, scheduler=scheduler, gl_devices=parse_devices(gl_devices))
    cfg = load_config(config)
    # every check first (prepare, GL, the folder's lock); then the warnings, each once; then the renders
    summary = run_all(cfg, resume=resume, progress=not no_progress, echo=click.echo, warn=_warn,
                           workers=pool, profile=profile)
    click.echo("")
    for line in summary.lines():
        click.echo(line)


@cli.command()
@config_arg
@click.option("--no-gl", is_flag=True, help="Skip the OpenGL check (to validate on a machine that will not render).")
@reports_errors
def validate(config: Path, no_gl: bool) -> None:
    """Every check of a run (CONFIG, every input file it names, the output folder, GL) without rendering
    or writing anything."""
    cfg = load_config(config)
    if cfg.render.tile is not None:  # the city's checks, the DSM read in strips
        city = prepare_city(cfg)
        renderer = "not checked" if no_gl else check_gl(cfg.render.max_tile, strategy=cfg.render.strategy)
        for w in city.warnings:
            _warn(w)
        click.echo(f"{config}: OK: DSM {city.shape[0]} x {city.shape[1]} cells at {city.grid.cell_size:g} m in "
                   f"{len(city.tiles)} tiles, {len(cfg.configurations)} configurations, {len(city.sun)} sun positions "
                   f"({int(city.sun.up.sum())} with the sun up); GL: {renderer}; {len(city.warnings)} warning(s)")
        return
    scene = prepare(cfg)
    views = plan_views(scene)
    notes = run_warnings(scene, views)
    renderer = "not checked" if no_gl else check_gl(cfg.render.max_tile, strategy=cfg.render.strategy)
    for w in notes:
        _warn(w)
    n_trees = sum(m.n_faces for m in scene.trees.values())
    click.echo(f"{config}: OK: DSM {scene.dsm.shape[0]} x {scene.dsm.shape[1]} cells at {scene.dsm.cell_size:g} m "
               f"({scene.terrain.n_faces} faces), {len(cfg.configurations)} configurations ({n_trees} tree faces), "
               f"{len(scene.sun)} sun positions ({int(scene.sun.up.sum())} with the sun up); "
               + "".join(f"area {a!r}: {int((m & scene.dsm.valid).sum())} cells; " for a, m in scene.areas.items())
               + f"GL: {renderer}; {len(notes)} warning(s)")


@cli.command()
@config_arg
@click.option("--no-calibrate", is_flag=True, help="Skip the calibration renders (no GL; no time estimate).")
@click.option("--workers", type=int, default=None, metavar="N",
              help="Also show how `run --workers N` would split the configurations.")
@reports_errors
def plan(config: Path, no_calibrate: bool, workers: int | None) -> None:
    """Print the passes CONFIG would run (effects, geometries, render counts, estimated time); render nothing
    but a few calibration views."""
    cfg = load_config(config)
    if cfg.render.tile is not None:
        return _plan_tiled(cfg, config, no_calibrate, workers)
    scene = prepare(cfg)
    views = plan_views(scene)
    for w in run_warnings(scene, views):
        _warn(w)
    p = make_plan(scene, views=views)
    click.echo(f"plan for run {cfg.name!r} ({config}): {len(cfg.configurations)} configurations, "
               f"DSM {scene.dsm.shape[0]} x {scene.dsm.shape[1]} cells ({scene.terrain.n_faces} faces)")
    for line in p.lines(cfg.render.order, cfg.render.share_static):
        click.echo(line)
    if workers is not None:
        Workers(n=workers)  # the same checks as run's
        parts = shard_renders(scene, p, workers)
        click.echo(f"--workers {workers}: {len(parts)} shard(s): "
                   + "; ".join(f"[{', '.join(part)}] {n} renders" for part, n in parts))
    if no_calibrate:
        return
    cal = calibrate(scene, p)
    if cal is None:
        click.echo("estimated time: 0 s (nothing to render)")
        return
    est = cal.estimate(p, cfg.render.pixel_size)
    pilot = ""
    if cal.pilot_s is not None:
        loop = cfg.render.order + (", static scene shared" if cfg.render.share_static else "")
        pilot = (f"; then {cal.pilot_views} sun views of the run's loop ({loop}, strategy {cfg.render.strategy}) "
                 f"over its geometries: {cal.pilot_s:.1f} s, {cal.pilot_factor:.2f}x the DSM-only fit"
                 + (f", plus {cal.pilot_upload_s:.1f} s of uploads" if cal.pilot_upload_s >= 0.05 else ""))
    click.echo(f"estimated time: {est:.1f} s for {p.n_renders} renders (calibration: {cal.samples} DSM-only renders on "
               f"{cal.renderer}: {1000 * cal.fixed:.1f} ms + {1e9 * cal.per_pixel:.1f} ms per Mpx per render{pilot})")
    if cal.thermal_sample:
        n = len(cfg.configurations)
        click.echo(f"  + the thermal effects: about {n * (cal.thermal_vf_s + cal.thermal_march_s):.0f} s "
                   f"({cal.thermal_vf_s:.1f} s of view factors and {cal.thermal_march_s:.1f} s of march per "
                   f"configuration, from {cal.thermal_sample} faces traced and stepped now)")


def _plan_tiled(cfg, config: Path, no_calibrate: bool, workers: int | None) -> None:
    """``uhi-sim plan`` of a run in spatial tiles: the tiles, halos, tasks and memory per worker, and the
    estimated time from the largest tile: its scene built and timed, a few calibration renders of it."""
    if workers is not None:
        Workers(n=workers)  # the same checks as run's
    city = prepare_city(cfg)
    for w in city.warnings:
        _warn(w)
    rows, cols = city.shape
    click.echo(f"plan for run {cfg.name!r} ({config}): {len(cfg.configurations)} configurations, "
               f"DSM {rows} x {cols} cells in tiles (render.tile)")
    for line in plan_lines(city, workers or 1):
        click.echo(line)
    live = [t for t in city.tiles if t.halo]
    if no_calibrate or not live:
        return
    sample = max(live, key=lambda t: t.rendered_cells)
    t0 = time.perf_counter()
    scene = tile_scene(city, sample)
    scene_s = time.perf_counter() - t0
    p = make_plan(scene, views=tile_views(city, scene, sample))
    cal = calibrate(scene, p)
    per_tile = scene_s + (cal.estimate(p, cfg.render.pixel_size) if cal is not None else 0.0)
    total = per_tile * len(live) / max(1, workers or 1)
    click.echo(f"per tile (the largest, {sample.name}: {sample.read[2]} x {sample.read[3]} cells with its halo): "
               f"{scene_s:.1f} s to read and mesh, {p.n_renders} renders"
               + (f" estimated at {per_tile - scene_s:.1f} s on {cal.renderer}" if cal is not None else ""))
    click.echo(f"estimated time: {total:.0f} s ({total / 3600:.2f} h) for {len(live)} tiles x every configuration "
               f"on {workers or 1} worker(s) (an upper bound: edge tiles are smaller)")


def _area_option(values: tuple[str, ...]) -> dict[str, VectorFile]:
    out = {}
    for v in values:
        name, sep, path = v.partition("=")
        path, layer = split_layer(path)
        if not sep or not name or not path or layer == "":
            raise ConfigError(f"--area {v!r}: give NAME=FILE (polygons in a vector file, or a mask raster on the "
                              f"grid) or NAME='FILE{LAYER_SEPARATOR}LAYER' (one layer of a vector file)")
        try:
            Configuration._safe(name)  # the rule of ranking.areas' names: the name is part of a file name
        except ValueError as exc:
            raise ConfigError(f"--area {v!r}: {exc}") from None
        if name in RESERVED_REGIONS:
            raise ConfigError(f"--area {v!r}: {name!r} is a built-in region ({', '.join(RESERVED_REGIONS)}); name the "
                              "area otherwise")
        out[name] = VectorFile(path=Path(path), layer=layer)
    return out


@cli.command(epilog="\b\nMetrics (each also as NAME_change, NAME_change_pct, NAME_per_tree):\n" + metrics_help())
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--area", "areas", multiple=True, metavar="NAME=FILE",
              help="Also rank over an area of interest (polygons in a vector file, in its own CRS, or a mask raster "
                   "on the results' grid; one layer of a file with several: NAME='FILE|layername=LAYER', as QGIS "
                   "names a layer's source); writes FOLDER/ranking_NAME.csv. Repeatable.")
@click.option("--keep-matching", is_flag=True,
              help="Rank the results of the scene most files share (on a tie, the newest file's) and leave out, "
                   "with a warning each, files computed on another scene (DSM, site, period, effects, settings); "
                   "without it such a folder is refused.")
@click.option("--metric", default=None, metavar="NAME",
              help="Rank by this metric (listed below), or its change form NAME_change, NAME_change_pct or "
                   "NAME_per_tree; default: the run's ranking.metric (FOLDER/run.json), else the first of "
                   "strong_heat_stress_hours, tmrt_mean, surface_temperature_mean, direct_mean the results hold.")
@reports_errors
def rank(folder: Path, areas: tuple[str, ...], keep_matching: bool, metric: str | None) -> None:
    """Rank the configurations whose results (*.nc) are in FOLDER, over every valid cell (FOLDER/ranking.csv),
    the ground when the results hold it (ranking_ground.csv, config key dem) and each --area
    (ranking_NAME.csv), without re-running anything."""
    if metric is None:  # the run's own choice, where its record says
        rec = read_record(folder) or {}
        metric = ((rec.get("settings") or {}).get("ranking") or {}).get("metric")
    if metric is not None:
        try:
            metric_named(metric)
        except KeyError as exc:
            raise ConfigError(f"--metric: {exc.args[0]}") from None
    table, by_area = rank_folder(folder, areas=_area_option(areas), warn=_warn, keep_matching=keep_matching,
                                 metric=metric)
    click.echo(format_rankings(table, by_area))


@cli.command()
@click.argument("folder", type=click.Path(path_type=Path))
@reports_errors
def report(folder: Path) -> None:
    """Write FOLDER/report.html again: one self-contained page with the rankings, charts, maps, settings,
    inputs with their hashes, warnings and timing of the run in FOLDER."""
    click.echo(f"report: {write_report(folder)}")


@cli.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--format", "fmt", default="geotiff", show_default=True, metavar="FORMAT",
              help=f"What to write: {', '.join(EXPORTERS)} (one Cloud-Optimised GeoTIFF per configuration and grid "
                   "variable, FOLDER/geotiff/<configuration>__<variable>.tif).")
@reports_errors
def export(folder: Path, fmt: str) -> None:
    """Export the results (*.nc) in FOLDER for GIS: units and descriptions in the band metadata, nodata NaN."""
    written = export_folder(folder, fmt)
    click.echo(f"{len(written)} files written to {folder / FOLDERS.get(fmt, fmt)}")


@cli.group()
def bench() -> None:
    """Benchmarks for users (print a table; write CSV, PNG and a JSON result file under outputs/bench/).

    The development benchmarks (throughput, buffers, frame, workers, Gothenburg) are not installed:
    run them from a checkout as `python -m benchmarks.NAME` (see docs/performance.md).
    """


@bench.command("accuracy")
@click.option("--quick", is_flag=True, help="Small scene, fewer values, 16 rays per face in the reference (about a minute).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/accuracy"), show_default=True)
@reports_errors
def bench_accuracy(quick: bool, out: Path) -> None:
    """Error against an Embree reference vs wall time, sweeping pixel size, refinement, time step and sun bins."""
    accuracy.run_bench(accuracy.QUICK if quick else accuracy.FULL, out, echo=click.echo,
                       command="uhi-sim bench accuracy" + (" --quick" if quick else ""))


@bench.command("kronenhuset")
@click.option("--data", type=click.Path(path_type=Path), required=True,
              help="The Kronenhuset folder: SOLWEIG's validation data (GPL-3.0, not shipped), e.g. UMEP-dev/umep-rust's "
                   "demos/data/Goteborg_SWEREF99_1200 and tests/validation/kronenhuset.")
@click.option("--directions", type=click.IntRange(4, 4096), default=145, show_default=True,
              help="Sky directions (the sky view factor and the view factors between surfaces).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/kronenhuset"), show_default=True)
@reports_errors
def bench_kronenhuset(data: Path, directions: int, out: Path) -> None:
    """The station's modelled Kdown, Kup, Ldown and Lup against the 2005-10-07 measurements, hour by hour."""
    kronenhuset.run_bench(data, out, echo=click.echo, directions=directions,
                          command="uhi-sim bench kronenhuset" + (f" --directions {directions}" if directions != 145 else ""))


def main() -> None:
    cli(prog_name="uhi-sim")


if __name__ == "__main__":
    main()
