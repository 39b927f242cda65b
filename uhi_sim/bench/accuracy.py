"""``uhi-sim bench accuracy``: what accuracy costs in time (a user command).

On a synthetic scene with hills, buildings and trees (:func:`~uhi_sim.validation.scenes.synthetic_scene`),
over one clear day, each accuracy knob is swept on its own from the baseline (pixel 0.5 m, refine 4,
step 30 min; refinement of the faces cell values come from, as in a run without ``output.faces``):

* ``pixel_size`` [m]: the sun view's ground pixel (``render.pixel_size``);
* ``refine`` [-]: how much finer the view for faces under ``refine_below`` pixels is (``render.refine``);
* ``step``: the time step of the period (``period.step``);
* ``sun_bin`` [deg]: sun-direction bins (``render.sun_bin``). Binning only merges steps of different
  days, so the day is scored the way a season run renders it: the whole season (June-August at the
  step) is binned with :func:`~uhi_sim.sun.bin_sun_directions`, each of the day's steps is rendered at
  its season bin's representative and keeps its own cosine and weights, and the season's render
  count is the number of bins.

Every configuration is scored against one reference: the Embree ray caster (64 rays per face) at
a 5 min step, on the cells' own faces. Errors are per cell (the model's output) over the day: mean
absolute error of sun hours [h] and of direct irradiation [Wh m-2], and the share of cells off by
more than 5 % of their reference value. Time is the wall time per sun position of the frame loop
(render, read back, accumulate), measured side by side for every pixel size and refinement on the
same positions (the fastest of a few rounds), and, extrapolated from it, a season: the number of
renders from June to August at the configuration's step (its sun-up positions, or with ``sun_bin``
its bins) times the time per position.
That extrapolation is stated as such in the table. ``--quick`` runs a smaller scene, fewer values
and 16 rays per face in the reference, in about a minute.

Writes ``accuracy.csv``, ``accuracy.png`` and the result file ``accuracy.json``
(:func:`~uhi_sim.bench.results.write_result`: machine, commit, date, the plan and the rows).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from uhi_sim.bench.results import write_result
from uhi_sim.config import Period, Render
from uhi_sim.exposure import FaceAccumulator, cell_values
from uhi_sim.render.context import describe, gl_context
from uhi_sim.scene.mesh import TOP
from uhi_sim.sun import SiteInfo, SunBins, SunPath, bin_sun_directions, solar_path
from uhi_sim.validation.compare import embree_lit, gl_lit
from uhi_sim.validation.scenes import synthetic_scene

SITE = SiteInfo(52.0, 0.0, 20.0)  #: a mid-latitude site (London's latitude)
DAY = "2026-06-21"
SEASON = ("2026-06-01", "2026-09-01")  #: June-August, for the extrapolated season time
BASELINE = {"pixel_size": 0.5, "refine": 4, "step": "30min", "sun_bin": 0.0}
#: what this benchmark recommends (the README's recommendation), scored on its own row, and once
#: more without sun bins (row ``rec_unbinned``)
RECOMMENDED = {"pixel_size": 1.0, "refine": 4, "step": "10min", "sun_bin": 1.0}


@dataclass
class Plan:
    """Scene size and the values each knob takes."""

    size: float
    n_trees: int
    n_buildings: int
    reference_step: str
    samples: int
    pixel_size: tuple[float, ...]
    refine: tuple[int, ...]
    step: tuple[str, ...]
    sun_bin: tuple[float, ...]
    timing_rounds: int = 3


FULL = Plan(120.0, 300, 8, "5min", 64, (2.0, 1.0, 0.7, 0.5, 0.35, 0.25), (1, 2, 4, 8),
            ("2h", "1h", "30min", "20min", "10min"), (0.5, 1.0, 2.0, 4.0))
QUICK = Plan(60.0, 40, 4, "5min", 16, (1.0, 0.5, 0.25), (1, 4), ("2h", "1h", "30min", "10min"),
             (0.5, 1.0, 2.0, 4.0), timing_rounds=2)


@dataclass
class Row:
    knob: str
    pixel_size: float
    refine: int
    step: str
    sun_bin: float
    positions: int
    mae_sun_hours: float
    mae_direct: float
    mae_direct_rel: float
    cells_off_5pct: float
    bias_sun_hours: float
    ms_per_position: float
    season_positions: int
    season_renders: int
    bin_max_deg: float
    season_min: float
    refined_per_position: float
    fine_pixels_per_position: float
    pixels_per_position: float


def day_path(step: str) -> SunPath:
    day = pd.Timestamp(DAY, tz="UTC")
    p = Period(start=day, end=day + pd.Timedelta("1D"), step=step)
    return solar_path(p.start, p.end, p.step, SITE)


def season_path(step: str) -> SunPath:
    """The sun June-August at ``step``."""
    a, b = (pd.Timestamp(t, tz="UTC") for t in SEASON)
    p = Period(start=a, end=b, step=step)
    return solar_path(p.start, p.end, p.step, SITE)


def season_positions(step: str) -> int:
    """Sun-up positions June-August at ``step`` (for the season extrapolation)."""
    return int(season_path(step).up.sum())


def season_views(path: SunPath, step: str, sun_bin: float) -> tuple[np.ndarray, SunBins]:
    """Where a season run with ``render.sun_bin`` renders the sun-up steps of ``path`` (a day of the season).

    Parameters
    ----------
    path : SunPath
        A day inside :data:`SEASON` at ``step`` (its interval midpoints are the season's).
    step : str
        The time step (``period.step``).
    sun_bin : float
        [deg] bin size.

    Returns
    -------
    views : (k, 3) float64
        For each sun-up step of ``path``, the representative of its bin among the season's bins.
    bins : SunBins
        The season's bins (their number is the season's sun renders).
    """
    season = season_path(step)
    up = np.flatnonzero(season.up)
    bins = bin_sun_directions(season.directions()[up], sun_bin, weights=season.hours[up])
    at = season.times.get_indexer(path.times[path.up])
    pos = np.searchsorted(up, at)
    if (at < 0).any() or not np.array_equal(up[np.minimum(pos, len(up) - 1)], at):
        raise ValueError("the day's sun-up steps are not steps of the season")
    return bins.directions[bins.index[pos]], bins


def cell_sums(terrain, faces: np.ndarray, lit: np.ndarray, path: SunPath, shape) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell sun hours [h] and direct irradiation [Wh m-2] from per-position sunlit fractions of ``faces``."""
    up = np.flatnonzero(path.up)
    dirs = path.directions()[up]
    normals = terrain.normals[faces]
    acc = FaceAccumulator.zeros(len(faces))
    for i, k in enumerate(up):
        acc.add(lit[i], normals @ dirs[i], float(path.dni[k]), float(path.hours[k]))
    full = np.zeros((2, terrain.n_faces))
    full[0, faces], full[1, faces] = acc.sun_hours, acc.direct
    return cell_values(terrain, full[0], shape), cell_values(terrain, full[1], shape)


