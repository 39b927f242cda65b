"""The thermal effects end to end in hard cases (real renders, real rays, the march, the NetCDF): the step
length, polar night, a 3 deg sun, a 100 m deep canyon, a snow-white albedo, a night-only period, a
canyon's longwave against its closed form, and no thermal work for a run that does not ask for it."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scenes import X0, Y0, config, write_epw, write_raster
from test_heat import SITE, column_alone, thermal_config

from uhi_sim import demo
from uhi_sim.config import parse_config
from uhi_sim.plan import make_plan
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.scene.mesh import TOP, WALL
from uhi_sim.thermal.balance import KELVIN, SIGMA
from uhi_sim.validation.sky_closed_forms import canyon_floor

#: [W m-2] the largest balance residual of any face and step the issue allows
RESIDUAL = 1e-6
DAY = {"start": "2026-06-15T00:00:00Z", "end": "2026-06-16T00:00:00Z", "step": "1h"}
#: 22-02 h UTC at the site: the sun down throughout
NIGHT = {"start": "2026-06-15T22:00:00Z", "end": "2026-06-16T02:00:00Z", "step": "1h"}


@pytest.fixture(scope="module")
def weather(tmp_path_factory):
    """The demo's synthetic design month (clear sky, 18-28 degC) as an EPW at the site."""
    path = tmp_path_factory.mktemp("w") / "design.epw"
    return write_epw(path, demo.design_weather(), lat=SITE["latitude"], lon=SITE["longitude"])


def winter_weather(path, lat: float, sun_hours: range = range(0), dni: float = 0.0, dhi: float = 0.0):
    """December 1-31 at (lat, 0 E): DNI/DHI [W m-2] in the records ending at ``sun_hours`` (UTC), none
    otherwise; air -12 to -8 degC (warmest at 15 h), RH 80 %, wind 3 m s-1."""
    recs = []
    for d in range(1, 32):
        for h in range(1, 25):
            ta = -10.0 + 2.0 * np.sin(2 * np.pi * (h - 9) / 24)
            up = h in sun_hours
            recs.append((2001, 12, d, h, dni if up else 0.0, dhi if up else 0.0, dhi if up else 0.0, ta, 80.0, 3.0))
    return write_epw(path, recs, lat=lat, lon=0.0)


def run_case(tmp, heights, weather, landcover=None, **extra):
    """(scene, run summary, dataset loaded) of one configuration 'bare' on the DSM ``heights`` (1 m cells)."""
    tmp.mkdir(parents=True, exist_ok=True)
    dsm = write_raster(tmp / "dsm.tif", heights)
    if landcover is not None:
        extra["landcover"] = str(write_raster(tmp / "lc.tif", landcover, dtype="uint8", nodata=None))
    cfg = thermal_config(tmp, dsm, weather, **extra)
    scene = prepare(cfg)
    summary = run(cfg, scene=scene, echo=lambda *_: None, warn=lambda *_: None, progress=False)
    with xr.open_dataset(tmp / "out" / "bare.nc") as ds:
        return scene, summary, ds.load()


def assert_finite_and_closed(scene, summary, ds):
    """Every balance face's and cell's outputs finite; the balance closes to :data:`RESIDUAL`."""
    faces = scene.heat.faces
    for v in ("surface_temperature_mean", "surface_temperature_max", "reflected_irradiation", "longwave_in_mean",
              "longwave_out_mean"):
        assert np.isfinite(ds[f"face_{v}"].values[faces]).all(), v
        assert np.isfinite(ds[v].values).all(), v
    assert summary.heat["bare"]["max_residual"] < RESIDUAL


def air_mean(scene) -> float:
    """[degC] the period's mean air temperature (every step the same length)."""
    f = scene.heat.forcing
    return float(f.ta[f.recorded].mean())


def canyon(rows: int, cols: int, height: float, width: int) -> np.ndarray:
    """An east-west street ``width`` cells wide in the middle rows between two blocks ``height`` [m] high."""
    h = np.full((rows, cols), height)
    top = (rows - width) // 2
    h[top:top + width] = 0.0
    return h


