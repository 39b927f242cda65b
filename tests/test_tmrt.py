"""A standing person's mean radiant temperature and UTCI (effects tmrt, utci): closed forms, an enclosure,
pythermalcomfort's published cases, properties and hard cases, through real rays and real runs."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scenes import box_faces, config, write_epw, write_obj, write_raster

from uhi_sim import demo, memory
from uhi_sim.config import parse_config
from uhi_sim.effects import heat_stress, resolve
from uhi_sim.maps import plot_heat
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import dsm_to_mesh
from uhi_sim.thermal import person
from uhi_sim.thermal import raytrace as rt
from uhi_sim.thermal.exchange import (
    build_combined_operator,
    build_point_operator,
    irradiance,
)

SIGMA = 5.670374419e-8  # [W m-2 K-4] Stefan-Boltzmann (CODATA 2018)
SITE = {"latitude": 51.5, "longitude": -0.13, "altitude": 20.0}
DAY = {"start": "2026-06-15T00:00:00Z", "end": "2026-06-16T00:00:00Z", "step": "1h"}
X0, Y0 = 1000.0, 2000.0  # the scenes' north-west corner (tests/scenes.py)


@pytest.fixture
def utci_package():
    """Effect utci's optional dependency (extra ``heat``): the test skips without it."""
    return pytest.importorskip("pythermalcomfort")


@pytest.fixture(scope="module")
def weather(tmp_path_factory):
    """The demo's synthetic design month (clear sky, 18-28 degC) as an EPW at the site."""
    path = tmp_path_factory.mktemp("w") / "design.epw"
    return write_epw(path, demo.design_weather(), lat=SITE["latitude"], lon=SITE["longitude"])


def person_config(tmp, dsm, weather, configurations=None, effects=("tmrt",), **extra):
    data = config(tmp, dsm, configurations or [{"name": "bare"}], site=SITE, period=DAY,
                  irradiance={"model": "weather", "file": str(weather)}, effects=list(effects),
                  thermal={"spinup_days": 1}, sky={"directions": 32})
    for k, v in extra.items():
        data[k] = {**data[k], **v} if isinstance(v, dict) and isinstance(data.get(k), dict) else v
    return parse_config(data)


def quiet(cfg, scene=None):
    return run(cfg, scene=scene, echo=lambda *_: None, warn=lambda *_: None)


# ----------------------------------------------------------------------------------------------
# the formula and the operator


def test_effects_resolve_tmrt_needs_the_march_and_utci_needs_tmrt():
    fx = resolve(["utci"])
    assert {"tmrt", "surface_temperature", "longwave", "reflected"} <= fx.effects
    assert {"tmrt_mean", "tmrt_max", "utci_mean", "utci_max", "heat_stress_hours"} <= set(fx.variables)
    assert "utci" not in resolve(["tmrt"]).effects
    assert resolve([], ["tmrt_max"]).effects >= {"tmrt", "surface_temperature"}


def test_weights_sum_to_one_and_a_uniform_black_enclosure_gives_its_temperature():
    """2 F_up + 4 F_side = 1: a person amid black surfaces at T (no shortwave) has Tmrt = T."""
    assert 2 * person.F_UP + 4 * person.F_SIDE == pytest.approx(1.0)
    for t in (-40.0, 0.0, 25.0, 60.0):
        e = SIGMA * (t + 273.15) ** 4
        s = person.absorbed(0.0, 0.0, np.zeros(4), e, e, np.full(4, e))
        assert person.mean_radiant_temperature(s) == pytest.approx(t, abs=1e-9)


def _with_crown(h: np.ndarray, where: tuple, bottom: float, top: float):
    """(mesh, height field) of heights ``h`` with a crown column [bottom, top] m over the cells ``where``."""
    dsm = Dsm.from_array(h, x0=X0, y0=Y0)
    crown = np.zeros(h.shape, bool)
    crown[where] = True
    return dsm_to_mesh(dsm), rt.HeightField.from_dsm(dsm, (np.where(crown, bottom, np.nan),
                                                            np.where(crown, top, np.nan)))


