"""The prepare stage: read and check every input of a run (config, DSM, trees, sun path) into a
:class:`Scene`; no GL, no view, nothing written.

A run never dies on a typo after an hour: everything that can be checked without rendering is
checked here (the view sizes are checked by :mod:`uhi_sim.plan`, the next stage). Errors are
:class:`~uhi_sim.errors.UhiSimError` subclasses with one line naming the key or file; warnings are
collected in :attr:`Scene.warnings` for the caller to show.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uhi_sim import checks
from uhi_sim.areas import Grid, area_mask
from uhi_sim.config import RunConfig, VectorFile
from uhi_sim.effects import PERSON_VARIABLES, THERMAL, EffectSet
from uhi_sim.effects import resolve as resolve_effects
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.heat import HeatSetup, Persons, canopy_columns, setup_heat
from uhi_sim.memory import LIMIT_ENV, available_memory, estimate_peak, refusal
from uhi_sim.met import MetRecords, is_umep, read_met
from uhi_sim.metrics import ground_cells
from uhi_sim.provenance import input_hashes, scene_hash
from uhi_sim.scene.canopy import canopy_from_raster, read_canopy_height
from uhi_sim.scene.dsm import Dsm, read_dsm
from uhi_sim.scene.instances import (
    check_tree_heights,
    place_instances,
    positions_in_dsm_crs,
    read_positions,
    read_tree_model,
)
from uhi_sim.scene.mesh import TriangleMesh, dsm_to_mesh
from uhi_sim.scene.obj import count_objects, load_configuration
from uhi_sim.scene.points import read_points
from uhi_sim.scene.rasters import read_on_grid
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import SiteInfo, SunPath, design_path, resolve_site, solar_path, with_met, with_weather
from uhi_sim.thermal.materials import DEFAULT_MATERIALS, override_materials, read_solweig_parameters
from uhi_sim.weather import WeatherFile, distance_km, read_weather

#: the effects of a library call (:func:`uhi_sim.simulate.simulate`): sun hours and direct irradiation
DIRECT_ONLY = resolve_effects(["direct"])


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
    trees : dict name -> TreeSet
        Each configuration's trees (dynamic data) as the GPU gets them: OBJ meshes, instanced trees or
        both; the merged mesh of instanced trees is built only when asked for
        (:attr:`~uhi_sim.scene.treeset.TreeSet.mesh`).
    origin : (3,) float64
        [m] scene centre, subtracted before the float32 upload.
    hashes : dict name -> str
        sha256 of the inputs behind each configuration's result.
    effects : EffectSet
        The effects computed and the variables written (config keys ``effects``,
        ``output.variables``), resolved once.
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
    trees: dict[str, TreeSet]
    origin: np.ndarray
    hashes: dict[str, str]
    geometry_keys: dict[str, str]
    effects: EffectSet = DIRECT_ONLY
    warnings: list[str] = field(default_factory=list)
    prepare_s: float = 0.0
    #: name -> (rows, cols) bool: the cells of each area of interest (config key ``ranking.areas``)
    areas: dict[str, np.ndarray] = field(default_factory=dict)
    #: sha256 of what makes results comparable (:func:`uhi_sim.provenance.scene_hash`): the
    #: ``scene_digest`` attribute of every result
    scene_digest: str = ""
    #: the thermal effects' inputs (:func:`uhi_sim.heat.setup_heat`); None without a thermal effect
    heat: HeatSetup | None = None
    #: (rows, cols) bool: the ranking's region ``ground`` (:func:`uhi_sim.metrics.ground_cells`; config keys
    #: ``dem``, ``ranking.ground_tolerance``); None without a DEM
    ground: np.ndarray | None = None
    #: name -> each configuration's number of trees (:func:`tree_count`; the result attribute ``tree_count``)
    tree_counts: dict[str, int] = field(default_factory=dict)

    def canopy_columns(self, conf) -> tuple[np.ndarray, np.ndarray] | None:
        """(bottom, top) [m] of configuration ``conf``'s crowns on the DSM grid (the thermal effects' rays)."""
        height = None
        if conf.cdsm is not None:
            height = read_canopy_height(conf.cdsm.path, self.dsm, conf.cdsm.band)
        t = self.config.transmissivity_for(conf)
        return canopy_columns(self.dsm, self.trees[conf.name], height,
                              conf.cdsm.trunk_fraction if conf.cdsm is not None else 0.0, t.trunk_materials)


def prepare(config: RunConfig) -> Scene:
    """Read and check every input (no GL, nothing written).

    Order: every input file exists, the output folder can be written (and holds no input a result
    would replace), the DSM, the site (near the DSM), the areas, the sun path, the trees, the
    estimated peak memory (before the DSM's mesh is built); then the warnings that need the whole
    scene. Raises
    :class:`~uhi_sim.errors.UhiSimError` subclasses with one line naming the key or file.
    """
    t_start = time.perf_counter()
    notes: list[str] = []
    effects = resolve_effects(config.effects, config.output.variables)
    checks.check_input_files(config)
    checks.check_output_dir(config)
    dsm = read_dsm(config.dsm.path, config.dsm.band)
    s = config.site
    site = resolve_site(dsm, *((s.latitude, s.longitude, s.altitude) if s is not None else ()))
    if s is not None and dsm.crs_wkt is not None:
        check_site_near_dsm(config, dsm, site)
    areas = area_masks(config, dsm, notes.append)  # after the DSM's own checks (resolve_site: its CRS)
    thermal = bool(effects.effects & THERMAL)
    weather, records = read_irradiance(config, thermal)
    sun = sun_path(config, site, weather, records)
    if weather is not None:
        notes += weather_notes(weather, site)
    notes += checks.period_notes(config, sun.up)
    if dsm.crs_wkt is None:
        notes.append(f"DSM: {dsm.path} has no CRS: its y axis is taken as true north and the results carry no "
                     "CRS (assign one with gdal_edit.py -a_srs EPSG:...)")
    n_nodata = int((~dsm.valid).sum())
    if n_nodata:
        notes.append(f"DSM: {n_nodata} nodata cells ({100 * n_nodata / dsm.valid.size:.1f}%) are holes: "
                     "no geometry, no shadow, NaN in the results")
    if dsm.window is not None:
        r0, c0, file_rows, file_cols = dsm.window
        notes.append(f"DSM: only rows {r0}..{r0 + dsm.shape[0] - 1} and columns {c0}..{c0 + dsm.shape[1] - 1} of its "
                     f"{file_rows} x {file_cols} cells hold data: the run and its results cover that window "
                     f"({dsm.shape[0]} x {dsm.shape[1]} cells)")
    if abs(site.grid_north_offset) > 0.5:
        notes.append(f"grid north differs from true north by {site.grid_north_offset:.2f} deg at the site; "
                     "sun azimuths are turned into the grid's frame")
    cx, cy = dsm.centre
    origin = np.array([cx, cy, float(np.nanmean(dsm.heights))])
    trees = read_trees(config, dsm, origin, notes)
    # before anything large is built (the DSM's mesh, merged trees): does the run fit in memory?
    check_memory(config, dsm, trees, int(sun.up.sum()) if thermal else None,
                 int(np.count_nonzero(dsm.valid)) if PERSON_VARIABLES & set(effects.variables) else 0)  # at most
    terrain = dsm_to_mesh(dsm, config.mesh.wall_angle)
    x_lo, x_hi = dsm.x0, dsm.x0 + dsm.shape[1] * dsm.cell_size
    y_lo, y_hi = dsm.y0 - dsm.shape[0] * dsm.cell_size, dsm.y0
    for c in config.configurations:
        ts = trees[c.name]
        if ts.n_faces:
            n_in, n_all = ts.vertices_inside(x_lo, x_hi, y_lo, y_hi)
            if not n_in:
                notes.append(f"configuration {c.name!r}: all its trees lie outside the DSM "
                             f"(x {x_lo:.1f}..{x_hi:.1f}, y {y_lo:.1f}..{y_hi:.1f}); check their CRS")
            elif n_in < n_all:
                out_n = n_all - n_in
                share = 100 * out_n / n_all
                notes.append(f"configuration {c.name!r}: {out_n:,} of its {n_all:,} tree vertices "
                             f"({share:.2g}%) lie outside the DSM")
    heat = thermal_inputs(config, dsm, terrain, site, sun, records, notes) if thermal else None
    if not thermal and config.output.points is not None:
        notes.append("output.points: point series are written by the thermal effects (reflected, longwave, "
                     "surface_temperature); none is on, so no point is written")
    common = scene_hash(config, effects)
    hashes, keys = input_hashes(config, effects, common.copy())
    ground = None
    if config.dem is not None:
        dem = read_on_grid(config.dem, dsm, None, "dem", "DEM")
        ground = ground_cells(dsm.heights, dem, config.ranking.ground_tolerance) & dsm.valid
    counts = {c.name: tree_count(c, trees[c.name]) for c in config.configurations}
    scene = Scene(config, dsm, terrain, site, sun, trees, origin, hashes, keys, effects,
                  list(dict.fromkeys(notes)), areas=areas, scene_digest=common.hexdigest(), heat=heat, ground=ground,
                  tree_counts=counts)
    scene.prepare_s = time.perf_counter() - t_start
    return scene


def read_irradiance(config: RunConfig, thermal: bool) -> tuple[WeatherFile | None, MetRecords | None]:
    """(EPW weather, met records) of config key ``irradiance`` (``weather`` model), each None when not used."""
    weather, records = None, None
    if config.irradiance.model == "weather":
        if is_umep(config.irradiance.file):  # a real period: every quantity from the met file
            records = read_met(config.irradiance.file, config.irradiance.timezone)
        else:
            if config.irradiance.timezone is not None:
                raise ConfigError(f"irradiance.timezone: {config.irradiance.file} is an EPW file, whose header gives "
                                  "its time zone; leave the key out")
            weather = read_weather(config.irradiance.file)
            records = read_met(config.irradiance.file) if thermal else None
    return weather, records


def read_trees(config: RunConfig, dsm: Dsm, origin: np.ndarray, notes: list[str], ground=None) -> dict[str, TreeSet]:
    """Every configuration's trees (OBJ files, canopy raster, instanced positions) as a :class:`TreeSet`.

    ``ground(source)``, optional: the ``ground(x, y)`` [m] of trees without z (default: the DSM's
    cells under them, :func:`_ground`); warnings go to ``notes``.
    """
    ground = ground or (lambda source: _ground(dsm, source))
    trees: dict[str, TreeSet] = {}
    models: dict = {}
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
            src = c.trees.positions
            cols, crs = read_positions(src.path, crs=c.trees.crs, warn=notes.append, layer=src.layer,
                                       key=f"configurations[{i}].trees.positions")
            check_tree_heights(models[key], cols, src.path)
            cols = positions_in_dsm_crs(cols, crs, dsm.crs_wkt, src.path)
            inst = place_instances(models[key], cols, ground=ground(src.path))
        # instanced trees: their merged mesh is built only if something needs more than normals and areas
        trees[c.name] = TreeSet(mesh, inst, origin)
    return trees


#: [km] farthest a configured site may be from the centre of a DSM with a CRS (as far as the weather
#: station warning, :func:`weather_notes`): farther, the site is taken for a typing error
SITE_DISTANCE_KM = 50.0


def check_site_near_dsm(config: RunConfig, dsm: Dsm, site: SiteInfo) -> None:
    """The configured site lies within :data:`SITE_DISTANCE_KM` of the DSM's centre (a DSM with a CRS).

    Raises
    ------
    ConfigError
        Naming both positions (the DSM's centre in longitude/latitude from its CRS) and the distance.
    """
    centre = resolve_site(dsm, altitude=0.0)
    km = distance_km(site.latitude, site.longitude, centre.latitude, centre.longitude)
    if km > SITE_DISTANCE_KM:
        swapped = distance_km(site.longitude, site.latitude, centre.latitude, centre.longitude) <= SITE_DISTANCE_KM
        raise ConfigError(
            f"{config.source}: site: latitude {site.latitude:g}, longitude {site.longitude:g} is {km:,.0f} km from "
            f"the centre of the DSM {dsm.path.name} (longitude {centre.longitude:.4f}, latitude {centre.latitude:.4f} "
            f"from its CRS), more than {SITE_DISTANCE_KM:g} km"
            + ("; latitude and longitude swapped?" if swapped else "; fix the site or drop it (default: the DSM's centre)"))


def memory_available() -> tuple[int | None, str]:
    """(bytes, where from) of :func:`uhi_sim.memory.available_memory`; a bad ``UHI_SIM_MEMORY_LIMIT``
    is a :class:`~uhi_sim.errors.ConfigError` naming it."""
    try:
        return available_memory()
    except ValueError as exc:
        raise ConfigError(f"{LIMIT_ENV}: {exc}") from None


def check_memory(config: RunConfig, dsm: Dsm, trees: dict[str, TreeSet], thermal_bins: int | None = None,
                 persons: int = 0) -> None:
    """Refuse a run whose estimated peak memory (:func:`uhi_sim.memory.estimate_peak`: the DSM's valid
    cells, every configuration's tree faces, the largest render target) exceeds the memory available
    (:func:`uhi_sim.memory.available_memory`), in one line naming the estimate, its drivers and the
    way out.

    Raises
    ------
    ConfigError
    """
    available, where = memory_available()
    if available is None:
        return
    r = config.render
    merged = sum(t.merged.n_faces for t in trees.values())
    instanced = sum(t.instances.n_faces for t in trees.values() if t.instances is not None)
    rows, cols = dsm.shape
    pixels = min((rows * dsm.cell_size / r.pixel_size) * (cols * dsm.cell_size / r.pixel_size), float(r.max_tile) ** 2)
    est = estimate_peak(int(np.count_nonzero(dsm.valid)), merged, instanced, pixels, r.strategy == "instanced",
                        thermal_bins, persons)
    line = refusal(est, available, where, config.source)
    if line is not None:
        raise ConfigError(line)


def sun_path(config: RunConfig, site: SiteInfo, weather: WeatherFile | None = None,
             records: MetRecords | None = None) -> SunPath:
    """The sun path a run configuration asks for (config keys ``period`` or ``sun.positions``, and
    ``irradiance``): pvlib positions with clear-sky or weather-file irradiance (an EPW file's
    ``weather``, or a UMEP met file's ``records``), or design-sun positions."""
    p = config.period
    if p is not None:
        path = solar_path(p.start, p.end, p.step, site)
        if weather is not None:
            return with_weather(path, weather, p.step)
        if records is not None:
            return with_met(path, records, p.step, config.irradiance.decomposition)
        return path
    pos = config.sun.positions
    return design_path([s.azimuth for s in pos], [s.elevation for s in pos], [s.dni for s in pos],
                       [s.dhi for s in pos], [s.hours for s in pos])


def tree_count(conf, trees: TreeSet) -> int:
    """A configuration's number of trees: its ``tree_count`` key, else one per position of its ``trees``
    plus :func:`~uhi_sim.scene.obj.count_objects` of each OBJ file (a canopy raster counts none)."""
    if conf.tree_count is not None:
        return int(conf.tree_count)
    positions = trees.instances.n if trees.instances is not None else 0
    return positions + sum(count_objects(p) for p in conf.obj)


def area_masks(config: RunConfig, dsm: Dsm, warn) -> dict[str, np.ndarray]:
    """name -> (rows, cols) bool: the DSM cells of each ``ranking.areas`` entry."""
    out = {}
    for name, src in config.ranking.areas.items():
        key = f"ranking.areas.{name}"
        mask = area_mask(src.path, Grid.of_dsm(dsm), key, warn, layer=src.layer)
        if not (mask & dsm.valid).any():
            raise InputFileError(f"{src.path}: the area {key} covers only nodata cells of the DSM")
        out[name] = mask
    return out


def _ground(dsm: Dsm, source: Path):
    """``ground(x, y)`` [m]: the DSM value of the cell under each point (trees without a z column)."""

    def heights_at(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        col = np.floor((x - dsm.x0) / dsm.cell_size).astype(np.int64)
        row = np.floor((dsm.y0 - y) / dsm.cell_size).astype(np.int64)
        inside = (row >= 0) & (row < dsm.shape[0]) & (col >= 0) & (col < dsm.shape[1])
        z = np.full(len(x), np.nan)
        z[inside] = dsm.heights[row[inside], col[inside]]
        return z

    return checked_ground(heights_at, source)


def checked_ground(heights_at, source: Path):
    """``ground(x, y)`` [m] of trees without z from ``heights_at(x, y)`` (NaN outside the DSM or on
    nodata), refusing trees without ground under them.

    Raises
    ------
    InputFileError
        Naming the positions file ``source`` and the first such tree.
    """

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        z = heights_at(x, y)
        bad = np.flatnonzero(~np.isfinite(z))
        if len(bad):
            raise InputFileError(f"{source}: {len(bad)} tree(s) without z lie outside the DSM or on nodata "
                                 f"(first at x={x[bad[0]]:.2f}, y={y[bad[0]]:.2f}); check their CRS (key "
                                 "trees.crs) or add a z column")
        return z

    return ground


def thermal_inputs(config: RunConfig, dsm: Dsm, terrain: TriangleMesh, site: SiteInfo, sun: SunPath,
                   records: MetRecords, notes: list[str]) -> HeatSetup:
    """The thermal effects' inputs (config keys ``landcover``, ``dem``, ``thermal``, ``longwave``,
    ``output.points``): :func:`uhi_sim.heat.setup_heat`."""
    th = config.thermal
    landcover = read_on_grid(config.landcover, dsm, None, "landcover", "land-cover raster") if config.landcover else None
    dem = read_on_grid(config.dem, dsm, None, "dem", "DEM") if config.dem else None
    table = read_solweig_parameters(th.parameters) if th.parameters is not None else dict(DEFAULT_MATERIALS)
    table = override_materials(table, {k: v.model_dump(exclude_none=True) for k, v in th.materials.items()})
    points = None
    if config.output.points is not None:
        spec = config.output.points
        vec = isinstance(spec, VectorFile)
        points = read_points(spec.path if vec else spec, dsm, config.output.height, dem, landcover,
                             warn=notes.append, layer=spec.layer if vec else None)
    fx = resolve_effects(config.effects, config.output.variables)
    grid = "tmrt" in fx and bool(PERSON_VARIABLES & set(fx.variables))  # else the points alone
    persons = Persons.on_ground(dsm, config.output.height, dem, landcover) if grid else None
    if persons is not None:
        notes.append(f"tmrt: a person {config.output.height:g} m above each of the {len(persons.cells):,} ground cells "
                     f"(of {int(dsm.valid.sum()):,} valid cells; "
                     + ("roofs from the land-cover raster)" if landcover is not None else
                        "roofs where the DSM stands over 2 m above the DEM)" if dem is not None else
                        "no land-cover raster or DEM: every cell is taken as ground, roofs too)"))
    return setup_heat(dsm=dsm, terrain=terrain, site=site, sun=sun, weather=records, step=config.period.step,
                      period_start=config.period.start, spinup_days=th.spinup_days, table=table,
                      landcover=landcover, landcover_source=str(config.landcover or "thermal.default_material"),
                      default_material=th.default_material, sky_model=config.longwave.sky_model,
                      cloud=config.longwave.cloud, points=points, notes=notes, persons=persons, utci="utci" in fx,
                      tmrt="tmrt" in fx)


def weather_notes(weather: WeatherFile, site: SiteInfo) -> list[str]:
    """What a user should know about a weather file: its distance from the site."""
    notes = []
    km = distance_km(site.latitude, site.longitude, weather.latitude, weather.longitude)
    if km > 50:
        notes.append(f"weather file {weather.path.name}: its station ({weather.latitude:.3f}, {weather.longitude:.3f}) "
                     f"is {km:.0f} km from the site")
    return notes