def with_sky_longwave(path, emissivity: float = 0.8):
    """``path`` (an EPW) with its horizontal infrared (field 12) set to ``emissivity sigma Ta^4`` (a test
    forcing): the sky's longwave comes from the file, no model."""
    lines = path.read_text().splitlines()
    out = []
    for line in lines:
        f = line.split(",")
        if len(f) > 20 and f[0].isdigit():
            f[12] = f"{emissivity * SIGMA * (float(f[6]) + KELVIN) ** 4:.1f}"
        out.append(",".join(f))
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.slow
def test_10_min_1_h_and_2_h_steps_give_daily_means_within_half_a_kelvin(tmp_path, weather):
    """Wherever the step does not change a face's sun (its direct irradiation within 2 %), within 0.5 K.

    The faces of the floor near a shadow's edge are lit, or not, for a whole step (the sun of its middle):
    their direct sum differs by up to 30 % (1 h) and 50 % (2 h) from the 10 min one, and their daily mean
    temperature by up to 1.2 K and 2.7 K (measured); that is the direct effect's step error
    (docs/accuracy.md), not the march's. The sky's longwave is the file's: the modelled one depends on the
    step (:func:`test_the_modelled_sky_longwave_does_not_depend_on_the_step`)."""
    w = with_sky_longwave(write_epw(tmp_path / "ir.epw", demo.design_weather(), lat=SITE["latitude"],
                                    lon=SITE["longitude"]))
    h = canyon(20, 16, 12.0, 6)
    means, direct, kind = {}, {}, None
    for step in ("10min", "1h", "2h"):
        scene, summary, ds = run_case(tmp_path / step, h, w, period={**DAY, "step": step},
                                      thermal={"spinup_days": 1})
        assert not any("sky longwave:" in n for n in scene.warnings)  # the file's own
        assert_finite_and_closed(scene, summary, ds)
        means[step] = ds.face_surface_temperature_mean.values[scene.heat.faces]
        direct[step] = ds.face_direct_irradiation.values[scene.heat.faces]
        kind = scene.terrain.kind[scene.heat.faces]
    for a, b in (("10min", "1h"), ("1h", "2h"), ("10min", "2h")):
        d = np.abs(means[a] - means[b])
        same_sun = np.abs(direct[a] - direct[b]) < 0.02 * np.maximum(direct[a], 1000.0)
        assert same_sun.sum() > 0.6 * len(d)
        assert d[same_sun].max() < 0.5, (a, b)
        assert d[kind == WALL].max() < 0.5, (a, b)
        assert np.median(d) < 0.1, (a, b)
        assert abs(means[a].mean() - means[b].mean()) < 0.1, (a, b)


def test_the_modelled_sky_longwave_does_not_depend_on_the_step(tmp_path, weather):
    dsm = write_raster(tmp_path / "flat.tif", np.full((4, 4), 1.0))
    night = {}
    for step in ("10min", "1h"):
        f = prepare(thermal_config(tmp_path, dsm, weather, period={**DAY, "step": step},
                                   thermal={"spinup_days": 0})).heat.forcing
        night[step] = f.l_sky.reshape(24, -1).mean(axis=1)[21:24]  # 21-24 h UTC, the sun down throughout
    # the night takes the mean cloud of the daylight before it (heat.night_cloud); when it held the last
    # daylit step's, 10 min gave 353 / 349 / 346 W m-2 against 376 / 372 / 369 at 1 h
    np.testing.assert_allclose(night["10min"], night["1h"], atol=2.0)


def test_polar_night_stays_finite_and_cools_below_the_air(tmp_path):
    w = winter_weather(tmp_path / "dec.epw", 78.0)
    h = np.zeros((12, 12))
    h[4:8, 4:8] = 6.0
    scene, summary, ds = run_case(tmp_path, h, w, site={"latitude": 78.0, "longitude": 0.0, "altitude": 0.0},
                                  period={"start": "2026-12-15T00:00:00Z", "end": "2026-12-16T00:00:00Z",
                                          "step": "1h"})
    assert not scene.sun.up.any()
    assert_finite_and_closed(scene, summary, ds)
    assert float(ds.face_reflected_irradiation.values[scene.heat.faces].max()) == 0.0
    ta = air_mean(scene)
    ground = ds.surface_temperature_mean.values[0:2, :]  # open ground north of the block
    assert (ground < ta).all() and (ground > ta - 15.0).all()


def test_a_3_deg_sun_warms_the_wall_facing_it_more_than_the_ground(tmp_path):
    # 63.5 N at the December solstice: the sun culminates at 90 - 63.5 - 23.4 = 3.1 deg
    w = winter_weather(tmp_path / "dec.epw", 63.5, range(10, 16), dni=300.0, dhi=20.0)
    h = np.zeros((16, 16))
    h[6:10, 6:10] = 8.0
    scene, summary, ds = run_case(tmp_path, h, w, site={"latitude": 63.5, "longitude": 0.0, "altitude": 0.0},
                                  period={"start": "2026-12-21T00:00:00Z", "end": "2026-12-22T00:00:00Z",
                                          "step": "1h"})
    el = scene.sun.elevation[scene.sun.up]
    assert len(el) >= 3 and 2.5 < el.max() < 3.6
    assert_finite_and_closed(scene, summary, ds)
    t = scene.terrain
    wall = t.kind == WALL
    south = np.flatnonzero(wall & (t.normals[:, 1] < -0.99))
    north = np.flatnonzero(wall & (t.normals[:, 1] > 0.99))
    tmax = ds.face_surface_temperature_max.values
    # the beam meets the south wall almost at normal incidence, the ground at 3 deg, the north wall not at all
    assert tmax[south].min() > tmax[north].max() + 1.0
    assert tmax[south].min() > float(ds.surface_temperature_max.values[12:, 2:14].max())


