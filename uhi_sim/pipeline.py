"""The run loop: configuration-major (the paper's Algorithm 2, default) or time-major (Algorithm 1).

``prepare`` does every check that needs no GL (config, DSM, tree files, sun path) so a run never dies
on a typo after an hour; ``run`` then uploads the DSM once into static buffers and, for each
configuration, brings its trees to the GPU once (``render.strategy``) and renders every sun
position with them; each configuration's NetCDF is written atomically as soon as it is done.
With ``render.order: time-major`` every configuration is rendered per sun position (optionally over
a shared copy of the DSM's render, ``render.share_static``) and the files are written at the end.
All sun views are fitted to one box (the DSM and every configuration), so every order and strategy
renders the same pixels and writes the same values.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from uhi_sim import __version__
from uhi_sim.config import Configuration, RunConfig
from uhi_sim.errors import ConfigError, InputFileError, OutputError
from uhi_sim.exposure import FaceAccumulator, cell_values, lit_fraction
from uhi_sim.output import add_faces, grid_dataset, write_atomic, write_text_atomic
from uhi_sim.scene.dsm import Dsm, read_dsm
from uhi_sim.scene.mesh import KIND_NAMES, TriangleMesh, dsm_to_mesh
from uhi_sim.scene.trees import TreeSet, load_configuration, place_instances, read_positions, read_tree_model
from uhi_sim.sun import SiteInfo, SunPath, resolve_site, sun_path

log = logging.getLogger(__name__)

LOCK_NAME = ".uhi-sim.lock"


class UhiSimWarning(UserWarning):
    """Something a user should know about the run (it still runs)."""


@dataclass
class Scene:
    """Everything a run needs, checked, before any GL work.

    Attributes
    ----------
    dsm : Dsm
    terrain : TriangleMesh
        The DSM's triangles (static data).
    site : SiteInfo
    sun : SunPath
    trees : dict name -> TriangleMesh
        Each configuration's merged tree mesh (dynamic data).
    origin : (3,) float64
        [m] scene centre, subtracted before the float32 upload.
    hashes : dict name -> str
        sha256 of the inputs behind each configuration's result.
    """

    config: RunConfig
    dsm: Dsm
    terrain: TriangleMesh
    site: SiteInfo
    sun: SunPath
    trees: dict[str, TriangleMesh]
    origin: np.ndarray
    hashes: dict[str, str]
    geometry_keys: dict[str, str]
    warnings: list[str] = field(default_factory=list)
    #: each configuration's trees as the GPU gets them (OBJ meshes + instanced trees)
    tree_sets: dict[str, TreeSet] = field(default_factory=dict)
    #: ((3,), (3,)) float64 [m]: box of the DSM and every configuration, local frame; all sun views are
    #: fitted to it, so every configuration (and order, and strategy) sees the same pixels
    view_bounds: tuple | None = None


def _file_digest(path: Path, h: "hashlib._Hash") -> None:
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)


def input_hashes(config: RunConfig) -> tuple[dict[str, str], dict[str, str]]:
    """(result hash, geometry key) per configuration.

    The result hash covers the software version, every setting that changes values (not the buffer
    strategy or loop order, which give identical values), the DSM's bytes and the configuration's tree
    files (OBJ, or positions + model); the geometry key covers only the configuration's OBJ bytes (two
    configurations with the same key give the same result and are computed once).
    """
    common = hashlib.sha256()
    common.update(__version__.encode())
    settings = config.model_dump(mode="json", exclude={"configurations", "output", "base_dir", "name"})
    settings.get("dsm", {}).pop("path", None)
    for key in ("strategy", "order", "share_static", "capacity"):  # how, not what: every choice gives the same values
        settings.get("render", {}).pop(key, None)
    common.update(json.dumps(settings, sort_keys=True, default=str).encode())
    _file_digest(config.dsm.path, common)
    out, keys = {}, {}
    for c in config.configurations:
        g = hashlib.sha256()
        paths = list(c.obj) + ([c.trees.positions, c.trees.model] if c.trees is not None else [])
        for p in paths:
            fh = hashlib.sha256()
            _file_digest(p, fh)
            g.update(fh.digest())
        if c.trees is not None:
            g.update(f"trees up={c.trees.up}".encode())
        keys[c.name] = g.hexdigest()
        h = common.copy()
        h.update(g.digest())
        out[c.name] = h.hexdigest()
    return out, keys


def prepare(config: RunConfig) -> Scene:
    """Read and check every input (no GL). Raises :class:`~uhi_sim.errors.UhiSimError` subclasses."""
    notes: list[str] = []
    dsm = read_dsm(config.dsm.path, config.dsm.band)
    site = resolve_site(config, dsm)
    sun = sun_path(config, site)
    n_nodata = int((~dsm.valid).sum())
    if n_nodata:
        notes.append(f"DSM: {n_nodata} nodata cells ({100 * n_nodata / dsm.valid.size:.1f}%) are holes: "
                     "no geometry, no shadow, NaN in the results")
    if abs(site.grid_north_offset) > 0.5:
        notes.append(f"grid north differs from true north by {site.grid_north_offset:.2f} deg at the site; "
                     "sun azimuths are turned into the grid's frame")
    terrain = dsm_to_mesh(dsm, config.mesh.wall_angle)
    cx, cy = dsm.centre
    origin = np.array([cx, cy, float(np.nanmean(dsm.heights))])
    trees: dict[str, TriangleMesh] = {}
    tree_sets: dict[str, TreeSet] = {}
    models: dict = {}
    x_lo, x_hi = dsm.x0, dsm.x0 + dsm.shape[1] * dsm.cell_size
    y_lo, y_hi = dsm.y0 - dsm.shape[0] * dsm.cell_size, dsm.y0
    for c in config.configurations:
        inst = None
        if c.trees is not None:
            key = (str(c.trees.model), c.trees.up)
            if key not in models:
                models[key] = read_tree_model(c.trees.model, c.trees.up)
            cols = read_positions(c.trees.positions)
            inst = place_instances(models[key], cols, ground=_ground(dsm, c.trees.positions))
        tree_sets[c.name] = TreeSet(load_configuration(list(c.obj)), inst, origin)
        mesh = tree_sets[c.name].mesh
        trees[c.name] = mesh
        if mesh.n_faces:
            v = mesh.vertices
            inside = (v[:, 0] >= x_lo) & (v[:, 0] <= x_hi) & (v[:, 1] >= y_lo) & (v[:, 1] <= y_hi)
            if not inside.any():
                notes.append(f"configuration {c.name!r}: all its trees lie outside the DSM "
                             f"(x {x_lo:.1f}..{x_hi:.1f}, y {y_lo:.1f}..{y_hi:.1f}); check their CRS")
            elif not inside.all():
                notes.append(f"configuration {c.name!r}: {100 * (1 - inside.mean()):.1f}% of its tree "
                             "vertices lie outside the DSM")
    hashes, keys = input_hashes(config)
    check_view_size(config, terrain, trees, sun, site, origin)
    return Scene(config, dsm, terrain, site, sun, trees, origin, hashes, keys, notes, tree_sets,
                 scene_bounds(terrain, trees, origin))


def _ground(dsm: Dsm, source: Path):
    """``ground(x, y)`` [m]: the DSM value of the cell under each point (trees without a z column)."""

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        col = np.floor((x - dsm.x0) / dsm.cell_size).astype(np.int64)
        row = np.floor((dsm.y0 - y) / dsm.cell_size).astype(np.int64)
        inside = (row >= 0) & (row < dsm.shape[0]) & (col >= 0) & (col < dsm.shape[1])
        z = np.full(len(x), np.nan)
        z[inside] = dsm.heights[row[inside], col[inside]]
        bad = np.flatnonzero(~np.isfinite(z))
        if len(bad):
            raise InputFileError(f"{source}: {len(bad)} tree(s) without z lie outside the DSM or on nodata "
                                 f"(first at x={x[bad[0]]:.2f}, y={y[bad[0]]:.2f}); add a z column")
        return z

    return ground


def scene_bounds(terrain: TriangleMesh, trees: dict[str, TriangleMesh], origin: np.ndarray):
    """(min, max) (3,) float64 [m], local frame: the DSM and every configuration's trees."""
    verts = [terrain.vertices] + [m.vertices for m in trees.values() if m.n_faces]
    lo = np.min([v.min(axis=0) for v in verts], axis=0) - origin
    hi = np.max([v.max(axis=0) for v in verts], axis=0) - origin
    return lo, hi


