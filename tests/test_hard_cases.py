"""Hard cases of the sun-view render, each against an analytic answer or the Embree reference.

Low sun, very large coordinates, nodata, walls and near-vertical steps, overhangs, degenerate and
duplicate triangles, trees in the terrain, faces far below a pixel, a 300 m tower beside kerbs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scene_helpers import box, grid, quad, soup, trees
from uhi_sim.config import Render
from uhi_sim.exposure import cell_values
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import DEGENERATE_AREA, TOP, TriangleMesh, dsm_to_mesh, empty_mesh
from uhi_sim.sun import sun_vectors
from uhi_sim.validation.compare import gl_lit
from uhi_sim.validation.scenes import scene_origin, tree_mesh


@pytest.fixture(scope="module")
def gl():
    from uhi_sim.render.context import gl_context

    with gl_context() as ctx:
        yield ctx
        assert ctx.error == "GL_NO_ERROR"


def sun(az, el):
    return sun_vectors([az], [el])


def lit_of(ctx, static: TriangleMesh, dynamic: TriangleMesh, dirs, render=Render(), origin=None):
    origin = static.vertices.mean(axis=0) if origin is None else origin
    lit, times = gl_lit(static, dynamic, origin, dirs, render, ctx=ctx)
    assert np.isfinite(lit).all() and (lit >= 0).all() and (lit <= 1).all()
    return lit, times


def embree(mesh: TriangleMesh, dirs, faces=None, samples=64):
    pytest.importorskip("embreex")
    from uhi_sim.validation.reference import embree_sunlit_fraction

    return embree_sunlit_fraction(mesh.triangles, dirs, faces=faces, samples=samples)


def flat_dsm(rows, cols, z=10.0, cell=1.0, x0=500000.0, y0=6400000.0):
    return Dsm.from_array(np.full((rows, cols), z), x0=x0, y0=y0, cell_size=cell)


# --------------------------------------------------------------------------------------------
# low sun
@pytest.mark.parametrize("elevation", [0.5, 1.0, 2.0, 3.0])
def test_low_sun_open_ground_fully_lit(gl, elevation):
    """Gentle hills under a 0.5-3 deg sun: every face that sees the sun over nothing gets 1."""
    y, x = np.mgrid[0:40, 0:60]
    dsm = Dsm.from_array(10 + 0.002 * x - 0.001 * y, x0=500000.0, y0=6400000.0)
    t = dsm_to_mesh(dsm)
    for az in (90.0, 200.0):
        lit, _ = lit_of(gl, t, empty_mesh(), sun(az, elevation), origin=scene_origin(dsm))
        top = (t.kind == TOP) & (t.normals @ sun(az, elevation)[0] > 0)
        np.testing.assert_array_equal(lit[0, top], 1.0)


def test_low_sun_wall_shadow_length(gl):
    """A 4 m wall under a 3 deg sun from the south shades 76.3 m of ground to its north."""
    h = np.full((90, 20), 10.0)
    h[85, :] = 14.0  # a 1 m thick wall, 4 m tall (a wall: more than tan(75 deg) per cell), 4 m from the south edge
    dsm = Dsm.from_array(h, x0=500000.0, y0=6400000.0)
    t = dsm_to_mesh(dsm)
    lit, _ = lit_of(gl, t, empty_mesh(), sun(180.0, 3.0), origin=scene_origin(dsm))
    cells = cell_values(t, lit[0], h.shape)
    length = 4.0 / math.tan(math.radians(3.0))
    dist = 85 - (np.arange(90) + 0.5)  # [m] from the wall's north face to each row's centre
    assert (cells[(dist > 0) & (dist < length - 1.0)] == 0).all()
    assert (cells[dist > length + 1.0] == 1).all()
    assert (cells[86:] == 1).all()  # south of the wall: in the sun


# --------------------------------------------------------------------------------------------
# very large coordinates
@pytest.mark.parametrize("offset", [(0.0, 0.0), (9.9e6, 9.9e6), (-7.3e6, 1.0e7)])
def test_coordinates_up_to_1e7_m(gl, offset):
    """The same scene far out in its CRS gives the same sunlit fractions (float64 recentring)."""
    h = np.full((30, 30), 5.0)
    h[10:16, 12:18] = 14.0
    tree = box(8.0, 10.0, -22.0, -20.0, 5.0, 9.0)  # local frame, x east, y north of the DSM's top edge
    results = []
    for x0, y0 in ((1000.0, 2000.0), (1000.0 + offset[0], 2000.0 + offset[1])):
        dsm = Dsm.from_array(h, x0=x0, y0=y0)
        t = dsm_to_mesh(dsm)
        lit, _ = lit_of(gl, t, trees(tree + [x0, y0, 0.0]), sun_vectors([130.0, 250.0], [35.0, 12.0]),
                        origin=scene_origin(dsm))
        results.append(lit)
    a, b = results
    assert np.abs(a - b).max() <= 1e-6
    assert (a > 0).any() and (a < 1).any()


# --------------------------------------------------------------------------------------------
# nodata
def test_nodata_holes_and_borders_cast_no_shadow(gl):
    """Holes and nodata borders have no geometry and shade nothing (their skirts hang below the
    surface they border); a building's shadow still passes over a hole."""
    h = np.full((50, 50), 10.0)
    h[:, :3] = np.nan  # nodata border strip in the west
    h[20:26, 20:26] = np.nan  # a hole
    h[20:26, 30:33] = 18.0  # a building east of the hole
    dsm = Dsm.from_array(h, x0=500000.0, y0=6400000.0)
    t = dsm_to_mesh(dsm)
    for az, el in ((270.0, 4.0), (90.0, 20.0), (200.0, 8.0)):
        lit, _ = lit_of(gl, t, empty_mesh(), sun(az, el), origin=scene_origin(dsm))
        cells = cell_values(t, lit[0], h.shape)
        assert np.isnan(cells[~np.isfinite(h)]).all()
        if az == 270.0:  # sun from the west, over the nodata strip and across the hole
            open_ground = np.isfinite(h) & (h == 10.0)
            open_ground[:, 33:] = False  # the building's shadow falls east of it
            np.testing.assert_array_equal(cells[open_ground], 1.0)
        if az == 90.0:  # sun from the east: the building (8 m) shades 22 m to its west, over the hole
            assert (cells[21:25, 9:19] == 0).all()  # beyond the hole, still in the shadow
            assert (cells[21:25, 4:7] == 1).all()  # beyond the shadow
            assert (cells[21:25, 34:] == 1).all()


