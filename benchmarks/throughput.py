"""``python -m benchmarks.throughput``: GL sun views against per-face Embree ray casting on a city-sized scene.

The scene: an ``--cells`` x ``--cells`` urban DSM at 1 m (gentle terrain, flat-roofed blocks with
vertical walls; 1000 x 1000 gives about 2 million faces) and one configuration of ``--trees`` copies
of the 390-face Quaternius tree on open ground (10,000 at 1000 x 1000), drawn instanced.

1. Accuracy: for each candidate pixel size, the GL per-face sunlit fraction of a random sample of
   sun-facing faces against Embree with 64 rays per face (mean absolute difference, the accuracy
   bar of the correctness issue: <= 0.02). The largest pixel size that meets it is used.
2. Embree's own cost at the bar: the fewest rays per face (1, 4, 16) whose fraction meets the bar
   against the 64-ray reference; then GL frames (draw, probe, count, readback, per-face sums) and
   Embree frames (every sun-facing face, BVH built once) timed side by side, interleaved, medians.
3. The shared static scene (the DSM once per sun position, each configuration over a copy).
4. A season: 92 days (June-August) hourly at 51.5 N, ``--configs`` configurations, projected from
   the measured costs for configuration-major and time-major + shared static scene.

Writes ``throughput.csv``, ``season.csv``, ``throughput.png`` and the result file ``throughput.json``
under ``--out`` (``outputs/bench/throughput``); ``--season-run`` instead runs the season end to end
and writes ``season_run.json``.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from types import SimpleNamespace

import click
import numpy as np

from benchmarks._common import QUATERNIUS, out_option, quick_option, record, reports_errors
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TriangleMesh, dsm_to_mesh, empty_mesh
from uhi_sim.scene.instances import TreeInstances, read_tree_model
from uhi_sim.scene.treeset import TreeSet

BAR = 0.02


def urban_ground(cells: int) -> np.ndarray:
    """(cells, cells) float64 [m]: the bench city's terrain under its buildings (row 0 north)."""
    y, x = np.mgrid[0:cells, 0:cells].astype(np.float64)
    return 20.0 + 0.004 * x + 5.0 * np.sin(x / 170.0) * np.cos(y / 230.0)


def urban_dsm(cells: int, seed: int = 11) -> tuple[Dsm, np.ndarray]:
    """A 1 m urban DSM: 5-15 m terrain relief, blocks of 6-30 m on a 60 m street grid. Also the open mask."""
    rng = np.random.default_rng(seed)
    n = cells
    ground = urban_ground(n)
    h = ground.copy()
    building = np.zeros((n, n), bool)
    for r0 in range(4, n - 20, 60):
        for c0 in range(4, n - 20, 60):
            for _ in range(rng.integers(1, 4)):
                dr, dc = rng.integers(10, 45, 2)
                rr, cc = r0 + rng.integers(0, 45 - min(dr, 44) + 1), c0 + rng.integers(0, 45 - min(dc, 44) + 1)
                r1, c1 = min(rr + dr, n), min(cc + dc, n)
                top = ground[rr:r1, cc:c1].max() + rng.uniform(6.0, 30.0)
                h[rr:r1, cc:c1] = np.maximum(h[rr:r1, cc:c1], top)
                building[rr:r1, cc:c1] = True
    return Dsm(h, 530000.0, 190000.0 + n, 1.0), ~building


def street_trees(model, dsm: Dsm, open_mask: np.ndarray, n: int, seed: int = 5) -> TreeInstances:
    """``n`` trees 6-15 m tall on open cells (at least 3 cells from any building)."""
    from scipy.ndimage import binary_erosion

    rng = np.random.default_rng(seed)
    ok = binary_erosion(open_mask, iterations=3)
    r, c = np.nonzero(ok)
    pick = rng.choice(len(r), size=min(n, len(r)), replace=False)
    x = dsm.x0 + c[pick] + rng.uniform(0.2, 0.8, len(pick))
    y = dsm.y0 - r[pick] - rng.uniform(0.2, 0.8, len(pick))
    z = dsm.heights[r[pick], c[pick]]
    height = rng.uniform(6.0, 15.0, len(pick))
    return TreeInstances(model, np.column_stack([x, y, z]), height / model.height, rng.uniform(0, 360, len(pick)))


def season_sun_count(latitude: float = 51.5, longitude: float = -0.1) -> int:
    """Hours with the sun up in 92 days from 1 June, hourly midpoints (pvlib)."""
    import pandas as pd
    import pvlib

    times = pd.date_range("2026-06-01", periods=92 * 24, freq="1h", tz="UTC") + pd.Timedelta(minutes=30)
    pos = pvlib.solarposition.get_solarposition(times, latitude, longitude)
    return int((pos["apparent_elevation"] > 0).sum())


def sun_dir(az: float, el: float) -> np.ndarray:
    a, e = np.radians(az), np.radians(el)
    return np.array([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)])


def gl_lit(gl, box, normals: np.ndarray, s: np.ndarray, scene) -> tuple[np.ndarray, float]:
    """(n_faces,) GL sunlit fraction and the frame's wall time [s] (render + per-face sums) of the
    engine ``gl``'s loaded configuration, the view fitted to ``box``."""
    from uhi_sim.passes import FrameSums

    sums = FrameSums(scene, SimpleNamespace(normals=normals[scene.terrain.n_faces:],
                                            n_faces=len(normals) - scene.terrain.n_faces))
    t0 = time.perf_counter()
    counts = gl.render(s, box)
    sums.add(counts, s, 1.0, 1.0)
    return sums.beam.sun_hours.copy(), time.perf_counter() - t0