def check_view_size(config: RunConfig, terrain: TriangleMesh, trees: dict[str, TriangleMesh], sun: SunPath,
                    site: SiteInfo, origin: np.ndarray) -> None:
    """Refuse pixel sizes whose largest sun view would not fit (config key ``render.pixel_size``)."""
    from uhi_sim.render.projection import image_size

    lo, hi = scene_bounds(terrain, trees, origin)
    dirs = sun.directions(site.grid_north_offset)[sun.up]
    if not len(dirs):
        return
    worst = dirs[np.argmin(dirs[:, 2])]
    w, h = image_size(lo, hi, worst, config.render.pixel_size)
    if w * h > config.render.max_pixels:
        raise ConfigError(
            f"render.pixel_size: {config.render.pixel_size} m makes a {w} x {h} px sun view at the lowest sun "
            f"({np.degrees(np.arcsin(worst[2])):.1f} deg), over render.max_pixels = {config.render.max_pixels:.3g}; "
            "use a larger pixel_size")


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on a results folder (released even when the process is killed)."""
    folder.mkdir(parents=True, exist_ok=True)
    fh = open(folder / LOCK_NAME, "a+")
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(f"{folder}: another uhi-sim run is writing to this folder (lock {LOCK_NAME}); "
                              "wait for it or choose another output.dir") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        yield
    finally:
        fh.close()


@dataclass
class RunSummary:
    """What a run did: counts, time per phase [s], warnings."""

    configurations: int = 0
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    resumed: list[str] = field(default_factory=list)
    sun_positions: int = 0
    sun_up: int = 0
    renders: int = 0
    tiles: int = 0
    phases: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    renderer: str = ""
    output_dir: Path | None = None
    buffers: dict = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = [f"configurations: {self.configurations} (computed {len(self.computed)}, "
               f"identical geometry reused {len(self.reused)}, kept from an earlier run {len(self.resumed)})",
               f"sun positions: {self.sun_positions} ({self.sun_up} with the sun up), renders: {self.renders} "
               f"({self.tiles} tiles)"]
        if self.phases:
            out.append("time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in self.phases.items())
                       + f"; wall {self.wall_s:.1f}")
        if self.renderer:
            out.append(f"renderer: {self.renderer}")
        if self.buffers:
            b = self.buffers
            out.append(f"buffers: strategy {b['strategy']}, order {b['order']}"
                       + (" (static scene shared)" if b["share_static"] else "")
                       + f"; {b['bytes_uploaded'] / 2**20:.1f} MiB uploaded, {b['orphans']} orphanings, "
                       f"{b['reallocations']} re-allocations, {b['reloads']} full reloads")
        out.append(f"warnings: {len(self.warnings)}")
        out += [f"  - {w}" for w in self.warnings]
        if self.output_dir is not None:
            out.append(f"results: {self.output_dir}")
        return out


def _attrs(scene: Scene, conf: Configuration) -> dict:
    cfg = scene.config
    a = {
        "title": f"uhi-sim result: run {cfg.name!r}, configuration {conf.name!r}",
        "run": cfg.name,
        "configuration": conf.name,
        "tree_files": ", ".join(str(p) for p in conf.obj) or "(none)",
        "site_latitude_deg": scene.site.latitude,
        "site_longitude_deg": scene.site.longitude,
        "site_altitude_m": scene.site.altitude,
        "grid_north_offset_deg": scene.site.grid_north_offset,
        "pixel_size_m": cfg.render.pixel_size,
        "wall_angle_deg": cfg.mesh.wall_angle,
        "sun_positions": len(scene.sun),
        "sun_positions_up": int(scene.sun.up.sum()),
        "sampling": "each interval [t, t+step) is represented by the sun at t + step/2 (pvlib apparent "
                    "elevation > 0 = sun up); DNI from pvlib Ineichen clear sky",
        "input_hash": scene.hashes[conf.name],
        "software": f"uhi-sim {__version__}",
    }
    if cfg.period is not None:
        a.update(period_start=cfg.period.start.isoformat(), period_end=cfg.period.end.isoformat(),
                 period_step=str(cfg.period.step), time_reference="UTC")
    else:
        a.update(period="design-sun positions (config key 'sun.positions')")
    return a


def existing_hash(path: Path) -> str | None:
    """The input hash recorded in a finished result file, or None."""
    if not path.is_file():
        return None
    try:
        with xr.open_dataset(path) as ds:
            return str(ds.attrs.get("input_hash"))
    except (OSError, ValueError):
        return None


class FrameSums:
    """One configuration's per-face sums and the preallocated per-frame arrays (nothing allocated per frame).

    Parameters
    ----------
    scene : Scene
    trees : TriangleMesh
        The configuration's tree faces (after the DSM's).
    scratch : dict, optional
        Per-frame work arrays shared between configurations (time-major keeps them all at once).
    """

    def __init__(self, scene: Scene, trees: TriangleMesh, scratch: dict | None = None):
        self.normals = np.concatenate([scene.terrain.normals, trees.normals]) if trees.n_faces else scene.terrain.normals
        n = len(self.normals)
        self.acc = FaceAccumulator.zeros(n)
        scratch = {} if scratch is None else scratch
        for key, dtype in (("lit", np.float64), ("cos", np.float64), ("tmp", np.float64), ("mask", bool)):
            if len(scratch.get(key, ())) < n:
                scratch[key] = np.empty(n, dtype=dtype)
        self.s = scratch

    def add(self, counts, sun_dir: np.ndarray, dni: float, hours: float) -> None:
        """Add one sun position's counts (:class:`~uhi_sim.render.sunview.FrameCounts`)."""
        n = len(self.normals)
        cos, lit = self.s["cos"][:n], self.s["lit"][:n]
        np.matmul(self.normals, sun_dir, out=cos)
        lit_fraction(counts.visible[1:], counts.total[1:], counts.probe[1:], cos, out=lit, mask=self.s["mask"])
        self.acc.add(lit, cos, dni, hours, scratch=self.s["tmp"])


