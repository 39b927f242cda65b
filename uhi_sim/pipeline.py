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
import re
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from uhi_sim import __version__, checks
from uhi_sim.config import Configuration, RunConfig
from uhi_sim.effects import resolve as resolve_effects
from uhi_sim.errors import ConfigError, InputFileError, OutputError, UhiSimWarning
from uhi_sim.exposure import FaceAccumulator, cell_values
from uhi_sim.output import add_faces, grid_dataset, write_atomic
from uhi_sim.scene.canopy import canopy_from_raster
from uhi_sim.scene.dsm import Dsm, read_dsm
from uhi_sim.scene.mesh import KIND_NAMES, TriangleMesh, dsm_to_mesh
from uhi_sim.scene.trees import (TreeFaces, TreeSet, load_configuration, material_libraries, place_instances,
                                 positions_in_dsm_crs, read_positions, read_tree_model, vertex_bounds,
                                 vertices_inside)
from uhi_sim.sun import SiteInfo, SunPath, resolve_site, sun_path

log = logging.getLogger(__name__)

LOCK_NAME = ".uhi-sim.lock"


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
    trees : dict name -> TriangleMesh or TreeFaces
        Each configuration's tree faces (dynamic data): the merged OBJ mesh, or, with instanced trees,
        a :class:`~uhi_sim.scene.trees.TreeFaces` that builds their merged mesh only when asked for more
        than normals, areas and vertex bounds.
    origin : (3,) float64
        [m] scene centre, subtracted before the float32 upload.
    hashes : dict name -> str
        sha256 of the inputs behind each configuration's result.
    warnings : list of str
        What a user should know (the run still goes ahead); whoever calls :func:`prepare` shows them.
    prepare_s : float
        [s] time spent reading and checking the inputs.
    """

    config: RunConfig | None  # None for a library call (simulate): no files, no run settings
    dsm: Dsm
    terrain: TriangleMesh
    site: SiteInfo
    sun: SunPath
    trees: dict[str, TriangleMesh | TreeFaces]
    origin: np.ndarray
    hashes: dict[str, str]
    geometry_keys: dict[str, str]
    warnings: list[str] = field(default_factory=list)
    prepare_s: float = 0.0
    #: each configuration's trees as the GPU gets them (OBJ meshes + instanced trees)
    tree_sets: dict[str, TreeSet] = field(default_factory=dict)
    #: ((3,), (3,)) float64 [m]: box of the DSM and every configuration, local frame; all sun views are
    #: fitted to it, so every configuration (and order, and strategy) sees the same pixels
    view_bounds: tuple | None = None
    #: name -> (rows, cols) bool: the cells of each area of interest (config key ``ranking.areas``)
    areas: dict[str, np.ndarray] = field(default_factory=dict)


def _file_digest(path: Path, h: "hashlib._Hash") -> None:
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)


def input_hashes(config: RunConfig) -> tuple[dict[str, str], dict[str, str]]:
    """(result hash, geometry key) per configuration.

    The result hash covers the software version, every setting that changes values (the effects and
    variables, the settings of the effects computed; not the buffer strategy or loop order, which give
    identical values), the DSM's and the weather file's bytes and the configuration's OBJ,
    tree-position, tree-model and canopy-raster bytes; the geometry key covers only the configuration's
    tree geometry (OBJ bytes, positions + model, canopy raster bytes and trunk fraction): configurations
    with the same key are rendered once.
    """
    from uhi_sim.effects import resolve
    from uhi_sim.effects.transmission import settings_for

    fx = resolve(config)
    common = hashlib.sha256()
    common.update(__version__.encode())
    settings = config.model_dump(mode="json", exclude={"configurations", "output", "ranking", "base_dir", "name",
                                                       "effects"})
    settings.get("dsm", {}).pop("path", None)
    settings["output_faces"] = config.output.faces  # changes what the file holds
    settings["effects"] = sorted(fx.effects)
    settings["variables"] = list(fx.variables)
    if "transmission" not in fx:
        settings.pop("transmissivity")
    if "sky" not in fx:
        settings.pop("sky")
    if settings["irradiance"].pop("file", None) is not None:
        _file_digest(config.irradiance.file, common)
    for key in ("strategy", "order", "share_static", "capacity"):  # how, not what: every choice gives the same values
        settings.get("render", {}).pop(key, None)
    if not config.render.sun_bin:  # off: the values (and so the hash) of a config without the key
        settings.get("render", {}).pop("sun_bin", None)
    common.update(json.dumps(settings, sort_keys=True, default=str).encode())
    _file_digest(config.dsm.path, common)
    out, keys = {}, {}
    for c in config.configurations:
        g = hashlib.sha256()
        paths = list(c.obj) + ([c.trees.positions, c.trees.model] if c.trees is not None else [])
        for p in paths:
            fh = hashlib.sha256()
            _file_digest(p, fh)
            for lib in material_libraries(p):  # the materials the OBJ names are part of its content
                fh.update(lib.name.encode())
                _file_digest(lib, fh)
            g.update(fh.digest())
        if c.cdsm is not None:
            fh = hashlib.sha256()
            _file_digest(c.cdsm.path, fh)
            g.update(b"cdsm" + fh.digest())
            g.update(json.dumps([c.cdsm.band, c.cdsm.trunk_fraction]).encode())
        if c.trees is not None:
            g.update(f"trees up={c.trees.up}".encode())
            if c.trees.crs is not None:
                g.update(f"crs={c.trees.crs}".encode())
        keys[c.name] = g.hexdigest()
        h = common.copy()
        h.update(g.digest())
        if "transmission" in fx:
            h.update(settings_for(config, c).model_dump_json().encode())
        out[c.name] = h.hexdigest()
    return out, keys


def prepare(config: RunConfig) -> Scene:
    """Read and check every input (no GL, nothing written).

    Order: every input file exists, the output folder can be written, the DSM, the site, the sun
    path, the OBJ files, the view size; then the warnings that need the whole scene. Raises
    :class:`~uhi_sim.errors.UhiSimError` subclasses with one line naming the key or file.
    """
    t_start = time.perf_counter()
    notes: list[str] = []
    checks.check_input_files(config)
    checks.check_output_dir(config)
    dsm = read_dsm(config.dsm.path, config.dsm.band)
    areas = area_masks(config, dsm, notes.append)
    site = resolve_site(config, dsm)
    weather = None
    if config.irradiance.model == "weather":
        from uhi_sim.weather import read_weather

        weather = read_weather(config.irradiance.file)
    sun = sun_path(config, site, weather)
    if weather is not None:
        notes += weather_notes(weather, site, sun)
    notes += checks.period_notes(config, sun.up)
    if dsm.crs_wkt is None:
        notes.append(f"DSM: {dsm.path} has no CRS: its y axis is taken as true north and the results carry no "
                     "CRS (assign one with gdal_edit.py -a_srs EPSG:...)")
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
    for i, c in enumerate(config.configurations):
        mesh = load_configuration(list(c.obj), warn=notes.append)
        if c.cdsm is not None:
            canopy = canopy_from_raster(c.cdsm.path, dsm, c.cdsm.trunk_fraction, c.cdsm.band,
                                        key=f"configurations[{i}].cdsm")
            if not canopy.n_faces:
                notes.append(f"configuration {c.name!r}: the canopy raster {c.cdsm.path.name} has no vegetation "
                             "(no cell > 0 m)")
            mesh = TriangleMesh.concatenate([mesh, canopy]) if mesh.n_faces else canopy
        inst = None
        if c.trees is not None:
            key = (str(c.trees.model), c.trees.up)
            if key not in models:
                models[key] = read_tree_model(c.trees.model, c.trees.up)
            cols, crs = read_positions(c.trees.positions, crs=c.trees.crs, warn=notes.append)
            cols = positions_in_dsm_crs(cols, crs, dsm.crs_wkt, c.trees.positions)
            inst = place_instances(models[key], cols, ground=_ground(dsm, c.trees.positions))
        tree_sets[c.name] = TreeSet(mesh, inst, origin)
        # instanced trees: their merged mesh is built only if something needs more than normals and areas
        mesh = TreeFaces(tree_sets[c.name]) if inst is not None and inst.n else mesh
        trees[c.name] = mesh
        if mesh.n_faces:
            n_in, n_all = vertices_inside(mesh, x_lo, x_hi, y_lo, y_hi)
            if not n_in:
                notes.append(f"configuration {c.name!r}: all its trees lie outside the DSM "
                             f"(x {x_lo:.1f}..{x_hi:.1f}, y {y_lo:.1f}..{y_hi:.1f}); check their CRS")
            elif n_in < n_all:
                out_n = n_all - n_in
                share = 100 * out_n / n_all
                notes.append(f"configuration {c.name!r}: {out_n:,} of its {n_all:,} tree vertices "
                             f"({share:.2g}%) lie outside the DSM")
    hashes, keys = input_hashes(config)
    sky_dirs = None
    if "sky" in resolve_effects(config):
        from uhi_sim.effects.sky import hemisphere_directions

        sky_dirs = hemisphere_directions(config.sky.directions)[0]
    lo, hi = scene_box(terrain, trees, origin)
    sun_dirs = sun.directions(site.grid_north_offset)
    view_dirs = sun_dirs[sun.up]
    if config.render.sun_bin > 0 and len(view_dirs):  # the views rendered are the bins' (plan.sun_bins)
        from uhi_sim.effects.direct import beam_steps
        from uhi_sim.plan import sun_bins

        view_dirs = sun_bins(sun, sun_dirs, beam_steps(sun, config), config.render.sun_bin).directions
    outside = [n for n in notes if "lie outside the DSM" in n]
    view = None
    if outside:  # trees far outside the DSM (a wrong CRS) make the view too large: if so, say that first
        with contextlib.suppress(OverflowError, ValueError):
            if not too_large(config, largest_view(config, *scene_box(terrain, {}, origin), view_dirs, sky_dirs)):
                view = largest_view(config, lo, hi, view_dirs, sky_dirs)
    if too_large(config, view):
        w, h, deg, what = view
        raise ConfigError(f"{config.source}: {outside[0]}; with them the {what} ({deg:.1f} deg) would be {w} x {h} "
                          f"px at render.pixel_size {config.render.pixel_size} m, over render.max_pixels = "
                          f"{config.render.max_pixels:.3g}")
    try:
        check_view_size(config, lo, hi, view_dirs, sky_dirs)
    except ConfigError as exc:
        raise ConfigError(f"{config.source}: {exc}" + (f" (note: {outside[0]})" if outside else "")) from None
    except (OverflowError, ValueError):
        raise ConfigError(f"{config.source}: render.pixel_size: {config.render.pixel_size} m gives a sun view too "
                          "large to compute; use a larger pixel_size") from None
    # the trees' faces are counted (and can be too small for a value of their own) only with output.faces
    notes += checks.small_face_notes(terrain, trees if config.output.faces else {}, keys,
                                     config.render.pixel_size, config.render.refine)
    if sky_dirs is not None:
        view_dirs = np.concatenate([view_dirs, sky_dirs])
    notes += checks.tile_notes(lo, hi, view_dirs, config.render.pixel_size, config.render.max_tile)
    scene = Scene(config, dsm, terrain, site, sun, trees, origin, hashes, keys, list(dict.fromkeys(notes)),
                  tree_sets=tree_sets, view_bounds=(lo, hi), areas=areas)
    scene.prepare_s = time.perf_counter() - t_start
    return scene


def area_masks(config: RunConfig, dsm: Dsm, warn) -> dict[str, np.ndarray]:
    """name -> (rows, cols) bool: the DSM cells of each ``ranking.areas`` entry."""
    from uhi_sim.areas import Grid, area_mask

    out = {}
    for name, path in config.ranking.areas.items():
        key = f"ranking.areas.{name}"
        mask = area_mask(path, Grid.of_dsm(dsm), key, warn)
        if not (mask & dsm.valid).any():
            raise InputFileError(f"{path}: the area {key} covers only nodata cells of the DSM")
        out[name] = mask
    return out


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
                                 f"(first at x={x[bad[0]]:.2f}, y={y[bad[0]]:.2f}); check their CRS (key "
                                 "trees.crs) or add a z column")
        return z

    return ground


def scene_box(terrain: TriangleMesh, trees: dict[str, TriangleMesh], origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) float64 [m]: the box around the terrain and every configuration's trees, local frame."""
    boxes = [vertex_bounds(m) for m in [terrain] + [m for m in trees.values() if m.n_faces]]
    lo = np.min([b[0] for b in boxes], axis=0) - origin
    hi = np.max([b[1] for b in boxes], axis=0) - origin
    return lo, hi