def test_the_combined_operator_is_the_weighted_sum_of_the_six_sensors(ctx):
    """One trace of the whole sphere gives F_up (up + down) + F_side (n + e + s + w), term by term."""
    h = np.zeros((20, 20))
    h[8:12, 2:6] = 12.0
    h[3:6, 12:18] = 6.0
    mesh, hf = _with_crown(h, (slice(13, 16), slice(10, 14)), 3.0, 7.0)
    pts = np.array([[X0 + 7.5, Y0 - 10.5, 1.1], [X0 + 11.5, Y0 - 14.5, 1.1], [X0 + 15.2, Y0 - 7.4, 1.1]])
    with rt.RayTracer(ctx, hf) as tracer:
        comb = build_combined_operator(tracer, mesh, hf, pts, 32, person.NORMALS, person.WEIGHTS)
        six = [build_point_operator(tracer, mesh, hf, pts, 32, n) for n in person.NORMALS]
    for name in ("sky", "canopy", "outside", "sky_deficit", "canopy_above"):
        want = sum(w * getattr(op, name) for w, op in zip(person.WEIGHTS, six))
        np.testing.assert_allclose(getattr(comb, name), want, atol=1e-12, err_msg=name)
    want = sum(w * op.faces for w, op in zip(person.WEIGHTS, six))
    assert abs(comb.faces - want).max() < 1e-12
    np.testing.assert_allclose(comb.row_sums(), 1.0, atol=1e-12)


def test_a_person_in_a_closed_box_has_the_box_temperature(ctx):
    """A pit 3 x 3 cells wide and 6 m deep, roofed over by a crown: every ray ends on a wall, the floor or
    the roof; all at T with emissivity 1 give Tmrt = T."""
    h = np.full((15, 15), 6.0)
    h[6:9, 6:9] = 0.0
    mesh, hf = _with_crown(h, (slice(5, 10), slice(5, 10)), 5.0, 6.5)
    p = np.array([[X0 + 7.5, Y0 - 7.5, 1.1], [X0 + 6.2, Y0 - 8.7, 1.6]])
    with rt.RayTracer(ctx, hf) as tracer:
        op = build_combined_operator(tracer, mesh, hf, p, 145, person.NORMALS, person.WEIGHTS)
    np.testing.assert_array_equal(op.sky, 0.0)
    np.testing.assert_array_equal(op.outside, 0.0)
    assert (op.canopy > 0.02).all() and (np.asarray(op.faces.sum(axis=1)).ravel() > 0.5).all()
    for t in (5.0, 31.0):
        e = SIGMA * (t + 273.15) ** 4
        lw = irradiance(op, np.full(mesh.n_faces, e), sky=0.0, canopy=e, outside=0.0)
        np.testing.assert_allclose(person.mean_radiant_temperature(person.ABS_L * lw), t, atol=1e-9)


# ----------------------------------------------------------------------------------------------
# UTCI


def test_utci_matches_pythermalcomfort_published_cases(utci_package):
    """pythermalcomfort 4.8's documented examples of ``utci`` (its docstring): 25 degC, Tmrt 25 degC,
    1 m s-1, 50 %: 24.6 degC; 40 degC air: 40.4 degC (one decimal, as published)."""
    u, bad = person.utci(np.array([25.0, 40.0]), np.array([25.0, 25.0]), 1.0, 50.0)
    np.testing.assert_allclose(np.round(u, 1), [24.6, 40.4])
    assert not bad.any()


def test_utci_outside_its_range_is_nan_and_counted_calm_is_raised_to_half_a_metre(utci_package):
    ta = np.array([20.0, 55.0, 20.0, 30.0, np.nan])
    tmrt = np.array([30.0, 55.0, 95.0, 40.0, 30.0])
    u, bad = person.utci(ta, tmrt, np.array([0.1, 1.0, 1.0, 25.0, 1.0]), 50.0)
    assert np.isfinite(u[0]) and np.isnan(u[1:]).all()
    assert bad.tolist() == [False, True, True, True, False]  # a NaN input is not "outside the range"
    calm, _ = person.utci(20.0, np.array([30.0]), 0.5, 50.0)
    assert u[0] == pytest.approx(calm[0], abs=1e-12)
    levels = person.heat_stress_levels(np.array([25.0, 27.0, 33.0, 39.0, 47.0, np.nan]))
    assert levels.sum(axis=0).tolist() == [0, 1, 2, 3, 4, 0]


# ----------------------------------------------------------------------------------------------
# end to end: the closed form of the open plane