def compute_configuration(renderer, store, scene: Scene, trees: TriangleMesh, progress=None):
    """Render every sun position with the configuration currently in ``store`` (Algorithm 2's inner loop).

    Returns
    -------
    FaceAccumulator
        Per-face sums over all faces (DSM faces first, then this configuration's trees).
    """
    sums = FrameSums(scene, trees)
    sun = scene.sun
    dirs = sun.directions(scene.site.grid_north_offset)
    for i in np.flatnonzero(sun.up):
        counts = renderer.render(store, dirs[i])
        t0 = time.perf_counter()
        sums.add(counts, dirs[i], float(sun.dni[i]), float(sun.hours[i]))
        renderer.times.accumulate += time.perf_counter() - t0
        if progress is not None:
            progress.update(1)
    return sums.acc


def compute_time_major(renderer, store, scene: Scene, sets: list[TreeSet], share_static: bool = False,
                       progress=None, stats: dict | None = None) -> list[FaceAccumulator]:
    """Every configuration per sun position (the paper's Algorithm 1).

    Without ``share_static`` each configuration is loaded into ``store`` before each of its renders,
    the way the strategy says (the paper's experiment). With it, every configuration stays resident
    in its own buffers and the DSM is drawn once per sun position
    (:meth:`~uhi_sim.render.sunview.SunViewRenderer.render_shared`).

    Returns
    -------
    list of FaceAccumulator
        One per entry of ``sets``. ``stats["resident_bytes"]`` (when given) gets the GL buffer bytes of
        the resident trees.
    """
    from uhi_sim.render.buffers import TreeBuffers

    scratch: dict = {}
    sums = [FrameSums(scene, ts.mesh, scratch) for ts in sets]
    sun = scene.sun
    dirs = sun.directions(scene.site.grid_north_offset)
    t = renderer.times
    resident = []
    try:
        if share_static:
            t0 = time.perf_counter()
            for ts in sets:
                tb = TreeBuffers(store.ctx, store.programs, instanced=store.strategy == "instanced")
                store.bytes_uploaded += tb.load(ts, store.origin, 1 + store.n_static)
                resident.append(tb)
            t.upload += time.perf_counter() - t0
        if stats is not None:
            stats["resident_bytes"] = sum(tb.nbytes for tb in resident)
        for i in np.flatnonzero(sun.up):
            dni, hours = float(sun.dni[i]), float(sun.hours[i])
            if share_static:
                frames = renderer.render_shared(store, resident, dirs[i])
                t0 = time.perf_counter()
                for f, counts in zip(sums, frames):
                    f.add(counts, dirs[i], dni, hours)
                t.accumulate += time.perf_counter() - t0
            else:
                for f, ts in zip(sums, sets):
                    t0 = time.perf_counter()
                    store.load_configuration(ts)
                    t.upload += time.perf_counter() - t0
                    counts = renderer.render(store, dirs[i])
                    t0 = time.perf_counter()
                    f.add(counts, dirs[i], dni, hours)
                    t.accumulate += time.perf_counter() - t0
            if progress is not None:
                progress.update(len(sets))
    finally:
        for tb in resident:
            tb.release()
    return [f.acc for f in sums]


