"""Render tests on the real EGL context: exact face ids and counts on tiny scenes."""

from __future__ import annotations

import numpy as np
import pytest

from uhi_sim.exposure import lit_fraction
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.render.projection import GRID_ANGLE, ViewBasis, fit_view
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TOP, dsm_to_mesh, empty_mesh
from uhi_sim.scene.obj import mesh_from_triangles
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import sun_vectors


def _render(ctx, dsm, trees=None, sun=(0.0, 90.0), pixel=0.5, grid_angle=0.0):
    mesh = dsm_to_mesh(dsm)
    origin = np.array([*dsm.centre, float(np.nanmean(dsm.heights))])
    trees = TreeSet(trees if trees is not None else empty_mesh())
    with SunViewEngine(mesh, origin, RenderSettings(pixel, grid_angle=grid_angle), ctx=ctx) as gl:
        gl.load(trees)
        s = sun_vectors(*sun)
        counts = gl.render(s, gl.geometry_box(trees))
        imap = gl.renderer.last_index_map(counts.view.tiles[-1])
        return dict(mesh=mesh, counts=counts, index_map=imap, s=s, store=gl.store)


def test_zenith_index_map_exact_face_ids(ctx):
    """A flat 2x2-cell DSM seen from the zenith at 0.5 m pixels, pixel grid aligned with the DSM's:
    each cell's 2x2 pixel block holds exactly that cell's two TOP face ids (+1), the margin is
    background (0)."""
    dsm = Dsm.from_array(np.zeros((2, 2)), x0=0.0, y0=2.0, cell_size=1.0)
    out = _render(ctx, dsm)
    mesh, imap = out["mesh"], out["index_map"]
    ids = np.flatnonzero(mesh.kind == TOP)
    assert set(np.unique(imap)) - {0} == set(ids + 1)
    # find the block: rows/cols that contain any face
    rows = np.flatnonzero((imap > 0).any(axis=1))
    cols = np.flatnonzero((imap > 0).any(axis=0))
    assert len(rows) == 4 and len(cols) == 4  # 2 m at 0.5 m
    block = imap[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    assert (block > 0).all()
    for r in range(2):
        for c in range(2):
            cell = r * 2 + c
            expected = set(np.flatnonzero(mesh.cell == cell) + 1)
            got = set(np.unique(block[2 * r:2 * r + 2, 2 * c:2 * c + 2]))
            assert got == expected, (r, c, got, expected)
    # unshaded: every fragment of a face is visible, so lit fraction is exactly 1
    c = out["counts"]
    np.testing.assert_array_equal(c.visible[ids + 1], c.total[ids + 1])
    assert c.visible[ids + 1].sum() == 16


def test_tree_ids_are_offset_past_the_terrain(ctx):
    """A tree face drawn over the terrain carries an id past every terrain face."""
    dsm = Dsm.from_array(np.zeros((4, 4)), x0=0.0, y0=4.0)
    tri = np.array([[[1.0, 1.0, 2.0], [3.0, 1.0, 2.0], [1.0, 3.0, 2.0]]])
    trees = mesh_from_triangles(tri)
    out = _render(ctx, dsm, trees)
    n_terrain = out["mesh"].n_faces
    ids = np.unique(out["index_map"])
    assert n_terrain + 1 in ids
    assert ids.max() == n_terrain + 1
    c = out["counts"]
    assert c.visible[n_terrain + 1] == c.total[n_terrain + 1] > 0


def test_occluded_face_counts_all_fragments_but_shows_none(ctx):
    """A ground face under an opaque plate: its fragments are counted, none is visible."""
    dsm = Dsm.from_array(np.zeros((6, 6)), x0=0.0, y0=6.0)
    plate = np.array([[[0.0, 0.0, 3.0], [6.0, 0.0, 3.0], [6.0, 6.0, 3.0]],
                      [[0.0, 0.0, 3.0], [6.0, 6.0, 3.0], [0.0, 6.0, 3.0]]])
    out = _render(ctx, dsm, mesh_from_triangles(plate))
    mesh, c = out["mesh"], out["counts"]
    top = np.flatnonzero(mesh.kind == TOP) + 1
    assert (c.total[top] > 0).all()
    assert (c.visible[top] == 0).all()
    cos = np.concatenate([mesh.normals, np.tile([0, 0, 1.0], (2, 1))]) @ out["s"]
    lit = lit_fraction(c.visible[1:], c.total[1:], c.probe[1:], cos)
    assert (lit[top - 1] == 0).all()
    assert (lit[-2:] == 1).all()


def test_low_sun_keeps_ground_pixels():
    """The anisotropic scale keeps about (cell / pixel)^2 pixels per ground cell at any elevation."""
    lo, hi = np.array([-10.0, -10.0, 0.0]), np.array([10.0, 10.0, 0.0])
    for angle in (0.0, GRID_ANGLE):
        for az in (180.0, 200.0, 90.0):
            ref = fit_view(lo, hi, sun_vectors(az, 60.0), 0.5, 1 << 20, angle)
            for el in (30.0, 3.0, 0.5):
                v = fit_view(lo, hi, sun_vectors(az, el), 0.5, 1 << 20, angle)
                assert (v.width, v.height) == (ref.width, ref.height), (az, el)
    assert fit_view(lo, hi, sun_vectors(180.0, 3.0), 0.5, 1 << 20, 0.0).pixels == 43 * 43


def test_view_basis_is_orthonormal_and_right_handed():
    for az, el in ((0, 45), (90, 10), (225, 3), (10, 89.9), (0, 90)):
        b = ViewBasis.from_sun(sun_vectors(az, el))
        m = np.stack([b.u, b.w, b.s])
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)
        assert b.u[2] == 0.0