def weather_notes(weather, site: SiteInfo, sun: SunPath) -> list[str]:
    """What a user should know about a weather file: its distance from the site, beam it loses."""
    from uhi_sim.weather import distance_km

    notes = []
    km = distance_km(site.latitude, site.longitude, weather.latitude, weather.longitude)
    if km > 50:
        notes.append(f"weather file {weather.path.name}: its station ({weather.latitude:.3f}, {weather.longitude:.3f}) "
                     f"is {km:.0f} km from the site")
    return notes


def largest_view(config: RunConfig, lo: np.ndarray, hi: np.ndarray, sun_dirs: np.ndarray,
                 extra_dirs: np.ndarray | None = None) -> tuple[int, int, float, str] | None:
    """The largest view a run renders: (width, height [px], elevation [deg], what it is), or None
    when it renders none.

    ``lo``, ``hi`` (3,) [m]: the scene's box (local frame). ``sun_dirs`` (n, 3): the sun directions
    rendered (with ``render.sun_bin``, the bins'; the lowest sun step may never be rendered).
    ``extra_dirs`` (n, 3): other render directions (the sky's hemisphere directions).
    """
    from uhi_sim.render.projection import image_size

    dirs = sun_dirs
    what = "sun view at the lowest sun" + (" bin" if config.render.sun_bin > 0 else "")
    if extra_dirs is not None and len(extra_dirs) and (not len(dirs) or extra_dirs[:, 2].min() < dirs[:, 2].min()):
        dirs, what = extra_dirs, "sky view at the lowest sky direction"
    if not len(dirs):
        return None
    worst = dirs[np.argmin(dirs[:, 2])]
    w, h = image_size(lo, hi, worst, config.render.pixel_size)
    return w, h, float(np.degrees(np.arcsin(worst[2]))), what