def closed_form_tmrt(dni, dhi, sin_el, cos_el, k_side_beam, albedo, eps, ts, l_sky):
    """[degC] a standing person over an infinite open plane at ``ts`` [degC] (albedo, emissivity), an
    isotropic sky of longwave ``l_sky`` and diffuse ``dhi``, the sun at ``sin_el``/``cos_el`` with ``dni``:

    K_down = DNI sin + DHI, K_up = albedo (DNI sin + DHI), each lateral K = DHI / 2 + K_up / 2 (the
    person's; the beam on the cylinder instead: DNI cos), L_down = L_sky, L_up = eps sigma Ts^4 +
    (1 - eps) L_sky, each lateral L = (L_down + L_up) / 2."""
    k_down = dni * sin_el + dhi
    k_up = albedo * k_down
    k_side = 0.5 * dhi + 0.5 * k_up
    l_up = eps * SIGMA * (ts + 273.15) ** 4 + (1 - eps) * l_sky
    l_side = 0.5 * (l_sky + l_up)
    s = (0.70 * (0.28 * dni * cos_el + 0.06 * (k_down + k_up) + 4 * 0.22 * k_side)
         + 0.97 * (0.06 * (l_sky + l_up) + 4 * 0.22 * l_side))
    return (s / (0.97 * SIGMA)) ** 0.25 - 273.15


def test_open_plane_matches_the_closed_form(tmp_path, weather, utci_package):
    """A person 1.1 m over a 30 m open plane (every downward ray of the 32-direction quadrature meets the
    plane within 3.4 m): point_tmrt and the grid's tmrt within 0.1 K of the closed form (the plane's own
    modelled temperature, the file's sky), the lateral fluxes those of the closed form."""
    dsm = write_raster(tmp_path / "flat.tif", np.full((30, 30), 10.0))
    pts = [{"name": "p", "x": X0 + 15.5, "y": Y0 - 15.5}]
    cfg = person_config(tmp_path, dsm, weather, effects=("utci",), output={"points": pts},
                        longwave={"sky_distribution": "isotropic"})
    scene = prepare(cfg)
    quiet(cfg, scene)
    h = scene.heat
    f = h.forcing
    rec = f.recorded
    albedo, eps = float(h.surfaces.albedo[0]), float(h.surfaces.emissivity[0])
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        ts = ds.point_surface_temperature.values[:, 0].astype(np.float64)
        sub = f.sub_sun[rec]  # the points' sun: the mean over each step's instants
        up = sub[:, :, 2] > 0
        sin_p = (np.clip(sub[:, :, 2], 0, None)).mean(axis=1)
        cos_p = (np.hypot(sub[:, :, 0], sub[:, :, 1]) * up).mean(axis=1)
        dni, dhi, l_sky = f.dni[rec], f.dhi[rec], f.l_sky[rec]
        # the ground's radiosity takes the step's own sun (the faces' render), the sensor the sub-steps'
        k_ground = albedo * (dni * np.clip(f.sun[rec][:, 2], 0, None) + dhi)
        tmrt = ds.point_tmrt.values[:, 0]
        k_down = dni * sin_p + dhi
        l_up = eps * SIGMA * (ts + 273.15) ** 4 + (1 - eps) * l_sky
        s = (0.70 * (0.28 * dni * cos_p + 0.06 * (k_down + k_ground) + 0.88 * (0.5 * dhi + 0.5 * k_ground))
             + 0.97 * (0.06 * (l_sky + l_up) + 0.88 * 0.5 * (l_sky + l_up)))
        want = (s / (0.97 * SIGMA)) ** 0.25 - 273.15
        np.testing.assert_allclose(tmrt, want, atol=0.1)
        assert np.abs(tmrt - want).max() < 0.01  # in fact to float32
        # the lateral sensors: half sky, half ground; the beam on them as a radiometer sees it
        for d, n in zip("nesw", person.NORMALS[2:]):
            beam = dni * (np.clip(sub @ n, 0, None) * up).mean(axis=1)
            np.testing.assert_allclose(ds[f"point_k{d}"].values[:, 0], 0.5 * dhi + 0.5 * k_ground + beam, atol=0.01)
            np.testing.assert_allclose(ds[f"point_l{d}"].values[:, 0], 0.5 * (l_sky + l_up), atol=0.01)
        assert ds.point_tmrt.units == "degC" and ds.point_kn.units == "W m-2"
        # the grid: the step's own sun (its bin), the centre cell
        sun = f.sun[rec]
        grid = closed_form_tmrt(dni, dhi, np.clip(sun[:, 2], 0, None), np.hypot(sun[:, 0], sun[:, 1]) * (sun[:, 2] > 0),
                                0.0, albedo, eps, ts, l_sky)
        assert float(ds.tmrt_mean[15, 15]) == pytest.approx(float(np.mean(grid)), abs=0.1)
        assert float(ds.tmrt_max[15, 15]) == pytest.approx(float(np.max(grid)), abs=0.1)
        assert ds.tmrt_mean.units == "degC" and ds.heat_stress_hours.units == "h"
        assert ds.heat_stress_hours.dims == ("utci_category", "y", "x")
        assert list(ds.utci_category_name.values) == ["moderate", "strong", "very_strong", "extreme"]
        # UTCI of the point from its own Tmrt, the file's air, humidity and 10 m wind
        u, _ = person.utci(f.ta[rec], ds.point_tmrt.values[:, 0].astype(np.float64), f.wind[rec], f.rh[rec])
        np.testing.assert_allclose(ds.point_utci.values[:, 0], u, atol=0.02)
        hours = (u > 26).sum()
        assert float(ds.heat_stress_hours.isel(utci_category=0)[15, 15]) == pytest.approx(hours, abs=1.0)


