"""``python -m benchmarks.thermal``: what the thermal effects (``reflected``, ``longwave``,
``surface_temperature``) cost in time and memory, beside the sun-view renders they come after.

The scene: the north-west ``--cells`` x ``--cells`` crop of :mod:`benchmarks.throughput`'s bench city
(a 1000 x 1000 m urban DSM at 1 m, about 2 million faces, and 10,000 instanced Quaternius trees per
km2), land cover roofs / walls / asphalt / grass. A clear June day at 51.5 N, hourly.

1. **Per time step, side by side in one process**: the sun-view render of a step (render, count, the
   per-face sums of :class:`~uhi_sim.passes.FrameSums`), median over ``--suns`` sun positions of the
   day, against the thermal march's step (reflected and longwave exchange through the face view
   factors, sparse matrix-vector products, and the surface energy balance with conduction, predictor
   and corrector): :func:`uhi_sim.thermal.march.march` timed over ``--steps`` steps, divided. The
   march is profiled (cProfile): the sparse products, the Thomas elimination and substitution, the
   Newton iteration with the step's fluxes, and the rest of the loop.
2. **Once per geometry**: the face view factors
   (:func:`uhi_sim.thermal.exchange.build_face_operator`, the GL compute-shader ray caster) at
   ``sky.directions`` 145 and at fewer directions (the accuracy knob: each one's sky view and view
   to the surfaces against 145's), rays per second, and the operator's bytes per face.
3. **Memory per face**: the view operator, the march's copy of it, the static
   :class:`~uhi_sim.thermal.balance.Surfaces`, the state array, the lit fractions (1 byte per face
   and sun bin), and the march's peak (tracemalloc).
4. **Scale**: the view factors on crops (``--vf-cells``) extrapolated linearly in faces to the full
   city (a ray's cost does not depend on the scene's size at a fixed density of buildings, and the
   rays grow with the faces); the march and the render on ``--cells``.
5. **A season with thermal effects** (92 days June-August hourly at 51.5 N, ``--configs``
   configurations, the spin-up days included): the shortwave season's renders (every sun-up hour and
   ``render.sun_bin`` 2 deg), plus the sky directions' renders, the view factors per geometry and the
   march's steps, projected from the measured per-step times and the extrapolated view factors.

Writes ``NAME.csv`` (the per-step and per-build timings), ``NAME.png`` and the result file
``NAME.json`` under ``--out`` (``outputs/bench/thermal``); NAME is ``thermal`` with ``--quick``, else
``thermal_full`` (both have a table in ``docs/performance.md``).
"""

from __future__ import annotations

import cProfile
import pstats
import time
import tracemalloc
from pathlib import Path
from types import SimpleNamespace

import click
import numpy as np
import pandas as pd
import pvlib
import scipy.sparse as sp

from benchmarks._common import QUATERNIUS, out_option, preset, quick_option, record, reports_errors
from benchmarks.throughput import season_renders, street_trees, urban_dsm
from uhi_sim import skylongwave
from uhi_sim.config import Transmissivity
from uhi_sim.heat import balance_faces, canopy_columns, face_codes
from uhi_sim.passes import LIT_SCALE, FrameSums
from uhi_sim.render.context import describe
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.instances import read_tree_model
from uhi_sim.scene.mesh import dsm_to_mesh, empty_mesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import solar_position, sun_vectors
from uhi_sim.thermal import balance, conduction, exchange, raytrace
from uhi_sim.thermal import materials as mat
from uhi_sim.thermal.march import Exchange, Forcing, march

#: the bench city's side [cells] (:mod:`benchmarks.throughput`'s full scene)
CITY = 1000
#: trees per km2 (the bench city's density)
TREES_PER_KM2 = 10000
LATITUDE, LONGITUDE = 51.5, -0.1
#: [m] the sun views' pixel size (the cheapest meeting the accuracy bar in benchmarks.throughput)
PIXEL_SIZE = 0.3
MAX_TILE = 8192
#: the season: 92 days (1 June - 31 August) hourly, the default ``thermal.spinup_days`` before it
SEASON_DAYS, SPINUP_DAYS = 92, 3
SKY_DIRECTIONS = 145
PRESETS = {"quick": {"cells": 300, "vf_cells": (300,), "directions": (145, 32), "suns": 4, "steps": 48,
                     "march_copies": 1, "full_render": False},
           # the direction counts on the smallest crop, 145 on the others
           "full": {"cells": 500, "vf_cells": (250, 500), "directions": (145, 64, 32), "suns": 6, "steps": 48,
                    "march_copies": 4, "full_render": True}}