# --------------------------------------------------------------------------------------------
# walls and near-vertical steps
@pytest.mark.parametrize("rise", [10.0, 3.5, 3.9])  # per 1 m cell: a wall; 74.1 deg (slope); 75.6 deg (wall)
def test_walls_and_near_vertical_steps_match_embree(gl, rise):
    h = np.full((40, 40), 2.0)
    ramp = np.clip((np.arange(40) - 15) * rise, 0, 10.0)  # a step or a steep ramp rising eastward
    h += ramp[None, :]
    dsm = Dsm.from_array(h, x0=500000.0, y0=6400000.0)
    t = dsm_to_mesh(dsm)
    dirs = sun_vectors([270.0, 250.0, 300.0], [30.0, 50.0, 15.0])  # the sun from the west: walls face it
    lit, _ = lit_of(gl, t, empty_mesh(), dirs, origin=scene_origin(dsm))
    ref = embree(t, dirs)
    facing = dirs @ t.normals.T > 0
    assert np.abs(lit - ref)[facing].mean() <= 0.02
    w = t.area * np.maximum(dirs @ t.normals.T, 0)
    assert abs((w * lit).sum() / (w * ref).sum() - 1) <= 0.01


# --------------------------------------------------------------------------------------------
# tree meshes: overhangs, trees in the terrain
def test_overhangs_in_tree_meshes_match_embree(gl):
    """A mushroom (trunk + wide cap) and a ledge: the cap's underside gets no sun, the ground under
    it is shaded where the cap's shadow falls, and everything agrees with Embree."""
    ground = soup(grid(-15, 15, -15, 15, 30, 30))
    shapes = np.concatenate([box(-0.3, 0.3, -0.3, 0.3, 0.0, 5.0), box(-3, 3, -3, 3, 5.0, 5.8),  # mushroom
                             box(6, 7, 4, 10, 0.0, 4.0), box(6, 10, 4, 10, 4.0, 4.3)])  # a ledge overhanging east
    tr = trees(shapes)
    dirs = sun_vectors([180.0, 120.0, 240.0], [60.0, 30.0, 20.0])
    lit, _ = lit_of(gl, ground, tr, dirs, origin=np.zeros(3))
    mesh = TriangleMesh.concatenate([ground, tr])
    ref = embree(mesh, dirs)
    facing = dirs @ mesh.normals.T > 0
    assert np.abs(lit - ref)[facing].mean() <= 0.02
    down = mesh.normals[:, 2] < -0.99
    assert (lit[:, down] == 0).all()
    c = mesh.centroids
    below = (np.abs(c[:, 0]) < 2.5) & (c[:, 1] > 0.5) & (c[:, 1] < 5.5) & (c[:, 2] < 0.1)
    assert below.sum() > 20 and (lit[0, below] == 0).all()  # the cap's shadow, 2.9-3.3 m north of it