# ----------------------------------------------------------------------------------------------
# properties


def _crown_shades(xyz: np.ndarray, sun: np.ndarray, box) -> np.ndarray:
    """(m,) bool: the ray from each point toward ``sun`` passes through the box (x0, x1, y0, y1, z0, z1)."""
    lo, hi = np.array(box[0::2]), np.array(box[1::2])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - xyz) / sun, (hi - xyz) / sun
    t_in = np.nanmax(np.minimum(t1, t2), axis=1)
    t_out = np.nanmin(np.maximum(t1, t2), axis=1)
    return (t_out > np.maximum(t_in, 0.0))


def test_a_tree_never_raises_tmrt_where_its_crown_shades_at_noon(tmp_path, weather):
    """The noon hour alone (after a day's spin-up): every cell whose person the crown shades is no warmer
    with the tree than without (the crown's longwave at air temperature never outweighs the beam it takes)."""
    dsm = write_raster(tmp_path / "flat.tif", np.full((30, 30), 10.0))
    box = (X0 + 12.0, X0 + 18.0, Y0 - 18.0, Y0 - 12.0, 13.0, 18.0)
    obj = write_obj(tmp_path / "tree.obj", [("leaves", box_faces(*box))])
    noon = {"start": "2026-06-15T11:30:00Z", "end": "2026-06-15T12:30:00Z", "step": "1h"}
    cfg = person_config(tmp_path, dsm, weather, [{"name": "bare"}, {"name": "tree", "obj": [str(obj)]}],
                        period=noon, effects=("tmrt", "transmission"))
    scene = prepare(cfg)
    quiet(cfg, scene)
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as a, xr.open_dataset(tmp_path / "out" / "tree.nc") as b:
        bare, tree = a.tmrt_mean.values.ravel(), b.tmrt_mean.values.ravel()
    p = scene.heat.persons
    shaded = _crown_shades(p.xyz, scene.heat.forcing.sun[-1], box)
    assert shaded.sum() >= 20
    assert (tree[p.cells[shaded]] <= bare[p.cells[shaded]] + 1e-3).all()
    assert np.mean(bare[p.cells[shaded]] - tree[p.cells[shaded]]) > 10.0  # the shade of a tree, in K


def _overcast_night_epw(path, ta: float = 20.0):
    """An EPW of days without sun at ``ta`` whose sky is a black body at ``ta`` (field 12)."""
    recs = [(2001, 12, d, h, 0.0, 0.0) for d in range(1, 32) for h in range(1, 25)]
    write_epw(path, recs, lat=78.0, lon=15.0)
    lines = path.read_text().splitlines()
    out = []
    for line in lines:
        f = line.split(",")
        if len(f) > 20 and f[0] == "2001":
            f[12] = f"{SIGMA * (ta + 273.15) ** 4:.1f}"
        out.append(",".join(f))
    path.write_text("\n".join(out) + "\n")
    return path


