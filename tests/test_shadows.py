"""Known values: flat planes against pvlib's sums, analytic wall and box shadows, a tilted plane,
and the same scene far from the origin."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pvlib
import pytest

from uhi_sim.config import Period
from uhi_sim.simulate import simulate
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.obj import mesh_from_triangles
from uhi_sim.sun import SiteInfo, design_path, solar_path
from uhi_sim.config import DesignSun, SunPosition


def _pvlib_sums(lat, lon, start, end, step):
    """Sun hours [h] and direct irradiation on a horizontal plane [Wh m-2], straight from pvlib."""
    starts = pd.date_range(start, end, freq=step, inclusive="left", tz="UTC")
    mid = starts + pd.Timedelta(step) / 2
    loc = pvlib.location.Location(lat, lon, altitude=0)
    pos = pvlib.solarposition.get_solarposition(mid, lat, lon, altitude=0)
    cs = loc.get_clearsky(mid, model="ineichen", solar_position=pos)
    up = pos["apparent_elevation"].to_numpy() > 0
    dt = pd.Timedelta(step) / pd.Timedelta(hours=1)
    hours = dt * up.sum()
    direct = (cs["dni"].to_numpy() * np.sin(np.radians(pos["apparent_elevation"].to_numpy())) * up).sum() * dt
    return hours, direct, pos["apparent_elevation"].to_numpy().max()


@pytest.mark.parametrize("lat, lon, start, end, max_el", [
    (48.1, 11.6, "2026-06-20", "2026-06-23", 90.0),      # mid latitude, 3 June days
    (78.2, 15.6, "2026-06-20", "2026-06-22", 90.0),      # polar day (Svalbard): the sun never sets
    (61.0, 10.0, "2026-12-20", "2026-12-22", 6.0),       # winter: the sun never climbs above 6 deg
])
def test_flat_plane_matches_pvlib(ctx, lat, lon, start, end, max_el):
    period = Period(start=start, end=end, step="1h")
    sun = solar_path(period.start, period.end, period.step, SiteInfo(lat, lon, 0.0))
    dsm = Dsm.from_array(np.full((30, 30), 0.0), x0=600000.0, y0=5300000.0)
    res = simulate(dsm, sun, ctx=ctx)
    hours, direct, el_max = _pvlib_sums(lat, lon, start, end, "1h")
    assert el_max <= max_el
    if lat > 70:
        assert hours == pytest.approx(48.0)
    interior = (slice(1, -1), slice(1, -1))
    sh = res["sun_hours"][interior]
    di = res["direct_irradiation"][interior]
    assert np.mean(np.abs(sh / hours - 1) <= 0.01) >= 0.99
    assert np.mean(np.abs(di / direct - 1) <= 0.01) >= 0.99


def _design(*positions):
    p = DesignSun(positions=[SunPosition(**p) for p in positions]).positions
    return design_path([s.azimuth for s in p], [s.elevation for s in p], [s.dni for s in p], [s.dhi for s in p],
                       [s.hours for s in p])


@pytest.mark.parametrize("az, el", [(180.0, 30.0), (180.0, 50.0), (0.0, 20.0)])
def test_wall_shadow_reaches_h_over_tan_el(ctx, az, el):
    """An east-west wall of height H on flat ground: the shadow reaches H / tan(el) along the azimuth."""
    H = 10.0
    h = np.zeros((80, 40))
    h[40, 5:35] = H
    dsm = Dsm.from_array(h, x0=0.0, y0=80.0)
    res = simulate(dsm, _design(dict(azimuth=az, elevation=el, hours=1.0, dni=1000.0)), ctx=ctx)
    lit = res["sun_hours"][:, 20]
    length = H / math.tan(math.radians(el))
    # distance of each cell's near and far edge from the wall face on the shadow side
    rows = np.arange(80)
    if az == 180.0:  # sun in the south, shadow to the north (smaller rows)
        near, far = 40 - rows - 1, 40 - rows
        side = rows < 40
    else:            # sun in the north, shadow to the south
        near, far = rows - 41, rows - 40
        side = rows > 40
    dark = side & (far <= length)
    bright = side & (near >= length)
    assert dark.sum() >= int(length) - 1
    assert (lit[dark] < 0.02).all()
    assert (lit[bright] > 0.98).all()
    # the shadow's length, from the lit fractions, within one cell
    measured = (1 - lit[side]).sum()
    assert measured == pytest.approx(length, abs=1.0)
    # the sun side is fully lit
    assert (lit[~side & (rows != 40)] > 0.98).all()


def _box(x0, x1, y0, y1, z0, z1):
    """Closed box as a triangle soup (outward CCW faces)."""
    p = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    quads = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return p[np.array(tris)]


@pytest.mark.parametrize("az, el", [(200.0, 50.0), (135.0, 35.0), (270.0, 60.0)])
def test_box_canopy_casts_its_analytic_projection(ctx, az, el):
    """A floating box canopy (4 x 4 m, from 3 to 5 m) shades exactly its projection along the sun:
    area = a*b + L*(a*|cos az| + b*|sin az|) with L = (z1 - z0) / tan(el), at the right place."""
    dsm = Dsm.from_array(np.zeros((60, 60)), x0=1000.0, y0=2060.0)
    cx, cy = 1030.0, 2030.0
    box = mesh_from_triangles(_box(cx - 2, cx + 2, cy - 2, cy + 2, 3.0, 5.0))
    res = simulate(dsm, _design(dict(azimuth=az, elevation=el)), trees=box, ctx=ctx)
    shade = 1 - res["sun_hours"]
    L = 2.0 / math.tan(math.radians(el))
    a = b = 4.0
    azr = math.radians(az)
    expected = a * b + L * (a * abs(math.cos(azr)) + b * abs(math.sin(azr)))
    assert shade.sum() == pytest.approx(expected, rel=0.04)
    # the shadow's centre lies at the canopy's centre height (4 m) projected away from the sun
    d = 4.0 / math.tan(math.radians(el))
    ex, ey = cx - d * math.sin(azr), cy - d * math.cos(azr)
    gx, gy = np.meshgrid(dsm.x, dsm.y)
    assert (shade * gx).sum() / shade.sum() == pytest.approx(ex, abs=0.25)
    assert (shade * gy).sum() / shade.sum() == pytest.approx(ey, abs=0.25)


def test_tilted_plane_facing_west(ctx):
    """A plane tilted 60 deg, facing west: DNI * max(0, n.s) in the afternoon, no sun in the morning."""
    cols = 30
    x = np.arange(cols) + 0.5
    h = np.tile(math.tan(math.radians(60.0)) * x, (20, 1))
    dsm = Dsm.from_array(h, x0=0.0, y0=20.0)
    n = np.array([-math.sin(math.radians(60.0)), 0.0, math.cos(math.radians(60.0))])
    positions = [dict(azimuth=90.0, elevation=20.0, dni=900.0), dict(azimuth=120.0, elevation=45.0, dni=900.0),
                 dict(azimuth=250.0, elevation=40.0, dni=800.0), dict(azimuth=290.0, elevation=15.0, dni=600.0)]
    from uhi_sim.sun import sun_vectors

    for p in positions:
        res = simulate(dsm, _design(p), ctx=ctx)
        s = sun_vectors(p["azimuth"], p["elevation"])
        ns = float(n @ s)
        interior = res["direct_irradiation"][2:-2, 2:-2]
        if ns <= 0:
            assert (res["sun_hours"][2:-2, 2:-2] == 0).all()
            assert (interior == 0).all()
        else:
            np.testing.assert_allclose(interior, p["dni"] * ns, rtol=1e-3)
            np.testing.assert_allclose(res["sun_hours"][2:-2, 2:-2], 1.0)


def test_same_scene_far_from_the_origin(ctx):
    """Results do not depend on where the scene sits in its CRS (recentring before float32)."""
    h = np.zeros((40, 40))
    h[15:20, 10:25] = 12.0
    tri = _box(18.0, 22.0, 8.0, 12.0, 4.0, 7.0)
    sun = _design(dict(azimuth=160.0, elevation=35.0), dict(azimuth=250.0, elevation=20.0))
    out = []
    for x0, y0 in ((0.0, 40.0), (712345.0, 5800040.0), (9.9e6, 1.0e7)):
        dsm = Dsm.from_array(h, x0=x0, y0=y0)
        trees = mesh_from_triangles(tri + np.array([x0, y0 - 40.0, 0.0]))
        out.append(simulate(dsm, sun, trees=trees, ctx=ctx))
    for other in out[1:]:
        for key in ("sun_hours", "direct_irradiation"):
            a, b = out[0][key], other[key]
            rel = np.abs(a - b).sum() / np.abs(a).sum()
            assert rel <= 1e-3, key


def test_polar_night_renders_nothing(ctx):
    period = Period(start="2026-12-20", end="2026-12-22", step="1h")
    sun = solar_path(period.start, period.end, period.step, SiteInfo(78.2, 15.6, 0.0))
    assert not sun.up.any()
    res = simulate(Dsm.from_array(np.zeros((5, 5))), sun, ctx=ctx)
    assert res["renders"] == 0
    assert (res["sun_hours"] == 0).all() and (res["direct_irradiation"] == 0).all()


def test_sunpath_sampling_convention():
    """Intervals [t, t+step) are sampled at t + step/2; 'up' is pvlib's apparent elevation > 0."""
    period = Period(start="2026-03-20T00:00", end="2026-03-21T00:00", step="30min", timezone="Europe/Berlin")
    sun = solar_path(period.start, period.end, period.step, SiteInfo(52.5, 13.4, 34.0))
    assert len(sun) == 48
    assert sun.times[0] == pd.Timestamp("2026-03-19T23:15", tz="UTC")  # 00:00 CET = 23:00 UTC, + 15 min
    pos = pvlib.solarposition.get_solarposition(sun.times, 52.5, 13.4, altitude=34.0)
    np.testing.assert_allclose(sun.elevation, pos["apparent_elevation"].to_numpy())
    np.testing.assert_array_equal(sun.up, pos["apparent_elevation"].to_numpy() > 0)
    np.testing.assert_allclose(sun.hours, 0.5)


@pytest.mark.parametrize("pixel", [0.5, 0.25])
@pytest.mark.parametrize("offset", [0.0, 2.0, 5.37, 30.0])
def test_thin_pole_shadow_area_whatever_the_grid_rotation(ctx, pixel, offset):
    """A 1 m x 1 m x 20 m pole: its shadow on flat ground covers L (|cos a| + |sin a|) m2 for a grid
    azimuth a. Vertical edges all project onto one image direction; with pixel columns along it the
    shadow's width would be quantised to whole pixels (up to -27% at 0.5 m pixels): the pixel grid is
    rotated (projection.GRID_ANGLE) so the error averages out along the edge."""
    h = np.zeros((80, 80))
    h[60, 40] = 20.0
    dsm = Dsm.from_array(h)
    res = simulate(dsm, _design(dict(azimuth=180.0, elevation=45.0)), pixel_size=pixel,
                   grid_north_offset=offset, ctx=ctx)
    shade = 1 - res["sun_hours"]
    shade[60, 40] = 0.0
    a = math.radians(180.0 + offset)
    expected = 20.0 * (abs(math.cos(a)) + abs(math.sin(a)))
    assert shade.sum() == pytest.approx(expected, rel=0.03)