def too_large(config: RunConfig, view: tuple[int, int, float, str] | None) -> bool:
    """Whether a :func:`largest_view` exceeds ``render.max_pixels``."""
    return view is not None and view[0] * view[1] > config.render.max_pixels


def check_view_size(config: RunConfig, lo: np.ndarray, hi: np.ndarray, sun_dirs: np.ndarray,
                    extra_dirs: np.ndarray | None = None) -> None:
    """Refuse pixel sizes whose largest view (:func:`largest_view`) would not fit (config key
    ``render.pixel_size``)."""
    from uhi_sim.errors import ConfigError

    view = largest_view(config, lo, hi, sun_dirs, extra_dirs)
    if too_large(config, view):
        w, h, deg, what = view
        raise ConfigError(
            f"render.pixel_size: {config.render.pixel_size} m makes a {w} x {h} px {what} "
            f"({deg:.1f} deg), over render.max_pixels = {config.render.max_pixels:.3g}; "
            "use a larger pixel_size" + (" or fewer sky.directions" if "sky" in what else ""))


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on a results folder (released even when the process is killed).

    The first thing a run creates: the folder and ``folder/.uhi-sim.lock`` (an ``fcntl.flock`` lock
    the kernel drops with the process). A second run on a locked folder gets an
    :class:`~uhi_sim.errors.OutputError` and changes nothing there.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / LOCK_NAME, "a+")
    except OSError as exc:
        raise OutputError(f"{folder}: cannot create the results folder or its lock file ({exc})") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            pid = fh.read().strip()
            who = f" (pid {pid})" if pid.isdigit() else ""
            raise OutputError(f"{folder}: another uhi-sim run{who} is writing to this folder (lock {LOCK_NAME}); "
                              "wait for it to finish or choose another output.dir") from None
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
    passes: object = None  # uhi_sim.passes.PassCounts of the run
    phases: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    renderer: str = ""
    output_dir: Path | None = None
    buffers: dict = field(default_factory=dict)
    #: (render.sun_bin [deg], steps rendered, sun directions rendered, max deviation [deg]) when binned
    sun_bins: tuple | None = None
    workers: int = 0  # worker processes that rendered (0: this process)

    def lines(self) -> list[str]:
        """The summary a run ends with. Warnings were shown once each as they arose; here only their count."""
        out = [f"configurations: {self.configurations} (computed {len(self.computed)}, "
               f"identical geometry reused {len(self.reused)}, kept from an earlier run {len(self.resumed)})",
               f"sun positions: {self.sun_positions} ({self.sun_up} with the sun up), renders: {self.renders} "
               f"({self.tiles} tiles)"]
        if self.passes is not None and self.passes.sky_renders:
            out[-1] += f"; {self.passes.sun_renders} sun + {self.passes.sky_renders} sky"
        if self.sun_bins is not None:
            size, steps, bins, dev = self.sun_bins
            out.append(f"sun bins: {steps} sun steps rendered as {bins} directions (render.sun_bin {size:g} deg, "
                       f"each step at most {dev:.2f} deg from its own)")
        if self.workers:
            out.append(f"workers: {self.workers} processes rendered the configurations (their render phases "
                       "below are summed over them)")
        if self.phases:
            out.append("time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in self.phases.items())
                       + f"; wall {self.wall_s:.1f}")
        if self.renderer:
            out.append(f"renderer: {self.renderer}")
        b = self.buffers
        if b and (b["strategy"], b["order"], b["share_static"]) != ("orphan", "configuration-major", False):
            out.append(f"buffers: strategy {b['strategy']}, order {b['order']}"
                       + (" (static scene shared)" if b["share_static"] else "")
                       + f"; {b['bytes_uploaded'] / 2**20:.1f} MiB uploaded, {b['orphans']} orphanings, "
                       f"{b['reallocations']} re-allocations, {b['reloads']} full reloads")
        out.append(f"warnings: {len(self.warnings)}" + (" (shown above as 'uhi-sim: warning:')" if self.warnings else ""))
        if self.output_dir is not None:
            out.append(f"results: {self.output_dir}")
        return out