def test_tmrt_is_the_air_temperature_under_an_opaque_overcast_night_sky(tmp_path, utci_package):
    """Polar night at 78 N, the sky a black body at the air's 20 degC, a street with a tree: after the
    spin-up every surface is at the air temperature, and so is every person (within 0.5 K)."""
    epw = _overcast_night_epw(tmp_path / "night.epw")
    h = np.full((24, 24), 10.0)
    dsm = write_raster(tmp_path / "flat.tif", h)
    obj = write_obj(tmp_path / "tree.obj", [("leaves", box_faces(X0 + 8, X0 + 14, Y0 - 14, Y0 - 8, 12.0, 17.0))])
    data = config(tmp_path, dsm, [{"name": "tree", "obj": [str(obj)]}], site={"latitude": 78.0, "longitude": 15.0,
                                                                          "altitude": 0.0},
                  period={"start": "2026-12-20T00:00:00Z", "end": "2026-12-21T00:00:00Z", "step": "2h"},
                  irradiance={"model": "weather", "file": str(epw)}, effects=["utci"], thermal={"spinup_days": 3},
                  sky={"directions": 32})
    data["output"]["points"] = [{"name": "under", "x": X0 + 11.5, "y": Y0 - 11.5}]
    quiet(parse_config(data))
    with xr.open_dataset(tmp_path / "out" / "tree.nc") as ds:
        tmrt = ds.tmrt_mean.values
        assert np.isfinite(tmrt).all()
        assert np.abs(tmrt - 20.0).max() < 0.5 and np.abs(ds.tmrt_max.values - 20.0).max() < 0.5
        assert np.abs(ds.point_tmrt.values - 20.0).max() < 0.5
        assert np.isfinite(ds.point_utci.values).all()


def test_results_do_not_move_with_the_scene_in_its_crs(tmp_path, weather):
    """The same street and tree near the origin and 500 km away: the same Tmrt (float32 rounding)."""
    h = np.full((20, 20), 10.0)
    h[:, :6] = 25.0
    out = []
    for k, (x0, y0) in enumerate(((X0, Y0), (X0 + 5e5, Y0 + 5.8e6))):
        d = tmp_path / str(k)
        d.mkdir()
        dsm = write_raster(d / "dsm.tif", h, x0=x0, y0=y0)
        obj = write_obj(d / "tree.obj", [("leaves", box_faces(x0 + 10, x0 + 14, y0 - 12, y0 - 8, 12.0, 16.0))])
        cfg = person_config(d, dsm, weather, [{"name": "tree", "obj": [str(obj)]}],
                            output={"points": [{"name": "p", "x": x0 + 8.5, "y": y0 - 10.5}]})
        quiet(cfg)
        with xr.open_dataset(d / "out" / "tree.nc") as ds:
            out.append((ds.tmrt_mean.values, ds.tmrt_max.values, ds.point_tmrt.values))
    for a, b in zip(*out):
        np.testing.assert_allclose(a, b, atol=0.02)


# ----------------------------------------------------------------------------------------------
# hard cases