def score(sun: np.ndarray, direct: np.ndarray, ref_sun: np.ndarray, ref_direct: np.ndarray) -> dict:
    ok = np.isfinite(ref_sun)
    d_sun, d_dir = (sun - ref_sun)[ok], (direct - ref_direct)[ok]
    floor_sun = 0.05 * np.nanmean(ref_sun)  # cells with (almost) no sun: judged against 5 % of the mean
    floor_dir = 0.05 * np.nanmean(ref_direct)
    off = (np.abs(d_sun) > 0.05 * np.maximum(ref_sun[ok], floor_sun)) | \
          (np.abs(d_dir) > 0.05 * np.maximum(ref_direct[ok], floor_dir))
    return {"mae_sun_hours": float(np.abs(d_sun).mean()), "mae_direct": float(np.abs(d_dir).mean()),
            "mae_direct_rel": float(np.abs(d_dir).mean() / np.nanmean(ref_direct)),
            "cells_off_5pct": float(off.mean()), "bias_sun_hours": float(d_sun.mean())}


def time_per_position(ctx, scene, combos, rounds: int, echo=print) -> dict[tuple[float, int], float]:
    """[s] frame-loop time per sun position of each (pixel_size, refine), measured side by side.

    Every combination renders the same sun positions (every 4th of the day's half-hourly ones), in
    turn, ``rounds`` times; the fastest round counts (the machine is shared: the minimum is the
    least disturbed). The time step does not change the time per position, only their number.
    """
    path = day_path(BASELINE["step"])
    dirs = path.directions()[path.up][::4]
    best: dict[tuple[float, int], float] = {}
    order = sorted(combos)
    for _ in range(rounds):
        for pixel, refine in order:
            _, times = gl_lit(scene.terrain, scene.trees, scene.origin, dirs, Render(pixel_size=pixel, refine=refine),
                              faces=np.zeros(0, dtype=np.int64), ctx=ctx, all_faces=False)
            per = times["wall_s"] / len(dirs)
            best[(pixel, refine)] = min(best.get((pixel, refine), np.inf), per)
    echo("time per sun position (fastest of %d rounds over %d positions): " % (rounds, len(dirs))
         + ", ".join(f"{p:g} m/x{r}: {1000 * best[(p, r)]:.0f} ms" for p, r in order))
    return best