def _embree_scene(local: np.ndarray):
    """An Embree BVH over (n, 3, 3) recentred triangles [m], committed (its first query runs here)."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh as EmbreeMesh

    scene = rtcs.EmbreeScene()
    EmbreeMesh(scene, np.ascontiguousarray(local, dtype=np.float32))
    scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), query="OCCLUDED")
    return scene


def _unoccluded(scene, org: np.ndarray, d32: np.ndarray) -> np.ndarray:
    """(r,) bool: which of the (r, 3) float32 ray origins ``org`` see direction ``d32`` past ``scene``."""
    if len(org) == 0:
        return np.zeros(0, bool)
    dirs = np.broadcast_to(d32, org.shape).copy()
    return np.asarray(scene.run(org, dirs, query="OCCLUDED")) == -1


class EmbreeFrame:
    """Per-face Embree ray casting as a renderer would run it: the BVH built once, then per sun position
    ``k`` stratified rays from every sun-facing face (the sample pattern and ray offset of
    :func:`~uhi_sim.validation.reference.embree_sunlit_fraction`), OCCLUDED queries on worker threads.

    ``triangles`` (n, 3, 3) float64 [m] is the whole scene; ``n_static`` > 0 also builds a BVH of its
    first ``n_static`` faces alone (the DSM) and one of the rest (the trees) for :meth:`static_pass` and
    :meth:`configuration_pass`, the shared static scene done the ray-casting way."""

    def __init__(self, triangles: np.ndarray, samples: int, n_static: int = 0, threads: int = 2):
        from uhi_sim.validation.reference import sample_barycentrics

        t0 = time.perf_counter()
        lo, hi = triangles.reshape(-1, 3).min(axis=0), triangles.reshape(-1, 3).max(axis=0)
        self.local = triangles - 0.5 * (lo + hi)
        self.scene = _embree_scene(self.local)
        self.build_s = time.perf_counter() - t0
        self.n_static = int(n_static)
        if self.n_static:
            t0 = time.perf_counter()
            self.static = _embree_scene(self.local[:self.n_static])
            self.static_build_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            self.trees = _embree_scene(self.local[self.n_static:])
            self.trees_build_s = time.perf_counter() - t0
        self.bary = sample_barycentrics(samples)
        self.threads = threads
        self.eps = max(1e-6 * float(np.linalg.norm(hi - lo)), 64.0 * float(np.spacing(np.float32(np.abs(self.local).max()))))

    def with_samples(self, samples: int) -> "EmbreeFrame":
        """The same BVHs, ``samples`` rays per face."""
        from uhi_sim.validation.reference import sample_barycentrics

        other = copy.copy(self)
        other.bary = sample_barycentrics(samples)
        return other

    def _origins(self, idx: np.ndarray, normals: np.ndarray) -> np.ndarray:
        pts = np.matmul(self.bary[None], self.local[idx]) + (self.eps * normals[idx])[:, None, :]
        return pts.reshape(-1, 3).astype(np.float32)

    def _chunks(self, faces: np.ndarray, chunk: int) -> list[np.ndarray]:
        step = max(1, chunk // len(self.bary))
        return [faces[a:a + step] for a in range(0, len(faces), step)]

    def _map(self, work, items):
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=self.threads) as ex:
            return list(ex.map(work, items))

    def _fractions(self, n: int, chunks, lits) -> np.ndarray:
        """(n,) float64 [-]: each chunk's faces get the share of their rays that are lit."""
        out = np.zeros(n)
        for idx, lit in zip(chunks, lits):
            out[idx] = lit.reshape(len(idx), len(self.bary)).mean(axis=1)
        return out

    def frame(self, faces: np.ndarray, sun: np.ndarray, normals: np.ndarray, chunk: int = 1 << 18,
              keep: bool = False):
        """Wall time [s] of one sun position over ``faces`` against the whole scene; with ``keep``
        also the (n_faces,) float64 [-] sunlit fractions (0 where not in ``faces``)."""
        d32 = np.asarray(sun, np.float32)
        t0 = time.perf_counter()
        chunks = self._chunks(faces, chunk)
        lits = self._map(lambda idx: _unoccluded(self.scene, self._origins(idx, normals), d32), chunks)
        dt = time.perf_counter() - t0
        return (dt, self._fractions(len(normals), chunks, lits)) if keep else dt

    def static_pass(self, faces: np.ndarray, sun: np.ndarray, normals: np.ndarray, chunk: int = 1 << 18):
        """Once per sun position: the rays of the static ``faces`` (indices < ``n_static``) against the
        DSM's BVH alone. Returns the wall time [s] and the state :meth:`configuration_pass` reads:
        per chunk, its faces, which rays the DSM left lit, and those rays' origins."""
        d32 = np.asarray(sun, np.float32)

        def work(idx):
            org = self._origins(idx, normals)
            lit = _unoccluded(self.static, org, d32)
            return idx, lit, org[lit]

        t0 = time.perf_counter()
        state = self._map(work, self._chunks(faces, chunk))
        return time.perf_counter() - t0, state

    def configuration_pass(self, state, tree_faces: np.ndarray, sun: np.ndarray, normals: np.ndarray,
                           chunk: int = 1 << 18, keep: bool = False):
        """Per configuration and sun position: the rays the DSM left lit against the trees' BVH, and the
        trees' own rays against the trees, then the DSM where the trees left them lit (an occlusion
        query over two BVHs is one over their union). Wall time [s]; with ``keep`` also the
        (n_faces,) sunlit fractions."""
        d32 = np.asarray(sun, np.float32)

        def static_work(item):
            idx, lit, org = item
            full = lit.copy()
            full[lit] = _unoccluded(self.trees, org, d32)
            return full

        def tree_work(idx):
            org = self._origins(idx, normals)
            lit = _unoccluded(self.trees, org, d32)
            lit[lit] = _unoccluded(self.static, org[lit], d32)
            return lit

        t0 = time.perf_counter()
        tree_chunks = self._chunks(tree_faces, chunk)
        lits = self._map(static_work, state) + self._map(tree_work, tree_chunks)
        dt = time.perf_counter() - t0
        if not keep:
            return dt
        return dt, self._fractions(len(normals), [item[0] for item in state] + tree_chunks, lits)