def subdata_capacity(config: RunConfig, scene: Scene, names: list[str]) -> tuple[int, int]:
    """(vertices, faces) of the largest configuration ``c_max``, for ``render.strategy: subdata``.

    From the sidecar CSV ``render.capacity`` (columns name, vertices, faces) when given, else from a
    metadata pass over the configurations (already read by :func:`prepare`).
    """
    path = config.render.capacity
    if path is None:
        sizes = [(scene.tree_sets[n].n_vertices, scene.tree_sets[n].n_faces) for n in names]
        return (max(v for v, _ in sizes), max(f for _, f in sizes)) if sizes else (0, 0)
    import pandas as pd

    try:
        table = pd.read_csv(path)
        rows = {str(r["name"]): (int(r["vertices"]), int(r["faces"])) for _, r in table.iterrows()}
    except (OSError, KeyError, ValueError, pd.errors.ParserError) as exc:
        raise ConfigError(f"render.capacity: {path}: cannot read the sidecar CSV (columns name, vertices, "
                          f"faces): {exc}") from None
    missing = [n for n in names if n not in rows]
    if missing:
        raise ConfigError(f"render.capacity: {path} has no row for configuration(s) {', '.join(missing)}")
    return max(rows[n][0] for n in names), max(rows[n][1] for n in names)


