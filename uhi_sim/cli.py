"""The ``uhi-sim`` command: run | validate | rank | bench.

Every :class:`~uhi_sim.errors.UhiSimError` becomes one line on stderr and exit status 2, no traceback.
"""

from __future__ import annotations

import functools
import sys
import warnings
from pathlib import Path

import click

from uhi_sim import __version__
from uhi_sim.config import Configuration, load_config
from uhi_sim.errors import ConfigError, UhiSimError
from uhi_sim.estimate import calibrate
from uhi_sim.plan import make_plan, plan_views
from uhi_sim.prepare import prepare
from uhi_sim.ranking import format_rankings, rank_folder
from uhi_sim.render.context import check_gl
from uhi_sim.run import run as run_all
from uhi_sim.workers import Workers, parse_devices, shard_renders


def _fail(message: str) -> None:
    click.echo(f"uhi-sim: error: {message}", err=True)
    sys.exit(2)


def reports_errors(fn):
    """Turn package errors into one line and exit status 2 (Ctrl-C: one line, exit status 130)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except UhiSimError as exc:
            _fail(" ".join(str(exc).split("\n")))
        except KeyboardInterrupt:
            click.echo("\nuhi-sim: interrupted; finished configurations are kept, `uhi-sim run CONFIG --resume` "
                       "computes the rest", err=True)
            sys.exit(130)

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
@reports_errors
def run(config: Path, resume: bool, no_progress: bool, workers: int | None, scheduler: str | None,
        gl_devices: str | None) -> None:
    """Simulate every configuration of CONFIG (YAML) and write NetCDF results plus a ranking."""
    pool = None
    if workers is not None or scheduler is not None or gl_devices is not None:
        pool = Workers(n=workers, scheduler=scheduler, gl_devices=parse_devices(gl_devices))
    cfg = load_config(config)
    # every check first (prepare, GL, the folder's lock); then the warnings, each once; then the renders
    summary = run_all(cfg, resume=resume, progress=not no_progress, echo=click.echo, warn=_warn,
                           workers=pool)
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
    scene = prepare(cfg)
    views = plan_views(scene)
    notes = list(dict.fromkeys(scene.warnings + views.notes))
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
    scene = prepare(cfg)
    views = plan_views(scene)
    for w in dict.fromkeys(scene.warnings + views.notes):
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


def _area_option(values: tuple[str, ...]) -> dict[str, Path]:
    out = {}
    for v in values:
        name, sep, path = v.partition("=")
        if not sep or not name or not path:
            raise ConfigError(f"--area {v!r}: give NAME=FILE (a GeoJSON of polygons or a mask raster on the grid)")
        try:
            Configuration._safe(name)  # the rule of ranking.areas' names: the name is part of a file name
        except ValueError as exc:
            raise ConfigError(f"--area {v!r}: {exc}") from None
        out[name] = Path(path)
    return out


@cli.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--area", "areas", multiple=True, metavar="NAME=FILE",
              help="Also rank over an area of interest (GeoJSON polygons or a mask raster on the results' grid); "
                   "writes FOLDER/ranking_NAME.csv. Repeatable.")
@reports_errors
def rank(folder: Path, areas: tuple[str, ...]) -> None:
    """Rank the configurations whose results (*.nc) are in FOLDER; rewrites FOLDER/ranking.csv."""
    table, by_area = rank_folder(folder, areas=_area_option(areas), warn=_warn)
    click.echo(format_rankings(table, by_area))


@cli.group()
def bench() -> None:
    """Benchmarks (print a table, write CSV/JSON/PNG under outputs/bench/)."""


@bench.command("accuracy")
@click.option("--quick", is_flag=True, help="Small scene, fewer values, 16 rays per face in the reference (about a minute).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/accuracy"), show_default=True)
@reports_errors
def bench_accuracy(quick: bool, out: Path) -> None:
    """Error against an Embree reference vs wall time, sweeping pixel size, refinement, time step and sun bins."""
    from uhi_sim.bench import accuracy

    accuracy.run_bench(accuracy.QUICK if quick else accuracy.FULL, out, echo=click.echo)


@bench.command("gothenburg")
@click.option("--data", type=click.Path(path_type=Path), default=None,
              help="Folder with the Gothenburg files (default: ../shared/real-data/gothenburg-kronenhuset).")
@click.option("--step", default="10min", show_default=True, help="Time step of the day's run.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/gothenburg"), show_default=True)
@reports_errors
def bench_gothenburg(data: Path | None, step: str, out: Path) -> None:
    """Real 1 m DSM of Gothenburg: station direct-sun timing vs measurements, shadows vs the ray march."""
    from uhi_sim.bench import gothenburg

    found = gothenburg.find_data(data)
    if found is None:
        where = data if data is not None else gothenburg.DATA
        click.echo(f"uhi-sim bench gothenburg: skipped: the Gothenburg data is not in {where} "
                   f"(needs {', '.join(gothenburg.FILES)}; it does not ship with uhi-sim, see its SOURCE.md)")
        return
    gothenburg.run_bench(found, out, step, echo=click.echo)


def _register_benchmarks() -> None:
    from uhi_sim.bench import canopy_gothenburg, sky_directions

    bench.add_command(canopy_gothenburg.command)
    bench.add_command(sky_directions.command)


_register_benchmarks()


def _preset(preset: dict, **given) -> dict:
    """A benchmark's preset sizes, with the options given on the command line (not None) instead."""
    return {**preset, **{k: v for k, v in given.items() if v is not None}}