def test_trees_intersecting_the_terrain_match_embree(gl):
    """Kenney trees sunk 1.5 m into a hillside (canopy through the slope), compared with Embree."""
    y, x = np.mgrid[0:40, 0:40]
    dsm = Dsm.from_array(10 + 0.25 * x, x0=500000.0, y0=6400000.0)  # 14 deg slope rising east
    t = dsm_to_mesh(dsm)
    px, py = 500000.0 + np.array([12.0, 20.0, 28.0]), 6400000.0 - np.array([15.0, 22.0, 30.0])
    pz = 10 + 0.25 * (px - 500000.0) - 1.5
    tr = tree_mesh(px, py, pz, [8.0, 9.0, 7.0], [0.0, 45.0, 120.0])
    dirs = sun_vectors([100.0, 180.0, 260.0], [25.0, 45.0, 20.0])
    lit, _ = lit_of(gl, t, tr, dirs, origin=scene_origin(dsm))
    mesh = TriangleMesh.concatenate([t, tr])
    ref = embree(mesh, dirs)
    facing = dirs @ mesh.normals.T > 0
    err = np.abs(lit - ref)[facing]
    assert err.mean() <= 0.02
    top = facing & (mesh.kind == TOP)[None]
    assert np.abs(lit - ref)[top].mean() <= 0.02


# --------------------------------------------------------------------------------------------
# degenerate and duplicate triangles
def test_degenerate_and_duplicate_triangles(gl):
    """Zero-area and needle faces get no sun and no NaN; exact duplicates get their original's value;
    the sun-facing one of two coincident opposite faces is the one that is lit; none of this
    changes any other face."""
    ground = grid(-5, 5, -5, 5, 10, 10)
    plate = box(-1, 1, -1, 1, 1.0, 1.1)
    base = np.concatenate([ground, plate])
    extras = np.concatenate([
        ground[[3, 40, 77]],  # exact duplicates (same corners, same order)
        ground[[5, 50]][:, ::-1],  # the same corners the other way round: the two sides
        [[[0, 0, 0.0], [1, 1, 0.0], [2, 2, 0.0]]],  # collinear
        [[[3, 3, 0.0], [3, 3, 0.0], [3, 3, 0.0]]],  # a point
        [[[0, 0, 0.0], [4, 0, 0.0], [2, 1e-9, 0.0]]],  # a needle, 2e-9 m2
    ])
    sunny = sun_vectors([200.0, 120.0], [50.0, 35.0])
    alone, _ = lit_of(gl, soup(base), empty_mesh(), sunny, origin=np.zeros(3))
    lit, _ = lit_of(gl, soup(np.concatenate([base, extras])), empty_mesh(), sunny, origin=np.zeros(3))
    n = len(base)
    np.testing.assert_array_equal(lit[:, :n], alone)  # the extras change nothing else
    np.testing.assert_array_equal(lit[:, n:n + 3], alone[:, [3, 40, 77]])  # duplicates
    np.testing.assert_array_equal(lit[:, n + 3:n + 5], 0.0)  # the sides facing down
    np.testing.assert_array_equal(lit[:, n + 5:], 0.0)  # degenerate
    assert (alone[:, :len(ground)] == 0).any()  # the plate does shade something
    m = soup(extras[-3:])
    assert (m.area < DEGENERATE_AREA).all() and (m.normals == 0).all()