def test_a_100_m_deep_canyon_floor_is_cooler_by_day_and_swings_less_than_an_open_plane(tmp_path, weather):
    h = canyon(30, 40, 100.0, 10)  # rows 10-19: the floor, 10 m wide between 100 m blocks
    pts = [{"name": "floor", "x": X0 + 20.5, "y": Y0 - 15.5}]
    scene, summary, ds = run_case(tmp_path, h, weather, output={"points": pts}, period=DAY)
    assert_finite_and_closed(scene, summary, ds)
    floor = ds.point_surface_temperature.values[:, 0]
    t = scene.terrain
    face = int(np.flatnonzero((t.kind == TOP) & (t.cell == 15 * 40 + 20))[0])
    open_plane = column_alone(scene, face)  # the same face with the whole sky and nothing around it
    assert floor.max() < open_plane.max() - 5.0
    # the walls damp the day's swing: less sun by day, less sky to lose heat to by night (its nights need
    # not be warmer: its whole column is cooler, having had less sun)
    assert floor.max() - floor.min() < open_plane.max() - open_plane.min() - 5.0
    assert np.isfinite(ds.face_surface_temperature_max.values[scene.heat.faces]).all()


def test_albedo_0_9_gives_a_cooler_surface_than_0_18_under_the_same_sun(tmp_path, weather):
    h = np.full((10, 10), 5.0)
    _, _, dark = run_case(tmp_path / "dark", h, weather, period=DAY)
    scene, summary, white = run_case(tmp_path / "white", h, weather, period=DAY,
                                     thermal={"materials": {1: {"albedo": 0.9}}})
    assert_finite_and_closed(scene, summary, white)
    assert {m.albedo for m in scene.heat.materials if m.name == "Dark_asphalt"} == {0.9}
    assert (white.surface_temperature_mean.values < dark.surface_temperature_mean.values - 2.0).all()
    assert (white.surface_temperature_max.values < dark.surface_temperature_max.values - 5.0).all()
    # snow-white asphalt in the sun: near the air, never far above it
    assert float(white.surface_temperature_max.max()) < float(scene.heat.forcing.ta.max()) + 10.0


def test_a_night_only_period_stays_finite(tmp_path, weather):
    h = np.full((10, 10), 5.0)
    scene, summary, ds = run_case(tmp_path, h, weather, thermal={"spinup_days": 1}, period=NIGHT)
    assert not scene.sun.up.any()
    assert any("spin-up steps at other times of day have no direct sun" in n for n in scene.warnings)
    assert_finite_and_closed(scene, summary, ds)
    assert float(ds.reflected_irradiation.max()) == 0.0


@pytest.mark.xfail(strict=True, reason="a period shorter than a day spins up without any sun (the spin-up's sun "
                   "is the period's own at the same time of day): a night-only period starts 7 K colder than the "
                   "same night after a sunny day (reported, heat.setup_heat)")
def test_a_night_only_period_continues_the_day_before_it(tmp_path, weather):
    h = np.full((10, 10), 5.0)
    pts = {"points": [{"name": "p", "x": X0 + 5.5, "y": Y0 - 5.5}]}
    _, _, night = run_case(tmp_path / "night", h, weather, thermal={"spinup_days": 1}, period=NIGHT, output=pts)
    # the same night as the end of a run that starts 22 h earlier (its spin-up has every hour's sun)
    _, _, full = run_case(tmp_path / "full", h, weather, thermal={"spinup_days": 1}, output=pts,
                          period={**NIGHT, "start": "2026-06-15T00:00:00Z"})
    # measured: 17.2 16.7 16.3 15.9 degC against 24.2 23.1 22.1 21.3 (the air 20.4 .. 18.8)
    np.testing.assert_allclose(night.point_surface_temperature.values[:, 0],
                               full.point_surface_temperature.values[-4:, 0], atol=0.5)