def test_hard_cases_are_finite_and_within_bounds(tmp_path, weather, utci_package):
    """Under a dense crown (transmissivity 0), against a sunlit south wall, a 3 deg sun (a step around
    sunrise), and roofs NaN with a land-cover raster: finite on the ground, within UTCI's range of Ta."""
    h = np.full((30, 30), 10.0)
    h[4:10, 5:25] = 30.0  # a 20 m block; its south wall faces row 10
    dsm = write_raster(tmp_path / "dsm.tif", h)
    lc = np.ones((30, 30))
    lc[4:10, 5:25] = 2  # buildings
    landcover = write_raster(tmp_path / "lc.tif", lc)
    obj = write_obj(tmp_path / "tree.obj", [("leaves", box_faces(X0 + 12, X0 + 20, Y0 - 26, Y0 - 18, 12.0, 14.0))])
    pts = [{"name": "under", "x": X0 + 16.5, "y": Y0 - 22.5}, {"name": "wall", "x": X0 + 15.5, "y": Y0 - 10.5}]
    cfg = person_config(tmp_path, dsm, weather, [{"name": "tree", "obj": [str(obj)]}], effects=("utci",),
                        landcover=str(landcover), transmissivity={"leaf_on": 0.0, "leaf_off": 0.0},
                        output={"points": pts})
    scene = prepare(cfg)
    quiet(cfg, scene)
    f = scene.heat.forcing
    rec = f.recorded
    with xr.open_dataset(tmp_path / "out" / "tree.nc") as ds:
        roof = lc == 2
        assert np.isnan(ds.tmrt_mean.values[roof]).all() and np.isfinite(ds.tmrt_mean.values[~roof]).all()
        assert np.isnan(ds.heat_stress_hours.values[:, roof]).all()
        tmrt = ds.point_tmrt.values
        assert np.isfinite(tmrt).all()
        ta = f.ta[rec][:, None]
        assert (tmrt >= ta - 30).all() and (tmrt <= ta + 70).all()
        el = np.degrees(np.arcsin(np.clip(f.sun[rec][:, 2], -1, 1)))
        low = np.flatnonzero((el > 0) & (el < 6))
        assert len(low) and np.isfinite(tmrt[low]).all()
        # the sunlit south wall warms its neighbour more than the dense crown's shade does
        noon = int(np.argmax(el))
        assert tmrt[noon, 1] > tmrt[noon, 0] + 10
        assert np.nanmax(ds.tmrt_max.values) < 80.0
    png = plot_heat(tmp_path / "out")  # Tmrt and the hours of strong heat stress
    assert png.name == "heat_maps.png" and png.stat().st_size > 10_000


# ----------------------------------------------------------------------------------------------
# ranking metrics


def test_heat_metrics_over_ground_cells_and_masks():
    tm = np.array([[30.0, 40.0], [np.nan, 50.0]])  # one roof (NaN)
    hs = np.zeros((4, 2, 2))
    hs[1] = [[0.0, 3.0], [np.nan, 5.0]]
    mask = np.array([[True, False], [True, True]])
    assert heat_stress.tmrt_mean(tm) == pytest.approx(40.0)
    assert heat_stress.tmrt_mean(tm, mask) == pytest.approx(40.0)
    assert heat_stress.tmrt_max(tm, ~mask) == pytest.approx(40.0)
    assert heat_stress.utci_mean(tm, np.array([[True, False], [False, False]])) == pytest.approx(30.0)
    assert heat_stress.strong_heat_stress_hours(hs) == pytest.approx(8.0 / 3)
    assert heat_stress.heat_stress_area(hs, 4.0) == pytest.approx(8.0)
    assert heat_stress.heat_stress_area(hs, 4.0, mask) == pytest.approx(4.0)
    assert np.isnan(heat_stress.tmrt_mean(tm, np.zeros((2, 2), bool)))
    assert heat_stress.per_tree_change(37.0, 40.0, 6) == pytest.approx(-0.5)
    assert np.isnan(heat_stress.per_tree_change(37.0, 40.0, 0))
    with pytest.raises(ValueError, match="grid"):
        heat_stress.tmrt_mean(tm, np.ones((3, 3), bool))


def test_the_memory_estimate_counts_the_persons():
    est = memory.estimate_peak(1000, 0, 0, 0.0, False, thermal_bins=10, persons=800)
    assert est.parts["tmrt: 800 persons"] == 800 * (memory.PERSON_CELL_BYTES + 10 * memory.PERSON_BIN_BYTES)
    assert not any(k.startswith("tmrt") for k in memory.estimate_peak(1000, 0, 0, 0.0, False, 10).parts)


def test_points_alone_when_no_grid_variable_is_asked_for(tmp_path, weather):
    """effects [tmrt] with output.variables naming none of its grid variables: no person grid is traced,
    the points still get their Tmrt and lateral fluxes."""
    dsm = write_raster(tmp_path / "flat.tif", np.full((12, 12), 10.0))
    cfg = person_config(tmp_path, dsm, weather, output={"points": [{"name": "p", "x": X0 + 6.5, "y": Y0 - 6.5}],
                                                        "variables": ["surface_temperature_mean"]})
    scene = prepare(cfg)
    assert scene.heat.persons is None and scene.heat.tmrt
    quiet(cfg, scene)
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        assert "tmrt_mean" not in ds and np.isfinite(ds.point_tmrt.values).all() and "point_lw" in ds
        assert "point_utci" not in ds
