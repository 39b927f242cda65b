"""``python -m benchmarks.frame``: where one sun view's time goes, with ablations, side by side in one process.

On a run configuration (default ``configs/demo.yaml``: 80k DSM faces, 30 trees, 0.5 m pixels), for a
spread of its sun positions, each repetition times, interleaved:

* ``frame``: the production frame (draw, probe, count, readback) plus the per-face sums;
* ``geometry``: the same draw into a 4 x 4 viewport (vertex shading, clipping, triangle set-up and
  binning only; no fragments);
* ``draw``: the draw as in production (fragment counter atomics, so no early depth test; DSM back
  faces culled); ``draw-no-cull``: without the culling; ``draw-early-z``: an id-only shader with
  ``early_fragment_tests``, culled alike (what the draw would cost without counting ``total``);
  per sun position the fastest of the repetitions counts (other work on a shared machine only adds
  time), then the median over the sun positions;
* ``probe-all`` vs ``probe``: the centroid probe pass over every face vs only faces without a
  fragment (production);
* ``count-gpu`` (production) vs ``count-cpu``: index map read back + ``np.bincount``;
* ``sums``: lit fraction and per-face sums on the CPU;
* ``frame-unmerged``: the production frame with the finer view's blocks left unmerged (one tile per
  ``REFINE_BLOCK``, as before :func:`~uhi_sim.render.tiling.merge_blocks`), and the finer view's
  tiles per frame with (``fine-tiles``) and without the merge.

With ``--profile`` a pyinstrument profile of the frame loop goes to ``profile.html``. Writes
``frame.csv`` and the result file ``frame.json`` under ``--out`` (``outputs/bench/frame``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from unittest import mock

import click
import numpy as np

from benchmarks._common import out_option, quick_option, record, reports_errors

EARLY_Z_FRAG = """#version 430
layout(early_fragment_tests) in;
uniform uint u_id_base;
flat in uint v_face;
out uint out_id;
void main() { out_id = u_id_base + v_face; }
"""


def _plain_draw_buffers(store) -> list:
    """(draw, (vertex buffer, index buffer)) of each of the store's non-instanced draws, for a VAO of
    another program over the same buffers (the strategies' own buffers: private, read here only)."""
    strategy = store.buffers
    out = []
    for d in store.draws:
        if d.instances:
            continue
        if store.strategy == "subdata":  # one shared set of buffers, the DSM's draw and the trees'
            bufs = strategy._bufs.bufs
        elif d.static:
            bufs = strategy._static.bufs
        else:
            bufs = strategy.trees.merged_bufs
        out.append((d, tuple(bufs[:2])))
    return out


def run_frame_bench(config_path: Path, out_dir: Path, suns: int, reps: int, profile: bool, echo=print) -> dict:
    import moderngl
    import pandas as pd

    from uhi_sim.config import load_config
    from uhi_sim.passes import FrameSums
    from uhi_sim.plan import plan_views
    from uhi_sim.prepare import prepare
    from uhi_sim.render import sunview
    from uhi_sim.render.buffers import VERTEX_FORMAT
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.render.programs import shader_source
    from uhi_sim.render.projection import gl_matrix
    from uhi_sim.render.sunview import _edge_on

    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = load_config(config_path)
    scene = prepare(cfg)
    name = max(scene.trees, key=lambda k: scene.trees[k].n_faces)
    trees = scene.trees[name]
    up = np.flatnonzero(scene.sun.up)
    dirs = scene.sun.directions(scene.site.grid_north_offset)[up[np.linspace(0, len(up) - 1, suns).astype(int)]]
    rows: list[dict] = []
    box = plan_views(scene).bounds  # the run's one view box
    # as in a run: the run's strategy and refinement; profile: each pass waited for, so the phases are its own
    with (SunViewEngine(scene.terrain, scene.origin, RenderSettings.from_render(cfg.render), cfg.render.strategy,
                        profile=True) as gl,
          contextlib.ExitStack() as own):
        ctx, store, renderer = gl.ctx, gl.store, gl.renderer
        gl.load(trees)
        gl.reset_times()  # the phases count the frames only (the uploads are not timed here)
        early = ctx.program(vertex_shader=shader_source("sunview.vert"), fragment_shader=EARLY_Z_FRAG)
        own.callback(early.release)
        early_vaos = []
        for d, (vbo, ibo) in _plain_draw_buffers(store):
            va = ctx.vertex_array(early, [(vbo, *VERTEX_FORMAT)], index_buffer=ibo, index_element_size=4)
            own.callback(va.release)
            early_vaos.append(va)
        sums = FrameSums(scene, trees)
        ids = np.empty(0, np.uint32)
        gl.render(dirs[0], box)  # warm-up: targets, counters, shader compilation
        for rep in range(reps):
            for k, s in enumerate(dirs):
                t: dict[str, float] = {}
                fine0 = renderer.times.fine_tiles
                t0 = time.perf_counter()
                counts = gl.render(s, box)
                sums.add(counts, s, 800.0, 1.0)
                t["frame"] = time.perf_counter() - t0
                fine = {"fine_tiles": renderer.times.fine_tiles - fine0}
                ta = time.perf_counter()
                sums.add(counts, s, 800.0, 1.0)
                t["sums"] = time.perf_counter() - ta
                # the same frame with the finer view's blocks unmerged, kept out of the phase totals
                # (the renderer reads REFINE_PASS_PX_PER_FACE, from uhi_sim.render.tiling, under its own name)
                kept = dataclasses.replace(renderer.times)
                with mock.patch.object(sunview, "REFINE_PASS_PX_PER_FACE", 0.0):
                    ta = time.perf_counter()
                    sums.add(gl.render(s, box), s, 800.0, 1.0)
                    t["frame-unmerged"] = time.perf_counter() - ta
                fine["fine_tiles_unmerged"] = renderer.times.fine_tiles - kept.fine_tiles
                renderer.times = kept
                view = renderer.view_for(box, s)
                sun = tuple(float(v) for v in s)
                renderer._set_view(view, sun, (view.pixel_u, view.pixel_w), _edge_on(view))  # not the finer view's
                target = renderer._target
                ctx.enable(moderngl.DEPTH_TEST)
                renderer.counters.bind()
                for key in ("geometry", "draw", "draw-no-cull", "draw-early-z", "probe-all", "probe",
                            "count-gpu", "count-cpu"):
                    t[key] = 0.0
                for tile in view.tiles:
                    mat = gl_matrix(tile.matrix)
                    renderer._begin_tile(target, tile)

                    def timed(key, fn):
                        ctx.finish()
                        ta = time.perf_counter()
                        fn()
                        ctx.finish()
                        t[key] += time.perf_counter() - ta

                    target.fbo.viewport = (0, 0, 4, 4)
                    target.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                    timed("geometry", lambda: renderer._draw(store.draws, mat))
                    target.fbo.viewport = (0, 0, tile.width, tile.height)

                    def no_cull():
                        for d in store.draws:
                            d.cull, d._c = False, d.cull
                        renderer._draw(store.draws, mat)
                        for d in store.draws:
                            d.cull = d._c

                    def early_z():
                        early["u_view_proj"].write(mat)
                        ctx.depth_func = "<"
                        for va, d in zip(early_vaos, [d for d in store.draws if not d.instances]):
                            (ctx.enable if d.cull else ctx.disable)(moderngl.CULL_FACE)
                            early["u_id_base"].value = d.id_base
                            va.render(moderngl.TRIANGLES, vertices=d.n_indices, first=d.first)
                        ctx.disable(moderngl.CULL_FACE)

                    for key, fn in (("draw-no-cull", no_cull), ("draw-early-z", early_z),
                                    ("draw", lambda: renderer._draw(store.draws, mat))):
                        target.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                        timed(key, fn)
                    below = renderer.probe_below
                    renderer.probe_below = 2 ** 32 - 1
                    timed("probe-all", lambda: renderer._probe(target, store.draws, mat, tile))
                    renderer.probe_below = below
                    timed("probe", lambda: renderer._probe(target, store.draws, mat, tile))
                    timed("count-gpu", lambda: renderer._count(target, tile))
                    n = tile.width * tile.height
                    if len(ids) < n:
                        ids = np.empty(n, np.uint32)

                    def count_cpu():
                        target.fbo.read_into(ids[:n], viewport=(0, 0, tile.width, tile.height), components=1,
                                             dtype="u4")
                        np.bincount(ids[:n], minlength=store.n_ids)

                    timed("count-cpu", count_cpu)
                rows.append({"rep": rep, "sun": k, "pixels": view.pixels, "tiles": len(view.tiles), **fine,
                             **{f"{key}_ms": 1e3 * v for key, v in t.items()}})
        phases = renderer.times.phases()
        prof_path = None
        if profile:
            try:
                from pyinstrument import Profiler
            except ImportError:
                echo("pyinstrument is not installed (pip install 'uhi-sim[bench]'); no profile")
            else:
                prof = Profiler(interval=0.001)
                prof.start()
                for s in dirs:
                    sums.add(gl.render(s, box), s, 800.0, 1.0)
                prof.stop()
                prof_path = out_dir / "profile.html"
                prof_path.write_text(prof.output_html())
                echo(prof.output_text(unicode=False, color=False, show_all=False)[:4000])
        renderer_name = gl.describe()
    table = pd.DataFrame(rows)
    table.to_csv(out_dir / "frame.csv", index=False, float_format="%.4g")
    # the machine is shared: per sun position the fastest repetition, then the median over sun positions
    med = table.drop(columns=["rep"]).groupby("sun").min().median()
    # the share of the production frame that is not the draw, from the frame's own phase timers
    ph = phases
    sums_s = float(table["sums_ms"].sum()) / 1e3
    whole = ph["setup"] + ph["render"] + ph["probe"] + ph["count"] + ph["readback"] + sums_s
    non_draw = (ph["setup"] + ph["count"] + ph["readback"] + sums_s) / whole
    summary = {"config": str(config_path), "configuration": name, "faces": int(scene.terrain.n_faces + trees.n_faces),
               "pixel_size_m": cfg.render.pixel_size, "renderer": renderer_name,
               "median_of_best_ms": {k.removesuffix("_ms"): float(v) for k, v in med.items() if k.endswith("_ms")},
               "median_pixels": float(med["pixels"]),
               "median_fine_tiles": float(med["fine_tiles"]),
               "median_fine_tiles_unmerged": float(med["fine_tiles_unmerged"]),
               "phases_s": ph, "sums_s": sums_s,
               "non_draw_share": float(non_draw),
               "non_draw_share_probe_counted": float(non_draw + ph["probe"] / whole)}
    record(out_dir, "frame", {"config": str(config_path), "suns": suns, "reps": reps,
                              "pixel_size_m": cfg.render.pixel_size, "faces": summary["faces"]},
           summary, gl_renderer=renderer_name)
    m = summary["median_of_best_ms"]
    echo(f"{summary['faces']} faces, {cfg.render.pixel_size} m pixels, median {med['pixels']:.0f} px per view, "
         f"{len(dirs)} sun positions x {reps} repetitions, best repetition per sun, median over suns [ms] "
         f"({renderer_name})")
    for key in ("frame", "frame-unmerged", "geometry", "draw", "draw-no-cull", "draw-early-z", "probe", "probe-all",
                "count-gpu", "count-cpu", "sums"):
        echo(f"  {key:<14} {m[key]:7.2f} ms")
    echo(f"  finer view: {med['fine_tiles']:.0f} tiles per frame with its blocks merged, "
         f"{med['fine_tiles_unmerged']:.0f} unmerged (median over suns)")
    echo("  production frames, all repetitions [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in ph.items() if v)
         + f", sums {sums_s:.2f}")
    echo(f"  not the draw (set-up, count, readback, sums): {100 * summary['non_draw_share']:.0f}% of the frame "
         f"({100 * summary['non_draw_share_probe_counted']:.0f}% counting the probe pass too)")
    echo(f"wrote {out_dir / 'frame.csv'}, frame.json" + (f", {prof_path.name}" if prof_path else ""))
    return summary


@click.command("frame")
@click.argument("config", type=click.Path(path_type=Path), default=Path("configs/demo.yaml"))
@quick_option("2 sun positions, 1 repetition")
@click.option("--suns", type=int, help="Sun positions, spread over the period (quick 2, default 6).")
@click.option("--reps", type=int, help="Repetitions (quick 1, default 3; the best per sun position counts).")
@click.option("--profile", is_flag=True, help="Also write a pyinstrument profile of the frame loop.")
@out_option("frame")
@reports_errors
def command(config, quick, suns, reps, profile, out) -> None:
    """Where one sun view's time goes (draw, probe, count, readback, sums), with ablations.

    CONFIG: a run configuration (default: configs/demo.yaml).
    """
    suns = suns or (2 if quick else 6)
    reps = reps or (1 if quick else 3)
    run_frame_bench(config, out, suns, reps, profile, echo=click.echo)


if __name__ == "__main__":
    command()