def _attrs(scene: Scene, conf: Configuration, bins=None) -> dict:
    """The NetCDF global attributes; ``bins`` (:class:`~uhi_sim.sun.SunBins`): the run's sun bins."""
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
        "refine": cfg.render.refine,
        "refine_below_px": cfg.render.refine_below,
        "sun_bin_deg": cfg.render.sun_bin,
        "wall_angle_deg": cfg.mesh.wall_angle,
        "sun_positions": len(scene.sun),
        "sun_positions_up": int(scene.sun.up.sum()),
        "sampling": "each interval [t, t+step) is represented by the sun at t + step/2 (pvlib apparent "
                    "elevation > 0 = sun up); " + _irradiance_note(cfg),
        "input_hash": scene.hashes[conf.name],
        "software": f"uhi-sim {__version__}",
    }
    if bins is not None and bins.size > 0:
        a.update(sun_bin_directions=len(bins), sun_bin_max_deviation_deg=bins.max_deviation)
    fx = resolve_effects(cfg)
    a["effects"] = ", ".join(fx.ordered)
    if conf.cdsm is not None:
        a["canopy_raster"] = str(conf.cdsm.path)
        a["canopy_trunk_fraction"] = conf.cdsm.trunk_fraction
    if "transmission" in fx:
        from uhi_sim.effects.transmission import settings_for

        t = settings_for(cfg, conf)
        a.update(transmissivity_leaf_on=t.leaf_on, transmissivity_leaf_off=t.leaf_off,
                 leaf_on_days=f"after day {t.first_leaf_day}, before day {t.last_leaf_day}"
                 + (" (evergreen: always)" if t.evergreen else ""),
                 trunk_materials=", ".join(t.trunk_materials))
    if "sky" in fx:
        a.update(sky_directions=cfg.sky.directions, sky_model="isotropic (SVF x DHI), no ground reflection")
    if cfg.period is not None:
        a.update(period_start=cfg.period.start.isoformat(), period_end=cfg.period.end.isoformat(),
                 period_step=cfg.period.step.isoformat(), time_reference="UTC")
    else:
        a.update(period="design-sun positions (config key 'sun.positions')")
    return a