#: the functions the profile of the march step reads (module file, function name)
PROFILED = {"incoming": "march.py", "longwave": "march.py", "eliminate": "conduction.py",
            "substitute": "conduction.py", "step": "balance.py", "march": "march.py"}


def bench_city(cells: int):
    """The north-west ``cells`` x ``cells`` crop of the bench city: its Dsm, DSM mesh, trees (TreeSet,
    instanced, the city's density) and land cover ((rows, cols) float64 UMEP codes: 2 buildings,
    5 grass in one street block of three, 1 asphalt elsewhere)."""
    full, open_full = urban_dsm(CITY)
    dsm = Dsm(full.heights[:cells, :cells].copy(), full.x0, full.y0, full.cell_size)
    open_mask = open_full[:cells, :cells]
    model = read_tree_model(QUATERNIUS, "y")
    inst = street_trees(model, dsm, open_mask, int(round(TREES_PER_KM2 * (cells / 1000) ** 2)))
    origin = np.array([*dsm.centre, float(dsm.heights.mean())])
    rows, cols = np.mgrid[0:cells, 0:cells]
    landcover = np.where(open_mask, np.where((rows // 60 + cols // 60) % 3 == 0, 5.0, 1.0), 2.0)
    return dsm, dsm_to_mesh(dsm), TreeSet(empty_mesh(), inst, origin), origin, landcover


def day_forcing(days: int, lit_dirs: np.ndarray) -> tuple[Forcing, np.ndarray]:
    """``days`` clear June days hourly at 51.5 N (pvlib's Ineichen clear sky; air temperature 17 +- 6
    degC peaking at 15 h, 60 % humidity, 2.5 m s-1 wind, Prata's clear sky longwave), each sun-up step
    reading the lit fractions of the nearest of the rendered sun directions ``lit_dirs`` (k, 3), as a
    sun bin does. Also the steps' sun vectors (T, 3)."""
    starts = pd.date_range("2026-06-01", periods=24 * days, freq="1h", tz="UTC")
    mid = starts + pd.Timedelta(minutes=30)
    az, el = solar_position(mid, LATITUDE, LONGITUDE)
    sun = sun_vectors(az, el)
    sky = pvlib.location.Location(LATITUDE, LONGITUDE).get_clearsky(mid)
    up = el > 0
    dni = np.where(up, sky["dni"].to_numpy(), 0.0)
    dhi = np.where(up, sky["dhi"].to_numpy(), 0.0)
    hour = mid.hour.to_numpy() + 0.5
    ta = 17.0 + 6.0 * np.sin(2 * np.pi * (hour - 9.0) / 24.0)
    rh = np.full(len(mid), 60.0)
    lit_row = np.where(up, np.argmax(sun @ lit_dirs.T, axis=1), -1)
    T = len(mid)
    return Forcing(start=starts.tz_localize(None).to_numpy(), hours=np.ones(T), sun=sun, dni=dni, dhi=dhi,
                   ghi=dni * np.clip(sun[:, 2], 0, None) + dhi, l_sky=skylongwave.sky_longwave(ta, rh, "prata"),
                   ta=ta, wind=np.full(T, 2.5), lit_row=lit_row, recorded=np.ones(T, bool),
                   day=np.arange(T) // 24, point_tau=np.ones(T), sub_sun=sun[:, None, :]), sun


def balance_surfaces(dsm: Dsm, terrain, landcover: np.ndarray) -> tuple[np.ndarray, balance.Surfaces]:
    """The balance faces (TOP and WALL) and their materials' properties (SOLWEIG's default table)."""
    faces = balance_faces(terrain)
    codes = face_codes(terrain, faces, landcover, None, dsm)
    index, materials = mat.face_materials(codes, mat.DEFAULT_MATERIALS)
    return faces, balance.surfaces(materials, index)


def faced_rays(normals: np.ndarray, n_directions: int) -> int:
    """The rays :func:`~uhi_sim.thermal.exchange.build_face_operator` traces: the (face, direction)
    pairs of the whole sphere's quadrature with ``normal . moment > 0``."""
    _, moments = exchange.sphere_directions(n_directions)
    n = np.where((np.abs(normals) > 0).any(axis=1, keepdims=True), normals, (0.0, 0.0, 1.0))
    return int(sum(int(((n[a:a + 200000] @ moments.T) > 0).sum()) for a in range(0, len(n), 200000)))


def march_exchange(op: exchange.ViewOperator, faces: np.ndarray) -> Exchange:
    """The march's view factors: ``op``'s columns of the balance faces (as :func:`uhi_sim.heat.configuration_heat`)."""
    return Exchange(op.sky, op.canopy, op.outside, op.faces.tocsc()[:, faces].tocsr(), op.sky_deficit)


def copies(ex: Exchange, surfaces: balance.Surfaces, normals, svf, lit, k: int):
    """``k`` side-by-side copies of a crop for the march (block-diagonal view factors): a scene of ``k``
    times its faces with the crop's view factors, materials and lit fractions."""
    if k == 1:
        return ex, surfaces, normals, svf, lit
    def rep(a):
        return np.concatenate([a] * k, axis=-1)

    col = surfaces.column
    column = conduction.Column(rep(col.capacity), rep(col.conductance), rep(col.inner_conductance),
                               rep(col.inner_temperature))
    big = balance.Surfaces(column, rep(surfaces.emissivity), rep(surfaces.albedo), rep(surfaces.water),
                           rep(surfaces.water_temperature))
    ex_k = Exchange(rep(ex.sky), rep(ex.canopy), rep(ex.outside), sp.block_diag([ex.faces] * k, format="csr"),
                    rep(ex.sky_deficit) if ex.sky_deficit is not None else None)
    return ex_k, big, np.concatenate([normals] * k), rep(svf), np.concatenate([lit] * k, axis=1)


def march_profile(args: tuple, steps: int) -> dict[str, float]:
    """[s] per step of the march's parts (cProfile, cumulative): ``matvec`` (the sparse products of the
    reflected and longwave exchange), ``thomas`` (the conduction's elimination and substitution),
    ``newton`` (:func:`uhi_sim.thermal.balance.step` without them: the Newton iteration and the step's
    fluxes), ``other`` (the march's own loop: direct and diffuse, the sums), ``total``."""
    forcing = args[0]
    prof = cProfile.Profile()
    prof.enable()
    march(_first(forcing, steps), *args[1:])
    prof.disable()
    stats = pstats.Stats(prof).stats
    cum = dict.fromkeys(PROFILED, 0.0)
    in_step = 0.0  # the Thomas parts called from inside balance.step (the elimination is the march's own)
    for (file, _, func), (_, _, _, ct, callers) in stats.items():
        if PROFILED.get(func) and file.endswith(PROFILED[func]):
            cum[func] += ct
            if func in ("eliminate", "substitute"):
                in_step += sum(c[3] for (f, _, fn), c in callers.items() if fn == "step" and f.endswith("balance.py"))
    out = {"matvec": cum["incoming"] + cum["longwave"], "thomas": cum["eliminate"] + cum["substitute"],
           "newton": cum["step"] - in_step}
    out["other"] = cum["march"] - sum(out.values())
    out["total"] = cum["march"]
    return {k: v / steps for k, v in out.items()}


def _first(forcing: Forcing, steps: int) -> Forcing:
    """The first ``steps`` steps of ``forcing``."""
    return Forcing(**{f: getattr(forcing, f)[:steps] for f in forcing.__dataclass_fields__})


def newton_iterations(forcing: Forcing, surfaces: balance.Surfaces, ex: Exchange, svf: np.ndarray,
                      tol: float = 1e-6) -> dict[str, int]:
    """Newton iterations a balance solve needs at noon and at midnight of ``forcing``'s first day, from
    every node at the air temperature: the fewest ``max_iter`` whose step closes every face's balance
    to ``tol`` [W m-2] (the march's own tolerance is 1e-9; the last iteration only confirms it)."""
    out = {}
    for name, t in (("noon", 12), ("midnight", 0)):
        ta = float(forcing.ta[t])
        state = balance.initial_state(surfaces, ta)
        black = balance.SIGMA * (ta + balance.KELVIN) ** 4
        l_in = ex.longwave(np.full(surfaces.n, black), float(forcing.l_sky[t]), black, black, black)
        k_abs = (1.0 - surfaces.albedo) * (forcing.dhi[t] * svf + forcing.dni[t] * max(forcing.sun[t][2], 0.0))
        for k in range(1, 51):
            _, fl = balance.step(state, surfaces, k_abs, l_in, ta, 2.5, 3600.0, max_iter=k)
            if np.nanmax(np.abs(fl.residual)) < tol:
                break
        out[name] = k
    return out


def run_thermal_bench(out_dir: Path, cells: int, vf_cells: tuple[int, ...], directions: tuple[int, ...], suns: int,
                      steps: int, march_copies: int, configs: int, full_render: bool, name: str = "thermal",
                      echo=print) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    trunk = Transmissivity.model_fields["trunk_materials"].default
    res: dict = {"cells": cells, "pixel_size": PIXEL_SIZE, "latitude": LATITUDE}
    rows: list[dict] = []
    # -- the view factors on the crops (each crop's own engine; the rays do not depend on the sun views)
    vf = []
    main = None
    for c in sorted(set(vf_cells) | {cells}):
        t0 = time.perf_counter()
        dsm, terrain, ts, origin, landcover = bench_city(c)
        faces, surfaces = balance_surfaces(dsm, terrain, landcover)
        echo(f"{c} x {c} m: {terrain.n_faces:,} DSM faces ({len(faces):,} with a balance), {ts.n_faces:,} tree faces "
             f"({ts.instances.n:,} trees), built in {time.perf_counter() - t0:.1f} s")
        hf = raytrace.HeightField.from_dsm(dsm, canopy_columns(dsm, ts, None, 0.0, trunk))
        with SunViewEngine(terrain, origin, RenderSettings(PIXEL_SIZE, MAX_TILE), "instanced") as gl:
            res["renderer"] = describe(gl.ctx)
            tracer = gl.ray_tracer(hf)
            ops = {}
            for k in directions if c == min(vf_cells) else (SKY_DIRECTIONS,) if c in vf_cells else ():
                rays = faced_rays(terrain.normals[faces], k)
                t0 = time.perf_counter()
                op = exchange.build_face_operator(tracer, terrain, hf, k, faces)
                dt = time.perf_counter() - t0
                ops[k] = op
                ex = march_exchange(op, faces)
                row = {"cells": c, "faces": len(faces), "directions": k, "rays": rays, "seconds": dt,
                       "rays_per_s": rays / dt, "operator_bytes_per_face": op.nbytes / len(faces),
                       "march_exchange_bytes_per_face": _csr_bytes(ex) / len(faces),
                       "nnz_per_face": op.faces.nnz / len(faces)}
                if k != SKY_DIRECTIONS and SKY_DIRECTIONS in ops:
                    ref = ops[SKY_DIRECTIONS]
                    row["sky_mae"] = float(np.mean(np.abs(op.sky - ref.sky)))
                    row["surfaces_mae"] = float(np.mean(np.abs(np.asarray(op.faces.sum(axis=1)).ravel()
                                                                - np.asarray(ref.faces.sum(axis=1)).ravel())))
                vf.append(row)
                rows.append({"what": "view factors", **row})
                echo(f"  view factors, {k} directions: {dt:.1f} s, {rays / 1e6:.1f} M rays ({rays / dt / 1e6:.2f} M/s), "
                     f"{row['operator_bytes_per_face']:.0f} B per face, {row['nnz_per_face']:.1f} surfaces per face"
                     + (f"; against 145: sky view MAE {row['sky_mae']:.4f}, surfaces {row['surfaces_mae']:.4f}"
                        if "sky_mae" in row else ""))
            if c == cells:
                if SKY_DIRECTIONS not in ops:
                    ops[SKY_DIRECTIONS] = exchange.build_face_operator(tracer, terrain, hf, SKY_DIRECTIONS, faces)
                main = (dsm, terrain, ts, origin, faces, surfaces, ops[SKY_DIRECTIONS], gl, hf)
                res.update(_steps_side_by_side(main, suns, steps, march_copies, echo, rows))
    res["view_factors"] = vf
    if full_render:
        res["full_city_render"] = render_city(suns, rows, echo)
    # -- extrapolated to the full city, linearly in faces (rays/s of the largest crop at each count)
    full_faces = res["full_city_faces"] = _full_city_faces()
    # each direction count from the largest crop it was built on
    res["view_factors_full_city"] = {str(r["directions"]): {"seconds": r["seconds"] * full_faces / r["faces"],
                                                            "from_cells": r["cells"],
                                                            "rays": r["rays"] * full_faces / r["faces"]}
                                     for r in sorted(vf, key=lambda r: r["cells"])}
    res["season"] = _season(res, configs)
    record(out_dir, name, {"cells": cells, "vf_cells": list(vf_cells), "directions": list(directions),
                                "suns": suns, "steps": steps, "march_copies": march_copies, "configs": configs,
                                "full_render": full_render,
                                "pixel_size": PIXEL_SIZE, "max_tile": MAX_TILE}, res, gl_renderer=res["renderer"], module="benchmarks.thermal")
    pd.DataFrame(rows).to_csv(out_dir / f"{name}.csv", index=False, float_format="%.6g")
    plot(res, out_dir / f"{name}.png")
    for line in summary_lines(res):
        echo(line)
    echo(f"wrote {out_dir}/{name}.csv, {name}.png, {name}.json")
    return res


def _csr_bytes(ex: Exchange) -> int:
    f = ex.faces
    return int(f.data.nbytes + f.indices.nbytes + f.indptr.nbytes + ex.sky.nbytes + ex.canopy.nbytes
               + ex.outside.nbytes + (ex.sky_deficit.nbytes if ex.sky_deficit is not None else 0))


def _full_city_faces() -> int:
    """Balance faces of the full 1000 x 1000 city (its mesh built, no GL)."""
    dsm, _ = urban_dsm(CITY)
    return int(len(balance_faces(dsm_to_mesh(dsm))))


def day_suns(suns: int) -> np.ndarray:
    """(suns, 3): sun vectors spread over the sun-up hours (above 3 deg) of :func:`day_forcing`'s day."""
    _, sun = day_forcing(1, np.array([[0.0, 0.0, 1.0]]))
    up = np.flatnonzero(sun[:, 2] > np.sin(np.radians(3.0)))
    return sun[up[np.linspace(0, len(up) - 1, suns).astype(int)]]


def render_steps(gl, terrain, ts: TreeSet, dirs: np.ndarray, rows: list) -> tuple[list[float], np.ndarray]:
    """The render step (render, count, :class:`~uhi_sim.passes.FrameSums`) of each sun ``dirs`` (k, 3) on
    the open engine ``gl`` with ``ts`` loaded here, view fitted to the geometry: the times [s] and the
    lit fractions of the DSM faces, (k, n_dsm) uint8 in 1/255 (the thermal effects' copy, not timed)."""
    n_dsm = terrain.n_faces
    gl.load(ts)
    box = gl.geometry_box(ts)
    sums = FrameSums(SimpleNamespace(terrain=terrain), ts)
    gl.render(dirs[0], box)  # warm-up: targets, counters, shader compilation
    times, lit = [], np.zeros((len(dirs), n_dsm), np.uint8)
    for k, d in enumerate(dirs):
        t0 = time.perf_counter()
        counts = gl.render(d, box)
        sums.add(counts, d, 800.0, 1.0)
        times.append(time.perf_counter() - t0)
        lit[k] = np.rint(sums.lit[:n_dsm] * LIT_SCALE)  # as passes._Sums keeps it for the march
        rows.append({"what": "render step", "faces": n_dsm + ts.n_faces, "sun": k,
                     "elevation_deg": float(np.degrees(np.arcsin(d[2]))), "seconds": times[-1]})
    return times, lit


def render_city(suns: int, rows: list, echo=print) -> dict:
    """The render step on the full bench city (1000 x 1000 m, 10,000 trees), median over ``suns``."""
    t0 = time.perf_counter()
    dsm, terrain, ts, origin, _ = bench_city(CITY)
    echo(f"full city: {terrain.n_faces:,} DSM faces + {ts.n_faces:,} tree faces, built in "
         f"{time.perf_counter() - t0:.1f} s")
    with SunViewEngine(terrain, origin, RenderSettings(PIXEL_SIZE, MAX_TILE), "instanced") as gl:
        times, _ = render_steps(gl, terrain, ts, day_suns(suns), rows)
    step = float(np.median(times))
    echo(f"  render step on the full city: median {1e3 * step:.0f} ms")
    return {"render_step_s": step, "render_steps_s": times, "faces": terrain.n_faces + ts.n_faces,
            "dsm_faces": terrain.n_faces}


def _steps_side_by_side(main, suns: int, steps: int, march_copies: int, echo, rows: list) -> dict:
    """The render step and the march step on the same scene, in one process (see the module)."""
    dsm, terrain, ts, origin, faces, surfaces, op, gl, hf = main
    n_dsm = terrain.n_faces
    dirs = day_suns(suns)
    render_s, lit = render_steps(gl, terrain, ts, dirs, rows)
    render_step = float(np.median(render_s))
    echo(f"  render step (render, count, per-face sums), {len(dirs)} suns: median {1e3 * render_step:.0f} ms "
         f"({n_dsm + ts.n_faces:,} faces, {PIXEL_SIZE} m pixels)")
    ex = march_exchange(op, faces)
    normals = terrain.normals[faces]
    args = copies(ex, surfaces, normals, op.sky, lit[:, faces], march_copies)
    ex_k, surf_k, normals_k, svf_k, lit_k = args
    n = surf_k.n
    days = max(1, -(-steps // 24))
    whole, _ = day_forcing(days, dirs)
    forcing = _first(whole, steps)
    lit_cols = np.arange(n)
    margs = (forcing, surf_k, normals_k, svf_k, lit_k, lit_cols, ex_k)
    march(_first(forcing, 2), *margs[1:])  # warm-up
    t0 = time.perf_counter()
    result = march(*margs)
    march_step = (time.perf_counter() - t0) / steps
    for t in range(steps):
        rows.append({"what": "march step", "faces": n, "seconds": march_step})
    prof = march_profile(margs, min(steps, 12))
    iters = newton_iterations(whole, surf_k, ex_k, svf_k)
    # memory: the march's peak over two steps (tracemalloc), per face
    tracemalloc.start()
    march(_first(forcing, 2), *margs[1:])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    state = balance.initial_state(surf_k, 20.0)
    per_face = {"view_operator": op.nbytes / len(faces), "march_exchange": _csr_bytes(ex) / len(faces),
                "surfaces": surf_k.nbytes / n, "state": state.nbytes / n, "lit_per_bin": 1.0,
                "march_peak": peak / n, "layers": surf_k.column.n_nodes - 1}
    ratio = march_step / render_step if march_copies == 1 else None  # only on the same scene
    on = f"{march_copies} copies of the {dsm.shape[0]} x {dsm.shape[0]} crop" if march_copies > 1 else "the crop"
    echo(f"  march step ({n:,} faces, {on}; reflected + longwave exchange + balance, predictor and corrector): "
         f"{1e3 * march_step:.0f} ms" + (f" = {ratio:.2f} x the render step" if ratio else "") + f"; max residual {result.max_residual:.1e} W m-2")
    echo("  march step by part [ms]: " + ", ".join(f"{k} {1e3 * v:.0f}" for k, v in prof.items())
         + f"; Newton iterations to 1e-6 W m-2: noon {iters['noon']}, midnight {iters['midnight']}")
    echo("  memory per face [B]: " + ", ".join(f"{k} {v:.0f}" for k, v in per_face.items()))
    scale = {"render_faces": n_dsm + ts.n_faces, "render_dsm_faces": n_dsm, "march_faces": n,
             "march_on": on, "march_copies": march_copies}
    return {"render_step_s": render_step, "render_steps_s": render_s, "march_step_s": march_step,
            "ratio_march_over_render": ratio, "march_parts_s": prof, "newton_iterations": iters,
            "max_residual": result.max_residual, "memory_per_face": per_face, "scale": scale,
            "march_steps": steps, "sun_elevations_deg": [float(np.degrees(np.arcsin(d[2]))) for d in dirs]}


def _season(res: dict, configs: int) -> dict:
    """The season projected: per configuration and for ``configs``, configuration-major (see the module)."""
    renders = season_renders((2.0,))
    steps = (SEASON_DAYS + SPINUP_DAYS) * 24
    sc = res["scale"]
    full = res["full_city_faces"]
    # per-step times on the full city: the march linearly in faces; the render as measured on its scene,
    # scaled in faces too where the scene is smaller (stated)
    march_full = res["march_step_s"] * full / sc["march_faces"]
    measured = "full_city_render" in res
    render_full = (res["full_city_render"]["render_step_s"] if measured
                   else res["render_step_s"] * full / sc["render_dsm_faces"])
    vf_full = res["view_factors_full_city"][str(SKY_DIRECTIONS)]["seconds"]
    rows = []
    for b, n in renders.items():
        sw = n * render_full
        sky = SKY_DIRECTIONS * render_full
        th = sky + vf_full + steps * march_full
        rows.append({"sun_bin_deg": b, "renders": n, "sky_renders": SKY_DIRECTIONS,
                     "shortwave_min_per_config": sw / 60, "sky_min_per_config": sky / 60,
                     "view_factors_min_per_config": vf_full / 60,
                     "march_min_per_config": steps * march_full / 60, "thermal_added_min_per_config": th / 60,
                     "with_thermal_min_per_config": (sw + th) / 60,
                     "shortwave_min": configs * sw / 60, "with_thermal_min": configs * (sw + th) / 60})
    return {"configs": configs, "march_steps": steps, "spinup_days": SPINUP_DAYS, "render_step_full_s": render_full,
            "render_measured_on_full_city": measured, "ratio_full_city": march_full / render_full,
            "march_step_full_s": march_full, "view_factors_full_s": vf_full, "rows": rows,
            "note": "projected, configuration-major: the march step measured on the bench's scene scaled linearly "
                    "in faces to the full city; the render step measured on the full city (else scaled linearly in "
                    "faces from the crop, which overstates it: a frame's fixed costs do not grow); view factors "
                    "from the largest crop, linear in faces; shortwave = the sun views; the thermal effects add the sky "
                    "directions' renders (they need the sky view; a shortwave run with the sky effect has them already), "
                    "the view factors and the march"}


def summary_lines(res: dict) -> list[str]:
    sc, m = res["scale"], res["memory_per_face"]
    lines = [f"per step on {sc['render_faces']:,} faces (render) / {sc['march_faces']:,} balance faces (march, "
             f"{sc['march_on']}): render {1e3 * res['render_step_s']:.0f} ms, march {1e3 * res['march_step_s']:.0f} ms"
             + (f", ratio {res['ratio_march_over_render']:.2f} (goal: <= 1)" if sc["march_copies"] == 1 else "")]
    for k, v in res["view_factors_full_city"].items():
        lines.append(f"view factors on the full city ({res['full_city_faces']:,} faces), {k} directions: "
                     f"{v['seconds'] / 60:.1f} min (extrapolated from {v['from_cells']} x {v['from_cells']})")
    lines.append(f"memory per face: view operator {m['view_operator']:.0f} B, march's copy {m['march_exchange']:.0f} B, "
                 f"surfaces {m['surfaces']:.0f} B, state {m['state']:.0f} B, march peak {m['march_peak']:.0f} B, "
                 f"1 B per sun bin")
    s = res["season"]
    lines.append(f"full city per step ({res['full_city_faces']:,} balance faces): march {1e3 * s['march_step_full_s']:.0f} "
                 f"ms (linear in faces) against render {1e3 * s['render_step_full_s']:.0f} ms ("
                 + ("measured" if s["render_measured_on_full_city"] else "scaled from the crop, an overstatement")
                 + f"): ratio {s['ratio_full_city']:.2f}")
    for r in s["rows"]:
        what = "every sun-up hour" if r["sun_bin_deg"] == 0 else f"render.sun_bin {r['sun_bin_deg']:g}"
        lines.append(f"season ({what}), per configuration: shortwave {r['shortwave_min_per_config']:.0f} min, "
                     f"+ thermal {r['thermal_added_min_per_config']:.0f} min (sky views {r['sky_min_per_config']:.0f}, view factors "
                     f"{r['view_factors_min_per_config']:.0f}, march {r['march_min_per_config']:.0f}); "
                     f"{s['configs']} configurations: {r['shortwave_min']:.0f} -> {r['with_thermal_min']:.0f} min")
    lines.append(f"renderer: {res['renderer']}")
    return lines


def plot(res: dict, path: Path) -> None:
    """``thermal.png``: the render step against the march step by part, and the view factors' time and
    accuracy against the number of directions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.5))
    parts = res["march_parts_s"]
    ax0.barh(0, 1e3 * res["render_step_s"], color="tab:blue", label="render step")
    left = 0.0
    for k, c in zip(("matvec", "thomas", "newton", "other"), ("tab:red", "tab:green", "tab:purple", "tab:gray")):
        v = 1e3 * max(parts[k], 0.0)
        ax0.barh(1, v, left=left, color=c, label=f"march: {k}")
        left += v
    labels = [f"render, {res['cells']} x {res['cells']} crop", f"march, {res['scale']['march_on']}"]
    if "full_city_render" in res:  # the march on copies is the full city's size: its render beside it
        ax0.barh(2, 1e3 * res["full_city_render"]["render_step_s"], color="tab:cyan", label="render step, full city")
        labels.append("render, full city")
    ax0.set_yticks(range(len(labels)), labels, fontsize=8)
    ax0.set_xlabel("time per step [ms]")
    ax0.set_title("per time step")
    ax0.legend(fontsize=7)
    largest = min(r["cells"] for r in res["view_factors"])  # the crop with every direction count
    vf = [r for r in res["view_factors"] if r["cells"] == largest]
    ax1.plot([r["directions"] for r in vf], [r["seconds"] for r in vf], "o-", color="tab:blue")
    ax1.set_xlabel("sky.directions")
    ax1.set_ylabel(f"view factors, {largest} x {largest} crop [s]", color="tab:blue")
    ax2 = ax1.twinx()
    acc = [r for r in vf if "sky_mae" in r]
    ax2.plot([r["directions"] for r in acc], [r["sky_mae"] for r in acc], "s--", color="tab:red", label="sky view")
    ax2.plot([r["directions"] for r in acc], [r["surfaces_mae"] for r in acc], "^--", color="tab:orange",
             label="view to surfaces")
    ax2.set_ylabel("MAE against 145 directions [1]", color="tab:red")
    ax2.legend(fontsize=7)
    ax1.set_title("once per geometry: the face view factors")
    fig.suptitle(f"benchmarks.thermal; {res.get('renderer', '')}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@click.command("thermal")
@quick_option("a 300 x 300 m crop of the bench city: view factors at 145 and 32 directions, render and march "
              "per step side by side (about 3 minutes)")
@click.option("--cells", type=int, help="[m] side of the crop the render and march steps run on (quick 300, full 500).")
@click.option("--vf-cells", help="[m] sides of the crops the view factors are built on, comma-separated "
              "(quick 300, full 250,500).")
@click.option("--suns", type=int, help="Sun positions rendered (quick 4, full 6).")
@click.option("--steps", type=int, help="March steps timed (default 48).")
@click.option("--march-copies", type=int, help="Copies of the crop the march runs on, block-diagonal view factors "
              "(quick 1, full 4: 4 x 500 x 500 is the full city's size).")
@click.option("--full-render/--no-full-render", default=None,
              help="Also time the render step on the full 1000 x 1000 city (quick no, full yes).")
@click.option("--configs", type=int, default=10, show_default=True, help="Configurations in the season projection.")
@out_option("thermal")
@reports_errors
def command(quick, cells, vf_cells, suns, steps, march_copies, full_render, configs, out) -> None:
    """What the thermal effects cost per time step and per geometry, beside the sun-view renders."""
    p = preset(PRESETS["quick" if quick else "full"], cells=cells, suns=suns, steps=steps, march_copies=march_copies, full_render=full_render,
               vf_cells=tuple(int(v) for v in vf_cells.split(",")) if vf_cells else None)
    run_thermal_bench(out, p["cells"], tuple(p["vf_cells"]), tuple(p["directions"]), p["suns"], p["steps"],
                      p["march_copies"], configs, p["full_render"], "thermal" if quick else "thermal_full", echo=click.echo)


if __name__ == "__main__":
    command()