def mae_and_se(err: np.ndarray) -> tuple[float, float]:
    """Mean absolute error over the sampled faces and its standard error [-] (the spread a different
    sample of as many faces would give: std / sqrt(n))."""
    err = np.abs(np.asarray(err, dtype=np.float64))
    se = float(err.std(ddof=1) / np.sqrt(len(err))) if len(err) > 1 else 0.0
    return float(err.mean()), se


def embree_at_bar(tri: np.ndarray, dirs: np.ndarray, faces: np.ndarray, refs: list[np.ndarray], echo=print
                  ) -> tuple[int, list[dict]]:
    """The fewest rays per face (1, 2, 3, 4, 6, 8, 16) whose sunlit fraction meets the bar against ``refs``."""
    from uhi_sim.validation.reference import embree_sunlit_fraction

    rows = []
    for k in (1, 2, 3, 4, 6, 8, 16):
        got = embree_sunlit_fraction(tri, dirs, faces=faces, samples=k)
        maes, ses = zip(*(mae_and_se(g - r) for g, r in zip(got, refs)))
        rows.append({"samples": k, "mae": list(maes), "mae_se": list(ses), "mae_max": max(maes),
                     "mae_max_se": ses[int(np.argmax(maes))]})
        echo(f"  Embree {k:2d} rays/face: MAE {', '.join(f'{m:.4f} (se {e:.4f})' for m, e in zip(maes, ses))}")
        if max(maes) <= BAR:
            return k, rows
    return 16, rows


class _SideBySide:
    """The interleaved frame times of one comparison (medians taken by the caller): GL one configuration
    and the shared static scene with one and with every resident configuration; Embree over the whole
    scene and with the static scene shared (``es_diff``: the largest difference of their fractions)."""

    def __init__(self):
        from uhi_sim.render.sunview import PhaseTimes

        self.gl, self.sh1, self.shk, self.em, self.es_static, self.es_cfg = [], [], [], [], [], []
        self.phase_cm, self.phase_sh = PhaseTimes(profiled=True), PhaseTimes(profiled=True)
        self.es_diff = 0.0
        self.resident = 0

    @staticmethod
    def per_frame(phases) -> dict[str, float]:
        """[s] each phase of ``phases`` (a PhaseTimes) per frame."""
        return {k: v / max(phases.frames, 1) for k, v in phases.phases().items()}

    def gl_shared(self, configs: int) -> dict:
        """GL's shared static scene from the medians [s]: the DSM once per sun position, each configuration's
        part (from the frames of one and of every resident configuration), and per configuration and sun
        position at ``configs`` configurations."""
        one, many = float(np.median(self.sh1)), float(np.median(self.shk))
        per_cfg = (many - one) / max(self.resident - 1, 1)
        static_once = max(one - per_cfg, 0.0)
        return {"one_config_s": one, f"{self.resident}_configs_s": many, "per_config_s": per_cfg,
                "static_once_s": static_once, "frame_s_at_configs": (static_once + configs * per_cfg) / configs,
                "phases_per_config_frame": self.per_frame(self.phase_sh)}

    def embree_shared(self, configs: int) -> dict:
        """Embree's shared static scene from the medians [s], as :meth:`gl_shared`."""
        es_static, es_cfg = float(np.median(self.es_static)), float(np.median(self.es_cfg))
        return {"static_once_s": es_static, "per_config_s": es_cfg,
                "frame_s_at_configs": (es_static + configs * es_cfg) / configs,
                "max_abs_diff_vs_whole_scene": self.es_diff}

    def gl_frames(self, gl, box, resident: list, own, sums: list, d: np.ndarray) -> None:
        """One sun ``d``: a frame of the engine's loaded configuration, then shared frames of one and all
        of ``resident``, each with its per-face sums (allocated once, as a run does it); views fitted to ``box``."""
        self.resident = len(resident)
        renderer = gl.renderer
        renderer.times = self.phase_cm
        ta = time.perf_counter()
        c = gl.render(d, box)
        tb = time.perf_counter()
        own.add(c, d, 1.0, 1.0)
        self.phase_cm.accumulate += time.perf_counter() - tb
        self.gl.append(time.perf_counter() - ta)
        renderer.times = self.phase_sh
        for subset, acc in ((resident[:1], self.sh1), (resident, self.shk)):
            ta = time.perf_counter()
            frames = gl.render_shared(subset, d, box)
            tb = time.perf_counter()
            for f, s_ in zip(frames, sums):
                s_.add(f, d, 1.0, 1.0)
            self.phase_sh.accumulate += time.perf_counter() - tb
            acc.append(time.perf_counter() - ta)

    def embree_frames(self, em: "EmbreeFrame", static_faces: np.ndarray, tree_faces: np.ndarray, d: np.ndarray,
                      normals: np.ndarray, check: bool) -> None:
        """One sun ``d``: Embree from the sun-facing ``static_faces`` and ``tree_faces`` over the whole
        scene, then shared; with ``check`` the two passes' fractions are compared (outside the timing)."""
        got = em.frame(np.concatenate([static_faces, tree_faces]), d, normals, keep=check)
        self.em.append(got[0] if check else got)
        dt_s, state = em.static_pass(static_faces, d, normals)
        self.es_static.append(dt_s)
        got_s = em.configuration_pass(state, tree_faces, d, normals, keep=check)
        self.es_cfg.append(got_s[0] if check else got_s)
        del state
        if check:
            self.es_diff = max(self.es_diff, float(np.abs(got[1] - got_s[1]).max()))


def _terrain_mae(row: dict) -> float:
    """The worse of the suns' MAE over the sampled DSM faces alone (a row of the pixel sweep)."""
    return max(t for t, _ in row["mae_terrain_trees"])