def _irradiance_note(cfg: RunConfig) -> str:
    if cfg.period is None:
        return "DNI and DHI as given per design-sun position"
    if cfg.irradiance.model == "weather":
        return (f"DNI and DHI from the weather file {cfg.irradiance.file} (EPW, hour-ending records in local "
                "standard time, time-weighted onto each step; the file's year ignored)")
    return "DNI and DHI from pvlib Ineichen clear sky"


#: temporary files of :func:`~uhi_sim.output.write_atomic` / ``write_text_atomic``: ``.<name>.<random>.tmp``
_TEMPORARY = re.compile(r"^\.(?:.+\.nc|ranking\.csv)\.[^.]+\.tmp$")


def remove_temporaries(folder: Path) -> list[str]:
    """Delete the temporary files of writes a killed run left behind; returns their names.

    Only call with the folder's lock held: a running writer's temporary file looks the same.
    """
    gone = []
    for tmp in sorted(folder.iterdir()) if folder.is_dir() else []:
        if _TEMPORARY.match(tmp.name) and tmp.is_file():
            with contextlib.suppress(OSError):
                tmp.unlink()
                gone.append(tmp.name)
    return gone


@dataclass
class ResumePlan:
    """Which configurations a run computes and which it keeps.

    Attributes
    ----------
    todo : list of Configuration
        To compute, in config order.
    kept : list of str
        Finished in an earlier run with the same input hash: left untouched.
    changed : list of str
        A result exists but was made from other inputs (or another uhi-sim version): recomputed.
    unreadable : list of str
        A result file exists but cannot be read (or has no hash): recomputed.
    overwritten : list of str
        Results that exist and are recomputed because ``resume`` is off.
    """

    todo: list[Configuration] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    changed: list[str] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)
    overwritten: list[str] = field(default_factory=list)


def plan_resume(config: RunConfig, scene: Scene, resume: bool) -> ResumePlan:
    """Compare each configuration's recorded input hash with the current one (reads, writes nothing).

    With ``resume``, a result whose ``input_hash`` equals the current hash is kept; any other is
    recomputed (results from different inputs are never mixed into one run). Without ``resume``
    every configuration is computed.
    """
    out = ResumePlan()
    for c in config.configurations:
        path = config.output_dir / f"{c.name}.nc"
        if not resume:
            if path.exists():
                out.overwritten.append(c.name)
            out.todo.append(c)
            continue
        old = existing_hash(path)
        if old is not None and old == scene.hashes[c.name]:
            out.kept.append(c.name)
            continue
        if old is not None:
            out.changed.append(c.name)
        elif path.exists():
            out.unreadable.append(c.name)
        out.todo.append(c)
    return out


def existing_hash(path: Path) -> str | None:
    """The input hash recorded in a finished result file, or None."""
    if not path.is_file():
        return None
    try:
        with xr.open_dataset(path) as ds:
            value = ds.attrs.get("input_hash")
    except Exception:  # noqa: BLE001 - a damaged file of any kind is simply not a finished result
        return None
    return str(value) if value else None