def _block_under_a_low_sun():
    """A 6 m block on 20 x 20 m of flat ground, its local origin, and a sun at 20 deg from the south-east."""
    h = np.zeros((20, 20))
    h[8:12, 8:12] = 6.0
    dsm = Dsm.from_array(h)
    return dsm_to_mesh(dsm), np.array([*dsm.centre, 0.0]), sun_vectors(135.0, 20.0)


def test_tiled_view_counts_match_untiled(ctx):
    """Splitting a sun view into tiles changes no count."""
    mesh, origin, s = _block_under_a_low_sun()
    res = []
    for tile in (4096, 64):
        with SunViewEngine(mesh, origin, RenderSettings(0.5, max_tile=tile), ctx=ctx) as gl:
            gl.load(TreeSet(empty_mesh()))
            c = gl.render(s, gl.geometry_box())
            res.append((c.visible.copy(), c.total.copy(), len(c.view.tiles)))
    assert res[0][2] == 1 and res[1][2] > 1
    # the same pixels, up to pixel centres lying exactly on a shared edge (a tie broken by rounding)
    assert res[0][0].sum() == res[1][0].sum()
    assert res[0][1].sum() == res[1][1].sum()
    assert np.abs(res[0][0] - res[1][0].astype(np.int64)).max() <= 1
    assert (res[0][0] != res[1][0]).mean() < 0.01
    np.testing.assert_array_equal(res[1][0][1:] <= res[1][1][1:], True)


def test_engine_borrows_a_given_context_and_releases_its_own(ctx):
    """A given context outlives the engine (the test's session context); without one the engine makes
    its own through uhi_sim.render.context and releases it on exit, and an error inside the ``with``
    still releases everything."""
    dsm = Dsm.from_array(np.zeros((4, 4)))
    mesh = dsm_to_mesh(dsm)
    origin = np.array([*dsm.centre, 0.0])
    with SunViewEngine(mesh, origin, RenderSettings(0.5), ctx=ctx) as gl:
        assert gl.ctx is ctx and "OpenGL" in gl.describe()
        gl.load(TreeSet(empty_mesh()))
        assert gl.render(sun_vectors(180.0, 60.0), gl.geometry_box()).total[1:].sum() > 0
    assert ctx.error == "GL_NO_ERROR" and ctx.info["GL_RENDERER"]  # still usable
    own = None
    with pytest.raises(RuntimeError, match="inside"):
        with SunViewEngine(mesh, origin, RenderSettings(0.5)) as gl:
            own = gl.ctx
            assert own is not ctx
            raise RuntimeError("inside")
    assert gl.ctx is None and gl.store is None and gl.renderer is None
    with pytest.raises(Exception):  # released: moderngl refuses a released context
        _ = own.info
    with pytest.raises(ValueError, match=r"unknown strategy 'mapped'; choose one of orphan, subdata"):
        SunViewEngine(mesh, origin, RenderSettings(0.5), "mapped", ctx=ctx)


def test_profiling_times_each_pass_and_changes_no_count(ctx):
    """``profile=True`` waits for the device after each pass (the pass times are their own): the
    counts are the bits of the production path, which waits only at the readback."""
    mesh, origin, s = _block_under_a_low_sun()
    out = {}
    for profile in (False, True):
        with SunViewEngine(mesh, origin, RenderSettings(0.5, 64, refine=4), profile=profile, ctx=ctx) as gl:
            gl.load(TreeSet(empty_mesh()))
            c = gl.render(s, gl.geometry_box())
            out[profile] = [a.copy() for a in (c.visible, c.total, c.probe)]
            assert gl.times.profiled is profile and ("each pass waited for" in gl.times.measured) is profile
            assert gl.times.frames == 1 and gl.times.readback > 0
    for a, b in zip(out[False], out[True]):
        np.testing.assert_array_equal(a, b)
