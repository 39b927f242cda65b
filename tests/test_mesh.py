"""The DSM mesh rule: smooth slopes stay continuous, building edges become vertical walls."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import SKIRT, TOP, WALL, dsm_to_mesh


def _top_normals(mesh, shape):
    top = mesh.kind == TOP
    n = np.zeros((shape[0] * shape[1], 3))
    np.add.at(n, mesh.cell[top], mesh.normals[top] * mesh.area[top, None])
    return (n / np.linalg.norm(n, axis=1, keepdims=True)).reshape(*shape, 3)


def test_smooth_60_degree_slope_has_no_walls():
    x = np.arange(12) + 0.5
    h = np.tile(math.tan(math.radians(60.0)) * x, (8, 1))
    mesh = dsm_to_mesh(Dsm.from_array(h))
    assert not (mesh.kind == WALL).any()
    n = _top_normals(mesh, h.shape)[1:-1, 1:-1]
    tilt = np.degrees(np.arccos(n[..., 2]))
    np.testing.assert_allclose(tilt, 60.0, atol=1e-6)


def test_building_edge_is_a_wall_and_the_ground_beside_it_stays_flat():
    h = np.zeros((10, 10))
    h[3:7, 3:7] = 8.0
    mesh = dsm_to_mesh(Dsm.from_array(h))
    walls = mesh.kind == WALL
    # 4 sides x 4 cells, one quad (2 triangles) each, 8 m high
    assert walls.sum() == 32
    assert mesh.area[walls].sum() == pytest.approx(16 * 8.0)
    assert np.allclose(mesh.normals[walls][:, 2], 0.0)
    # walls face away from the building
    c = mesh.centroids[walls][:, :2] - np.array([5.0, 5.0])
    assert (np.einsum("ij,ij->i", c, mesh.normals[walls][:, :2]) > 0).all()
    # every TOP face is horizontal: no smoothed, tilted cells beside the building
    n = _top_normals(mesh, h.shape)
    np.testing.assert_allclose(n[..., 2], 1.0)


def test_the_surface_is_closed_and_outward():
    """Tops + walls + skirts close up to the skirts' flat bottom rim: the vector area sum(A n)
    equals the valid footprint with a downward cap removed, (0, 0, valid area). A gap in a wall or a
    wrongly oriented face would leave a horizontal component or change the vertical one."""
    rng = np.random.default_rng(1)
    h = rng.choice([0.0, 0.5, 6.0, 20.0], size=(9, 11)) + rng.normal(0, 0.3, (9, 11))
    h[4, 4] = np.nan
    h[0, 7] = np.nan
    for cs in (1.0, 0.5):
        mesh = dsm_to_mesh(Dsm.from_array(h, cell_size=cs))
        vec = (mesh.normals * mesh.area[:, None]).sum(axis=0)
        valid_area = np.isfinite(h).sum() * cs * cs
        np.testing.assert_allclose(vec, [0.0, 0.0, valid_area], atol=1e-9 * valid_area * 100)
        assert (mesh.kind == SKIRT).any() and (mesh.kind == WALL).any()


def test_nodata_cells_have_no_faces_and_cells_map_back():
    h = np.arange(20.0).reshape(4, 5)
    h[1, 2] = np.nan
    mesh = dsm_to_mesh(Dsm.from_array(h))
    top = mesh.kind == TOP
    assert (mesh.cell[top] != 1 * 5 + 2).all()
    assert np.bincount(mesh.cell[top], minlength=20).tolist() == [2] * 7 + [0] + [2] * 12
    assert (mesh.cell[~top] == -1).all()


def test_a_low_step_on_level_ground_is_a_wall_but_a_slope_foot_is_not():
    """A 2 m garden wall (below the 3.7 m steepness limit) between flat areas becomes a wall; the foot
    and crest of a smooth 45 deg ramp between flat areas stay continuous."""
    h = np.zeros((6, 12))
    h[:, 6:] = 2.0
    mesh = dsm_to_mesh(Dsm.from_array(h))
    walls = mesh.kind == WALL
    assert mesh.area[walls].sum() == pytest.approx(6 * 2.0)
    np.testing.assert_allclose(_top_normals(mesh, h.shape)[..., 2], 1.0)
    ramp = np.tile(np.clip(np.arange(12) - 3.0, 0, 5), (6, 1))  # flat, 45 deg ramp, flat
    mesh = dsm_to_mesh(Dsm.from_array(ramp))
    assert not (mesh.kind == WALL).any()


# ---------------------------------------------------------------------------------------------
# OBJ polygons: triangulation (uhi_sim.scene.triangulate.triangulate_polygon)

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@st.composite
def star_polygons(draw, max_corners=24):
    """A simple polygon (star-shaped about the origin: increasing angles no more than pi apart, random
    radii, some corners on a straight run), turned into a random plane and moved far from the origin:
    (k, 3) float64."""
    k = draw(st.integers(4, max_corners))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * (np.arange(k) + 0.9 * rng.uniform(size=k)) / k  # increasing, every gap < pi
    r = rng.uniform(0.2, 3.0, k)
    pts = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.zeros(k)])
    if k > 5 and draw(st.booleans()):  # a straight corner: the midpoint of its neighbours
        pts[2] = 0.5 * (pts[1] + pts[3])
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    if draw(st.booleans()):
        pts = pts[::-1]  # clockwise
    return pts @ q.T + rng.uniform(-1e5, 1e5, 3)


def _area_vectors(t):
    return 0.5 * np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def _shapes(t):
    """Triangle shape: 1 equilateral, 0 sliver (4 sqrt 3 area / sum of squared sides)."""
    a = np.linalg.norm(_area_vectors(t), axis=1)
    d2 = sum(((t[:, i] - t[:, (i + 1) % 3]) ** 2).sum(axis=1) for i in range(3))
    return 4 * np.sqrt(3) * a / d2


def _best_worst_shape_by_brute_force(p):
    """Every triangulation of the polygon by recursion on the edge (0, k-1); one whose triangles all
    turn the polygon's way tiles it (their signed areas add up to its area). The best worst shape."""
    n = _newell_of(p)

    def all_of(i, j):
        if j - i < 2:
            yield []
            return
        for m in range(i + 1, j):
            for left in all_of(i, m):
                for right in all_of(m, j):
                    yield left + right + [(i, m, j)]

    best = -1.0
    for tris in all_of(0, len(p) - 1):
        t = p[np.array(tris)]
        if (_area_vectors(t) @ n > 1e-12).all():
            best = max(best, float(_shapes(t).min()))
    return best