def result_dataset(scene: Scene, conf: Configuration, acc: FaceAccumulator, trees: TriangleMesh) -> xr.Dataset:
    shape = scene.dsm.shape
    cells = {"sun_hours": cell_values(scene.terrain, acc.sun_hours, shape),
             "direct_irradiation": cell_values(scene.terrain, acc.direct, shape)}
    ds = grid_dataset(scene.dsm, cells, _attrs(scene, conf))
    if scene.config.output.faces:
        allm = TriangleMesh.concatenate([scene.terrain, trees]) if trees.n_faces else scene.terrain
        ds = add_faces(ds, {"face_sun_hours": acc.sun_hours, "face_direct_irradiation": acc.direct},
                       allm.centroids, allm.kind, KIND_NAMES)
    return ds


def run(config: RunConfig, resume: bool = False, progress: bool = True, scene: Scene | None = None,
        echo=print) -> RunSummary:
    """Run a whole configuration file: every configuration, every sun position; write results.

    Parameters
    ----------
    config : RunConfig
    resume : bool
        Keep finished configurations whose recorded input hash matches; recompute the rest.
    progress : bool
        Show a progress bar (configurations x sun positions, with ETA) on stderr.
    """
    from tqdm import tqdm

    from uhi_sim.maps import plot_run
    from uhi_sim.ranking import format_table, rank_folder
    from uhi_sim.render.buffers import GeometryStore
    from uhi_sim.render.context import describe, gl_context
    from uhi_sim.render.sunview import SunViewRenderer

    t_start = time.perf_counter()
    scene = scene or prepare(config)
    summary = RunSummary(configurations=len(config.configurations), sun_positions=len(scene.sun),
                         sun_up=int(scene.sun.up.sum()), warnings=list(scene.warnings))
    out_dir = config.output_dir
    summary.output_dir = out_dir
    todo: list[Configuration] = []
    with run_lock(out_dir):
        for c in config.configurations:
            path = out_dir / f"{c.name}.nc"
            old = existing_hash(path) if resume else None
            if old is not None and old == scene.hashes[c.name]:
                summary.resumed.append(c.name)
            else:
                if resume and old is not None:
                    summary.warnings.append(f"configuration {c.name!r}: inputs changed since {path.name} was "
                                            "written; recomputing it")
                todo.append(c)
        if resume and summary.resumed:
            echo(f"resuming: keeping {len(summary.resumed)} finished configuration(s) "
                 f"({', '.join(summary.resumed)}), computing {len(todo)}")
        first: dict[str, Configuration] = {}
        for c in todo:
            first.setdefault(scene.geometry_keys[c.name], c)
        rcfg = config.render
        n_renders = len(first) * summary.sun_up
        done: dict[str, FaceAccumulator] = {}
        if todo:
            with gl_context() as ctx:
                summary.renderer = describe(ctx)
                renderer = SunViewRenderer(ctx, rcfg.pixel_size, rcfg.max_tile)
                t0 = time.perf_counter()
                capacity = (subdata_capacity(config, scene, [c.name for c in first.values()])
                            if rcfg.strategy == "subdata" else None)
                store = GeometryStore(ctx, renderer.programs, scene.terrain, scene.origin, rcfg.strategy, capacity)
                store.view_bounds = scene.view_bounds
                renderer.times.upload += time.perf_counter() - t0
                bar = tqdm(total=n_renders, unit="render", disable=not progress, dynamic_ncols=True,
                           desc="uhi-sim")
                try:
                    if rcfg.order == "time-major":  # Algorithm 1: every configuration per sun position
                        accs = compute_time_major(renderer, store, scene, [scene.tree_sets[c.name] for c in first.values()],
                                                  rcfg.share_static, bar)
                        done = dict(zip(first, accs))
                    for c in todo:  # Algorithm 2 (configuration-major) computes here, one configuration at a time
                        key = scene.geometry_keys[c.name]
                        if key in done:
                            if first[key] is not c:
                                summary.reused.append(c.name)
                            else:
                                summary.computed.append(c.name)
                            acc = done[key]
                        else:
                            bar.set_description(f"{c.name}")
                            t0 = time.perf_counter()
                            store.load_configuration(scene.tree_sets[c.name])
                            renderer.times.upload += time.perf_counter() - t0
                            acc = compute_configuration(renderer, store, scene, scene.trees[c.name], bar)
                            done[key] = acc
                            summary.computed.append(c.name)
                        ds = result_dataset(scene, c, acc, scene.trees[c.name])
                        write_atomic(ds, out_dir / f"{c.name}.nc")
                finally:
                    bar.close()
                    summary.buffers = {"strategy": rcfg.strategy, "order": rcfg.order,
                                       "share_static": rcfg.share_static, "orphans": store.orphans,
                                       "reallocations": store.reallocations, "reloads": store.reloads,
                                       "bytes_uploaded": store.bytes_uploaded}
                    store.release()
                    renderer.release()
                t = renderer.times
                summary.renders = t.frames
                summary.tiles = t.tiles
                summary.phases = t.phases()
                if t.tiles > t.frames:
                    summary.warnings.append(f"{t.tiles - t.frames} sun views were split into tiles "
                                            f"(render.max_tile = {config.render.max_tile} px)")
                if store.reallocations:
                    summary.warnings.append(f"render.strategy subdata: {store.reallocations} configuration(s) "
                                            "were larger than the reserved capacity and re-allocated the buffers "
                                            "(check render.capacity)")
        table = rank_folder_for(out_dir, config)
        write_text_atomic(table.to_csv(index=False, float_format="%.6g"), out_dir / "ranking.csv")
        if config.output.maps:
            plot_run(out_dir, names=[c.name for c in config.configurations])
    summary.wall_s = time.perf_counter() - t_start
    echo(format_table(table))
    return summary


def rank_folder_for(out_dir: Path, config: RunConfig):
    """Rank exactly this run's configurations (other .nc files in the folder are left out)."""
    from uhi_sim.ranking import metrics, rank_table

    return rank_table([metrics(out_dir / f"{c.name}.nc") for c in config.configurations])