def configurations(plan: Plan) -> list[tuple[str, dict]]:
    """(knob, settings) for every swept value; the baseline once, under the knob 'baseline'; last the
    recommendation without sun bins ('rec_unbinned') and with them ('recommended')."""
    out = [("baseline", dict(BASELINE))]
    for knob in ("pixel_size", "refine", "step", "sun_bin"):
        for v in getattr(plan, knob):
            cfg = {**BASELINE, knob: v}
            if cfg != BASELINE:
                out.append((knob, cfg))
    out.append(("rec_unbinned", {**RECOMMENDED, "sun_bin": 0.0}))
    out.append(("recommended", dict(RECOMMENDED)))
    return out


def run_bench(plan: Plan, out_dir: Path, echo=print, command: str | None = None) -> pd.DataFrame:
    """Score every configuration of ``plan`` against the reference; write the CSV, PNG and result file
    (``command``: the command line recorded in it)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scene = synthetic_scene(size=plan.size, n_trees=plan.n_trees, n_buildings=plan.n_buildings)
    terrain, shape = scene.terrain, scene.dsm.shape
    faces = np.flatnonzero(terrain.kind == TOP)
    mesh = scene.mesh
    echo(f"scene: {plan.size:g} m, {plan.n_buildings} buildings, {plan.n_trees} trees; {terrain.n_faces} DSM faces "
         f"+ {scene.trees.n_faces} tree faces; {DAY}, {SITE.latitude:g} N")
    ref_path = day_path(plan.reference_step)
    t0 = time.perf_counter()
    ref_lit = embree_lit(mesh, ref_path.directions()[ref_path.up], plan.samples, faces=faces)
    echo(f"reference: Embree, {plan.samples} rays per face, step {plan.reference_step} "
         f"({int(ref_path.up.sum())} positions), {time.perf_counter() - t0:.0f} s")
    ref_sun, ref_direct = cell_sums(terrain, faces, ref_lit, ref_path, shape)
    rows: list[Row] = []
    with gl_context() as ctx:
        renderer_name = describe(ctx)
        echo(f"renderer: {renderer_name}")
        confs = configurations(plan)
        speed = time_per_position(ctx, scene, {(c["pixel_size"], c["refine"]) for _, c in confs}, plan.timing_rounds,
                                  echo)
        base_sun = None
        for knob, c in confs:
            path = day_path(c["step"])
            dirs = path.directions()[path.up]
            n_season = season_positions(c["step"])
            views, inverse, n_renders, max_dev = dirs, None, n_season, 0.0
            if c["sun_bin"]:  # render each season bin the day falls in once, at its representative
                rep_dirs, bins = season_views(path, c["step"], c["sun_bin"])
                views, inverse = np.unique(rep_dirs, axis=0, return_inverse=True)
                n_renders, max_dev = len(bins), bins.max_deviation
            lit, times = gl_lit(terrain, scene.trees, scene.origin, views,
                                Render(pixel_size=c["pixel_size"], refine=c["refine"]), faces=faces, ctx=ctx,
                                all_faces=False)  # cell values only, like a run without output.faces
            if inverse is not None:  # each step: its bin's lit fractions, none where its own n.s <= 0
                lit = lit[inverse.reshape(-1)] * (dirs @ terrain.normals[faces].T > 0)
            sun, direct = cell_sums(terrain, faces, lit, path, shape)
            base_sun = sun if base_sun is None else base_sun
            k = len(views)
            per = speed[(c["pixel_size"], c["refine"])]
            rows.append(Row(knob, c["pixel_size"], c["refine"], c["step"], c["sun_bin"], len(dirs),
                            **score(sun, direct, ref_sun, ref_direct), ms_per_position=1000 * per,
                            season_positions=n_season, season_renders=n_renders, bin_max_deg=max_dev,
                            season_min=per * n_renders / 60,
                            refined_per_position=times["refined_faces"] / k,
                            fine_pixels_per_position=times["fine_pixels"] / k,
                            pixels_per_position=times["pixels"] / k))
            r = rows[-1]
            echo(f"  {knob:<12} pixel {r.pixel_size:<4g} refine {r.refine} step {r.step:<6} bin {r.sun_bin:g} "
                 f"MAE {r.mae_sun_hours:.3f} h, {100 * r.cells_off_5pct:.1f}% off; "
                 f"{n_renders} season renders; vs baseline MAE {np.nanmean(np.abs(sun - base_sun)):.3f} h"
                 + (f"; steps <= {max_dev:.2f} deg from their view" if c["sun_bin"] else ""))
    table = pd.DataFrame([asdict(r) for r in rows])
    table.to_csv(out_dir / "accuracy.csv", index=False, float_format="%.5g")
    write_result(out_dir / "accuracy.json", "accuracy",
                 {"plan": asdict(plan), "baseline": BASELINE, "recommended": RECOMMENDED, "site": asdict(SITE),
                  "day": DAY, "season": SEASON},
                 {"rows": table.to_dict(orient="records"), "reference_mean_sun_hours": float(np.nanmean(ref_sun))},
                 gl_renderer=renderer_name, command=command)
    plot(table, out_dir / "accuracy.png", f"Embree, {plan.reference_step} step")
    echo("")
    echo(format_table(table, ref_sun))
    echo("")
    echo("season time = measured time per sun position x renders June-August at that step (sun-up positions, "
         "or with sun_bin the season's bins; an extrapolation, not a measured season run); one tree configuration")
    echo(f"wrote {out_dir}/accuracy.csv, accuracy.json, accuracy.png")
    return table


def format_table(table: pd.DataFrame, ref_sun: np.ndarray | None = None) -> str:
    head = (f"{'knob':<12} {'pixel [m]':>9} {'refine':>6} {'step':>6} {'bin [deg]':>9} {'MAE sun [h]':>11} "
            f"{'MAE direct':>10} {'(% mean)':>8} {'off >5%':>7} {'ms/pos':>7} {'renders':>7} {'season [min]':>12}")
    lines = [head, "-" * len(head)]
    for r in table.itertuples():
        lines.append(f"{r.knob:<12} {r.pixel_size:>9g} {r.refine:>6d} {r.step:>6} {r.sun_bin:>9g} "
                     f"{r.mae_sun_hours:>11.3f} {r.mae_direct:>10.1f} {100 * r.mae_direct_rel:>7.2f}% "
                     f"{100 * r.cells_off_5pct:>6.1f}% {r.ms_per_position:>7.0f} {r.season_renders:>7d} "
                     f"{r.season_min:>12.1f}")
    if ref_sun is not None:
        lines.append(f"(reference mean sun hours per cell: {np.nanmean(ref_sun):.2f} h; direct in Wh m-2)")
    return "\n".join(lines)


def plot(table: pd.DataFrame, path: Path, reference: str = "Embree") -> None:
    base = table[table["knob"] == "baseline"].iloc[0]
    fig = Figure(figsize=(11, 4.2), dpi=120)  # no pyplot: no GUI backend, no global state
    axes = fig.subplots(1, 2)
    for ax, col, label in ((axes[0], "mae_sun_hours", "MAE sun hours per cell [h]"),
                           (axes[1], "cells_off_5pct", "cells off by > 5 % [-]")):
        for knob, marker in (("pixel_size", "o"), ("refine", "s"), ("step", "^"), ("sun_bin", "v")):
            t = pd.concat([table[table["knob"] == knob], table[table["knob"] == "baseline"]])
            t = t.sort_values("season_min")
            ax.plot(t["season_min"], t[col], marker + "-", label=knob)
            for r in t.itertuples():
                val = {"pixel_size": f"{r.pixel_size:g} m", "refine": f"x{r.refine}", "step": r.step,
                       "sun_bin": f"{r.sun_bin:g} deg"}[knob]
                ax.annotate(val, (r.season_min, getattr(r, col)), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        ax.plot([base["season_min"]], [base[col]], "k*", ms=12, label="baseline")
        for knob, style, name in (("rec_unbinned", "rs", "1 m, x4, 10 min"),
                                  ("recommended", "rD", "recommended (1 m, x4, 10 min, 1 deg sun bins)")):
            rec = table[table["knob"] == knob]
            if len(rec):
                ax.plot(rec["season_min"], rec[col], style, ms=8, label=name,
                        mfc="none" if knob != "recommended" else None)
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("wall time for a season (June-August), extrapolated [min]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"uhi-sim bench accuracy: error against the reference ({reference}) vs time; one knob at a time")
    fig.tight_layout()
    fig.savefig(path)