def _newell_of(p):
    from uhi_sim.scene.triangulate import newell_normal

    n = newell_normal(p)
    return n / np.linalg.norm(n)


def _check_tiling(p, tris):
    assert tris is not None and tris.shape == (len(p) - 2, 3)
    assert sorted(set(tris.ravel())) == list(range(len(p)))
    local = p - p.mean(axis=0)
    unit = _newell_of(local)
    av = _area_vectors(local[tris])
    # every triangle turns the polygon's way, and together they cover exactly its area
    assert (av @ unit >= -1e-9).all()
    area = 0.5 * np.linalg.norm(__import__("uhi_sim.scene.triangulate", fromlist=["newell_normal"]).newell_normal(local))
    assert np.abs(av @ unit).sum() == pytest.approx(area, rel=1e-9)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(p=star_polygons())
def test_triangulation_tiles_a_simple_polygon_and_keeps_its_winding(p):
    from uhi_sim.scene.triangulate import triangulate_polygon

    best = triangulate_polygon(p)
    ears = triangulate_polygon(p, optimal_up_to=0)  # ear clipping, as for polygons of many corners
    _check_tiling(p, best)
    _check_tiling(p, ears)
    # the best-shaped triangulation is at least as good as the ears'
    assert _shapes(p[best]).min() >= _shapes(p[ears]).min() - 1e-9


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(p=star_polygons(max_corners=8))
def test_the_best_shaped_triangulation_is_the_best_of_all(p):
    from uhi_sim.scene.triangulate import triangulate_polygon

    tris = triangulate_polygon(p)
    assert _shapes(p[tris]).min() == pytest.approx(_best_worst_shape_by_brute_force(p), abs=1e-9)


def test_the_bundled_quaternius_tree_gets_no_sliver_it_can_avoid():
    """Its 7 non-convex polygons: the fan covered up to 2.1x their area with triangles turned over;
    ear clipping (first ear) left slivers of shape 0.007 where 0.099 is possible."""
    from uhi_sim.scene.obj import scan_obj

    tree = Path(__file__).resolve().parents[1] / "data" / "trees" / "quaternius" / "Tree1_conv.obj"
    polys = scan_obj(tree).concave
    assert [c.line for c in polys] == [471, 472, 477, 501, 554, 557, 735]
    for c in polys:
        _check_tiling(c.corners, c.triangles)
        if len(c.corners) <= 9:
            assert _shapes(c.corners[c.triangles]).min() == pytest.approx(
                _best_worst_shape_by_brute_force(c.corners), abs=1e-9)


def test_a_polygon_whose_edges_cross_is_not_triangulated():
    from uhi_sim.scene.triangulate import triangulate_polygon

    bow = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [2, 1.5, 0], [1, -1, 0]], float)
    assert triangulate_polygon(bow) is None
    assert triangulate_polygon(bow, optimal_up_to=0) is None
