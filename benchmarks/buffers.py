"""``python -m benchmarks.buffers``: the paper's Table 3 (orphaning vs sub-data), plus reload, instancing,
both loop orders and the shared static scene, side by side in one process.

Scenarios (the paper's section 5.1-5.2): a rolling 10 m DTM like the UK Environment Agency subset,
and two sets of tree configurations made of copies of one low-poly tree (the 390-face Quaternius
tree, ``data/trees/quaternius``), placed at random:

* ``same``: ``--configs`` configurations of ``--trees`` trees each (paper: 10 x 10,000);
* ``ascending``: ``--configs`` configurations from 100 up to ``--trees`` trees, in ascending order.

``subdata-stream`` is sub-data without the metadata pass (capacity unknown: each larger configuration
re-allocates, as the paper warns). ``persistent`` (the paper's outlook) writes each configuration into
persistently mapped buffers sized by the same metadata pass.

Every variant (strategy x order) renders every configuration at every sun position (``--suns``,
spread over a summer day) with the full frame of the pipeline (draw, probe, count, readback,
per-face sums). Reported per frame: upload, draw, probe, count, copy, readback, accumulate [ms],
FPS, process CPU time [s] (llvmpipe's rasteriser threads included), GL buffer memory [MiB].
Results go to ``outputs/bench/buffers/``: ``buffers.csv``, ``buffers.png`` and the result file
``buffers.json``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import click
import numpy as np

from benchmarks._common import QUATERNIUS, out_option, preset, quick_option, record, reports_errors
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import dsm_to_mesh
from uhi_sim.scene.instances import TreeInstances, read_tree_model
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import SunPath

#: (strategy, order, share_static) in the order they are run and reported
VARIANTS = [
    ("orphan", "configuration-major", False),
    ("subdata", "configuration-major", False),
    ("subdata-stream", "configuration-major", False),
    ("reload", "configuration-major", False),
    ("instanced", "configuration-major", False),
    ("persistent", "configuration-major", False),
    ("orphan", "time-major", False),
    ("subdata", "time-major", False),
    ("reload", "time-major", False),
    ("instanced", "time-major", False),
    ("persistent", "time-major", False),
    ("orphan", "time-major", True),
    ("instanced", "time-major", True),
]

#: the paper's Table 3 (FPS, CPU s), integrated / dedicated GPU, Algorithm 1
PAPER_TABLE3 = {
    ("subdata", "int."): (48.0840, 0.0183, 115.7615, 0.0071),
    ("subdata", "ded."): (60.4534, 0.0162, 206.0668, 0.0047),
    ("orphan", "int."): (97.3502, 0.0088, 196.1540, 0.0025),
    ("orphan", "ded."): (91.2254, 0.0108, 210.801, 0.0044),
}


def variant_name(strategy: str, order: str, share: bool) -> str:
    return f"{strategy}/{'cfg' if order == 'configuration-major' else 'time'}{'+shared' if share else ''}"


def rolling_dtm(cells: int, cell_size: float = 10.0, seed: int = 3) -> Dsm:
    """A smooth rolling terrain (a DTM like the paper's 10 m EA subset): hills of 5-40 m over 60 m."""
    rng = np.random.default_rng(seed)
    n = cells
    y, x = np.mgrid[0:n, 0:n] * cell_size
    h = 60.0 + 0.01 * x + np.zeros_like(x)
    size = n * cell_size
    for _ in range(12):
        cx, cy = rng.uniform(0, size, 2)
        sigma = rng.uniform(0.05, 0.2) * size
        h += rng.uniform(5, 40) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2))
    return Dsm(h, 400000.0, 300000.0 + size, cell_size)


