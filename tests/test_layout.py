"""GPU vertex layout and back-face culling of closed tree meshes (render/buffers.py, scene/mesh.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uhi_sim.render.buffers import VERTEX_DTYPE, laid_out_vertices, provoking_layout
from uhi_sim.scene.mesh import TREE, TriangleMesh
from uhi_sim.scene.treeset import TreeSet

CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
#: outward (counter-clockwise seen from outside)
CUBE_F = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
                   [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])


def mesh(v, f) -> TriangleMesh:
    n = len(f)
    return TriangleMesh(np.asarray(v, float), np.asarray(f), np.full(n, TREE, np.uint8), np.full(n, -1))


def test_closed_outward_cube_inverted_open_and_leaf():
    assert mesh(CUBE_V, CUBE_F).closed_outward
    assert not mesh(CUBE_V, CUBE_F[:, ::-1]).closed_outward  # normals inward: culling would be wrong
    assert not mesh(CUBE_V, CUBE_F[:-1]).closed_outward  # a hole: back faces can be seen through it
    assert mesh(CUBE_V, [[0, 1, 2], [0, 2, 1]]).closed_outward  # a two-sided leaf: one side always faces the sun
    # two cubes, one of them inward: the inward part forbids culling
    two = np.vstack([CUBE_V, CUBE_V + 3.0])
    assert mesh(two, np.vstack([CUBE_F, CUBE_F + 8])).closed_outward
    assert not mesh(two, np.vstack([CUBE_F, CUBE_F[:, ::-1] + 8])).closed_outward


def test_closed_outward_welds_split_vertices():
    """An OBJ often repeats a position per face (split normals/UVs): still closed."""
    tri = CUBE_V[CUBE_F].reshape(-1, 3)
    assert mesh(tri, np.arange(len(tri)).reshape(-1, 3)).closed_outward


def test_bundled_tree_models_are_closed():
    from pathlib import Path

    from uhi_sim.scene.instances import read_tree_model

    root = Path(__file__).resolve().parents[1] / "data" / "trees"
    for path in sorted(root.glob("*/*.obj")):
        assert read_tree_model(path, "y").mesh.closed_outward, path


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(3, 30), st.integers(0, 2**31 - 1))
def test_provoking_layout_keeps_triangles_and_gives_each_face_its_own_last_vertex(n_faces, n_vertices, seed):
    rng = np.random.default_rng(seed)
    pos = rng.integers(0, 4, (n_vertices, 3)).astype(np.float32)  # repeated positions on purpose
    faces = np.array([rng.choice(n_vertices, 3, replace=False) for _ in range(n_faces)])
    source, laid = provoking_layout(faces, pos)
    assert len(np.unique(laid[:, 2])) == n_faces  # distinct provoking vertices
    assert len(source) <= n_vertices + n_faces
    # each face is a cyclic rotation of itself: same corners, same winding
    new = source[laid]
    for f, g in zip(faces, new):
        assert any(np.array_equal(np.roll(f, r), g) for r in range(3))
    # the order depends on positions only: two faces over the same three distinct points, in the same
    # cyclic order, get the same corner sequence (so they rasterise to bit-identical depths)
    corners = pos[new]
    for i in range(n_faces):
        pi = pos[faces[i]]
        if len({tuple(p) for p in pi}) < 3:
            continue  # degenerate: no area, no pixel
        for j in range(i):
            if any(np.array_equal(np.roll(pi, r, axis=0), pos[faces[j]]) for r in range(3)):
                np.testing.assert_array_equal(corners[i], corners[j])
    verts, idx = laid_out_vertices(pos, faces, face_base=5)
    assert verts.dtype == VERTEX_DTYPE
    np.testing.assert_array_equal(verts["face"][idx.reshape(-1, 3)[:, 2]], 5 + np.arange(n_faces))
    np.testing.assert_array_equal(verts["p"][idx.reshape(-1, 3)], corners)


def test_culled_trees_render_the_same_sun_as_two_sided_ones(ctx):
    """Culling a closed mesh's back faces changes no lit fraction of a sun-facing face."""
    import uhi_sim.render.buffers as buffers
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.scene.dsm import Dsm
    from uhi_sim.scene.mesh import dsm_to_mesh
    from uhi_sim.sun import sun_vectors

    dsm = Dsm(np.full((20, 20), 10.0), 0.0, 20.0, 1.0)
    terrain = dsm_to_mesh(dsm)
    boxes = [CUBE_V * [2, 2, 3] + [4 + 6 * i, 6, 10] for i in range(2)]
    trees = mesh(np.vstack(boxes), np.vstack([CUBE_F, CUBE_F + 8]))
    origin = np.array([10.0, 10.0, 10.0])
    sun = sun_vectors(200.0, 35.0)
    faces_all = TriangleMesh.concatenate([terrain, trees])
    facing = faces_all.normals @ sun > 0
    out = {}
    real = buffers.closed_draw
    try:
        for cull in (True, False):
            buffers.closed_draw = (lambda *a: False) if not cull else real
            with SunViewEngine(terrain, origin, RenderSettings(0.1), ctx=ctx) as gl:
                gl.load(TreeSet(trees))
                assert gl.store.dynamic_draws[0].cull == cull
                c = gl.render(sun, gl.geometry_box(TreeSet(trees)))
                out[cull] = np.where(c.total[1:] > 0, c.visible[1:] / np.maximum(c.total[1:], 1), 0.0)
    finally:
        buffers.closed_draw = real
    np.testing.assert_array_equal(out[True][facing], out[False][facing])
    assert (out[True][facing] > 0.99).sum() > 100  # most of the open ground is lit


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 12), st.floats(0.2, 6.0), st.integers(0, 2**31 - 1))
def test_bin_sums_equal_step_by_step_sums(m, spread_deg, seed):
    """BeamSums.add_bin == BeamSums.add per step with the bin's lit fraction and each step's own n.s
    (the hot-hours sun too, each step with its own share of the window)."""
    from uhi_sim.effects.direct import BeamSums
    from uhi_sim.sun import sun_vectors

    rng = np.random.default_rng(seed)
    n = 400
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    az, el = rng.uniform(0, 360), rng.uniform(5, 80)
    dirs = sun_vectors(az + rng.uniform(-spread_deg, spread_deg, m), el + rng.uniform(-spread_deg, spread_deg, m))
    rep = dirs.mean(axis=0)
    rep /= np.linalg.norm(rep)
    cos_rep = normals @ rep
    lit = np.where(cos_rep > 0, rng.uniform(0, 1, n), 0.0)
    hours, beam = rng.uniform(0.5, 1, m), rng.uniform(100, 900, m)
    weights = {"beam": np.ones(m), "tau": rng.uniform(0, 1, m)}
    hot = hours * rng.choice([0.0, 0.4, 1.0], m)
    a, b = BeamSums.zeros(n, weights, hot=True), BeamSums.zeros(n, weights, hot=True)
    scratch = np.empty(n)
    a.add_bin(lit, cos_rep, normals, rep, dirs, hours, beam, weights, scratch, hot)
    for i in range(m):
        c = normals @ dirs[i]
        b.add(lit * (c > 0), c, hours[i], beam[i], {k: w[i] for k, w in weights.items()}, scratch, hot_hours=hot[i])
    np.testing.assert_allclose(a.sun_hours, b.sun_hours, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(a.hot_sun, b.hot_sun, rtol=1e-12, atol=1e-9)
    for k in weights:
        np.testing.assert_allclose(a.direct[k], b.direct[k], rtol=1e-12, atol=1e-7)