@bench.command("buffers")
@click.option("--quick", is_flag=True, help="Small sizes (about a minute on 2 cores); default: the paper's sizes.")
@click.option("--dsm-cells", type=int, help="DTM side [cells of 10 m] (quick 100, full 200).")
@click.option("--configs", type=int, help="Configurations per scenario (quick 4, full 10).")
@click.option("--trees", type=int, help="Trees per configuration, the largest in 'ascending' (quick 1000, full 10000).")
@click.option("--suns", type=int, help="Sun positions per configuration (quick 2, full 2).")
@click.option("--pixel-size", type=float, help="[m] sun-view pixel (quick 4, full 2).")
@click.option("--reps", type=int, help="Repetitions, round robin; each variant's best counts (quick 2, full 1).")
@click.option("--only", multiple=True, help="Run only these variants, e.g. 'orphan/cfg' (repeatable).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/buffers"), show_default=True)
@reports_errors
def bench_buffers(quick, dsm_cells, configs, trees, suns, pixel_size, reps, only, out) -> None:
    """Table 3 of the paper and beyond: orphan / subdata / reload / instanced x both loop orders."""
    from uhi_sim.bench.buffers import PRESETS, VARIANTS, run_bench, variant_name

    opts = _preset(PRESETS["quick" if quick else "full"], dsm_cells=dsm_cells, configs=configs, trees=trees,
                   suns=suns, pixel_size=pixel_size, reps=reps)
    variants = [v for v in VARIANTS if not only or variant_name(*v) in only]
    if not variants:
        raise click.BadParameter(f"no variant matches; choose from {', '.join(variant_name(*v) for v in VARIANTS)}",
                                 param_hint="--only")
    run_bench(out, variants=variants, echo=click.echo, **opts)


@bench.command("frame")
@click.argument("config", type=click.Path(path_type=Path), default=Path("configs/demo.yaml"))
@click.option("--suns", type=int, default=6, show_default=True, help="Sun positions, spread over the period.")
@click.option("--reps", type=int, default=3, show_default=True, help="Repetitions (medians are reported).")
@click.option("--profile", is_flag=True, help="Also write a pyinstrument profile of the frame loop.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/frame"), show_default=True)
@reports_errors
def bench_frame(config, suns, reps, profile, out) -> None:
    """Where one sun view's time goes (draw, probe, count, readback, sums), with ablations."""
    from uhi_sim.bench.frame import run_frame_bench

    run_frame_bench(config, out, suns, reps, profile, echo=click.echo)


@bench.command("workers")
@click.option("--quick", is_flag=True, help="A 300 x 300 m city, one day (about a minute); default 1000 x 1000 m, 3 days.")
@click.option("--workers", "workers", default="1,2", show_default=True, help="Worker counts to compare with one process.")
@click.option("--order", type=click.Choice(["time-major", "configuration-major"]), default="time-major",
              show_default=True, help="render.order (time-major shares the static scene, as the season does).")
@click.option("--cells", type=int, help="City side [1 m cells].")
@click.option("--trees", type=int, help="Trees per configuration.")
@click.option("--configs", type=int, help="Configurations.")
@click.option("--days", type=int, help="Days simulated, hourly.")
@click.option("--reps", type=int, help="Repetitions (the order of the variants rotated each time).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/workers"), show_default=True)
@reports_errors
def bench_workers(quick, workers, order, cells, trees, configs, days, reps, out) -> None:
    """One run in one process against the same run on N worker processes (uhi-sim run --workers N)."""
    from uhi_sim.bench import workers as bench

    opts = _preset(bench.QUICK if quick else bench.FULL, cells=cells, trees=trees, configs=configs, days=days,
                   reps=reps)
    try:
        counts = [int(n) for n in workers.split(",")]
    except ValueError:
        raise click.BadParameter(f"{workers!r} is not a comma-separated list of worker counts", param_hint="--workers")
    bench.run_bench(out, counts, order=order, echo=click.echo, **opts)


@bench.command("throughput")
@click.option("--quick", is_flag=True, help="A 200 x 200 m scene (about a minute); default 1000 x 1000 m, 10,000 trees.")
@click.option("--cells", type=int, help="DSM side [1 m cells].")
@click.option("--trees", type=int, help="Trees in the configuration (default 10,000 per km2).")
@click.option("--configs", type=int, default=10, show_default=True, help="Configurations in the season projection.")
@click.option("--pixel-sizes", default="0.5,0.35,0.3,0.25", show_default=True, help="[m] candidates, comma-separated.")
@click.option("--max-tile", type=int, default=8192, show_default=True,
              help="[px] largest render target side (each tile draws the whole scene again).")
@click.option("--season-run", "season", is_flag=True,
              help="Instead: run the season end to end through the pipeline (92 days hourly, --configs plans).")
@click.option("--pixel-size", type=float, default=0.3, show_default=True, help="[m] --season-run's pixel size (the cheapest meeting the bar in the bench).")
@click.option("--sun-bin", type=float, default=2.0, show_default=True, help="[deg] --season-run's render.sun_bin.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("outputs/bench/throughput"), show_default=True)
@reports_errors
def bench_throughput(quick, cells, trees, configs, pixel_sizes, max_tile, season, pixel_size, sun_bin, out) -> None:
    """GL sun views vs per-face Embree ray casting at the accuracy bar; a season projected (or run)."""
    from uhi_sim.bench.throughput import run_season, run_throughput

    cells = cells or (200 if quick else 1000)
    trees = trees if trees is not None else int(round(10000 * (cells / 1000) ** 2))
    if season:
        run_season(out, cells, trees, configs, pixel_size, sun_bin, echo=click.echo)
        return
    sizes = [float(v) for v in pixel_sizes.split(",") if v.strip()]
    run_throughput(out, cells, trees, configs, sizes, sample=4000 if quick else 20000,
                   max_tile=max_tile, echo=click.echo)


def main() -> None:
    cli(prog_name="uhi-sim")


if __name__ == "__main__":
    main()