def cells_only(ctx, terrain, origin, ts, others: list, bounds, normals: np.ndarray, dirs: np.ndarray,
               pick: np.ndarray, refs: list, acc_rows: list, scene_e: "EmbreeFrame", tri: np.ndarray,
               max_tile: int, configs: int, reps: int, echo=print) -> dict:
    """What a run without ``output.faces`` computes, GL against Embree side by side: the DSM's faces
    counted (the cells come from them), the trees only occluding.

    GL at the largest swept pixel size whose MAE over the sampled DSM faces meets the bar (a frame's
    DSM counts do not depend on whether the trees are counted: tests/test_frame.py), with
    ``count_trees`` False; Embree with the fewest rays meeting the bar on the same faces, cast from
    the DSM's sun-facing faces only (against the whole scene; shared: against the DSM's BVH once per
    sun position, then the rays it left lit against each configuration's trees). Timed interleaved,
    medians, as the per-face comparison.
    """
    from uhi_sim.passes import FrameSums, work_arrays
    from uhi_sim.render.engine import RenderSettings, SunViewEngine

    n_t = terrain.n_faces
    meeting = [r for r in acc_rows if _terrain_mae(r) <= BAR]
    row = max(meeting, key=lambda r: r["pixel_size"]) if meeting else min(acc_rows, key=_terrain_mae)
    p = row["pixel_size"]
    is_t = pick < n_t
    echo(f"cells only (the trees occlude, only the DSM's faces counted): GL pixel {p} m (DSM-face MAE "
         f"{_terrain_mae(row):.4f}); Embree on the {int(is_t.sum())} sampled DSM faces:")
    k, emb = embree_at_bar(tri, dirs, pick[is_t], [r[is_t] for r in refs], echo)
    em = scene_e.with_samples(k)
    scene = SimpleNamespace(terrain=terrain)
    work = work_arrays(n_t)
    own = FrameSums(scene, None, work)
    sums = [FrameSums(scene, None, work) for _ in others]
    sb = _SideBySide()
    none = np.zeros(0, dtype=np.int64)
    settings = RenderSettings(p, max_tile, count_trees=False)
    with (SunViewEngine(terrain, origin, settings, "instanced", ctx=ctx, profile=True) as gl,
          gl.resident(others) as resident):
        gl.load(ts)
        gl.render_shared(resident, dirs[0], bounds)  # warm-up
        for rep_ in range(reps):
            for d in dirs:
                sb.gl_frames(gl, bounds, resident, own, sums, d)
                sb.embree_frames(em, np.flatnonzero(normals[:n_t] @ d > 0), none, d, normals, check=rep_ == 0)
    gl_frame, em_frame = float(np.median(sb.gl)), float(np.median(sb.em))
    gl, es = sb.gl_shared(configs), sb.embree_shared(configs)
    out = {"pixel_size": p, "mae_terrain": _terrain_mae(row), "embree_samples": k, "embree_accuracy": emb,
           "gl_frame_s": gl_frame, "gl_frames_s": sb.gl, "gl_phases": sb.per_frame(sb.phase_cm), "shared": gl,
           "embree_frame_s": em_frame, "embree_frames_s": sb.em, "embree_shared": es}
    out["ratio_gl_over_embree"] = em_frame / gl_frame
    out["ratio_shared_over_embree_shared"] = es["frame_s_at_configs"] / gl["frame_s_at_configs"]
    echo(f"cells only, side by side: GL {gl_frame:.2f} s (one configuration), shared static {gl['static_once_s']:.2f} s + "
         f"{gl['per_config_s']:.2f} s per configuration; Embree at {k} rays/face {em_frame:.2f} s, shared "
         f"{es['static_once_s']:.2f} s + {es['per_config_s']:.2f} s per configuration (fractions equal to the whole "
         f"scene's within {sb.es_diff:.2g})")
    return out


def season_renders(bins: tuple[float, ...] = (1.0, 2.0, 4.0)) -> dict[float, int]:
    """Sun views a season needs: 0 -> every sun-up hour; d -> the number of ``d``-degree sky bins
    those hours fall into (:func:`uhi_sim.sun.bin_sun_directions`, ``render.sun_bin``)."""
    import pandas as pd
    import pvlib

    times = pd.date_range("2026-06-01", periods=92 * 24, freq="1h", tz="UTC") + pd.Timedelta(minutes=30)
    pos = pvlib.solarposition.get_solarposition(times, 51.5, -0.1)
    up = pos["apparent_elevation"].to_numpy() > 0
    out = {0.0: int(up.sum())}
    from uhi_sim.sun import bin_sun_directions, sun_vectors

    dirs = sun_vectors(pos["azimuth"].to_numpy()[up], pos["apparent_elevation"].to_numpy()[up])
    for d in bins:
        out[float(d)] = len(bin_sun_directions(dirs, d))
    return out


