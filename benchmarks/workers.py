"""``python -m benchmarks.workers``: one run in one process against the same run on N worker processes.

The scene is :mod:`benchmarks.throughput`'s city (``--cells`` x ``--cells`` at 1 m, ``--configs`` plans of
``--trees`` instanced Quaternius trees) over ``--days`` days hourly from 21 June, with the season's
render settings (time-major, shared static scene, ``render.sun_bin``) unless ``--order`` says
otherwise. Each variant runs the whole pipeline (``uhi_sim.run.run``: prepare, renders, NetCDF,
ranking) into the same folder, in turn, ``--reps`` times with the order of the variants rotated
each repetition (the machine's speed drifts); wall times are medians. The NetCDF files of every
variant are checked equal to the byte.

Writes ``workers.csv`` (one row per run), ``workers.png`` and the result file ``workers.json``
under ``--out``.
"""

from __future__ import annotations

import hashlib
import statistics
import time
from pathlib import Path

import click

from benchmarks._common import out_option, preset, quick_option, record, reports_errors

#: phases summed in the table (time [s], over the worker processes when there are several)
PHASES = ("prepare", "workers start", "worker prepare", "upload", "setup", "render", "probe", "count", "readback", "accumulate", "copy",
          "ranking+maps")

FULL = dict(cells=1000, trees=10000, configs=4, days=3, pixel_size=0.3, sun_bin=4.0, reps=2)
QUICK = dict(cells=300, trees=900, configs=4, days=1, pixel_size=0.5, sun_bin=4.0, reps=1)


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.nc"))}


def run_bench(out_dir: Path, workers: list[int], order: str = "time-major", echo=print, **opts) -> dict:
    """Run the variants (one process, then ``--workers n`` for each n) and report; see the module."""
    import pandas as pd

    from benchmarks.throughput import write_city_project
    from uhi_sim.config import load_config
    from uhi_sim.run import run
    from uhi_sim.workers import Workers

    o = {**FULL, **opts}
    out_dir.mkdir(parents=True, exist_ok=True)
    start = "2026-06-21T00:00:00Z"
    end = (pd.Timestamp(start) + pd.Timedelta(days=o["days"])).strftime("%Y-%m-%dT%H:%M:%SZ")
    render = {"pixel_size": o["pixel_size"], "refine": 1, "max_tile": 8192, "order": order,
              "share_static": order == "time-major", "sun_bin": o["sun_bin"]}
    path = write_city_project(out_dir / "city", o["cells"], o["trees"], o["configs"],
                              {"start": start, "end": end, "step": "1h"}, render, "workers")
    config = load_config(path)
    echo(f"benchmarks.workers: {path} ({o['configs']} configurations x {o['trees']} trees, {o['cells']} x {o['cells']} m, "
         f"{o['days']} days hourly, pixel {o['pixel_size']} m, sun_bin {o['sun_bin']:g} deg, {order}"
         + (", static scene shared" if render["share_static"] else "") + f"; {o['reps']} repetitions)")
    variants = [0, *workers]  # 0: in this process
    rows, digests = [], {}
    for rep in range(o["reps"]):
        k = rep % len(variants)
        for n in variants[k:] + variants[:k]:
            label = "one process" if n == 0 else f"--workers {n}"
            t0 = time.perf_counter()
            summary = run(config, progress=False, echo=lambda *a, **k: None, warn=lambda m: None,
                          workers=Workers(n=n) if n else None)
            wall = time.perf_counter() - t0
            digests[label] = _digests(config.output_dir)
            row = {"variant": label, "workers": n, "rep": rep, "wall_s": wall, "renders": summary.renders,
                   **{f"{p}_s": summary.phases.get(p, 0.0) for p in PHASES}}
            rows.append(row)
            echo(f"  rep {rep + 1}: {label:<12s} {wall:7.1f} s wall, {summary.renders} renders, "
                 f"render phase {row['render_s']:.1f} s (summed)")
    labels = list(dict.fromkeys(r["variant"] for r in rows))
    reference = digests[labels[0]]
    identical = all(d == reference for d in digests.values())
    if not identical:
        raise AssertionError(f"the variants wrote different NetCDF files: {digests}")
    table = []
    base = statistics.median(r["wall_s"] for r in rows if r["workers"] == 0)
    for label in labels:
        mine = [r for r in rows if r["variant"] == label]
        wall = statistics.median(r["wall_s"] for r in mine)
        table.append({"variant": label, "workers": mine[0]["workers"], "wall_s": wall, "speedup": base / wall,
                      **{f"{p}_s": statistics.median(r[f"{p}_s"] for r in mine) for p in PHASES}})
    res = {"options": {**o, "order": order, "workers": workers}, "config": str(path), "runs": rows,
           "table": table, "identical_netcdf": identical, "renderer": summary.renderer}
    pd.DataFrame(rows).to_csv(out_dir / "workers.csv", index=False, float_format="%.4f")
    record(out_dir, "workers", res["options"], res, gl_renderer=summary.renderer)
    plot(table, out_dir / "workers.png")
    echo("")
    shown = [p for p in PHASES if any(t[p + "_s"] >= 0.05 for t in table)]
    echo(f"{'variant':<12s} {'wall [s]':>9s} {'speed-up':>9s}  " + " ".join(f"{p:>{max(8, len(p))}s}" for p in shown))
    for t in table:
        echo(f"{t['variant']:<12s} {t['wall_s']:9.1f} {t['speedup']:8.2f}x  "
             + " ".join(f"{t[p + '_s']:{max(8, len(p))}.1f}" for p in shown))
    echo(f"(phases: medians of each run's time per phase, summed over its worker processes; NetCDF files "
         f"identical across variants: {identical}; renderer: {summary.renderer})")
    echo(f"wrote {out_dir}/workers.csv, workers.json, workers.png")
    return res


