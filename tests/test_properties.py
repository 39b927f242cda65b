"""Property tests (hypothesis) of the whole GL path on small random scenes.

Translating the scene changes nothing; removing an occluder never lowers any face's exposure; a
period split in two sums to the whole; adding a configuration does not change the others; the
serial result is bitwise reproducible. Examples are few (each one renders) and deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scene_helpers import box, run_config, run_values, trees, write_dsm, write_obj
from uhi_sim.config import Render
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TriangleMesh, dsm_to_mesh
from uhi_sim.sun import sun_vectors
from uhi_sim.validation.compare import gl_lit
from uhi_sim.validation.scenes import scene_origin

N = 24  # [cells] side of the random DSMs (1 m cells)
SETTINGS = settings(max_examples=4, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module")
def gl():
    from uhi_sim.render.context import gl_context

    with gl_context() as ctx:
        yield ctx
        assert ctx.error == "GL_NO_ERROR"


@st.composite
def scenes(draw):
    """(heights (N, N), tree boxes [(x0, x1, y0, y1, z0, z1)] in DSM-local metres, sun (2, 3))."""
    h = np.full((N, N), 2.0)
    r0, c0 = draw(st.integers(2, 14)), draw(st.integers(2, 14))
    dr, dc = draw(st.integers(2, 7)), draw(st.integers(2, 7))
    top = draw(st.floats(6.0, 14.0))
    h[r0:r0 + dr, c0:c0 + dc] = top
    boxes = []
    for _ in range(draw(st.integers(1, 3))):
        x, y = draw(st.floats(2.0, N - 4.0)), draw(st.floats(2.0, N - 4.0))
        w, z1 = draw(st.floats(0.3, 2.5)), draw(st.floats(3.0, top - 0.5))
        boxes.append((x, x + w, -y - w, -y, 2.0 + draw(st.floats(0.0, 1.0)), z1))
    az = draw(st.lists(st.floats(0.0, 359.0), min_size=2, max_size=2))
    el = draw(st.lists(st.floats(5.0, 70.0), min_size=2, max_size=2))
    return h, boxes, sun_vectors(az, el)


def build(h, boxes, x0=0.0, y0=0.0):
    dsm = Dsm.from_array(h, x0=x0, y0=y0)
    tr = [trees(box(a + x0, b + x0, c + y0, d + y0, e, f)) for a, b, c, d, e, f in boxes]
    return dsm, dsm_to_mesh(dsm), tr


def lit_of(ctx, dsm, terrain, tree_meshes, dirs):
    t = TriangleMesh.concatenate(tree_meshes) if tree_meshes else TriangleMesh.concatenate([])
    return gl_lit(terrain, t, scene_origin(dsm), dirs, Render(), ctx=ctx)[0]


@SETTINGS
@given(scene=scenes(), dx=st.integers(-10_000_000, 10_000_000), dy=st.integers(0, 10_000_000))
def test_translating_the_scene_changes_nothing(gl, scene, dx, dy):
    h, boxes, dirs = scene
    a = lit_of(gl, *build(h, boxes, 1000.0, 2000.0 + N), dirs)
    b = lit_of(gl, *build(h, boxes, 1000.0 + dx, 2000.0 + N + dy), dirs)
    assert np.abs(a - b).max() <= 1e-6


@SETTINGS
@given(scene=scenes(), which=st.integers(0, 2))
def test_removing_an_occluder_never_lowers_exposure(gl, scene, which):
    h, boxes, dirs = scene
    dsm, terrain, tr = build(h, boxes, 0.0, float(N))
    which = which % len(tr)
    before = lit_of(gl, dsm, terrain, tr, dirs)
    after = lit_of(gl, dsm, terrain, tr[:which] + tr[which + 1:], dirs)
    n = [m.n_faces for m in tr]
    keep = np.ones(before.shape[1], bool)
    start = terrain.n_faces + sum(n[:which])
    keep[start:start + n[which]] = False
    assert (after >= before[:, keep] - 1e-12).all()


@SETTINGS
@given(split=st.integers(1, 23), seed=st.integers(0, 2**16))
def test_a_period_split_in_two_sums_to_the_whole(tmp_path_factory, split, seed):
    """Per-face float64 sums of [t0, t2) equal those of [t0, t1) plus [t1, t2)."""
    from uhi_sim.prepare import prepare
    from uhi_sim.simulate import compute_configuration
    from uhi_sim.render.context import gl_context
    from uhi_sim.render.engine import RenderSettings, SunViewEngine

    tmp = tmp_path_factory.mktemp("split")
    rng = np.random.default_rng(seed)
    h = 2.0 + rng.random((N, N))
    h[8:14, 9:12] = 11.0
    dsm = write_dsm(tmp / "dsm.tif", h, epsg=None)
    t0 = np.datetime64("2026-05-01T00:00")
    t1, t2 = t0 + np.timedelta64(split, "h"), t0 + np.timedelta64(24, "h")
    sums = []
    with gl_context() as ctx:
        for a, b in ((t0, t2), (t0, t1), (t1, t2)):
            cfg = run_config(tmp, dsm, [{"name": "bare"}], site=SITE,
                             period={"start": f"{a}Z", "end": f"{b}Z", "step": "1h"})
            scene = prepare(cfg)
            settings = RenderSettings(cfg.render.pixel_size, refine=cfg.render.refine)
            with SunViewEngine(scene.terrain, scene.origin, settings, ctx=ctx) as gl:
                sums.append(compute_configuration(gl, scene, scene.trees["bare"]))
    whole, first, second = sums
    np.testing.assert_allclose(whole.sun_hours, first.sun_hours + second.sun_hours, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(whole.direct, first.direct + second.direct, rtol=1e-12, atol=1e-9)


SITE = {"latitude": 50.0, "longitude": 8.0}


def _files(tmp_path_factory, label, scene):
    """(folder, DSM file, OBJ with the first tree box, OBJ with the others) of a random scene."""
    h, boxes, _ = scene
    tmp = tmp_path_factory.mktemp(label)
    dsm = write_dsm(tmp / "dsm.tif", h, x0=0.0, y0=0.0, epsg=None)  # the boxes' frame: y = 0 the north edge
    a = write_obj(tmp / "a.obj", np.concatenate([box(*b) for b in boxes[:1]]))
    b = write_obj(tmp / "b.obj", np.concatenate([box(*b) for b in (boxes[1:] or boxes[:1])]))
    return tmp, dsm, a, b


def _assert_identical(x: dict, y: dict, names) -> None:
    for name in names:
        for var in ("sun_hours", "direct_irradiation"):
            assert x[name][var].tobytes() == y[name][var].tobytes(), (name, var)


@SETTINGS
@given(scene=scenes())
def test_adding_a_configuration_changes_no_other(tmp_path_factory, scene):
    tmp, dsm, a, b = _files(tmp_path_factory, "add", scene)
    design = {"positions": [{"azimuth": 150.0, "elevation": 40.0}, {"azimuth": 240.0, "elevation": 15.0}]}
    two = [{"name": "bare"}, {"name": "a", "obj": [str(a)]}]
    three = two + [{"name": "b", "obj": [str(b)]}]
    v2 = run_values(run_config(tmp, dsm, two, out="two", sun=design, site=SITE))
    v3 = run_values(run_config(tmp, dsm, three, out="three", sun=design, site=SITE))
    _assert_identical(v2, v3, ("bare", "a"))


@SETTINGS
@given(scene=scenes())
def test_serial_result_is_bitwise_reproducible(tmp_path_factory, scene):
    tmp, dsm, a, b = _files(tmp_path_factory, "repro", scene)
    confs = [{"name": "bare"}, {"name": "a", "obj": [str(a)]}, {"name": "b", "obj": [str(b)]}]
    period = {"start": "2026-06-01T04:00Z", "end": "2026-06-01T20:00Z", "step": "2h"}
    first, second = (run_values(run_config(tmp, dsm, confs, out=f"run{i}", period=period, site=SITE))
                     for i in range(2))
    _assert_identical(first, second, ("bare", "a", "b"))