def run_throughput(out_dir: Path, cells: int, trees: int, configs: int, pixel_sizes: list[float], sample: int,
                   max_tile: int = 8192, reps: int = 2, echo=print) -> dict:
    from uhi_sim.passes import FrameSums, work_arrays
    from uhi_sim.render.context import describe, gl_context
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.validation.reference import embree_sunlit_fraction

    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    dsm, open_mask = urban_dsm(cells)
    terrain = dsm_to_mesh(dsm)
    model = read_tree_model(QUATERNIUS, "y")
    inst = street_trees(model, dsm, open_mask, trees)
    origin = np.array([*dsm.centre, float(dsm.heights.mean())])
    ts = TreeSet(empty_mesh(), inst, origin)
    allm = TriangleMesh.concatenate([terrain, ts.mesh])
    normals = allm.normals
    n_faces = allm.n_faces
    lo, hi = allm.vertices.min(axis=0) - origin, allm.vertices.max(axis=0) - origin
    echo(f"scene: {cells} x {cells} m DSM at 1 m ({terrain.n_faces} faces) + {inst.n} trees x {model.mesh.n_faces} "
         f"faces = {n_faces} faces (built in {time.perf_counter() - t0:.1f} s)")
    suns = [(135.0, 25.0), (200.0, 55.0)]
    rng = np.random.default_rng(3)
    res: dict = {"max_tile": max_tile, "cells": cells, "faces": n_faces, "terrain_faces": terrain.n_faces, "trees": inst.n,
                 "tree_faces": ts.n_faces, "bar": BAR, "suns": suns}
    scene = SimpleNamespace(terrain=terrain)
    with gl_context() as ctx:
        res["renderer"] = describe(ctx)
        tri = allm.triangles
        dirs = np.array([sun_dir(az, el) for az, el in suns])
        te = time.perf_counter()
        # the 64-ray Embree reference on a sample of faces facing every sun (one BVH build for all suns)
        both = np.flatnonzero(np.all(normals @ dirs.T > 1e-3, axis=1))
        pick = np.sort(rng.choice(both, size=min(sample, len(both)), replace=False))
        refs = list(embree_sunlit_fraction(tri, dirs, faces=pick, samples=64))
        echo(f"Embree reference: {len(suns)} suns x {len(pick)} faces x 64 rays in {time.perf_counter() - te:.1f} s")
        # 1. accuracy per pixel size (GL)
        acc_rows = []
        chosen = None
        box = (lo, hi)
        for p in pixel_sizes:
            maes, ses, secs, split = [], [], [], []
            with SunViewEngine(terrain, origin, RenderSettings(p, max_tile), "instanced", ctx=ctx, profile=True) as gl:
                gl.load(ts)
                gl.render(sun_dir(*suns[0]), box)  # warm-up (shader compilation)
                gl.reset_times()
                for (az, el), ref in zip(suns, refs):
                    lit, dt = gl_lit(gl, box, normals, sun_dir(az, el), scene)
                    err = np.abs(lit[pick] - ref)
                    m_, se_ = mae_and_se(err)
                    maes.append(m_)
                    ses.append(se_)
                    is_tree = pick >= terrain.n_faces
                    split.append((float(err[~is_tree].mean()), float(err[is_tree].mean()) if is_tree.any() else 0.0))
                    secs.append(dt)
                times = gl.times.as_dict()
            row = {"pixel_size": p, "mae_max": max(maes), "mae_max_se": ses[int(np.argmax(maes))], "mae": maes,
                   "mae_se": ses, "mae_terrain_trees": split,
                   "frame_s": float(np.mean(secs)), "fps": 1.0 / float(np.mean(secs)), "phases": times}
            acc_rows.append(row)
            echo(f"  GL pixel {p:5.3f} m: MAE {', '.join(f'{m:.4f} (se {e:.4f})' for m, e in zip(maes, ses))} (terrain / trees "
                 f"{', '.join(f'{a:.4f}/{b:.4f}' for a, b in split)})  frame {row['frame_s']:.2f} s")
            if row["mae_max"] <= BAR and (chosen is None or p > chosen["pixel_size"]):
                chosen = row
        res["gl"] = acc_rows
        if chosen is None:
            chosen = min(acc_rows, key=lambda r: r["mae_max"])
            echo(f"  no pixel size meets MAE <= {BAR}; using the most accurate, {chosen['pixel_size']} m")
        res["gl_chosen"] = chosen
        # 2. Embree at the bar: fewest rays per face whose fraction meets it (vs the 64-ray reference)
        k, emb = embree_at_bar(tri, dirs, pick, refs, echo)
        # 3. side by side, interleaved (the machine is noisy): per sun, a GL frame of one configuration
        # (configuration-major), a shared-static frame of `resident` configurations (time-major, the DSM
        # drawn once), and an Embree frame
        p = chosen["pixel_size"]
        scene_e = EmbreeFrame(tri, k, n_static=terrain.n_faces)
        scene_16 = scene_e.with_samples(16)  # the ray count of the validation reference (tests/test_validation.py)
        ref16_s: list[float] = []
        resident_n = min(configs, 4)
        others = [TreeSet(empty_mesh(), street_trees(model, dsm, open_mask, trees, seed=100 + i), origin)
                  for i in range(resident_n)]
        work = work_arrays(terrain.n_faces + max(o.n_faces for o in others))  # shared, as in a time-major run
        sums = [FrameSums(scene, SimpleNamespace(normals=o.mesh.normals, n_faces=o.n_faces), work) for o in others]
        own = FrameSums(scene, SimpleNamespace(normals=normals[terrain.n_faces:], n_faces=ts.n_faces))
        sb = _SideBySide()
        with (SunViewEngine(terrain, origin, RenderSettings(p, max_tile), "instanced", ctx=ctx, profile=True) as gl,
              gl.resident(others) as resident):
            gl.load(ts)
            gl.render_shared(resident, dirs[0], box)  # warm-up
            for _rep in range(reps):
                for d in dirs:
                    sb.gl_frames(gl, box, resident, own, sums, d)
                    facing = np.flatnonzero(normals @ d > 0)
                    sb.embree_frames(scene_e, facing[facing < terrain.n_faces], facing[facing >= terrain.n_faces], d,
                                     normals, check=_rep == 0)
                    if _rep == 0:
                        ref16_s.append(scene_16.frame(facing, d, normals))
        chosen["frame_s"] = float(np.median(sb.gl))
        chosen["fps"] = 1.0 / chosen["frame_s"]
        chosen["frames_s"] = sb.gl
        chosen["phases_side_by_side"] = sb.per_frame(sb.phase_cm)
        frame = float(np.median(sb.em))
        es = sb.embree_shared(configs)
        es_static, es_cfg, es_frame, es_diff = (es[key] for key in ("static_once_s", "per_config_s", "frame_s_at_configs",
                                                                  "max_abs_diff_vs_whole_scene"))
        res["embree"] = {"accuracy": emb, "samples": k, "frame_s": frame, "fps": 1 / frame, "frames_s": sb.em,
                         "bvh_build_s": scene_e.build_s, "frame_s_16_rays": float(np.median(ref16_s)),
                         "note": "every sun-facing face, k rays each, OCCLUDED queries on 2 threads; the BVH is "
                         "built once per configuration (not in the frame time)",
                         "shared": {**es, "static_bvh_build_s": scene_e.static_build_s,
                                    "trees_bvh_build_s": scene_e.trees_build_s,
                                    "note": "per sun position the DSM faces' rays against the DSM's BVH once; per "
                                    "configuration the rays it left lit against the trees' BVH, the trees' rays "
                                    "against the trees' and then the DSM's"}}
        res["shared"] = {"resident": resident_n, **sb.gl_shared(configs), "configs": configs}
        static_once, per_cfg, season_frame = (res["shared"][key] for key in ("static_once_s", "per_config_s",
                                                                             "frame_s_at_configs"))
        # 5. cells only: a run without output.faces (the trees occlude, only the DSM's faces are counted)
        res["cells_only"] = cells_only(ctx, terrain, origin, ts, others, box, normals, dirs, pick, refs,
                                       acc_rows, scene_e, tri, max_tile, configs, reps, echo)
        echo(f"side by side ({reps} x {len(dirs)} suns): GL {chosen['frame_s']:.2f} s (one configuration), "
             f"shared static {static_once:.2f} s + {per_cfg:.2f} s per configuration, Embree at {k} rays/face "
             f"{frame:.2f} s per frame (BVH build {scene_e.build_s:.1f} s once per configuration); Embree with "
             f"the static scene shared {es_static:.2f} s + {es_cfg:.2f} s per configuration (fractions equal to "
             f"the whole scene's within {es_diff:.2g})")
    # 4. season
    n_sun = season_renders()
    res["season"] = {"renders": {str(b): n for b, n in n_sun.items()}, "configs": configs, "rows": []}
    for b, n in n_sun.items():
        row = {"sun_bin_deg": b, "renders": n,
               "configuration_major_min": n * configs * chosen["frame_s"] / 60,
               "time_major_shared_min": n * (static_once + configs * per_cfg) / 60,
               "embree_min": n * configs * frame / 60,
               "embree_shared_min": n * (es_static + configs * es_cfg) / 60,
               "cells_only_shared_min": n * configs * res["cells_only"]["shared"]["frame_s_at_configs"] / 60,
               "cells_only_embree_shared_min": n * configs * res["cells_only"]["embree_shared"]["frame_s_at_configs"] / 60}
        res["season"]["rows"].append(row)
    res["fps_ratio_gl_over_embree"] = chosen["fps"] / res["embree"]["fps"]
    res["fps_ratio_shared_over_embree"] = frame / season_frame
    res["fps_ratio_shared_over_embree_shared"] = es_frame / season_frame
    res["fps_ratio_gl_over_embree_16"] = res["embree"]["frame_s_16_rays"] / chosen["frame_s"]
    record(out_dir, "throughput", {"cells": cells, "trees": trees, "configs": configs, "pixel_sizes": pixel_sizes,
                                   "sample": sample, "max_tile": max_tile, "reps": reps, "bar": BAR},
           res, gl_renderer=res["renderer"])
    lines = [
        f"pixel size meeting MAE <= {BAR}: {chosen['pixel_size']} m (MAE {chosen['mae_max']:.4f})",
        f"Embree: {res['embree']['fps']:.3f} FPS at {k} rays/face, the fewest meeting the bar "
        f"({res['embree']['frame_s']:.2f} s per frame)",
        f"GL, one configuration (configuration-major): {chosen['fps']:.3f} FPS ({chosen['frame_s']:.2f} s per frame): "
        f"{res['fps_ratio_gl_over_embree']:.2f}x Embree",
        f"GL, {configs} configurations (time-major, shared static scene): {1 / season_frame:.3f} FPS "
        f"({season_frame:.2f} s per configuration and sun position): {res['fps_ratio_shared_over_embree']:.2f}x Embree "
        f"(bar: >= 3x); against Embree with the static scene shared too ({es_frame:.2f} s): "
        f"{res['fps_ratio_shared_over_embree_shared']:.2f}x",
        f"Embree at 16 rays/face (the validation reference's count): {res['embree']['frame_s_16_rays']:.2f} s per "
        f"frame; GL one configuration: {res['fps_ratio_gl_over_embree_16']:.1f}x that",
    ]
    co = res["cells_only"]
    lines.append(f"cells only (a run without output.faces; GL {co['pixel_size']} m, Embree {co['embree_samples']} "
                 f"rays/face, each the cheapest meeting the bar on DSM faces): GL one configuration "
                 f"{co['gl_frame_s']:.2f} s = {co['ratio_gl_over_embree']:.2f}x Embree ({co['embree_frame_s']:.2f} s); "
                 f"shared static {co['shared']['frame_s_at_configs']:.2f} s per configuration and sun position = "
                 f"{co['ratio_shared_over_embree_shared']:.2f}x Embree shared "
                 f"({co['embree_shared']['frame_s_at_configs']:.2f} s)")
    for row in res["season"]["rows"]:
        what = "every sun-up hour" if row["sun_bin_deg"] == 0 else f"render.sun_bin {row['sun_bin_deg']:g} deg"
        lines.append(f"season, {what}: {row['renders']} sun views x {configs} configurations: configuration-major "
                     f"{row['configuration_major_min']:.0f} min, time-major + shared static "
                     f"{row['time_major_shared_min']:.0f} min, Embree {row['embree_min']:.0f} min "
                     f"({row['embree_shared_min']:.0f} min shared); cells only: shared {row['cells_only_shared_min']:.0f} "
                     f"min, Embree shared {row['cells_only_embree_shared_min']:.0f} min (bar: 30 min)")
    lines.append(f"renderer: {res['renderer']}")
    import pandas as pd

    pd.DataFrame([{k2: v for k2, v in r.items() if k2 not in ("phases", "mae", "mae_se", "frames_s", "phases_side_by_side")}
                  for r in acc_rows]).to_csv(out_dir / "throughput.csv", index=False, float_format="%.6g")
    pd.DataFrame(res["season"]["rows"]).to_csv(out_dir / "season.csv", index=False, float_format="%.6g")
    plot(res, out_dir / "throughput.png")
    lines.append(f"wrote {out_dir}/throughput.csv, throughput.json, season.csv, throughput.png")
    for line in lines:
        echo(line)
    return res