def plot(table: list[dict], path: Path) -> None:
    """Left: wall time per variant; right: the phases each variant spent, summed over its processes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [t["variant"] for t in table]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.bar(labels, [t["wall_s"] for t in table], color="#4c72b0")
    for i, t in enumerate(table):
        a.annotate(f"{t['speedup']:.2f}x", (i, t["wall_s"]), ha="center", va="bottom")
    a.set_ylabel("wall time [s] (median)")
    a.set_title("the run, end to end")
    bottom = [0.0] * len(table)
    colours = plt.get_cmap("tab20").colors
    for i, p in enumerate(PHASES):
        vals = [t[p + "_s"] for t in table]
        if not any(vals):
            continue
        b.bar(labels, vals, bottom=bottom, label=p, color=colours[i % len(colours)])
        bottom = [x + v for x, v in zip(bottom, vals)]
    b.set_ylabel("time [s], summed over processes")
    b.set_title("where the time went")
    b.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@click.command("workers")
@quick_option("a 300 x 300 m city, one day (about a minute); default 1000 x 1000 m, 3 days")
@click.option("--workers", "workers", default="1,2", show_default=True, help="Worker counts to compare with one process.")
@click.option("--order", type=click.Choice(["time-major", "configuration-major"]), default="time-major",
              show_default=True, help="render.order (time-major shares the static scene, as the season does).")
@click.option("--cells", type=int, help="City side [1 m cells].")
@click.option("--trees", type=int, help="Trees per configuration.")
@click.option("--configs", type=int, help="Configurations.")
@click.option("--days", type=int, help="Days simulated, hourly.")
@click.option("--reps", type=int, help="Repetitions (the order of the variants rotated each time).")
@out_option("workers")
@reports_errors
def command(quick, workers, order, cells, trees, configs, days, reps, out) -> None:
    """One run in one process against the same run on N worker processes (uhi-sim run --workers N)."""
    opts = preset(QUICK if quick else FULL, cells=cells, trees=trees, configs=configs, days=days, reps=reps)
    try:
        counts = [int(n) for n in workers.split(",")]
    except ValueError:
        raise click.BadParameter(f"{workers!r} is not a comma-separated list of worker counts", param_hint="--workers")
    run_bench(out, counts, order=order, echo=click.echo, **opts)


if __name__ == "__main__":
    command()
