"""Analytic checks of the independent CPU shadow references (no GL involved)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("embreex")

from uhi_sim.validation.reference import (  # noqa: E402
    embree_sunlit_fraction,
    raymarch_lit,
    sample_barycentrics,
)


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def sun_vec(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector toward the sun, x east, y north, z up."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


def grid_plane(x0, x1, y0, y1, nx, ny, z=lambda x, y: 0.0 * x):
    """(2*nx*ny, 3, 3) triangles of a gridded surface z(x, y), normals facing up."""
    xs = np.linspace(x0, x1, nx + 1)
    ys = np.linspace(y0, y1, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y, z(X, Y)], axis=-1)
    a, b = P[:-1, :-1], P[1:, :-1]  # (x0,y0), (x1,y0)
    c, d = P[1:, 1:], P[:-1, 1:]  # (x1,y1), (x0,y1)
    t1 = np.stack([a, b, c], axis=-2).reshape(-1, 3, 3)
    t2 = np.stack([a, c, d], axis=-2).reshape(-1, 3, 3)
    return np.concatenate([t1, t2])


def quad(p0, p1, p2, p3):
    """Two triangles of the quad p0-p1-p2-p3 (winding p0->p1->p2)."""
    p0, p1, p2, p3 = map(np.asarray, (p0, p1, p2, p3))
    return np.array([[p0, p1, p2], [p0, p2, p3]], dtype=np.float64)


def areas(tri):
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


OFFSETS = [(0.0, 0.0, 0.0), (5.8e5, 5.8e6, 35.0)]


# ----------------------------------------------------------------------------------------
# sample pattern
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("samples", [1, 4, 7, 16, 25, 32])
@pytest.mark.parametrize("seed", [0, 3])
def test_sample_pattern_strictly_inside(samples, seed):
    w = sample_barycentrics(samples, seed)
    assert w.shape == (samples, 3)
    assert np.all(w > 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    # deterministic
    np.testing.assert_array_equal(w, sample_barycentrics(samples, seed))


def test_sample_pattern_is_area_uniform():
    # the mean of an area-uniform stratified pattern is close to the centroid
    w = sample_barycentrics(64)
    np.testing.assert_allclose(w.mean(axis=0), 1 / 3, atol=0.01)


# ----------------------------------------------------------------------------------------
# Embree: unoccluded planes
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("offset", OFFSETS)
@pytest.mark.parametrize("elevation", [60.0, 5.0, 1.0])
def test_flat_big_triangles_fully_lit(offset, elevation):
    tri = grid_plane(-500, 500, -500, 500, 1, 1) + np.asarray(offset)
    dirs = np.array([sun_vec(az, elevation) for az in (0, 37, 90, 180, 225, 300)])
    lit = embree_sunlit_fraction(tri, dirs)
    assert lit.shape == (6, 2)
    assert np.all(lit == 1.0)


@pytest.mark.parametrize("offset", OFFSETS)
@pytest.mark.parametrize("elevation", [60.0, 5.0, 1.0])
def test_flat_small_triangle_grid_fully_lit(offset, elevation):
    tri = grid_plane(-100, 100, -100, 100, 80, 80) + np.asarray(offset)
    dirs = np.array([sun_vec(az, elevation) for az in (0, 45, 90, 135, 180, 270, 333)])
    lit = embree_sunlit_fraction(tri, dirs)
    assert lit.shape == (7, tri.shape[0])
    assert np.all(lit == 1.0)


@pytest.mark.parametrize("offset", OFFSETS)
def test_tilted_plane_grazing_fully_lit(offset):
    # plane rising east with slope 0.1 (5.7 deg); normal points west-up.
    tri = grid_plane(-300, 300, -300, 300, 60, 60, z=lambda x, y: 0.1 * x + 0.02 * y)
    tri = tri + np.asarray(offset)
    # sun from the west at 1 deg (ray runs downhill), and from the east at 10 deg
    # (ray climbs faster than the slope: 4.3 deg relative grazing)
    dirs = np.array([sun_vec(270, 1.0), sun_vec(90, 10.0), sun_vec(200, 2.0)])
    lit = embree_sunlit_fraction(tri, dirs)
    assert np.all(lit == 1.0)


@pytest.mark.parametrize("offset", OFFSETS)
def test_convex_dome_never_self_shadows(offset):
    # a convex surface cannot shadow itself: every face with n.s > 0 is fully lit, also
    # the nearly tangent ones at very low sun (a hard test of the self-intersection offset)
    tri = grid_plane(-500, 500, -500, 500, 100, 100, z=lambda x, y: 50 - 1e-4 * (x**2 + y**2))
    tri = tri + np.asarray(offset)
    dirs = np.array([sun_vec(az, el) for az in (0, 77, 260) for el in (0.2, 1.0, 5.0)])
    lit = embree_sunlit_fraction(tri, dirs)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    facing = (n @ dirs.T).T > 0
    assert facing.sum() > 0 and (~facing).sum() > 0
    np.testing.assert_array_equal(lit[facing], 1.0)
    np.testing.assert_array_equal(lit[~facing], 0.0)


def test_single_direction_shape_and_faces_subset():
    tri = grid_plane(0, 10, 0, 10, 4, 4)
    s = sun_vec(120, 40)
    full = embree_sunlit_fraction(tri, s)
    assert full.shape == (tri.shape[0],)
    sub = embree_sunlit_fraction(tri, s, faces=np.array([3, 0, 7]))
    assert sub.shape == (3,)
    np.testing.assert_array_equal(sub, full[[3, 0, 7]])
    assert embree_sunlit_fraction(tri, s[None, :]).shape == (1, tri.shape[0])


# ----------------------------------------------------------------------------------------
# Embree: back faces, degenerate faces
# ----------------------------------------------------------------------------------------
def test_back_face_gets_zero():
    up = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=np.float64)
    down = up[:, ::-1]  # clockwise from above: normal points down
    tri = np.concatenate([up, down + [5.0, 0, 0]])
    lit = embree_sunlit_fraction(tri, sun_vec(180, 45))
    np.testing.assert_array_equal(lit, [1.0, 0.0])
    # sun below the horizon: the up face is a back face, the down face sees it
    lit = embree_sunlit_fraction(tri, -sun_vec(180, 45))
    np.testing.assert_array_equal(lit, [0.0, 1.0])


def test_wall_facing_away_from_sun_is_dark():
    # vertical wall at y = 0 whose normal points north (-y side toward +y), sun in the south
    wall = quad([10, 0, 0], [-10, 0, 0], [-10, 0, 5], [10, 0, 5])
    n = np.cross(wall[0, 1] - wall[0, 0], wall[0, 2] - wall[0, 0])
    assert n[1] > 0
    lit = embree_sunlit_fraction(wall, sun_vec(180, 30))
    np.testing.assert_array_equal(lit, [0.0, 0.0])
    lit = embree_sunlit_fraction(wall, sun_vec(0, 30))
    np.testing.assert_array_equal(lit, [1.0, 1.0])
    # sun exactly in the wall's plane: n.s = 0 -> 0
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    lit = embree_sunlit_fraction(wall, np.array([[c, 0.0, s], [-c, 0.0, s]]))
    np.testing.assert_array_equal(lit, [[0.0, 0.0], [0.0, 0.0]])


def test_degenerate_face_gets_zero():
    tri = np.array(
        [
            [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
            [[0, 0, 0], [1, 1, 0], [2, 2, 0]],  # collinear
            [[3, 3, 3], [3, 3, 3], [3, 3, 3]],  # a point
        ],
        dtype=np.float64,
    )
    lit = embree_sunlit_fraction(tri, sun_vec(0, 80))
    np.testing.assert_array_equal(lit, [1.0, 0.0, 0.0])


# ----------------------------------------------------------------------------------------
# Embree: wall shadow length
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("offset", OFFSETS)
@pytest.mark.parametrize("azimuth,elevation", [(180.0, 45.0), (90.0, 30.0)])
def test_wall_shadow_length(offset, azimuth, elevation):
    H = 5.0
    L = H / math.tan(math.radians(elevation))
    cell = 0.5
    ground = grid_plane(-20, 20, -20, 20, 80, 80)
    if azimuth == 180.0:
        # wall along x at y = 0 (longer than the ground), sun from the south
        wall = quad([-30, 0, 0], [30, 0, 0], [30, 0, H], [-30, 0, H])
        along = lambda c: c[:, 1]  # noqa: E731  distance behind the wall (north)
    else:
        # wall along y at x = 0, sun from the east: shadow to the west
        wall = quad([0, -30, 0], [0, 30, 0], [0, 30, H], [0, -30, H])
        along = lambda c: -c[:, 0]  # noqa: E731
    tri = np.concatenate([ground, wall]) + np.asarray(offset)
    nground = ground.shape[0]
    lit = embree_sunlit_fraction(tri, sun_vec(azimuth, elevation), faces=np.arange(nground))

    d = along(ground.reshape(-1, 3)).reshape(-1, 3)  # per-vertex distance behind the wall
    dmin, dmax = d.min(axis=1), d.max(axis=1)
    tol = 1e-6  # faces whose edge lies exactly on the shadow line are fully on one side
    in_shadow = (dmin >= -tol) & (dmax <= L + tol)
    beyond = dmin >= L - tol
    in_front = dmax <= tol
    assert in_shadow.sum() > 0 and beyond.sum() > 0 and in_front.sum() > 0
    np.testing.assert_array_equal(lit[in_shadow], 0.0)
    np.testing.assert_array_equal(lit[beyond], 1.0)
    np.testing.assert_array_equal(lit[in_front], 1.0)
    # faces that straddle the shadow edge are partially lit
    straddle = (dmin < L - tol) & (dmax > L + tol)
    assert np.all((lit[straddle] > 0) & (lit[straddle] < 1))
    # the shaded ground area behind the wall equals the strip width x L
    dark_area = np.sum((1 - lit) * areas(ground))
    width = 40.0  # the wall spans the whole ground
    assert dark_area == pytest.approx(width * L, rel=cell / L)


# ----------------------------------------------------------------------------------------
# Embree: horizontal plate shadow area
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("offset", OFFSETS)
@pytest.mark.parametrize("azimuth,elevation", [(200.0, 40.0), (90.0, 60.0), (315.0, 25.0)])
def test_plate_shadow_area(offset, azimuth, elevation):
    ground = grid_plane(-6, 6, -6, 6, 120, 120)  # 0.1 m cells
    # 2 x 2 m plate at z = 1, normal up (the ground rays hit its back side)
    plate = quad([-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1])
    tri = np.concatenate([ground, plate]) + np.asarray(offset)
    lit = embree_sunlit_fraction(tri, sun_vec(azimuth, elevation))
    g = lit[: ground.shape[0]]
    np.testing.assert_array_equal(lit[ground.shape[0]:], 1.0)  # the plate itself is lit
    dark_area = np.sum((1 - g) * areas(ground))
    assert dark_area == pytest.approx(4.0, rel=0.03)
    # and it sits where the projection puts it: displaced away from the sun by 1/tan(el)
    s = sun_vec(azimuth, elevation)
    shift = -s[:2] / s[2]
    cen = ground.mean(axis=1)[:, :2]
    w = (1 - g) * areas(ground)
    np.testing.assert_allclose((w[:, None] * cen).sum(axis=0) / w.sum(), shift, atol=0.05)


def test_plate_shadow_area_lower_sample_count():
    ground = grid_plane(-4, 4, -4, 4, 80, 80)
    plate = quad([-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1])
    tri = np.concatenate([ground, plate])
    for samples, seed in [(4, 0), (7, 0), (16, 5)]:
        lit = embree_sunlit_fraction(
            tri, sun_vec(150, 50), faces=np.arange(ground.shape[0]), samples=samples, seed=seed
        )
        assert np.sum((1 - lit) * areas(ground)) == pytest.approx(4.0, rel=0.03)


# ----------------------------------------------------------------------------------------
# raster ray march
# ----------------------------------------------------------------------------------------
def block_raster(n=101, H=10.0, lo=45, hi=56):
    """(n, n) zero raster with an H [m] tall block on rows/cols lo..hi-1."""
    h = np.zeros((n, n))
    h[lo:hi, lo:hi] = H
    return h


@pytest.mark.parametrize("cell_size", [1.0, 0.5])
@pytest.mark.parametrize("elevation", [30.0, 45.0, 20.0])
@pytest.mark.parametrize("azimuth", [0.0, 90.0, 180.0, 225.0])
@pytest.mark.parametrize("sample", ["nearest", "centre"])
def test_raymarch_block_shadow_length(azimuth, elevation, cell_size, sample):
    H = 10.0
    # a 101 m raster with an 11 m block in the middle, whatever the cell size
    n, lo, hi = (int(round(v / cell_size)) for v in (101, 45, 56))
    h = block_raster(n=n, H=H, lo=lo, hi=hi)
    lit = raymarch_lit(h, cell_size, azimuth, elevation, sample=sample)
    L = H / math.tan(math.radians(elevation))  # [m]
    mid = (lo + hi) // 2
    if azimuth == 0.0:  # sun north -> shadow south (increasing row)
        line = lit[hi:, mid]
        sunny = lit[:lo, mid]
        pitch = cell_size
    elif azimuth == 180.0:  # sun south -> shadow north (decreasing row)
        line = lit[:lo, mid][::-1]
        sunny = lit[hi:, mid]
        pitch = cell_size
    elif azimuth == 90.0:  # sun east -> shadow west (decreasing col)
        line = lit[mid, :lo][::-1]
        sunny = lit[mid, hi:]
        pitch = cell_size
    else:  # 225: sun south-west -> shadow north-east, along the diagonal from the NE corner
        kmax = min(lo, n - hi)
        line = np.array([lit[lo - k, hi - 1 + k] for k in range(1, kmax)])
        sunny = np.array([lit[hi - 1 + k, lo - k] for k in range(1, kmax)])
        pitch = cell_size * math.sqrt(2)
    # shadow is one contiguous run starting at the block
    n_dark = int(np.argmax(line)) if line.any() else line.size
    assert not np.any(~line[n_dark:]), "dark cells after the first lit one"
    if sample == "nearest":  # each cell a block: exact up to the cell pitch
        assert abs(n_dark * pitch - L) <= pitch
    else:  # heights stand at cell centres: a block's shadow comes out up to half a cell shorter
        assert -1.5 * pitch - 1e-9 <= n_dark * pitch - L <= pitch
    assert np.all(sunny), "cells on the sun side of the block must be lit"
    # the block top is lit
    assert np.all(lit[lo:hi, lo:hi])


@pytest.mark.parametrize("elevation", [60.0, 5.0, 1.0])
def test_raymarch_flat_all_lit(elevation):
    h = np.full((40, 60), 123.4)
    for az in (0, 45, 90, 180, 225, 300):
        assert raymarch_lit(h, 1.0, az, elevation).all()
        assert raymarch_lit(h, 1.0, az, elevation, eps=0.0).all()


def test_raymarch_nan_never_occludes():
    h = block_raster()
    h[45:56, 45:56] = np.nan  # the "block" is nodata
    lit = raymarch_lit(h, 1.0, 180.0, 10.0)
    assert not lit[45:56, 45:56].any()  # NaN cells themselves are False
    finite = np.isfinite(h)
    assert lit[finite].all()


def test_raymarch_shadow_passes_over_nan():
    H = 10.0
    h = block_raster(H=H)
    h[30:35, :] = np.nan  # a nodata band north of the block, inside the shadow
    lit = raymarch_lit(h, 1.0, 180.0, 30.0)
    L = H / math.tan(math.radians(30.0))
    # cells north of the band but within L of the block (north edge at row 45) stay dark
    rows = np.arange(h.shape[0])
    dist = 45 - (rows + 0.5)  # [m] from the block's north edge
    col = lit[:, 50]
    assert not col[(dist > 0) & (dist < L - 1) & np.isfinite(h[:, 50])].any()
    assert col[(dist > L + 1)].all()
    assert not col[30:35].any()


def test_raymarch_sun_below_horizon_and_zenith():
    h = block_raster()
    h[0, 0] = np.nan
    assert not raymarch_lit(h, 1.0, 180.0, -1.0).any()
    assert not raymarch_lit(h, 1.0, 180.0, 0.0).any()
    z = raymarch_lit(h, 1.0, 180.0, 90.0)
    np.testing.assert_array_equal(z, np.isfinite(h))


def test_raymarch_agrees_with_embree_on_block():
    """Cross-check: a DSM-like block mesh ray-cast by Embree vs the raster march."""
    H, n = 6.0, 41
    h = np.zeros((n, n))
    h[18:23, 18:23] = H
    az, el = 140.0, 35.0
    lit_r = raymarch_lit(h, 1.0, az, el)
    # mesh: ground grid with 1 m cells (x east = col, y north = -row) plus a box
    ground = grid_plane(0, n, -n, 0, n, n)
    x0, x1, y0, y1 = 18.0, 23.0, -23.0, -18.0
    box = np.concatenate(
        [
            quad([x0, y0, H], [x1, y0, H], [x1, y1, H], [x0, y1, H]),
            quad([x0, y0, 0], [x1, y0, 0], [x1, y0, H], [x0, y0, H]),
            quad([x1, y0, 0], [x1, y1, 0], [x1, y1, H], [x1, y0, H]),
            quad([x1, y1, 0], [x0, y1, 0], [x0, y1, H], [x1, y1, H]),
            quad([x0, y1, 0], [x0, y0, 0], [x0, y0, H], [x0, y1, H]),
        ]
    )
    tri = np.concatenate([ground, box])
    lit_e = embree_sunlit_fraction(tri, sun_vec(az, el), faces=np.arange(ground.shape[0]))
    # per raster cell: the two ground triangles of that cell
    cen = ground.mean(axis=1)
    col = np.floor(cen[:, 0]).astype(int)
    row = np.floor(-cen[:, 1]).astype(int)
    cell_frac = np.zeros((n, n))
    np.add.at(cell_frac, (row, col), lit_e / 2)
    outside = np.ones((n, n), bool)
    outside[18:23, 18:23] = False
    # cells that are clearly lit/dark by Embree must agree with the ray march
    clear = outside & ((cell_frac == 0) | (cell_frac == 1))
    assert clear.sum() > 0.9 * outside.sum()
    np.testing.assert_array_equal(lit_r[clear], cell_frac[clear] == 1)


@pytest.mark.parametrize("theta", [20.0, 35.0, 50.0])
def test_raymarch_centre_sampling_on_a_slope_rising_toward_the_sun(theta):
    """A plane rising toward the sun at theta faces away from it: lit exactly when elevation > theta
    (centre sampling); nearest-cell sampling turns the slope into self-shading stairs."""
    rows = 60
    h = np.tile((math.tan(math.radians(theta)) * (rows - np.arange(rows)))[:, None], (1, 20))  # rises to the north
    inner = (slice(5, -5), slice(5, -5))
    for el in (theta - 3.0, theta + 3.0):
        lit = raymarch_lit(h, 1.0, 0.0, el)[inner]
        assert lit.all() == (el > theta) and (~lit).all() == (el < theta)
    stairs = raymarch_lit(h, 1.0, 0.0, theta + 3.0, sample="nearest")[inner]
    assert not stairs.any()