def frame_bars(res: dict) -> list[tuple[str, dict[str, float]]]:
    """[s] per configuration and sun position of every loop the bench timed side by side, by phase where
    the frame has phases (GL; Embree's frame is one phase, ``rays``): (label, {phase: seconds}) pairs.

    A shared loop's time is the static scene's once per sun position spread over the configurations, plus
    one configuration's (``frame_s_at_configs``). Each bar's phases keep the shares they had in the frames
    timed (for a shared loop: its frames of one and of every resident configuration) and are scaled to the
    bar's time.
    """
    def scaled(phases: dict, total: float) -> dict:
        s = sum(phases.values())
        return {k: v * total / s for k, v in phases.items() if v > 0} if s > 0 else {"frame": total}

    g, e, sh, co = res["gl_chosen"], res["embree"], res["shared"], res["cells_only"]
    n = sh["configs"]
    px, k, kc, pc = g["pixel_size"], e["samples"], co["embree_samples"], co["pixel_size"]
    return [
        (f"GL {px:g} m, one configuration", scaled(g["phases_side_by_side"], g["frame_s"])),
        (f"GL {px:g} m, shared static, {n} configurations",
         scaled(sh["phases_per_config_frame"], sh["frame_s_at_configs"])),
        (f"Embree {k} rays/face", {"rays": e["frame_s"]}),
        (f"Embree {k} rays/face, shared static", {"rays": e["shared"]["frame_s_at_configs"]}),
        (f"cells only: GL {pc:g} m, one configuration", scaled(co["gl_phases"], co["gl_frame_s"])),
        (f"cells only: GL {pc:g} m, shared static", scaled(co["shared"]["phases_per_config_frame"],
                                                           co["shared"]["frame_s_at_configs"])),
        (f"cells only: Embree {kc} rays/face", {"rays": co["embree_frame_s"]}),
        (f"cells only: Embree {kc} rays/face, shared static", {"rays": co["embree_shared"]["frame_s_at_configs"]}),
    ]