def random_trees(model, dsm: Dsm, n: int, rng: np.random.Generator) -> TreeInstances:
    """``n`` copies of ``model`` at random positions on the DSM, 8-20 m tall, random rotation."""
    rows, cols = dsm.shape
    margin = 2 * dsm.cell_size
    x = rng.uniform(dsm.x0 + margin, dsm.x0 + cols * dsm.cell_size - margin, n)
    y = rng.uniform(dsm.y0 - rows * dsm.cell_size + margin, dsm.y0 - margin, n)
    c = ((x - dsm.x0) // dsm.cell_size).astype(int)
    r = ((dsm.y0 - y) // dsm.cell_size).astype(int)
    z = dsm.heights[r, c]
    height = rng.uniform(8.0, 20.0, n)
    return TreeInstances(model, np.column_stack([x, y, z]), height / model.height, rng.uniform(0, 360, n))


def summer_suns(k: int) -> SunPath:
    """``k`` sun positions across a summer day (azimuth 100-260 deg, elevation 20-60 deg), 1 h each."""
    az = np.linspace(100.0, 260.0, k) if k > 1 else np.array([180.0])
    el = 20.0 + 40.0 * np.sin(np.radians(np.linspace(15.0, 165.0, k))) if k > 1 else np.array([60.0])
    return SunPath(None, az, el, np.full(k, 800.0), np.full(k, 100.0), np.ones(k), np.ones(k, bool))


@dataclass
class Scenario:
    name: str
    terrain: object
    origin: np.ndarray
    sets: list[TreeSet]
    bounds: tuple


def make_scenarios(dsm_cells: int, configs: int, trees: int, seed: int = 7) -> tuple[Dsm, list[Scenario], object]:
    """The DTM, its mesh and the two scenarios of the paper."""
    dsm = rolling_dtm(dsm_cells)
    terrain = dsm_to_mesh(dsm)
    cx, cy = dsm.centre
    origin = np.array([cx, cy, float(np.nanmean(dsm.heights))])
    model = read_tree_model(QUATERNIUS, "y")
    rng = np.random.default_rng(seed)
    counts = {"same": [trees] * configs,
              "ascending": [int(round(v)) for v in np.linspace(min(100, trees), trees, configs)]}
    out = []
    lo = terrain.vertices.min(axis=0) - origin
    hi = terrain.vertices.max(axis=0) - origin
    hi = hi + np.array([0.0, 0.0, 25.0])  # room for the tallest tree
    for name, ns in counts.items():
        sets = [TreeSet(terrain_empty(), random_trees(model, dsm, n, rng), origin) for n in ns]
        out.append(Scenario(name, terrain, origin, sets, (lo - np.array([5.0, 5.0, 0.0]), hi + np.array([5.0, 5.0, 0.0]))))
    return dsm, out, model


def terrain_empty():
    from uhi_sim.scene.mesh import empty_mesh

    return empty_mesh()


def sums_digest(results) -> str:
    """A short hash of the per-face sun hours and direct sums of every configuration, in order: every
    variant of a scenario must give the same one (their sums are bit-identical)."""
    import hashlib

    h = hashlib.sha1()
    for r in results:
        h.update(np.ascontiguousarray(r.beam.sun_hours).tobytes())
        for key in sorted(r.beam.direct):
            h.update(np.ascontiguousarray(r.beam.direct[key]).tobytes())
    return h.hexdigest()[:12]


def run_variant(ctx, pixel_size: float, sc: Scenario, suns: SunPath, strategy: str, order: str, share: bool) -> dict:
    """Render every configuration at every sun position; time per phase, FPS, CPU, memory.

    The variant's engine borrows ``ctx`` and is made inside the timed span (its DSM upload counts in
    the wall and CPU time, not in the upload phase); ``profile``: each pass waited for, so the
    phases are the passes' own times.
    """
    from uhi_sim.effects.direct import BEAM
    from uhi_sim.passes import PassCounts, run_geometry, run_time_major
    from uhi_sim.plan import Geometry, direct_plan
    from uhi_sim.render.engine import RenderSettings, SunViewEngine

    scene = SimpleNamespace(terrain=sc.terrain, sun=suns, site=SimpleNamespace(grid_north_offset=0.0))
    # subdata: c_max from a metadata pass; subdata-stream: no metadata, the buffers grow when a larger
    # configuration arrives (a re-allocation each time)
    capacity = ((max(s.n_vertices for s in sc.sets), max(s.n_faces for s in sc.sets))
                if strategy in ("subdata", "persistent") else None)
    label, strategy = strategy, strategy.removesuffix("-stream")
    if strategy != "instanced" or share:  # the paper's data sit in NumPy arrays before the measurement starts
        from uhi_sim.render.buffers import tree_arrays

        for s in sc.sets:
            tree_arrays(s, sc.origin, 1 + sc.terrain.n_faces, with_instances=strategy != "instanced")
    for s in sc.sets:  # the per-face sums' normals (kept on each TreeSet), before the measurement starts
        _ = s.normals
    # the runs' own passes: a plan of effect direct over the sun positions, one geometry per configuration
    plan = direct_plan(suns, 0.0, sc.bounds, sc.terrain.n_faces)
    geometries = [Geometry(f"c{i}", f"configuration {i}", ts, sun=True,
                           beam_weights={BEAM: np.ones(len(suns))}) for i, ts in enumerate(sc.sets)]
    passes = PassCounts()
    results: dict = {}
    w0, c0 = time.perf_counter(), time.process_time()
    with SunViewEngine(sc.terrain, sc.origin, RenderSettings(pixel_size), strategy, capacity, ctx=ctx,
                       profile=True) as gl:
        gl.reset_times()  # the DSM's upload: in the wall time, not in the upload phase
        t = gl.times
        peak = gl.store.buffer_bytes
        if order == "configuration-major":
            for g in geometries:
                gl.load(g.trees)
                peak = max(peak, gl.store.buffer_bytes)
                results[g.key] = run_geometry(gl, scene, plan, g, counts=passes)
        else:
            results = run_time_major(plan, gl, scene, geometries, share_static=share, counts=passes)
            peak = max(peak, gl.store.buffer_bytes + passes.resident_bytes)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        stats = gl.stats
        counters = {"orphans": stats.orphans, "reallocations": stats.reallocations, "reloads": stats.reloads,
                    "uploaded_mib": stats.bytes_uploaded / 2 ** 20}
    frames = t.frames
    row = {"scenario": sc.name, "variant": variant_name(label, order, share), "strategy": label,
           "order": order, "share_static": share, "frames": frames, "fps": frames / wall,
           "cpu_s_per_frame": cpu / frames, "wall_s": wall, "buffer_mib": peak / 2 ** 20, **counters,
           "sums_digest": sums_digest([results[g.key] for g in geometries])}
    for k, v in t.phases().items():
        row[f"{k}_ms"] = 1e3 * v / frames
    frame_ms = 1e3 * wall / frames
    row["frame_ms"] = frame_ms
    row["non_draw_share"] = (row["setup_ms"] + row["count_ms"] + row["readback_ms"] + row["accumulate_ms"]) / frame_ms
    return row


def instancing_memory(ctx, model, n: int = 10000) -> dict:
    """GL buffer bytes of ``n`` copies of ``model``: merged (orphan) vs instanced (the trees' own
    buffers: one resident configuration of each strategy; the DSM under them is not counted)."""
    from uhi_sim.render.engine import RenderSettings, SunViewEngine

    dsm = rolling_dtm(100)
    rng = np.random.default_rng(1)
    ts = TreeSet(terrain_empty(), random_trees(model, dsm, n, rng), np.array([*dsm.centre, 60.0]))
    out = {"trees": n, "faces_per_tree": model.mesh.n_faces}
    for name, strategy in (("merged", "orphan"), ("instanced", "instanced")):
        with (SunViewEngine(dsm_to_mesh(dsm), ts.origin, RenderSettings(1.0), strategy, ctx=ctx) as gl,
              gl.resident([ts]) as (tb,)):
            out[f"{name}_bytes"] = tb.nbytes
    out["ratio"] = out["merged_bytes"] / out["instanced_bytes"]
    return out


COLUMNS = ["scenario", "variant", "frames", "fps", "cpu_s_per_frame", "frame_ms", "upload_ms", "render_ms", "probe_ms",
           "count_ms", "copy_ms", "readback_ms", "accumulate_ms", "setup_ms", "non_draw_share", "buffer_mib",
           "orphans", "reallocations", "reloads", "uploaded_mib", "sums_digest"]


def format_rows(rows: list[dict]) -> str:
    head = (f"{'scenario':<10} {'variant':<22} {'FPS':>7} {'CPU s':>7} {'upload':>7} {'draw':>7} {'probe':>6} "
            f"{'count':>6} {'copy':>5} {'read':>5} {'accum':>6} {'MiB':>8} {'realloc':>7}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['scenario']:<10} {r['variant']:<22} {r['fps']:7.2f} {r['cpu_s_per_frame']:7.3f} "
                     f"{r['upload_ms']:7.1f} {r['render_ms']:7.1f} {r['probe_ms']:6.1f} {r['count_ms']:6.1f} "
                     f"{r['copy_ms']:5.1f} {r['readback_ms']:5.1f} {r['accumulate_ms']:6.1f} {r['buffer_mib']:8.1f} "
                     f"{r['reallocations']:7d}")
    lines.append("(per frame [ms] unless noted; CPU s = process CPU time per frame, llvmpipe threads included)")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    names = list(dict.fromkeys(r["variant"] for r in rows))
    x = np.arange(len(names))
    for k, sc in enumerate(("same", "ascending")):
        sel = {r["variant"]: r for r in rows if r["scenario"] == sc}
        axes[0].bar(x + (k - 0.5) * 0.4, [sel[n]["fps"] if n in sel else 0 for n in names], 0.4, label=sc)
        axes[2].bar(x + (k - 0.5) * 0.4, [sel[n]["buffer_mib"] if n in sel else 0 for n in names], 0.4, label=sc)
    axes[0].set_ylabel("frames per second")
    axes[2].set_ylabel("peak GL buffer memory [MiB]")
    axes[2].set_yscale("log")
    same = [next(r for r in rows if r["scenario"] == "same" and r["variant"] == n) for n in names]
    bottom = np.zeros(len(names))
    for phase in ("upload", "render", "probe", "count", "copy", "readback", "accumulate", "setup"):
        vals = np.array([r[f"{phase}_ms"] for r in same])
        axes[1].bar(x, vals, 0.6, bottom=bottom, label=phase)
        bottom += vals
    axes[1].set_ylabel("ms per frame (same-size scenario)")
    for ax in axes:
        ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
        ax.legend(fontsize=7, loc="upper left", framealpha=0.8)
    fig.suptitle("benchmarks.buffers: strategies x orders (llvmpipe)" if rows else "")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_bench(out_dir: Path, dsm_cells: int, configs: int, trees: int, suns: int, pixel_size: float,
              variants: list[tuple] | None = None, reps: int = 1, echo=print) -> dict:
    """Run every variant on both scenarios; write CSV, JSON and PNG to ``out_dir``."""
    import pandas as pd

    from uhi_sim.render.context import describe, gl_context

    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    dsm, scenarios, model = make_scenarios(dsm_cells, configs, trees)
    sun = summer_suns(suns)
    echo(f"DTM {dsm.shape[0]} x {dsm.shape[1]} cells at {dsm.cell_size:g} m ({scenarios[0].terrain.n_faces} faces); "
         f"tree model {model.mesh.n_faces} faces; configurations {configs} x up to {trees} trees "
         f"({max(s.n_faces for s in scenarios[0].sets)} tree faces); {suns} sun positions; pixel {pixel_size} m "
         f"(set-up {time.perf_counter() - t0:.1f} s)")
    rows = []
    with gl_context() as ctx:
        renderer_name = describe(ctx)
        mem = instancing_memory(ctx, model)
        echo(f"instancing memory: {mem['trees']} x {mem['faces_per_tree']}-face tree: merged "
             f"{mem['merged_bytes'] / 2**20:.1f} MiB, instanced {mem['instanced_bytes'] / 2**10:.1f} KiB "
             f"({mem['ratio']:.0f}x less)")
        sc0 = scenarios[0]
        i0 = sc0.sets[0].instances
        few = TreeInstances(i0.model, i0.xyz[:20], i0.scale[:20], i0.rotation[:20])
        small = Scenario("warm-up", sc0.terrain, sc0.origin, [TreeSet(terrain_empty(), few, sc0.origin)], sc0.bounds)
        for strategy, order, share in variants or VARIANTS:  # compile every shader path once, untimed
            run_variant(ctx, pixel_size, small, summer_suns(1), strategy, order, share)
        for sc in scenarios:
            best: dict[str, dict] = {}
            for rep in range(reps):  # round robin; the machine is shared, so each variant's best repetition
                for strategy, order, share in variants or VARIANTS:
                    row = run_variant(ctx, pixel_size, sc, sun, strategy, order, share)
                    row["reps"] = reps
                    if row["variant"] not in best or row["fps"] > best[row["variant"]]["fps"]:
                        best[row["variant"]] = row
                    echo(f"  {sc.name:<10} {row['variant']:<22} {row['fps']:7.2f} FPS (repetition {rep + 1})")
            rows.extend(best.values())
            for s in sc.sets:  # free the scenario's CPU copies before the next one
                s.__dict__.pop("_upload_cache", None)
                s.__dict__.pop("_bench_normals", None)
    table = pd.DataFrame(rows)
    table[COLUMNS].to_csv(out_dir / "buffers.csv", index=False, float_format="%.6g")
    params = {"reps": reps, "dsm_cells": dsm_cells, "cell_size_m": dsm.cell_size,
              "terrain_faces": scenarios[0].terrain.n_faces, "configs": configs, "trees": trees, "suns": suns,
              "pixel_size_m": pixel_size, "tree_faces": model.mesh.n_faces,
              "variants": [variant_name(*v) for v in variants or VARIANTS]}
    meta = {"renderer": renderer_name, **params, "instancing_memory": mem,
            "paper_table3": {f"{k[0]} {k[1]}": v for k, v in PAPER_TABLE3.items()}, "rows": rows}
    record(out_dir, "buffers", params, meta, gl_renderer=renderer_name)
    plot(rows, out_dir / "buffers.png")
    echo("")
    echo(format_rows(rows))
    echo("")
    echo(paper_comparison(rows))
    for sc in scenarios:  # every variant must give the same sums, bit for bit
        digests = {r["sums_digest"] for r in rows if r["scenario"] == sc.name}
        echo(f"{sc.name}: every variant's per-face sums identical: {'yes' if len(digests) == 1 else 'NO'}"
             + ("" if len(digests) == 1 else f" ({len(digests)} different)"))
    echo(f"\nrenderer: {renderer_name}\nwrote {out_dir / 'buffers.csv'}, buffers.json, buffers.png")
    return meta


def paper_comparison(rows: list[dict]) -> str:
    """Our orphan / sub-data rows (time-major, as the paper measured) beside the paper's Table 3."""
    def get(sc, v):
        return next((r for r in rows if r["scenario"] == sc and r["variant"] == v), None)

    lines = [f"{'':<28} {'same FPS':>9} {'same CPU':>9} {'asc FPS':>9} {'asc CPU':>9}"]
    for (strategy, gpu), vals in PAPER_TABLE3.items():
        lines.append(f"paper {strategy:<8} {gpu:<13} {vals[0]:9.2f} {vals[1]:9.4f} {vals[2]:9.2f} {vals[3]:9.4f}")
    for v in ("subdata/time", "orphan/time", "reload/time", "instanced/time", "persistent/time", "orphan/time+shared",
              "instanced/time+shared", "orphan/cfg", "instanced/cfg"):
        a, b = get("same", v), get("ascending", v)
        if a is None or b is None:
            continue
        lines.append(f"ours  {v:<22} {a['fps']:9.2f} {a['cpu_s_per_frame']:9.4f} {b['fps']:9.2f} "
                     f"{b['cpu_s_per_frame']:9.4f}")
    return "\n".join(lines)


PRESETS = {"quick": dict(dsm_cells=100, configs=4, trees=1000, suns=2, pixel_size=4.0, reps=2),
           "full": dict(dsm_cells=200, configs=10, trees=10000, suns=2, pixel_size=2.0, reps=1)}



@click.command("buffers")
@quick_option("small sizes (about a minute on 2 cores); default: the paper's sizes")
@click.option("--dsm-cells", type=int, help="DTM side [cells of 10 m] (quick 100, full 200).")
@click.option("--configs", type=int, help="Configurations per scenario (quick 4, full 10).")
@click.option("--trees", type=int, help="Trees per configuration, the largest in 'ascending' (quick 1000, full 10000).")
@click.option("--suns", type=int, help="Sun positions per configuration (quick 2, full 2).")
@click.option("--pixel-size", type=float, help="[m] sun-view pixel (quick 4, full 2).")
@click.option("--reps", type=int, help="Repetitions, round robin; each variant's best counts (quick 2, full 1).")
@click.option("--only", multiple=True, help="Run only these variants, e.g. 'orphan/cfg' (repeatable).")
@out_option("buffers")
@reports_errors
def command(quick, dsm_cells, configs, trees, suns, pixel_size, reps, only, out) -> None:
    """Table 3 of the paper and beyond: orphan / subdata / reload / instanced x both loop orders."""
    opts = preset(PRESETS["quick" if quick else "full"], dsm_cells=dsm_cells, configs=configs, trees=trees,
                  suns=suns, pixel_size=pixel_size, reps=reps)
    variants = [v for v in VARIANTS if not only or variant_name(*v) in only]
    if not variants:
        raise click.BadParameter(f"no variant matches; choose from {', '.join(variant_name(*v) for v in VARIANTS)}",
                                 param_hint="--only")
    run_bench(out, variants=variants, echo=click.echo, **opts)


if __name__ == "__main__":
    command()