def test_a_canyon_floor_at_night_gets_its_closed_form_longwave(tmp_path, weather):
    # every surface water at the air temperature, black (emissivity 1), under an isotropic sky: a floor
    # point x from a wall receives SVF(x) L_sky + (1 - SVF(x)) sigma Ta^4 (SVF: the infinite canyon's)
    H, W = 10.0, 10
    h = canyon(30, 80, H, W)  # an 80 m long street; its middle 20 m are nearly infinite
    lc = np.full(h.shape, 7)
    scene, summary, ds = run_case(tmp_path, h, weather, landcover=lc, longwave={"sky_distribution": "isotropic"},
                                  thermal={"spinup_days": 0, "materials": {7: {"emissivity": 1.0}}},
                                  sky={"directions": 145}, period=NIGHT)
    assert summary.heat["bare"]["max_residual"] < RESIDUAL
    f = scene.heat.forcing
    l_sky = float(f.l_sky[f.recorded].mean())
    black = float(np.mean(SIGMA * (f.ta[f.recorded] + KELVIN) ** 4))
    t = scene.terrain
    mid = (t.centroids[:, 0] > X0 + 30) & (t.centroids[:, 0] < X0 + 50)
    floor = np.flatnonzero((t.kind == TOP) & mid & (t.centroids[:, 2] < 0.5))
    x = (Y0 - 10.0) - t.centroids[floor, 1]  # from the north wall
    svf = canyon_floor(x, H, W)
    expected = svf * l_sky + (1 - svf) * black
    got = ds.face_longwave_in_mean.values[floor]
    # the sky view's quadrature error at 145 directions times the contrast: measured <= 0.025 per face (the
    # faces' centroids, ray origins ORIGIN_OFFSET off the floor), +0.005 for the floor's mean
    contrast = black - l_sky
    assert contrast > 50.0
    assert np.abs(got - expected).max() < 0.03 * contrast
    assert abs(got.mean() - expected.mean()) < 0.01 * contrast
    roof = np.flatnonzero((t.kind == TOP) & mid & (t.centroids[:, 2] > H - 0.5) & (np.abs(t.centroids[:, 1] - (Y0 - 4.5))
                                                                                     < 1.0))
    np.testing.assert_allclose(ds.face_longwave_in_mean.values[roof], l_sky, rtol=1e-6)


def plan_counts(cfg):
    """(scene, plan) of ``cfg``."""
    scene = prepare(cfg)
    return scene, make_plan(scene)


def test_only_the_effects_asked_for_are_computed(tmp_path, weather):
    h = canyon(12, 12, 6.0, 4)
    dsm = write_raster(tmp_path / "dsm.tif", h)
    base = config(tmp_path, dsm, [{"name": "bare"}], site=SITE, period=DAY,
                  irradiance={"model": "weather", "file": str(weather)}, effects=["direct"])
    pts = [{"name": "p", "x": X0 + 6.5, "y": Y0 - 6.5}]
    with_points = {**base, "output": {**base["output"], "points": pts}}
    s0, p0 = plan_counts(parse_config(base))
    s1, p1 = plan_counts(parse_config(with_points))
    assert s0.heat is None and s1.heat is None
    assert any("no point is written" in w for w in s1.warnings)
    assert p0.n_renders == p1.n_renders and p0.n_sun_renders == p1.n_sun_renders
    summary = run(parse_config(with_points), scene=s1, echo=lambda *_: None, warn=lambda *_: None, progress=False)
    assert summary.heat == {} and "view factors" not in summary.phases and "march" not in summary.phases
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        assert not [v for v in ds.data_vars if "temperature" in v or "longwave" in v or v.startswith("point_")]
        assert "time" not in ds.dims
    # the thermal effects' points are traced, not rendered: the same renders with and without them
    thermal = thermal_config(tmp_path, dsm, weather, period=DAY)
    t0, q0 = plan_counts(thermal)
    t1, q1 = plan_counts(thermal_config(tmp_path, dsm, weather, period=DAY, output={"points": pts}))
    assert t0.heat.points is None and len(t1.heat.points.xyz) == 1
    assert q0.n_renders == q1.n_renders and q0.n_sun_renders == q1.n_sun_renders
    assert q0.n_sky_renders > 0 == p0.n_sky_renders  # the thermal effects need the sky; direct alone does not


def test_reflected_alone_writes_only_what_it_asks_for(tmp_path, weather):
    h = canyon(12, 12, 6.0, 4)
    scene, summary, ds = run_case(tmp_path, h, weather, period=DAY, effects=["reflected"])
    assert "reflected_irradiation" in ds and "surface_temperature_mean" not in ds
    assert np.isfinite(ds.reflected_irradiation.values).all() and float(ds.reflected_irradiation.max()) > 0
    assert summary.heat["bare"]["max_residual"] < RESIDUAL