def plot(res: dict, path: Path) -> None:
    """``throughput.png``: what accuracy costs (per-face MAE against frame time, GL's pixel sizes and Embree
    at the bar), and every loop's time per configuration and sun position by phase, with the issue's 3x
    Embree line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [1, 1.4]})
    gl = res["gl"]
    ax0.plot([r["frame_s"] for r in gl], [r["mae_max"] for r in gl], "o-", color="tab:blue",
             label="GL, one configuration (pixel sweep)")
    for r in gl:
        ax0.annotate(f"{r['pixel_size']:g} m", (r["frame_s"], r["mae_max"]), textcoords="offset points",
                     xytext=(5, 4), fontsize=8)
    e, g, sh = res["embree"], res["gl_chosen"], res["shared"]
    emae = e["accuracy"][-1]["mae_max"]
    ax0.errorbar([g["frame_s"]], [g["mae_max"]], yerr=[g["mae_max_se"]], fmt="s", color="tab:blue", ms=8,
                 label=f"GL {g['pixel_size']:g} m side by side")
    ax0.plot([sh["frame_s_at_configs"]], [g["mae_max"]], "D", color="tab:cyan", ms=8,
             label=f"GL shared static ({sh['configs']} configurations)")
    ax0.errorbar([e["frame_s"]], [emae], yerr=[e["accuracy"][-1]["mae_max_se"]], fmt="^", color="tab:red", ms=9,
                 label=f"Embree {e['samples']} rays/face")
    ax0.plot([e["shared"]["frame_s_at_configs"]], [emae], "v", color="tab:orange", ms=9,
             label="Embree shared static")
    ax0.axhline(res["bar"], color="k", ls="--", lw=1, label=f"bar: MAE {res['bar']:g}")
    ax0.axvline(e["frame_s"] / 3, color="tab:red", ls=":", lw=1, label="3x Embree's frames per second")
    ax0.set_xlabel("time per configuration and sun position [s]")
    ax0.set_ylabel("per-face MAE of the sunlit fraction (worse of 2 suns)")
    ax0.set_title("what accuracy costs")
    ax0.set_ylim(bottom=0)
    ax0.legend(fontsize=7)
    ax0.set_xlim(0, 1.15 * max([r["frame_s"] for r in gl] + [e["frame_s"], g["frame_s"]]))
    bars = frame_bars(res)
    colours = dict(upload="tab:cyan", setup="tab:gray", render="tab:blue", probe="tab:green", count="tab:purple",
                   copy="tab:pink", readback="tab:olive", accumulate="tab:brown", rays="tab:red", frame="tab:blue")
    shown: set[str] = set()
    for i, (label, phases) in enumerate(bars):
        left = 0.0
        for ph, v in phases.items():
            ax1.barh(i, v, left=left, color=colours.get(ph, "black"), label=None if ph in shown else ph)
            shown.add(ph)
            left += v
        ax1.text(left, i, f" {left:.3g} s", va="center", fontsize=8)
    half = len(bars) // 2  # the per-face loops, then the cells-only ones (frame_bars)
    for i0, base in ((0, res["embree"]["frame_s"]), (half, res["cells_only"]["embree_frame_s"])):
        ax1.plot([base / 3] * 2, [i0 - 0.45, i0 + half - 0.55], color="k", ls=":", lw=1)
    ax1.set_yticks(range(len(bars)), [b[0] for b in bars], fontsize=8)
    ax1.invert_yaxis()
    ax1.set_xlabel("time per configuration and sun position [s] (dotted: 3x Embree's frames per second)")
    ax1.set_title("at the bar, side by side, by phase")
    ax1.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"benchmarks.throughput: {res['faces']:,} faces ({res['trees']:,} trees); {res.get('renderer', '')}",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_city_project(work: Path, cells: int, trees: int, configs: int, period: dict, render: dict,
                       name: str) -> Path:
    """The bench's city as files a run reads: ``work/dsm.tif`` (1 m, EPSG:27700), ``configs`` tree
    plans ``planNN.csv`` of ``trees`` Quaternius trees each (different placements), and
    ``work/<name>.yaml`` over ``period`` with ``render``'s keys and instancing; returns the YAML's path."""
    import pandas as pd
    import rasterio
    import yaml
    from rasterio.crs import CRS
    from rasterio.transform import Affine

    work.mkdir(parents=True, exist_ok=True)
    dsm, open_mask = urban_dsm(cells)
    profile = dict(driver="GTiff", width=cells, height=cells, count=1, dtype="float32", crs=CRS.from_epsg(27700),
                   transform=Affine(1.0, 0.0, dsm.x0, 0.0, -1.0, dsm.y0), nodata=-9999.0)
    with rasterio.open(work / "dsm.tif", "w", **profile) as ds:
        ds.write(dsm.heights.astype(np.float32), 1)
    model = read_tree_model(QUATERNIUS, "y")
    confs = []
    for i in range(configs):
        inst = street_trees(model, dsm, open_mask, trees, seed=100 + i)
        pd.DataFrame({"x": inst.xyz[:, 0], "y": inst.xyz[:, 1], "z": inst.xyz[:, 2],
                      "height": inst.scale * model.height, "rotation": inst.rotation}).to_csv(
            work / f"plan{i:02d}.csv", index=False, float_format="%.4f")
        confs.append({"name": f"plan{i:02d}", "trees": {"positions": f"plan{i:02d}.csv", "model": str(QUATERNIUS),
                                                        "up": "y"}})
    cfg = {"name": name, "dsm": "dsm.tif", "period": period, "configurations": confs,
           "render": {"strategy": "instanced", **render}, "output": {"dir": "results"}}
    path = work / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def run_season(out_dir: Path, cells: int, trees: int, configs: int, pixel_size: float, sun_bin: float,
               echo=print) -> dict:
    """The season itself, end to end through ``uhi-sim run``'s pipeline (not a projection).

    Writes the bench's city (DSM GeoTIFF at 1 m, EPSG:27700) and ``configs`` tree plans of ``trees``
    Quaternius trees each (CSV positions, different placements) under ``out_dir/season/``, a run
    configuration for 92 days (1 June - 31 August) hourly with instancing, time-major with the shared
    static scene and ``render.sun_bin``, runs it and reports the wall time and the time per phase.
    """
    from uhi_sim.config import load_config
    from uhi_sim.run import run

    path = write_city_project(
        out_dir / "season", cells, trees, configs,
        {"start": "2026-06-01T00:00:00Z", "end": "2026-09-01T00:00:00Z", "step": "1h"},
        {"pixel_size": pixel_size, "refine": 1, "max_tile": 8192, "order": "time-major", "share_static": True,
         "sun_bin": sun_bin}, "season")
    echo(f"season run: {path} ({configs} configurations x {trees} trees, 92 days hourly, pixel {pixel_size} m, "
         f"render.sun_bin {sun_bin:g} deg)")
    t0 = time.perf_counter()
    summary = run(load_config(path), progress=True, echo=echo)
    wall = time.perf_counter() - t0
    for line in summary.lines():
        echo(line)
    res = {"wall_s": wall, "wall_min": wall / 60, "renders": summary.renders, "phases": summary.phases,
           "sun_bins": summary.sun_bins, "configs": configs, "trees": trees, "pixel_size": pixel_size,
           "sun_bin": sun_bin, "renderer": summary.renderer}
    record(out_dir, "season_run", {"cells": cells, "trees": trees, "configs": configs, "pixel_size": pixel_size,
                                   "sun_bin": sun_bin, "days": 92, "step": "1h"},
           res, gl_renderer=summary.renderer, module="benchmarks.throughput")
    echo(f"season, end to end: {wall / 60:.1f} min wall for {configs} configurations (bar: 30 min)")
    return res


@click.command("throughput")
@quick_option("a 200 x 200 m scene, 4,000 sampled faces (about a minute)")
@click.option("--cells", type=int, help="DSM side [1 m cells] (quick 200, full 1000).")
@click.option("--trees", type=int, help="Trees in the configuration (default 10,000 per km2).")
@click.option("--configs", type=int, default=10, show_default=True, help="Configurations in the season projection.")
@click.option("--pixel-sizes", default="0.5,0.35,0.3,0.25", show_default=True, help="[m] candidates, comma-separated.")
@click.option("--max-tile", type=int, default=8192, show_default=True,
              help="[px] largest render target side (each tile draws the whole scene again).")
@click.option("--season-run", "season", is_flag=True,
              help="Instead: run the season end to end through the pipeline (92 days hourly, --configs plans).")
@click.option("--pixel-size", type=float, default=0.3, show_default=True,
              help="[m] --season-run's pixel size (the cheapest meeting the bar in the bench).")
@click.option("--sun-bin", type=float, default=2.0, show_default=True, help="[deg] --season-run's render.sun_bin.")
@out_option("throughput")
@reports_errors
def command(quick, cells, trees, configs, pixel_sizes, max_tile, season, pixel_size, sun_bin, out) -> None:
    """GL sun views vs per-face Embree ray casting at the accuracy bar; a season projected (or run)."""
    cells = cells or (200 if quick else 1000)
    trees = trees if trees is not None else int(round(10000 * (cells / 1000) ** 2))
    if season:
        run_season(out, cells, trees, configs, pixel_size, sun_bin, echo=click.echo)
        return
    sizes = [float(v) for v in pixel_sizes.split(",") if v.strip()]
    run_throughput(out, cells, trees, configs, sizes, sample=4000 if quick else 20000, max_tile=max_tile,
                   echo=click.echo)


if __name__ == "__main__":
    command()
