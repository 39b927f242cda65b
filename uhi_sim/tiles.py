"""Spatial tiles: a city's DSM in square windows, each rendered with a shadow halo (config key ``render.tile``).

A run too large for one process, one GL scene or one machine is split into tiles of ``size`` x ``size``
cells. Each tile's scene is its own cells plus a *halo*: every cell that can shade them during the
period. A surface of height ``z`` at a horizontal distance ``d`` shades a cell at height ``z0`` under a
sun (or sky direction) of elevation ``e`` only if ``z - z0 > d tan(e)``, so nothing farther than

    halo = (highest surface in the halo ring - lowest surface of the tile) / tan(lowest rendered elevation)

can reach the tile (the lowest rendered elevation is the lowest sun bin's, or the lowest sky
direction's with ``sky``). The ring's highest surface is found on coarse blocks of the DSM
(:func:`uhi_sim.scene.dsm.summarise_heights`, read in strips: the DSM is never read whole) and the
trees' tops, first over the halo of the whole DSM's highest point, then over the ring that halo gives
(a ring's maximum can only fall as it shrinks, so the second halo holds every shadow the first did).
The halo is capped at ``max_halo`` [m]; the hours whose shadows the cap cuts are named in a warning.
Every tile has at least :data:`MIN_HALO` cells of halo: a cell's corner heights are means over its
neighbours (:mod:`uhi_sim.scene.mesh`).

**Identical results.** Each tile is rendered on the pixel lattice of the whole city's sun view
(:func:`uhi_sim.render.projection.fit_view_on`: the same axes, pixel origin and depth range, cut to the
tile's own cells) and recentred on the whole city's origin, so its own cells' faces are rasterised
with the same float32 vertices onto the same pixels as in one view of the whole scene; the halo holds
every occluder in front of them. The tiled result equals the untiled one to the last pixel flip of a
different float32 matrix (``tests/test_tiles.py`` states the measured differences).

**Work units.** A tile x a configuration is one task (:func:`compute_tile`): it reads its DSM window
(plus halo) by a rasterio window, keeps the trees whose crowns touch the window or halo, renders, and
writes the tile's own cells as a *part* (``<output.dir>/.uhi-sim-tiles/<name>/<tile>.nc``, atomic).
When every part of a configuration is there, :func:`assemble` writes ``<name>.nc`` on the full grid
by windows (NetCDF4 chunked by tiles, written in place through netCDF4; one format for users, no
Zarr), checksums it and renames it into place: a partial output never has a result's name, a
killed run's parts are kept, and ``--resume`` skips the parts already written for the same inputs.
A task run twice (a worker killed mid-task, retried by Dask) writes the same part again: nothing is
counted twice.

Not tiled (a ConfigError says so): the thermal effects (their view factors and the march need every
surface a face sees, a halo of its own not built yet), per-face output (``output.faces``: faces are
numbered per scene) and canopy rasters (``configurations[].cdsm``). OBJ trees are given whole to
every tile (a tile's view clips them); instanced trees only to the tiles their crowns touch.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import math
import os
import resource
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from uhi_sim import checks
from uhi_sim.areas import Grid, area_mask
from uhi_sim.compute import Computed, compute
from uhi_sim.config import Configuration, RunConfig
from uhi_sim.effects import THERMAL, EffectSet
from uhi_sim.effects import resolve as resolve_effects
from uhi_sim.errors import ConfigError
from uhi_sim.memory import MemoryEstimate, estimate_peak, refusal
from uhi_sim.output import grid_dataset, result_attrs, write_atomic
from uhi_sim.plan import Views, make_plan, view_directions
from uhi_sim.prepare import (
    Scene,
    checked_ground,
    memory_available,
    read_irradiance,
    read_trees,
    sun_path,
    weather_notes,
)
from uhi_sim.provenance import input_hashes, scene_hash
from uhi_sim.render.context import create_context
from uhi_sim.runfolder import TILE_PARTS, add_checksum, damage, file_mode
from uhi_sim.scene.dsm import Dsm, HeightSummary, read_dsm, summarise_heights
from uhi_sim.scene.instances import TreeInstances
from uhi_sim.scene.mesh import dsm_to_mesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import SunBins, SunPath, resolve_site

#: [cells] the least halo of a tile: a cell's top corners are means over the cells around them, whose
#: links depend on their own neighbours (:mod:`uhi_sim.scene.mesh`)
MIN_HALO = 2
#: the hidden folder of the results folder holding the tiles' parts until each result is assembled
PARTS_DIR = TILE_PARTS
#: [cells] the largest coarse block of the height summary (the halo's ring maxima are taken over them)
MAX_BLOCK = 64


@dataclass(frozen=True)
class Tile:
    """One spatial tile: its own cells and the halo around them, on the run's grid.

    Attributes
    ----------
    row, col : int
        Position in the grid of tiles (row 0 = north).
    r0, c0, rows, cols : int
        Its own cells (row and column offsets and sizes on the DSM grid).
    halo : int
        [cells] ring rendered around them (clipped at the DSM's edges).
    grid : (int, int)
        (rows, cols) of the whole DSM.
    halo_m : float
        [m] the halo the shadows need (before the cap), for the plan.
    cut : bool
        The cap ``max_halo`` cut it.
    """

    row: int
    col: int
    r0: int
    c0: int
    rows: int
    cols: int
    halo: int
    grid: tuple[int, int]
    halo_m: float = 0.0
    cut: bool = False

    @property
    def name(self) -> str:
        return f"r{self.row:04d}c{self.col:04d}"

    @property
    def read(self) -> tuple[int, int, int, int]:
        """(row_off, col_off, rows, cols): its cells and halo, clipped to the DSM."""
        a, b = max(0, self.r0 - self.halo), max(0, self.c0 - self.halo)
        e = min(self.grid[0], self.r0 + self.rows + self.halo)
        f = min(self.grid[1], self.c0 + self.cols + self.halo)
        return a, b, e - a, f - b

    @property
    def own(self) -> tuple[slice, slice]:
        """Its own cells within :attr:`read`."""
        a, b, _, _ = self.read
        return slice(self.r0 - a, self.r0 - a + self.rows), slice(self.c0 - b, self.c0 - b + self.cols)

    @property
    def rendered_cells(self) -> int:
        return self.read[2] * self.read[3]


@dataclass
class City:
    """A tiled run's whole scene without its geometry: what every tile shares (:func:`prepare_city`).

    Attributes
    ----------
    config : RunConfig
    grid : Dsm
        The DSM's grid (transform, CRS, file); its ``heights`` are one cell only (never the whole DSM).
    shape : (int, int)
        (rows, cols) of the DSM.
    heights : HeightSummary
    site, sun, origin, trees, hashes, geometry_keys, effects, scene_digest, areas
        As :class:`~uhi_sim.prepare.Scene` (``trees``: every configuration's, placed on the whole DSM).
    lattice : ((3,), (3,)) float64
        [m] the whole scene's box (local frame): the pixel lattice and depth range of every tile's views.
    steps, sun_directions, bins, sky_directions, sky_moments
        What is rendered (:func:`uhi_sim.plan.view_directions`).
    tiles : list of Tile
    warnings : list of str
    """

    config: RunConfig
    grid: Dsm
    shape: tuple[int, int]
    heights: HeightSummary
    site: object
    sun: SunPath
    origin: np.ndarray
    trees: dict[str, TreeSet]
    hashes: dict[str, str]
    geometry_keys: dict[str, str]
    effects: EffectSet
    scene_digest: str
    lattice: tuple[np.ndarray, np.ndarray]
    steps: object
    sun_directions: np.ndarray
    bins: SunBins
    sky_directions: np.ndarray
    sky_moments: np.ndarray
    tiles: list[Tile] = field(default_factory=list)
    areas: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    prepare_s: float = 0.0

    @property
    def lowest_elevation(self) -> float:
        """[deg] the lowest direction rendered (a sun bin's, or a sky direction's with ``sky``)."""
        z = [self.bins.directions[:, 2]] if len(self.bins) else []
        if len(self.sky_directions):
            z.append(self.sky_directions[:, 2])
        return float(np.degrees(np.arcsin(np.concatenate(z).min()))) if z else 90.0


def refuse_tiling(config: RunConfig, fx: EffectSet) -> None:
    """What tiles do not do yet, as one :class:`~uhi_sim.errors.ConfigError` naming the key."""
    thermal = sorted(fx.effects & THERMAL)
    if thermal:
        raise ConfigError(f"render.tile: the thermal effect {thermal[0]!r} is not tiled yet (its view factors need every "
                          "surface a face sees, beyond a shadow halo); run it untiled or drop render.tile")
    if config.output.faces:
        raise ConfigError("render.tile: output.faces is not tiled (faces are numbered per tile's scene); "
                          "drop one of them")
    for i, c in enumerate(config.configurations):
        if c.cdsm is not None:
            raise ConfigError(f"configurations[{i}].cdsm: canopy rasters are not tiled yet; give the trees as "
                              "positions or OBJ, or drop render.tile")


def prepare_city(config: RunConfig) -> City:
    """Read and check a tiled run's inputs without reading the DSM whole: its header, its heights in
    strips (:func:`~uhi_sim.scene.dsm.summarise_heights`), the site, the sun path, the trees, the
    hashes; then the tiles and their halos (:func:`plan_tiles`). Nothing written, no GL.

    Raises
    ------
    ConfigError, InputFileError
        As :func:`uhi_sim.prepare.prepare`, and what tiles do not do (:func:`refuse_tiling`).
    """
    t0 = time.perf_counter()
    spec = config.render.tile
    fx = resolve_effects(config.effects, config.output.variables)
    refuse_tiling(config, fx)
    checks.check_input_files(config)
    checks.check_output_dir(config)
    notes: list[str] = []
    probe = read_dsm(config.dsm.path, config.dsm.band, window=(0, 0, 1, 1))  # the header's checks
    shape = probe.window[2:]
    block = max(1, min(MAX_BLOCK, spec.size // 4))
    summary = summarise_heights(probe, config.dsm.band, block)
    grid = replace(probe, window=None)  # (0, 0) is the file's corner: the grid is the file's
    s = config.site
    cx, cy = grid.x0 + shape[1] * grid.cell_size / 2, grid.y0 - shape[0] * grid.cell_size / 2
    centre = Dsm(np.array([[summary.mean]]), cx - grid.cell_size / 2, cy + grid.cell_size / 2, grid.cell_size,
                 grid.crs_wkt, grid.crs_is_geographic, grid.path)  # one cell at the centre, at the mean height
    site = resolve_site(centre, *((s.latitude, s.longitude, s.altitude) if s is not None else ()))
    thermal = False
    weather, records = read_irradiance(config, thermal)
    sun = sun_path(config, site, weather, records)
    if weather is not None:
        notes += weather_notes(weather, site)
    notes += checks.period_notes(config, sun.up)
    n_nodata = shape[0] * shape[1] - summary.valid
    if n_nodata:
        notes.append(f"DSM: {n_nodata} nodata cells ({100 * n_nodata / (shape[0] * shape[1]):.1f}%) are holes: "
                     "no geometry, no shadow, NaN in the results")
    origin = np.array([cx, cy, summary.mean])

    def heights_at(x, y):
        return summarise_heights(probe, config.dsm.band, block, x, y).point_heights

    trees = read_trees(config, grid, origin, notes, ground=lambda source: checked_ground(heights_at, source))
    common = scene_hash(config, fx)
    hashes, keys = input_hashes(config, fx, common.copy())
    steps, sun_dirs, bins, sky_dirs, sky_moments = view_directions(config, sun, fx, site)
    lo = np.array([grid.x0, grid.y0 - shape[0] * grid.cell_size, summary.lowest - 1.0])  # the skirts' base
    hi = np.array([grid.x0 + shape[1] * grid.cell_size, grid.y0, summary.highest])
    for t in trees.values():
        if t.n_faces:
            a, b = t.vertex_bounds()
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    g = Grid(tuple(shape), grid.x0, grid.y0, grid.cell_size, grid.crs_wkt)
    areas = {name: area_mask(path, g, f"ranking.areas.{name}", notes.append)
             for name, path in config.ranking.areas.items()}
    city = City(config, grid, tuple(shape), summary, site, sun, origin, trees, hashes, keys, fx, common.hexdigest(),
                (lo - origin, hi - origin), steps, sun_dirs, bins, sky_dirs, sky_moments, areas=areas)
    city.tiles, cut = plan_tiles(city)
    if cut:
        notes.append(cut)
    check_tile_memory(city)
    city.warnings = list(dict.fromkeys(notes))
    city.prepare_s = time.perf_counter() - t0
    return city


def check_tile_memory(city: City) -> None:
    """Refuse a tiled run whose largest task would not fit in this machine's memory (a worker's is
    its own: the same files, a machine like this one), naming the estimate and a smaller tile.

    Raises
    ------
    ConfigError
    """
    available, where = memory_available()
    live = [t for t in city.tiles if t.halo]
    if available is None or not live:
        return
    est = tile_memory(city, max(live, key=lambda t: t.rendered_cells))
    line = refusal(est, available, where, city.config.source)
    if line is not None:
        raise ConfigError(line.replace("the run would need", "one tile's task (the largest, with its halo) would "
                                       "need") + " or a smaller render.tile.size")


def tree_tops(trees: dict[str, TreeSet]) -> float:
    """[m] the highest tree vertex of any configuration (-inf without trees)."""
    tops = [t.vertex_bounds()[1][2] for t in trees.values() if t.n_faces]
    return max(tops) if tops else -np.inf


def plan_tiles(city: City) -> tuple[list[Tile], str | None]:
    """The tiles of ``render.tile`` and each one's halo (see the module docstring), and the warning
    naming the hours whose shadows ``max_halo`` cuts (None when it cuts none).

    Raises
    ------
    ConfigError
        A tile larger than the DSM in neither direction is no error (one tile); none.
    """
    spec = city.config.render.tile
    rows, cols = city.shape
    cs = city.grid.cell_size
    hs = city.heights
    b = hs.block
    el = city.lowest_elevation
    tan = math.tan(math.radians(max(el, 1e-3)))
    top_trees = tree_tops(city.trees)
    out, worst = [], 0.0
    for i, r0 in enumerate(range(0, rows, spec.size)):
        for j, c0 in enumerate(range(0, cols, spec.size)):
            nr, nc = min(spec.size, rows - r0), min(spec.size, cols - c0)
            own_min = hs.coarse_min[r0 // b:-(-(r0 + nr) // b), c0 // b:-(-(c0 + nc) // b)]
            if not np.isfinite(own_min).any():  # nodata throughout: nothing to render, NaN in the results
                out.append(Tile(i, j, r0, c0, nr, nc, 0, (rows, cols)))
                continue
            low = float(np.nanmin(own_min))
            if spec.halo != "auto":
                out.append(Tile(i, j, r0, c0, nr, nc, max(MIN_HALO, int(spec.halo)), (rows, cols)))
                continue
            need = max(hs.highest, top_trees) - low
            for _ in range(2):  # the whole DSM's highest point, then the ring that halo gives
                ring = min(need / tan, spec.max_halo) if need > 0 else 0.0
                k = int(math.ceil(ring / cs))
                block = hs.coarse_max[max(0, r0 - k) // b:-(-min(rows, r0 + nr + k) // b),
                                      max(0, c0 - k) // b:-(-min(cols, c0 + nc + k) // b)]
                need = max(float(np.nanmax(block)), top_trees) - low
            halo_m = max(need, 0.0) / tan
            cut = halo_m > spec.max_halo
            worst = max(worst, need if cut else 0.0)
            cells = max(MIN_HALO, int(math.ceil(min(halo_m, spec.max_halo) / cs)) + 1)
            out.append(Tile(i, j, r0, c0, nr, nc, cells, (rows, cols), halo_m, cut))
    return out, cut_warning(city, worst)


def cut_warning(city: City, relief: float) -> str | None:
    """The warning for a halo cap ``render.tile.max_halo`` below the shadows of ``relief`` [m]: the
    hours whose sun is too low for the cap, and the sky directions."""
    if relief <= 0:
        return None
    cap = city.config.render.tile.max_halo
    limit = math.degrees(math.atan(relief / cap))  # suns below this cast shadows longer than the cap
    idx = city.steps.indices
    el = np.degrees(np.arcsin(np.clip(city.sun_directions[idx, 2], -1, 1)))
    low = idx[el < limit]
    if city.sun.times is not None:
        labels = [t.strftime("%Y-%m-%d %H:%M UTC") for t in city.sun.times[low[:6]]]
    else:
        labels = [f"sun.positions[{i}]" for i in low[:6]]
    shown = ", ".join(labels) + (" ..." if len(low) > 6 else "")
    sky = (f"; sky directions below {limit:.1f} deg too" if len(city.sky_directions)
           and np.degrees(np.arcsin(city.sky_directions[:, 2].min())) < limit else "")
    return (f"render.tile.max_halo: {cap:g} m cuts the shadows of surfaces {relief:.1f} m above a tile's lowest cell "
            f"under suns below {limit:.1f} deg: {len(low)} sun step(s) rendered with shadows cut"
            + (f" ({shown})" if len(low) else "") + sky + "; raise max_halo to keep them")


# ----------------------------------------------------------------------------------------------
# one tile


def tile_trees(trees: TreeSet, box: tuple[float, float, float, float], origin: np.ndarray) -> TreeSet:
    """The trees of a tile: the OBJ meshes whole, the instances whose crowns touch ``box``
    (x_lo, x_hi, y_lo, y_hi) [m] (a crown's reach: the model's farthest vertex from its trunk, scaled)."""
    inst = trees.instances
    if inst is None or not inst.n:
        return TreeSet(trees.merged, inst, origin)
    v = inst.model.mesh.vertices
    reach = float(np.hypot(v[:, 0], v[:, 1]).max()) * inst.scale
    x, y = inst.xyz[:, 0], inst.xyz[:, 1]
    keep = ((x + reach >= box[0]) & (x - reach <= box[1]) & (y + reach >= box[2]) & (y - reach <= box[3]))
    sub = TreeInstances(inst.model, inst.xyz[keep], inst.scale[keep], inst.rotation[keep])
    return TreeSet(trees.merged, sub, origin)


def tile_scene(city: City, tile: Tile) -> Scene | None:
    """The scene of one tile: its DSM window and halo read by a rasterio window, its mesh, the trees
    that touch it; the city's site, sun, origin and hashes. None when the window holds no valid cell."""
    config = city.config
    dsm = read_dsm(config.dsm.path, config.dsm.band, window=tile.read)
    if not dsm.valid.any():
        return None
    x_lo, y_hi = dsm.x0, dsm.y0
    box = (x_lo, x_lo + dsm.shape[1] * dsm.cell_size, y_hi - dsm.shape[0] * dsm.cell_size, y_hi)
    trees = {name: tile_trees(t, box, city.origin) for name, t in city.trees.items()}
    terrain = dsm_to_mesh(dsm, config.mesh.wall_angle)
    return Scene(config, dsm, terrain, city.site, city.sun, trees, city.origin, city.hashes, city.geometry_keys,
                 city.effects, scene_digest=city.scene_digest)


def own_box(scene: Scene, tile: Tile, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((3,), (3,)) float64 [m], local frame: the box of a tile's own top faces (their corners are
    means over the cells around them: the heights of the own cells and one ring)."""
    d = scene.dsm
    rs, cs_ = tile.own
    ring = d.heights[max(0, rs.start - 1):rs.stop + 1, max(0, cs_.start - 1):cs_.stop + 1]
    c = d.cell_size
    lo = np.array([d.x0 + cs_.start * c, d.y0 - rs.stop * c, np.nanmin(ring) if np.isfinite(ring).any() else 0.0])
    hi = np.array([d.x0 + cs_.stop * c, d.y0 - rs.start * c, np.nanmax(ring) if np.isfinite(ring).any() else 0.0])
    return lo - origin, hi - origin


def tile_views(city: City, scene: Scene, tile: Tile) -> Views:
    """The city's rendered directions with a tile's own box: what its plan renders
    (:func:`~uhi_sim.plan.make_plan`; the engine cuts each view from the city's, ``lattice``)."""
    return Views(city.steps, city.sun_directions, city.bins, city.sky_directions, city.sky_moments,
                 own_box(scene, tile, city.origin))


def parts_dir(config: RunConfig, name: str) -> Path:
    return config.output_dir / PARTS_DIR / name


def part_path(config: RunConfig, name: str, tile: Tile) -> Path:
    return parts_dir(config, name) / f"{tile.name}.nc"


def part_done(city: City, name: str, tile: Tile) -> bool:
    """Whether the part of ``tile`` for configuration ``name`` is written, intact, from the same inputs."""
    path = part_path(city.config, name, tile)
    if not path.is_file() or damage(path) is not None:
        return False
    try:
        with netCDF4.Dataset(path) as nc:
            return (nc.getncattr("input_hash") == city.hashes[name]
                    and list(np.atleast_1d(nc.getncattr("tile_window"))) == [tile.r0, tile.c0, tile.rows, tile.cols])
    except (OSError, AttributeError, KeyError):
        return False


def _empty_part(city: City, conf: Configuration, tile: Tile) -> xr.Dataset:
    heights = np.full((tile.rows, tile.cols), np.nan)
    c = city.grid.cell_size
    dsm = Dsm(heights, city.grid.x0 + tile.c0 * c, city.grid.y0 - tile.r0 * c, c, city.grid.crs_wkt)
    scene = Scene(city.config, dsm, None, city.site, city.sun, {}, city.origin, city.hashes, city.geometry_keys,
                  city.effects, scene_digest=city.scene_digest)
    return grid_dataset(dsm, {v: heights for v in city.effects.variables}, result_attrs(scene, conf, city.bins))


#: the GL context of this process, kept across the tiles it renders (:func:`compute_tile`)
_CONTEXT: list = []


def process_context():
    """This process's GL context, made on first use and kept (a worker renders many tiles)."""
    if not _CONTEXT:
        _CONTEXT.append(create_context())
    return _CONTEXT[0]


def release_heap() -> None:
    """Give the freed heap back to the system after a task (glibc's ``malloc_trim``; elsewhere nothing):
    a worker renders many tiles, and their freed arrays would otherwise keep its resident memory at
    the largest it has been, and raise it further with fragmentation."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


@dataclass
class TileDone:
    """What one task did: the tile, the configurations written, timings and memory."""

    tile: str
    names: list[str]
    computed: Computed | None
    wall_s: float
    rendered_cells: int
    written_cells: int
    peak_rss_mib: float
    pid: int


def compute_tile(city: City, tile: Tile, names: list[str], progress=None, ctx=None) -> TileDone:
    """One task: render the configurations ``names`` over one tile and write their parts atomically.

    ``ctx``: a GL context to borrow (default: this process's, :func:`process_context`).

    The tile's scene, plan and render state hang together in reference cycles, which only the
    interpreter's oldest-generation collection frees: the task collects them as it ends (and gives
    the heap back, :func:`release_heap`), or a long-lived worker's memory grows with every task it
    runs (measured on a 1 km city in tiles of 250 cells: 30-50 MiB per task, to 1.27 GB after 24 tasks,
    against a flat 0.53-0.56 GB with the collection).
    """
    t0 = time.perf_counter()
    done, rendered = _render_tile(city, tile, names, progress, ctx)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    gc.collect()
    release_heap()
    return TileDone(tile.name, names, done, time.perf_counter() - t0, rendered, tile.rows * tile.cols, rss, os.getpid())


def _render_tile(city: City, tile: Tile, names: list[str], progress, ctx) -> tuple:
    """(what :func:`uhi_sim.compute.compute` returned or None, the cells rendered) of one task: its parts
    written (an empty part for a tile without valid cells)."""
    config = city.config
    confs = [c for c in config.configurations if c.name in set(names)]
    scene = tile_scene(city, tile) if tile.halo else None
    done = None

    def sink(name: str, ds: xr.Dataset) -> None:
        rs, cs_ = tile.own
        part = ds.isel(y=rs, x=cs_)
        write_part(city, name, tile, part)

    if scene is None:
        for c in confs:
            write_part(city, c.name, tile, _empty_part(city, c, tile))
    else:
        plan = make_plan(scene, confs, tile_views(city, scene, tile))
        done = compute(scene, plan, progress, sink=sink, lattice=city.lattice, ctx=ctx or process_context())
    return done, tile.rendered_cells if scene is not None else 0


def write_part(city: City, name: str, tile: Tile, ds: xr.Dataset) -> None:
    """Write one tile's own cells of configuration ``name`` as its part (atomic)."""
    ds = ds.copy()
    ds.attrs.update(tile=tile.name, tile_window=np.array([tile.r0, tile.c0, tile.rows, tile.cols], np.int64),
                    tile_halo_cells=tile.halo)
    path = part_path(city.config, name, tile)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(ds, path)


# ----------------------------------------------------------------------------------------------
# the result on the full grid

#: attributes of a part that are not the result's
_PART_ATTRS = ("tile", "tile_window", "tile_halo_cells", "data_checksum")


def assemble(city: City, name: str) -> Path:
    """Write ``<output.dir>/<name>.nc`` on the full grid from the parts of configuration ``name``, tile by
    tile (netCDF4, chunks of one tile; memory: one tile), checksummed, then renamed into place.

    Raises
    ------
    WriteError
        As :func:`uhi_sim.output.write_atomic`.
    """
    config = city.config
    path = config.output_dir / f"{name}.nc"
    rows, cols = city.shape
    size = config.render.tile.size
    g = city.grid
    with _atomic(path) as tmp:
        first = part_path(config, name, city.tiles[0])
        with netCDF4.Dataset(first) as src, netCDF4.Dataset(tmp, "w", format="NETCDF4") as dst:
            dst.setncatts({k: src.getncattr(k) for k in src.ncattrs() if k not in _PART_ATTRS})
            dst.createDimension("y", rows)
            dst.createDimension("x", cols)
            for dim, values in (("y", g.y0 - (np.arange(rows) + 0.5) * g.cell_size),
                                ("x", g.x0 + (np.arange(cols) + 0.5) * g.cell_size)):
                v = dst.createVariable(dim, "f8", (dim,))
                v.setncatts({k: src[dim].getncattr(k) for k in src[dim].ncattrs()})
                v[:] = values
            for vname, var in src.variables.items():
                if vname in ("x", "y"):
                    continue
                fill = var.getncattr("_FillValue") if "_FillValue" in var.ncattrs() else None
                if var.dimensions == ("y", "x"):
                    out = dst.createVariable(vname, var.dtype, ("y", "x"), zlib=True, complevel=4, fill_value=fill,
                                             chunksizes=(min(size, rows), min(size, cols)))
                else:
                    out = dst.createVariable(vname, var.dtype, var.dimensions, fill_value=fill)
                    out.set_auto_maskandscale(False)
                    var.set_auto_maskandscale(False)
                    out[...] = var[...]
                out.setncatts({k: var.getncattr(k) for k in var.ncattrs() if k != "_FillValue"})
            if "spatial_ref" in dst.variables:
                dst["spatial_ref"].setncattr("GeoTransform", " ".join(repr(float(v)) for v in g.transform))
            for tile in city.tiles:
                with netCDF4.Dataset(part_path(config, name, tile)) as part:
                    for vname, var in part.variables.items():
                        if var.dimensions == ("y", "x"):
                            var.set_auto_maskandscale(False)
                            out = dst[vname]
                            out.set_auto_maskandscale(False)
                            out[tile.r0:tile.r0 + tile.rows, tile.c0:tile.c0 + tile.cols] = var[...]
        add_checksum(Path(tmp))
    return path


@contextlib.contextmanager
def _atomic(path: Path):
    """``with _atomic(path) as tmp:`` write ``tmp``; renamed over ``path`` (fsynced) on success, removed
    otherwise (the temporary's name is :func:`uhi_sim.runfolder.remove_temporaries`' pattern)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, file_mode())
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# ----------------------------------------------------------------------------------------------
# the plan of a tiled run

def tile_memory(city: City, tile: Tile) -> MemoryEstimate:
    """The estimated peak of one task (:func:`uhi_sim.memory.estimate_peak` of the tile's window and
    halo, the trees that touch it, the largest render target)."""
    r = city.config.render
    _, _, nr, nc = tile.read
    c = city.grid.cell_size
    x0 = city.grid.x0 + tile.read[1] * c
    y1 = city.grid.y0 - tile.read[0] * c
    box = (x0, x0 + nc * c, y1 - nr * c, y1)
    merged = instanced = 0
    for t in city.trees.values():
        sub = tile_trees(t, box, city.origin)
        merged += sub.merged.n_faces
        if sub.instances is not None:
            instanced += sub.instances.n_faces
    pixels = min((tile.rows + 2) * c / r.pixel_size * (tile.cols + 2) * c / r.pixel_size * 4, float(r.max_tile) ** 2)
    return estimate_peak(nr * nc, merged, instanced, pixels, r.strategy == "instanced")


def plan_lines(city: City, workers: int = 1) -> list[str]:
    """``uhi-sim plan``'s description of a tiled run: tiles, halos, tasks, memory per worker."""
    spec = city.config.render.tile
    tiles = [t for t in city.tiles]
    live = [t for t in tiles if t.halo]
    n_conf = len(city.config.configurations)
    rendered = sum(t.rendered_cells for t in live)
    written = sum(t.rows * t.cols for t in tiles)
    halos = [t.halo for t in live] or [0]
    rows = -(-city.shape[0] // spec.size)
    cols = -(-city.shape[1] // spec.size)
    mem = max((tile_memory(city, t).total for t in live), default=0.0)
    cut = sum(t.cut for t in live)
    out = [f"tiles: {len(tiles)} ({rows} x {cols} of {spec.size} cells; {len(tiles) - len(live)} without data), "
           f"halo {'auto' if spec.halo == 'auto' else spec.halo} (lowest rendered elevation "
           f"{city.lowest_elevation:.1f} deg): {min(halos)}..{max(halos)} cells, median {int(np.median(halos))}"
           + (f", {cut} capped at max_halo {spec.max_halo:g} m" if cut else ""),
           f"halo overhead: {rendered / max(written, 1):.2f} rendered cells per written cell",
           f"tasks: {len(live) * n_conf} (tiles x {n_conf} configurations), each reads its window by rasterio and "
           f"writes its part; {workers} worker(s)",
           f"memory per worker: about {mem / 2**20:,.0f} MiB (the largest tile with its halo and trees; "
           "uhi_sim.memory's model)"]
    return out