# --------------------------------------------------------------------------------------------
# faces much smaller than a pixel
@pytest.mark.parametrize("refine", [4, 1])
def test_faces_far_below_a_pixel_keep_their_sun(gl, refine):
    """A ground of 2.5 cm triangles (1/800 of a 0.5 m pixel each) under a 2 x 2 m plate: the
    unshaded ones keep all their sun and the shadow has the plate's area."""
    ground = grid(-4, 4, -4, 4, 320, 320)  # 204,800 faces of 3.1e-4 m2
    plate = quad([-1, -1, 1.0], [1, -1, 1.0], [1, 1, 1.0], [-1, 1, 1.0])
    m = soup(np.concatenate([ground, plate]))
    s = sun(200.0, 40.0)
    lit, times = lit_of(gl, m, empty_mesh(), s, Render(refine=refine), origin=np.zeros(3))
    g = lit[0, :len(ground)]
    area = m.area[:len(ground)]
    shift = -s[0, :2] / s[0, 2]  # the shadow is the plate moved away from the sun
    c = m.centroids[:len(ground), :2] - shift
    margin = 1.5 * 0.5 / refine  # [m] one and a half (fine) pixels
    far = (np.abs(c) > 1.0 + margin).any(axis=1)  # outside the shadow
    inside = (np.abs(c) < 1.0 - margin).all(axis=1)
    assert g[far].min() == 1.0  # no face far from the shadow loses any sun
    assert g[inside].max() == 0.0
    tol = 0.01 if refine > 1 else 0.05
    assert ((1 - g) * area).sum() == pytest.approx(4.0, rel=tol)


# --------------------------------------------------------------------------------------------
# a very tall scene: depth precision
def test_tall_tower_beside_kerbs(gl):
    """A 300 m tower 40 m from 0.15 m kerbs on a 0.5 m DSM: the kerbs' own little shadows come out
    as in Embree although the depth range is over 300 m."""
    cell = 0.5
    h = np.zeros((120, 240))
    h[10:50, 10:50] = 300.0  # 20 x 20 m tower in the north-west
    kerb_rows = (80, 100)
    for r in kerb_rows:
        h[r, 60:] = 0.15  # kerbs, one cell (0.5 m) wide, running east-west
    dsm = Dsm.from_array(h, x0=500000.0, y0=6400000.0, cell_size=cell)
    t = dsm_to_mesh(dsm, wall_angle=10.0)  # the kerbs' 0.15 m steps become vertical walls
    dirs = sun_vectors([180.0, 160.0], [30.0, 20.0])  # kerb shadows 0.26 and 0.41 m long, to the north
    lit, _ = lit_of(gl, t, empty_mesh(), dirs, origin=scene_origin(dsm))
    near = np.zeros(t.n_faces, bool)
    for r in kerb_rows:
        y = dsm.y0 - (r + 0.5) * cell
        near |= (np.abs(t.centroids[:, 1] - y) < 1.5) & (t.centroids[:, 0] > dsm.x0 + 32)
    idx = np.flatnonzero(near)
    ref = embree(t, dirs, faces=idx)
    facing = (dirs @ t.normals[idx].T) > 0
    assert np.abs(lit[:, idx] - ref)[facing].mean() <= 0.03
    north_of_kerb = (t.kind == TOP) & near & (t.centroids[:, 1] > dsm.y0 - (kerb_rows[0] + 0.5) * cell + 0.25) & \
        (t.centroids[:, 1] < dsm.y0 - (kerb_rows[0] + 0.5) * cell + 0.55)
    assert (lit[:, north_of_kerb] < 1).any()  # the kerb's shadow is there