def compute_configuration(gl, scene: Scene, trees: TriangleMesh, progress=None, sun_bin: float = 0.0):
    """Effect ``direct`` only (trees opaque, every step with the sun up) for the trees now loaded in
    ``gl`` (a :class:`~uhi_sim.render.engine.SunViewEngine`), every view fitted to the box of the DSM
    and ``trees``; ``sun_bin`` [deg]: render one view per sun-direction bin of this size (0: one per step).

    Returns
    -------
    FaceAccumulator
        Per-face sums over all faces (DSM faces first, then this configuration's trees).
    """
    from uhi_sim.effects.direct import BEAM
    from uhi_sim.passes import run_geometry
    from uhi_sim.plan import Geometry, direct_plan

    plan = direct_plan(scene.sun, scene.site.grid_north_offset, gl.geometry_box(trees), scene.terrain.n_faces,
                       sun_bin)
    g = Geometry("current", "current", trees, sun=True, beam_weights={BEAM: np.ones(len(scene.sun))})
    res = run_geometry(gl, scene, plan, g, progress)
    return FaceAccumulator(res.beam.sun_hours, res.beam.direct[BEAM])


def subdata_capacity(config: RunConfig, scene: Scene, names: list[str]) -> tuple[int, int]:
    """(vertices, faces) of the largest configuration ``c_max``, for ``render.strategy`` subdata or persistent.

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


def result_dataset(scene: Scene, conf: Configuration, faces, trees: TriangleMesh, bins=None) -> xr.Dataset:
    """The NetCDF dataset of one configuration.

    ``faces``: dict of variable name -> (n_faces,) float64 per-face values (or a FaceAccumulator: sun
    hours and direct irradiation). ``bins``: the run's :class:`~uhi_sim.sun.SunBins` (recorded in the
    attributes when ``render.sun_bin`` is on).
    """
    if isinstance(faces, FaceAccumulator):
        faces = {"sun_hours": faces.sun_hours, "direct_irradiation": faces.direct}
    shape = scene.dsm.shape
    cells = {k: cell_values(scene.terrain, v, shape) for k, v in faces.items()}
    ds = grid_dataset(scene.dsm, cells, _attrs(scene, conf, bins))
    if scene.config.output.faces:
        allm = TriangleMesh.concatenate([scene.terrain, trees]) if trees.n_faces else scene.terrain
        ds = add_faces(ds, {f"face_{k}": v for k, v in faces.items()}, allm.centroids, allm.kind, KIND_NAMES)
    return ds


def _warn_default(message: str) -> None:
    warnings.warn(message, UhiSimWarning, stacklevel=3)


def run(config: RunConfig, resume: bool = False, progress: bool = True, scene: Scene | None = None,
        echo=print, warn=None, workers=None) -> RunSummary:
    """Run a whole configuration file: every configuration, every sun position; write results.

    Nothing is written before every check passed: :func:`prepare`, then a GL context is tried, then
    the results folder is created and locked (:func:`run_lock`).

    Parameters
    ----------
    config : RunConfig
    resume : bool
        Keep finished configurations whose recorded input hash matches; recompute the rest.
    progress : bool
        Show a progress bar (configurations x sun positions, with ETA) on stderr.
    scene : Scene, optional
        From :func:`prepare` (the caller has shown its warnings); default: prepared here, its
        warnings passed to ``warn`` once GL works and the folder is locked.
    echo : callable
        Receives the lines a user reads (resume decisions, the ranking).
    warn : callable, optional
        Receives each warning once, when it arises; default :class:`UhiSimWarning` via :mod:`warnings`.
    workers : uhi_sim.workers.Workers, optional
        Render in worker processes (a local Dask cluster, or the workers of a running Dask
        scheduler), the configurations split between them; default: in this process.
    """
    from tqdm import tqdm

    from uhi_sim.maps import plot_ranking, plot_run
    from uhi_sim.plan import make_plan
    from uhi_sim.ranking import format_rankings, write_rankings
    from uhi_sim.render.context import check_gl

    t_start = time.perf_counter()
    warn = warn or _warn_default
    own_scene = scene is None
    scene = scene or prepare(config)
    summary = RunSummary(configurations=len(config.configurations), sun_positions=len(scene.sun),
                         sun_up=int(scene.sun.up.sum()), warnings=list(scene.warnings))
    out_dir = config.output_dir
    summary.output_dir = out_dir

    def note(message: str) -> None:
        summary.warnings.append(message)
        warn(message)

    first = plan_resume(config, scene, resume).todo
    any_todo = bool(first)
    software = False
    if any_todo and (workers is None or workers.local):
        # before anything is created: no GL, no folder (a remote cluster's workers check their own)
        software = "llvmpipe" in check_gl(config.render.max_tile, strategy=config.render.strategy)
    # the workers too: a cluster that cannot start, or a scheduler out of reach, leaves nothing behind
    pool = contextlib.nullcontext()
    if workers is not None and any_todo:
        from uhi_sim.workers import shards

        pool = workers.connect(needed=len(shards(make_plan(scene, first), workers.n)) if workers.local else None)
    t_pool = time.perf_counter()
    with pool as client, run_lock(out_dir):
        pool_s = time.perf_counter() - t_pool  # starting (or reaching) the workers
        if own_scene:  # shown once the run is sure to go ahead (a refused run prints its error alone)
            for w in scene.warnings:
                warn(w)
        if software and workers is not None and workers.n > 1:
            note(f"--workers {workers.n} on llvmpipe, a CPU renderer that already uses every core: expect no "
                 "speed-up (on 2 cores `uhi-sim bench workers` measured 2 workers slower than one process); "
                 "worker processes pay off with a GPU each (--gl-devices), or on several machines (--scheduler)")
        stale = remove_temporaries(out_dir)
        if stale:
            echo(f"removed {len(stale)} unfinished temporary file(s) of an interrupted run")
        rp = plan_resume(config, scene, resume)  # again, under the lock
        todo = rp.todo
        summary.resumed = rp.kept
        for name in rp.changed:
            note(f"configuration {name!r}: {name}.nc was made from other inputs (config, DSM, OBJ or uhi-sim "
                 "version changed); recomputing it")
        for name in rp.unreadable:
            note(f"configuration {name!r}: {name}.nc is damaged or has no input hash; recomputing it")
        if resume:
            echo(f"resuming: keeping {len(rp.kept)} finished configuration(s)"
                 + (f" ({', '.join(rp.kept)})" if rp.kept else "") + f", computing {len(todo)}"
                 + (f" ({', '.join(c.name for c in todo)})" if todo else ""))
        elif rp.overwritten:
            echo(f"overwriting {len(rp.overwritten)} earlier result(s) in {out_dir} "
                 "(--resume keeps finished ones)")
        if todo:  # the ranking and maps describe a complete run: none until this one is complete
            for path in [out_dir / "ranking.csv", out_dir / "maps.png", out_dir / "ranking.png",
                         *out_dir.glob("ranking_*.csv")]:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
        plan = make_plan(scene, todo)
        summary.computed += [r.name for r in plan.recipes.values() if r.new]
        summary.reused += [r.name for r in plan.recipes.values() if not r.new]

        if config.render.sun_bin and plan.n_sun_renders:
            summary.sun_bins = (config.render.sun_bin, len(plan.rendered), len(plan.bins), plan.bins.max_deviation)

        if todo:
            if client is None:
                bar = tqdm(total=plan.n_renders, unit="render", disable=not progress, dynamic_ncols=True,
                           desc="uhi-sim", mininterval=0.1 if sys.stderr.isatty() else 5.0)
                try:
                    done = compute(scene, todo, bar, plan)
                finally:
                    bar.close()
            else:
                from uhi_sim.workers import compute_distributed

                done = compute_distributed(scene, todo, client, workers, progress=progress, echo=echo, warn=note,
                                           plan=plan)
            summary.renderer = done.renderer
            summary.renders, summary.tiles, summary.passes = done.renders, done.tiles, done.passes
            summary.phases, summary.buffers, summary.workers = done.phases, done.buffers, done.workers
            if done.buffers["reallocations"]:
                note(f"render.strategy {config.render.strategy}: {done.buffers['reallocations']} configuration(s) "
                     "were larger than the reserved capacity and re-allocated the buffers (check render.capacity)")
        t0 = time.perf_counter()
        table, by_area = rank_folder_for(out_dir, config, scene.areas)
        write_rankings(out_dir, table, by_area, prune=True)
        if config.output.maps and {"sun_hours", "direct_irradiation"} <= set(resolve_effects(config).variables):
            plot_run(out_dir, names=[c.name for c in config.configurations], areas=scene.areas)
            plot_ranking(out_dir, table, by_area)
        start = {"workers start": pool_s} if client is not None else {}
        summary.phases = {"prepare": scene.prepare_s, **start, **summary.phases,
                          "ranking+maps": time.perf_counter() - t0}
    summary.wall_s = time.perf_counter() - t_start + (0.0 if own_scene else scene.prepare_s)
    echo(format_rankings(table, by_area))
    return summary


@dataclass
class Computed:
    """What rendering some configurations did: in this process (:func:`compute`) or summed over worker
    processes (:func:`uhi_sim.workers.compute_distributed`)."""

    renderer: str = ""
    renders: int = 0
    tiles: int = 0
    passes: object = None  # uhi_sim.passes.PassCounts
    #: [s] time per phase (summed over the workers' processes when there are several)
    phases: dict[str, float] = field(default_factory=dict)
    #: strategy, order, share_static, orphans, reallocations, reloads, bytes_uploaded
    buffers: dict = field(default_factory=dict)
    workers: int = 0  # worker processes that rendered (0: this process)
    names: list[str] = field(default_factory=list)  # the configurations written


def compute(scene: Scene, todo: list[Configuration], progress=None, plan=None, profile: bool = False) -> Computed:
    """Render ``todo`` and write each configuration's NetCDF (atomically) as soon as it is done.

    The caller holds the results folder's lock (:func:`run_lock`). One GL context, made and released
    here (:class:`~uhi_sim.render.engine.SunViewEngine`); ``progress`` (a tqdm-like ``update`` /
    ``set_description``) counts renders; ``plan``: the :func:`~uhi_sim.plan.make_plan` of ``todo``,
    made here when not given; ``profile``: time each render pass on its own (the device waited for
    after each, :class:`~uhi_sim.render.sunview.PhaseTimes`).
    """
    from uhi_sim.passes import execute
    from uhi_sim.plan import make_plan
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.render.store import strategy_class

    config = scene.config
    plan = plan if plan is not None else make_plan(scene, todo)
    confs = {c.name: c for c in todo}
    out = Computed(names=[c.name for c in todo])

    def write(name: str, faces: dict) -> None:
        ds = result_dataset(scene, confs[name], faces, scene.trees[name], plan.bins)
        write_atomic(ds, config.output_dir / f"{name}.nc")

    rcfg = config.render
    capacity = (subdata_capacity(config, scene, list(plan.recipes))
                if strategy_class(rcfg.strategy).needs_capacity else None)
    settings = RenderSettings.from_render(rcfg, all_faces=config.output.faces)
    with SunViewEngine(scene.terrain, scene.origin, settings, rcfg.strategy, capacity, profile=profile) as gl:
        out.renderer = gl.describe()
        try:
            out.passes = execute(plan, gl, scene, write, progress, order=rcfg.order, share_static=rcfg.share_static)
        finally:
            st = gl.stats
            out.buffers = {"strategy": rcfg.strategy, "order": rcfg.order, "share_static": rcfg.share_static,
                           "orphans": st.orphans, "reallocations": st.reallocations,
                           "reloads": st.reloads, "bytes_uploaded": st.bytes_uploaded}
        t = gl.times
        out.renders, out.tiles, out.phases = t.frames, t.tiles, t.phases()
        if not rcfg.share_static:
            out.phases.pop("copy")  # only the shared static scene copies buffers
    return out


def rank_folder_for(out_dir: Path, config: RunConfig, areas: dict[str, np.ndarray] | None = None):
    """Rank exactly this run's configurations (other .nc files in the folder are left out), over every
    valid cell and over each area of interest: (table, {area: table})."""
    from uhi_sim.ranking import area_tables, metrics, rank_table

    rows = [metrics(out_dir / f"{c.name}.nc", areas=areas) for c in config.configurations]
    return rank_table(rows), area_tables(rows)


def simulate(dsm: Dsm, sun: SunPath, trees: TriangleMesh | None = None, pixel_size: float = 0.5,
             wall_angle: float = 75.0, grid_north_offset: float = 0.0, ctx=None,
             max_tile: int = 4096, refine: int = 4, refine_below: float = 1.0,
             sun_bin: float = 0.0) -> dict[str, np.ndarray]:
    """Library entry point: one configuration over arrays, no files.

    Parameters
    ----------
    dsm : Dsm
    sun : SunPath
        e.g. :func:`uhi_sim.sun.design_path` or :func:`uhi_sim.sun.solar_path`.
    trees : TriangleMesh, optional
        The configuration's trees (scene coordinates).
    pixel_size : float
        [m] sun-view pixel size.
    refine, refine_below
        The finer view for small faces (config keys ``render.refine``, ``render.refine_below``).
    sun_bin : float
        [deg] group the sun steps into sky bins of this size and render each bin once (config key
        ``render.sun_bin``, :func:`uhi_sim.sun.bin_sun_directions`); 0: one render per step.
    ctx : moderngl.Context, optional
        Reuse a context (tests); else one is created and released.

    Returns
    -------
    dict
        ``sun_hours``, ``direct_irradiation``: (rows, cols) float64 [h], [Wh m-2];
        ``face_sun_hours``, ``face_direct_irradiation``: (n_faces,) float64 (DSM faces, then trees);
        ``mesh``: the DSM's TriangleMesh; ``renders``: sun views rendered (int).
    """
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.scene.mesh import empty_mesh

    trees = trees if trees is not None else empty_mesh()
    terrain = dsm_to_mesh(dsm, wall_angle)
    cx, cy = dsm.centre
    origin = np.array([cx, cy, float(np.nanmean(dsm.heights))])
    site = SiteInfo(0.0, 0.0, 0.0, grid_north_offset)
    scene = Scene(None, dsm, terrain, site, sun, {"_": trees}, origin, {}, {})
    settings = RenderSettings(pixel_size, max_tile, refine=refine, refine_below=refine_below)
    with SunViewEngine(terrain, origin, settings, ctx=ctx) as gl:
        gl.load(trees)
        acc = compute_configuration(gl, scene, trees, sun_bin=sun_bin)
        renders = gl.times.frames
    return {"sun_hours": cell_values(terrain, acc.sun_hours, dsm.shape),
            "direct_irradiation": cell_values(terrain, acc.direct, dsm.shape),
            "face_sun_hours": acc.sun_hours, "face_direct_irradiation": acc.direct, "mesh": terrain,
            "renders": renders}
