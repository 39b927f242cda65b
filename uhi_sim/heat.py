"""The thermal stage: what the thermal effects (``reflected``, ``longwave``, ``surface_temperature``)
need from the inputs, and their time march per configuration.

Two parts, like the rest of the run:

* :func:`setup_heat` (called by :func:`uhi_sim.prepare.prepare`, no GL): the weather of every step
  (the period's and the spin-up days' before it), each DSM face's material, the points;
* :func:`configuration_heat` (called by :mod:`uhi_sim.compute` for each configuration, GL open):
  the view factors between surfaces and of the points (:mod:`uhi_sim.thermal.exchange`, once per
  geometry), then the march (:mod:`uhi_sim.thermal.march`) over the lit fractions the sun renders
  left (:attr:`uhi_sim.passes.GeometryResult.lit`).

Spin-up: ``thermal.spinup_days`` days are stepped before the period with the same rules. Their sun
geometry is the period's first day's at the same time of day (the sun's path moves by less than
0.5 deg a day); their weather is the file's where it reaches back, else the period's first day's at
the same time of day (the run's notes say so).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
import scipy.sparse as sp

from uhi_sim import met as met_io
from uhi_sim import skylongwave
from uhi_sim.effects.transmission import canopy_faces, transmissivity_series
from uhi_sim.errors import InputFileError
from uhi_sim.scene.canopy import MATERIAL as CANOPY_MATERIAL
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TOP, WALL, TriangleMesh
from uhi_sim.scene.points import BUILDING, Points, ground_cells
from uhi_sim.sun import SiteInfo, SunPath, clear_sky_ghi, solar_position, sun_vectors
from uhi_sim.thermal import balance, exchange, person, raytrace
from uhi_sim.thermal import materials as mat
from uhi_sim.thermal.march import SUN_CANOPY, SUN_OPEN, Exchange, Forcing, PersonGrid, PointSensors, march

DAY = pd.Timedelta(days=1)
#: sun positions per step for the points' sun visibility (10 min apart at a 1 h step)
SUB_STEPS = 6
#: [deg] the cloud fraction from the shortwave is taken only while the sun is at least this high (a
#: documented default, not fitted: below it the ratio of measured to clear-sky irradiance divides by a
#: small number and the air mass models are at their weakest); the night, and the low sun around it,
#: take the mean of the daylight before, weighted by the sun's elevation sine, so the night's value
#: does not depend on the step length
CLOUD_MIN_ELEVATION = 10.0


@dataclass(frozen=True)
class HeatSetup:
    """The thermal effects' inputs, shared by every configuration.

    Attributes
    ----------
    forcing : Forcing
        Every step, spin-up first; ``lit_row`` and ``point_tau`` are filled per configuration.
    source_step : (T,) int64
        The period step whose sun geometry each step takes (itself for the period's steps; -1: a
        spin-up step at a time of day the period's first day does not have: no beam).
    faces : (n,) int64
        The DSM faces with an energy balance (TOP and WALL, skirts excluded), ascending.
    surfaces : balance.Surfaces
        Their materials' properties.
    materials : tuple of Material
        The materials present; ``material_index`` (n,) int16 indexes it.
    points : Points or None
    spinup_days : int
    repeated_days : int
        Spin-up days whose weather repeats the period's first day.
    """

    forcing: Forcing
    source_step: np.ndarray
    faces: np.ndarray
    surfaces: balance.Surfaces
    materials: tuple
    material_index: np.ndarray
    points: Points | None
    spinup_days: int
    repeated_days: int
    #: effect ``tmrt``: the people at ``output.height`` above every ground cell (None without it, or when
    #: ``output.variables`` asks for no grid variable of it: the points alone)
    persons: "Persons | None" = None
    #: effect ``utci``
    utci: bool = False
    #: effect ``tmrt`` (the points get their lateral sensors and Tmrt)
    tmrt: bool = False


@dataclass(frozen=True)
class Persons:
    """A standing person above every ground cell (:func:`uhi_sim.scene.points.ground_cells`).

    Attributes
    ----------
    cells : (m,) int64
        Linear cell index (row * cols + col) of each ground cell, ascending.
    xyz : (m, 3) float64
        [m] the person's point: the cell's centre, ``height`` above its ground.
    height : float
        [m] ``output.height``.
    """

    cells: np.ndarray
    xyz: np.ndarray
    height: float

    @classmethod
    def on_ground(cls, dsm: Dsm, height: float, dem: np.ndarray | None = None,
                  landcover: np.ndarray | None = None) -> "Persons":
        ground, z = ground_cells(dsm, dem, landcover)
        cells = np.flatnonzero(ground.ravel())
        r, c = np.divmod(cells, dsm.shape[1])
        xyz = np.column_stack([dsm.x[c], dsm.y[r], z.ravel()[cells] + height])
        return cls(cells.astype(np.int64), xyz, float(height))


def night_cloud(cloud: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(T,) float64 [1]: a cloud fraction series with its gaps (NaN: the sun too low to tell) filled by
    the ``weight``-weighted mean of the run of values before each gap (the last daylight's), 0 before
    the first (a series that starts at night starts clear, as SOLWEIG's)."""
    c = np.asarray(cloud, np.float64)
    out = c.copy()
    ok = np.isfinite(c)
    held, total, w_sum = 0.0, 0.0, 0.0
    for t in range(len(c)):  # over time steps (a few thousand), not faces
        if ok[t]:
            total += c[t] * weight[t]
            w_sum += weight[t]
        else:
            if w_sum > 0:
                held = total / w_sum
                total, w_sum = 0.0, 0.0
            out[t] = held
    return out


def balance_faces(terrain: TriangleMesh) -> np.ndarray:
    """(n,) int64: the DSM faces that carry an energy balance (TOP and WALL; skirts have none)."""
    return np.flatnonzero((terrain.kind == TOP) | (terrain.kind == WALL))


def face_codes(terrain: TriangleMesh, faces: np.ndarray, landcover: np.ndarray | None, default,
               dsm: Dsm | None = None) -> np.ndarray:
    """(n,) float64: each balance face's land-cover code.

    TOP faces: their cell's code (``default`` everywhere without a raster). WALL faces: the walls' code
    (:data:`~uhi_sim.thermal.materials.WALL_CODE`) where the cell behind the wall (half a cell into
    the solid, against its normal) is a building (code 2) or there is no raster; a step in the terrain
    (a bank, a retaining wall in a park) takes the code of the ground it belongs to.
    """
    kind = terrain.kind[faces]
    codes = np.full(len(faces), float(mat.WALL_CODE))
    top = kind == TOP
    if landcover is None:
        codes[top] = float(default)
        return codes
    codes[top] = landcover.ravel()[terrain.cell[faces[top]]]
    walls = faces[~top]
    if len(walls) and dsm is not None:
        behind = terrain.centroids[walls][:, :2] - 0.5 * dsm.cell_size * terrain.normals[walls][:, :2]
        rows, cols = dsm.shape
        c = np.clip(np.floor((behind[:, 0] - dsm.x0) / dsm.cell_size).astype(np.int64), 0, cols - 1)
        r = np.clip(np.floor((dsm.y0 - behind[:, 1]) / dsm.cell_size).astype(np.int64), 0, rows - 1)
        code = landcover[r, c]
        ground = np.isfinite(code) & (code != BUILDING)
        w = codes[~top]
        w[ground] = code[ground]
        codes[~top] = w
    return codes


def setup_heat(*, dsm: Dsm, terrain: TriangleMesh, site: SiteInfo, sun: SunPath, weather: met_io.MetRecords,
               step: pd.Timedelta, period_start: pd.Timestamp, spinup_days: int, table: dict,
               landcover: np.ndarray | None, landcover_source: str, default_material, sky_model: str,
               cloud: str, points: Points | None, notes: list[str], persons: Persons | None = None,
               utci: bool = False, tmrt: bool = False) -> HeatSetup:
    """The thermal effects' inputs (see :class:`HeatSetup`); appends what a user should know to ``notes``.

    Parameters
    ----------
    sun : SunPath
        The period's steps (their DNI and DHI already from the weather file).
    weather : MetRecords
        The weather file: air temperature, humidity, wind and sky longwave for every step.
    table : dict of int -> Material
        Land-cover code -> material (defaults, SOLWEIG's JSON, the YAML's overrides applied).
    default_material : int or str
        Code or material name of every top face without a land-cover raster.
    sky_model, cloud : str
        The sky longwave model where the file has none, and the cloud rule (``solweig`` or
        ``crawford_duchon``).
    persons : Persons, optional
        Effect ``tmrt``'s grid: a person above every ground cell.
    utci, tmrt : bool
        Effects ``utci`` and ``tmrt`` (at the persons and the points).
    """
    n_period = len(sun)
    starts = pd.DatetimeIndex(sun.times) - step / 2
    per_day = max(1, int(round(DAY / step)))
    k = spinup_days * per_day
    spin_starts = pd.DatetimeIndex([period_start - spinup_days * DAY + i * step for i in range(k)])
    all_starts = spin_starts.append(starts)
    # the period step with the same time of day on the period's first day
    tod = ((spin_starts - period_start) % DAY) // step if k else np.zeros(0, np.int64)
    source = np.concatenate([np.where(np.asarray(tod) < n_period, np.asarray(tod), -1),
                             np.arange(n_period)]).astype(np.int64)
    q = ("ta", "rh", "wind", "ldown", "pressure", "dhi")
    means = met_io.met_step_means(weather, all_starts, step, q)
    period = slice(k, k + n_period)
    missing = ~(np.isfinite(means["ta"][period]) & np.isfinite(means["rh"][period]))
    if missing.any():
        i = int(np.flatnonzero(missing)[0])
        raise InputFileError(f"{weather.path}: no air temperature or humidity for the step starting "
                             f"{starts[i].isoformat()} ({int(missing.sum())} of {n_period} steps); the thermal effects "
                             "need both at every step of the period")
    repeated = 0
    if k:
        gap = ~(np.isfinite(means["ta"][:k]) & np.isfinite(means["rh"][:k]))
        usable = source[:k] >= 0
        for name in q:  # a spin-up step the file does not reach takes the first day's value
            v = means[name]
            fill = gap & usable
            v[:k][fill] = v[k + source[:k][fill]]
        repeated = int(np.ceil(gap.sum() / per_day))
        if repeated:
            notes.append(f"thermal spin-up: the weather file does not reach back {spinup_days} day(s) before the "
                         f"period; {repeated} spin-up day(s) repeat the period's first day")
        if (~usable).any():
            notes.append(f"thermal spin-up: the period is shorter than a day; {int((~usable).sum())} spin-up steps "
                         "at other times of day have no direct sun (no render of them), only the file's diffuse")
    if not np.isfinite(means["wind"]).all():
        notes.append(f"{weather.path}: wind speed missing at {int((~np.isfinite(means['wind'])).sum())} steps; "
                     f"convection uses {balance.DEFAULT_WIND:g} m s-1 there (FAO-56's default)")
    geo = np.maximum(source, 0)
    have = source >= 0
    up = sun.up[geo] & have
    sunvec = sun.directions(site.grid_north_offset)[geo]
    dni = np.where(up, sun.dni[geo], 0.0)
    dhi = np.where(have, sun.dhi[geo], np.nan_to_num(means["dhi"]))
    ghi = dni * np.clip(sunvec[:, 2], 0.0, None) + dhi
    ta, rh = means["ta"], means["rh"]
    l_sky = means["ldown"]
    if not np.isfinite(l_sky).all():
        zenith = 90.0 - np.where(have, sun.elevation[geo], -90.0)
        if cloud == "solweig":
            clf = skylongwave.solweig_cloud_fraction(ghi, zenith, all_starts.day_of_year.to_numpy(), ta, rh,
                                                     means["pressure"], site.latitude)
        else:
            clf = skylongwave.cloud_fraction(ghi, clear_sky_ghi(site, all_starts + step / 2))  # NaN at night
        # by day, each step's own; through the night, the mean of the daylight before it (not the last
        # step's, which depends on where the step before sunset falls): docs/method.md
        elevation = 90.0 - zenith
        clf = night_cloud(np.where(elevation >= CLOUD_MIN_ELEVATION, clf, np.nan),
                          np.sin(np.radians(np.clip(elevation, 0.0, 90.0))))
        model = skylongwave.sky_longwave(ta, rh, sky_model, clf)
        gaps = ~np.isfinite(l_sky)
        l_sky = np.where(gaps, model, l_sky)
        notes.append(f"sky longwave: {sky_model} clear sky with {cloud} cloud fraction at {int(gaps.sum())} of "
                     f"{len(l_sky)} steps (the weather file has none there)")
    recorded = np.arange(k + n_period) >= k
    day = np.where(recorded, ((all_starts - period_start) // DAY).to_numpy(), -1).astype(np.int64)
    # the sun within each step, for the points only (S instants per step; the faces' renders use the middle)
    sub_sun = np.zeros((k + n_period, 0, 3))
    if points is not None:
        sub = SUB_STEPS
        utc = starts.tz_convert("UTC").tz_localize(None)
        inst = pd.DatetimeIndex(np.concatenate([(utc + (j + 0.5) * step / sub).to_numpy()[:, None]
                                                for j in range(sub)], axis=1).ravel()).tz_localize("UTC")
        az, el = solar_position(inst, site.latitude, site.longitude, site.altitude)
        sub_sun = sun_vectors(az + site.grid_north_offset, el).reshape(n_period, sub, 3)[geo]
        sub_sun[~have] = 0.0
    forcing = Forcing(start=all_starts.tz_convert("UTC").tz_localize(None).to_numpy(),
                      hours=np.full(k + n_period, step / pd.Timedelta(hours=1)), sun=sunvec, dni=dni, dhi=dhi, ghi=ghi,
                      l_sky=l_sky, ta=ta, wind=means["wind"], lit_row=np.full(k + n_period, -1, np.int64),
                      recorded=recorded, day=day, point_tau=np.ones(k + n_period), sub_sun=sub_sun, rh=rh)
    faces = balance_faces(terrain)
    if landcover is None:
        notes.append(f"thermal: no 'landcover' raster; every ground and roof face is material "
                     f"{default_material!r} and every wall {table[mat.WALL_CODE].name!r}")
        default = _code_of(default_material, table)
    else:
        default = None
    codes = face_codes(terrain, faces, landcover, default, dsm)
    cells = None
    if landcover is not None:
        top = terrain.kind[faces] == TOP
        rc = np.full((len(faces), 2), -1)
        rc[top] = np.column_stack(np.divmod(terrain.cell[faces[top]], dsm.shape[1]))
        cells = rc
    index, materials = mat.face_materials(codes, table, cells, source=landcover_source)
    surfaces = balance.surfaces(materials, index)
    return HeatSetup(forcing, source, faces, surfaces, materials, index, points, spinup_days, repeated, persons,
                     bool(utci), bool(tmrt or utci or persons is not None))


def _code_of(name_or_code, table: dict) -> int:
    """The land-cover code of ``thermal.default_material`` (a code or a material name)."""
    codes = mat.codes_named(table, name_or_code)
    if codes:
        return int(codes[0])
    known = ", ".join(f"{m.name} ({c})" for c, m in sorted(table.items()))
    raise InputFileError(f"thermal.default_material: unknown material {name_or_code!r}; choose among {known}")


def with_configuration(setup: HeatSetup, step_bin: np.ndarray, tau: np.ndarray) -> Forcing:
    """The forcing of one configuration's geometry.

    Parameters
    ----------
    step_bin : (n_period,) int64
        The sun bin (row of the lit fractions) of each period step, -1 where none was rendered.
    tau : (n_period,) float64
        [1] the configuration's canopy transmissivity per period step.
    """
    src = setup.source_step
    ok = src >= 0
    rows = np.where(ok, step_bin[np.maximum(src, 0)], -1)
    return replace(setup.forcing, lit_row=rows.astype(np.int64),
                   point_tau=np.where(ok, tau[np.maximum(src, 0)], 1.0))


def period_transmissivity(times, n: int, t) -> np.ndarray:
    """(n,) float64: a configuration's canopy transmissivity (``transmissivity`` settings ``t``) per step."""
    return transmissivity_series(times, n, t.leaf_on, t.leaf_off, t.first_leaf_day, t.last_leaf_day, t.evergreen)


# ----------------------------------------------------------------------------------------------
# per configuration (GL open)


@dataclass
class ConfigurationHeat:
    """One configuration's thermal results.

    Attributes
    ----------
    faces : dict of str -> (n_faces,) float64
        Per face of the geometry (DSM faces, then the trees'): the thermal variables; NaN on skirts;
        tree faces: surface temperature = air temperature, the rest NaN.
    daily : dict of str -> (days, n_faces) float32
    points : PointSeries or None
    exchange_s, march_s : float
        [s] building the view factors, and the march.
    operator_bytes : int
        [B] the view factors' memory.
    max_residual : float
        [W m-2] the largest balance residual of any face and step.
    cells : dict of str -> (rows, cols) or (4, rows, cols) float64
        Effect ``tmrt`` (and ``utci``): the person grid's variables on the DSM grid, NaN off the ground.
    cells_daily : dict of str -> (days, rows, cols) or (days, 4, rows, cols) float32
    utci_invalid : int
        Cell steps (and point steps) whose UTCI was NaN for inputs outside its validity.
    person_bytes : int
        [B] the person grid's operator and sun codes.
    person_s : float
        [s] of ``exchange_s``: the person grid's rays.
    """

    faces: dict
    daily: dict
    points: object
    exchange_s: float
    march_s: float
    operator_bytes: int
    max_residual: float
    cells: dict = field(default_factory=dict)
    cells_daily: dict = field(default_factory=dict)
    utci_invalid: int = 0
    person_bytes: int = 0
    person_s: float = 0.0


def canopy_columns(dsm: Dsm, trees, cdsm_height: np.ndarray | None, trunk_fraction: float,
                   trunk_materials) -> tuple[np.ndarray, np.ndarray] | None:
    """(bottom, top) (rows, cols) float64 [m] of a configuration's tree crowns, or None without trees.

    A CDSM gives its columns exactly (:func:`~uhi_sim.thermal.raytrace.canopy_columns_from_height`);
    tree meshes give theirs from their canopy faces (trunks left out), the CDSM's own canopy faces
    excluded (material ``canopy``)."""
    parts = []
    if cdsm_height is not None:
        parts.append(raytrace.canopy_columns_from_height(dsm, cdsm_height, trunk_fraction))
    if trees.n_faces:
        mesh = trees.mesh
        crown = canopy_faces(mesh, trunk_materials)
        if cdsm_height is not None:
            names = np.array([n.lower() for n in mesh.material_names] + [""])
            crown &= names[mesh.material] != CANOPY_MATERIAL
        if crown.any():
            parts.append(raytrace.canopy_columns_from_mesh(mesh, dsm, crown))
    if not parts:
        return None
    return raytrace.merge_canopy(*parts) if len(parts) > 1 else parts[0]


def _balance_exchange(op: exchange.ViewOperator, faces: np.ndarray, anisotropic: bool = True) -> Exchange:
    """The march's view factors: ``op``'s columns restricted to the balance faces (skirt columns are
    empty); ``anisotropic``: the sky's longwave by Martin & Berdahl (1984), else isotropic."""
    f = op.faces
    column = np.full(f.shape[1], -1, np.int64)
    column[faces] = np.arange(len(faces))
    index = column[f.indices]  # the view factors' data and row pointers shared, only the columns renumbered
    if (index < 0).any():
        raise ValueError("a view factor to a face without a balance (a skirt)")
    matrix = sp.csr_matrix((f.data, index.astype(np.int32), f.indptr), shape=(f.shape[0], len(faces)))
    return Exchange(op.sky, op.canopy, op.outside, matrix, op.sky_deficit if anisotropic else None, op.canopy_above)


@dataclass
class HeatGeometry:
    """What one geometry's thermal march reads besides the weather: its view factors and the points'.

    Attributes
    ----------
    exchange : Exchange
        The balance faces' view factors (the longwave sky anisotropic or not, as asked).
    sensors : PointSensors or None
        The points' sensors and their sun (the sun's sub-steps of :attr:`Forcing.sub_sun`).
    operator_bytes : int
        [B] the face view factors' memory.
    seconds : float
        [s] tracing the rays and building the view factors.
    """

    exchange: Exchange
    sensors: PointSensors | None
    operator_bytes: int
    seconds: float
    #: effect ``tmrt``: the person grid (None without it)
    persons: PersonGrid | None = None
    #: [s] of ``seconds``: the person grid's rays (its sphere and its sun)
    person_s: float = 0.0


def heat_geometry(gl, setup: HeatSetup, dsm: Dsm, terrain: TriangleMesh, forcing: Forcing, columns,
                  n_directions: int, anisotropic_sky: bool = True,
                  bin_directions: np.ndarray | None = None) -> HeatGeometry:
    """The view factors of the balance faces and of the points, for one geometry (rays traced in ``gl``'s
    context; ``columns`` the crowns, :func:`canopy_columns`; ``n_directions``: ``sky.directions``).

    ``bin_directions`` (n_bins, 3): the sun bins' directions (rows of :attr:`Forcing.lit_row`), where the
    person grid's sun is traced (effect ``tmrt``)."""
    t0 = time.perf_counter()
    hf = raytrace.HeightField.from_dsm(dsm, columns)
    faces = setup.faces
    tracer = gl.ray_tracer(hf)
    op = exchange.build_face_operator(tracer, terrain, hf, n_directions, faces)
    ex = _balance_exchange(op, faces, anisotropic_sky)
    sensors = None
    if setup.points is not None:
        pts = setup.points
        up, down = exchange.build_sensor_operators(tracer, terrain, hf, pts.xyz, n_directions)
        T, sub = forcing.sub_sun.shape[:2]
        vis = exchange.sun_visibility(tracer, pts.xyz, forcing.sub_sun.reshape(-1, 3))
        crown = vis.through_canopy.reshape(T, sub, -1)

        def beam(share):  # (T, S, 1) -> the step means in the open and through a crown
            seen = vis.open.reshape(T, sub, -1) * share
            return np.where(crown, 0.0, seen).mean(axis=1), np.where(crown, seen, 0.0).mean(axis=1)

        sun_open, sun_canopy = beam(np.clip(forcing.sub_sun[:, :, 2], 0.0, None)[:, :, None])
        ground = []
        for r, c in zip(pts.row, pts.col):
            cell = int(r) * dsm.shape[1] + int(c)
            ground.append(np.flatnonzero((terrain.kind[faces] == TOP) & (terrain.cell[faces] == cell)))
        lateral, cyl = None, (None, None)
        if setup.tmrt:
            lateral = tuple(_balance_exchange(exchange.build_point_operator(tracer, terrain, hf, pts.xyz, n_directions,
                                                                            n), faces, anisotropic_sky)
                            for n in person.NORMALS[2:])
            ss = forcing.sub_sun
            up_sun = ss[:, :, 2] > 0
            cyl = beam((np.hypot(ss[:, :, 0], ss[:, :, 1]) * up_sun)[:, :, None])
            side = [beam((np.clip(ss @ n, 0.0, None) * up_sun)[:, :, None]) for n in person.NORMALS[2:]]
            side = (np.stack([a for a, _ in side]), np.stack([b for _, b in side]))
        else:
            side = (None, None)
        sensors = PointSensors(_balance_exchange(up, faces, anisotropic_sky),
                               _balance_exchange(down, faces, anisotropic_sky), sun_open, sun_canopy, ground,
                               lateral, cyl[0], cyl[1], setup.utci, side[0], side[1])
    grid, t_person = None, 0.0
    if setup.persons is not None:
        t1 = time.perf_counter()
        grid = person_grid(tracer, terrain, hf, setup, n_directions, anisotropic_sky, bin_directions)
        t_person = time.perf_counter() - t1
    tracer.release()
    return HeatGeometry(ex, sensors, op.nbytes, time.perf_counter() - t0, grid, t_person)


#: person-sun rays per trace call (bins x persons), to bound the hits' memory
_SUN_RAYS = 1 << 22


def person_grid(tracer, terrain: TriangleMesh, hf, setup: HeatSetup, n_directions: int, anisotropic_sky: bool,
                bin_directions: np.ndarray | None) -> PersonGrid:
    """The person grid of one geometry: each person's sphere traced once into the six hemispheres'
    weighted operator (:func:`uhi_sim.thermal.exchange.build_combined_operator`, its face weights
    stored float32), and the sun seen from each person in each sun bin."""
    xyz = setup.persons.xyz
    op = exchange.build_combined_operator(tracer, terrain, hf, xyz, n_directions, person.NORMALS, person.WEIGHTS)
    ex = _balance_exchange(op, setup.faces, anisotropic_sky)
    f = ex.faces
    ex = replace(ex, faces=sp.csr_matrix((f.data.astype(np.float32), f.indices, f.indptr), shape=f.shape))
    dirs = np.zeros((0, 3)) if bin_directions is None else np.asarray(bin_directions, np.float64).reshape(-1, 3)
    sun = np.zeros((len(dirs), len(xyz)), np.uint8)
    per = max(1, _SUN_RAYS // max(len(dirs), 1))
    for a in range(0, len(xyz) if len(dirs) else 0, per):  # no sun bin (polar night): nothing to trace
        vis = exchange.sun_visibility(tracer, xyz[a:a + per], dirs)
        sun[:, a:a + per] = np.where(vis.through_canopy, SUN_CANOPY, np.where(vis.open > 0, SUN_OPEN, 0))
    return PersonGrid(ex, sun, setup.utci)


def march_geometry(setup: HeatSetup, geometry: HeatGeometry, forcing: Forcing, terrain: TriangleMesh, result,
                   daily: bool = False, surfaces: balance.Surfaces | None = None):
    """:func:`~uhi_sim.thermal.march.march` over one geometry's renders (``result``: its
    :class:`~uhi_sim.passes.GeometryResult`); ``surfaces``: other materials than the setup's."""
    faces = setup.faces
    svf = result.svf[faces] if result.svf is not None else np.ones(len(faces))
    lit = result.lit if result.lit is not None else np.zeros((1, terrain.n_faces), np.uint8)
    return march(forcing, surfaces or setup.surfaces, terrain.normals[faces], svf, lit, faces, geometry.exchange,
                 daily=daily, points=geometry.sensors, persons=geometry.persons)


def configuration_heat(gl, setup: HeatSetup, dsm: Dsm, terrain: TriangleMesh, trees, result, step_bin: np.ndarray,
                       tau: np.ndarray, columns, n_directions: int, daily: bool = False,
                       anisotropic_sky: bool = True, bin_directions: np.ndarray | None = None) -> ConfigurationHeat:
    """The thermal march of one configuration: :func:`heat_geometry`, then :func:`march_geometry`.

    Parameters
    ----------
    gl : SunViewEngine
        Open; its context traces the rays.
    setup : HeatSetup
    trees : TreeSet
        The configuration's trees (their faces follow the DSM's in the results).
    result : GeometryResult
        The geometry's renders: ``lit`` (n_bins, n_dsm) uint8 and ``svf`` (n_faces,) [1].
    step_bin : (n_period,) int64
        Each period step's row in ``result.lit`` (-1: not rendered).
    tau : (n_period,) float64
        [1] canopy transmissivity per period step.
    columns : (bottom, top) or None
        The crowns (:func:`canopy_columns`).
    n_directions : int
        ``sky.directions``: the hemisphere quadrature of the view factors.
    anisotropic_sky : bool
        ``longwave.sky_distribution: anisotropic`` (Martin & Berdahl 1984), else isotropic.
    bin_directions : (n_bins, 3) float64, optional
        The sun bins' directions (the rows of ``result.lit``): where the person grid's sun is traced.
    """
    forcing = with_configuration(setup, step_bin, tau)
    geo = heat_geometry(gl, setup, dsm, terrain, forcing, columns, n_directions, anisotropic_sky, bin_directions)
    t1 = time.perf_counter()
    out = march_geometry(setup, geo, forcing, terrain, result, daily)
    t2 = time.perf_counter()
    faces = setup.faces
    n_all = terrain.n_faces + trees.n_faces
    per_face = {}
    for name, values in out.variables.items():
        a = np.full(n_all, np.nan)
        a[faces] = values
        per_face[name] = a
    rec = forcing.recorded
    if trees.n_faces:  # tree faces exchange at the air temperature
        ta = forcing.ta[rec]
        h = forcing.hours[rec]
        per_face["surface_temperature_mean"][terrain.n_faces:] = float(np.sum(ta * h) / np.sum(h))
        per_face["surface_temperature_max"][terrain.n_faces:] = float(np.max(ta))
    days = {}
    for name, values in out.daily.items():
        a = np.full((values.shape[0], n_all), np.nan, np.float32)
        a[:, faces] = values
        days[name] = a
    cells, cells_daily = {}, {}
    if setup.persons is not None:
        cells = {k: person_cells(setup.persons.cells, v, dsm.shape) for k, v in out.person.items()}
        cells_daily = {k: person_cells(setup.persons.cells, v, dsm.shape).astype(np.float32)
                       for k, v in out.person_daily.items()}
    return ConfigurationHeat(per_face, days, out.points, geo.seconds, t2 - t1, geo.operator_bytes, out.max_residual,
                             cells, cells_daily, out.utci_invalid + out.utci_invalid_points,
                             geo.persons.nbytes if geo.persons is not None else 0, geo.person_s)


def person_cells(cells: np.ndarray, values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(..., rows, cols) float64: the person grid's ``values`` (..., m) on the DSM grid, NaN off the ground."""
    v = np.asarray(values, np.float64)
    out = np.full(v.shape[:-1] + (shape[0] * shape[1],), np.nan)
    out[..., cells] = v
    return out.reshape(v.shape[:-1] + tuple(shape))
