"""The GL sun-view path against the independent Embree reference on synthetic scenes with trees.

Bars (issue #3), at the default render settings (pixel 0.5 m, refine 4 below 1 px), over a day of
sun positions: per-face sunlit fraction over the day within 0.02 (mean absolute difference), total
direct irradiation within 1 %, and the same for faces smaller than a pixel on their own.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("embreex")

from uhi_sim.config import Render  # noqa: E402
from uhi_sim.sun import SiteInfo, solar_path  # noqa: E402
from uhi_sim.validation.compare import compare, format_rows  # noqa: E402
from uhi_sim.validation.scenes import synthetic_scene  # noqa: E402

SITE = SiteInfo(55.0, 13.0, 10.0)


def day(step: str):
    p = solar_path("2026-04-20T00:00Z", "2026-04-21T00:00Z", step, SITE)
    return p.directions()[p.up], p.dni[p.up], p.hours[p.up]


@pytest.fixture(scope="module")
def small():
    """60 m scene, 4 buildings, 40 trees (22,400 tree faces), every 2 h of a day, 16 rays per face."""
    scene = synthetic_scene(size=60, n_trees=40, n_buildings=4, seed=0)
    dirs, dni, hours = day("2h")
    return scene, dirs, dni, hours, compare(scene.terrain, scene.trees, scene.origin, dirs, dni, hours, samples=16)


def rows_of(c):
    return {r["subset"]: r for r in c.table()}


def test_scene_is_deterministic_and_has_what_it_says():
    a = synthetic_scene(size=60, n_trees=40, n_buildings=4, seed=0)
    b = synthetic_scene(size=60, n_trees=40, n_buildings=4, seed=0)
    np.testing.assert_array_equal(a.dsm.heights, b.dsm.heights)
    np.testing.assert_array_equal(a.trees.vertices, b.trees.vertices)
    assert a.trees.n_faces == 40 * 560
    assert np.ptp(a.ground) > 1.0  # hilly
    assert (a.dsm.heights - a.ground).max() > 6.0  # buildings
    # trees stand on the ground, their trunks a little into it
    assert a.trees.vertices[:, 2].min() < a.ground.max()


def test_gl_agrees_with_embree_over_a_day(small):
    scene, dirs, dni, hours, c = small
    print("\n" + format_rows(c.table()))
    r = rows_of(c)
    for subset in ("all faces", "faces < 1 px"):
        assert r[subset]["mae"] <= 0.02, subset  # sun position by sun position
        assert r[subset]["mae_daily"] <= 0.02, subset  # each face over the day
        assert abs(r[subset]["direct_rel"]) <= 0.01, subset
    assert r["faces < 1 px"]["pairs"] > 5000


def test_refinement_is_what_keeps_subpixel_faces(small):
    """Without the finer view, faces under a pixel drift from the reference (the method's fix)."""
    scene, dirs, dni, hours, c = small
    off = compare(scene.terrain, scene.trees, scene.origin, dirs, dni, hours, Render(refine=1), ref=c.ref)
    before, after = rows_of(off)["faces < 1 px"], rows_of(c)["faces < 1 px"]
    assert before["mae"] > 1.5 * after["mae"]
    assert off.times["refined_faces"] == 0 and c.times["refined_faces"] > 0


@pytest.mark.slow
def test_gl_agrees_with_embree_realistic_scene():
    """120 m, 8 buildings, 300 trees (168,000 tree faces), hourly through a day, 64 rays per face."""
    scene = synthetic_scene(size=120, n_trees=300, seed=0)
    dirs, dni, hours = day("1h")
    c = compare(scene.terrain, scene.trees, scene.origin, dirs, dni, hours, samples=64)
    print("\n" + format_rows(c.table()))
    r = rows_of(c)
    for subset in ("all faces", "faces < 1 px"):
        assert r[subset]["mae"] <= 0.02, subset
        assert r[subset]["mae_daily"] <= 0.02, subset
        assert abs(r[subset]["direct_rel"]) <= 0.01, subset


def test_runs_without_face_output_refine_only_top_faces(small):
    """Cell values come from the DSM's top faces only: without output.faces the trees are not refined
    (they still occlude), and the top faces come out exactly as with every face refined."""
    from uhi_sim.scene.mesh import TOP
    from uhi_sim.validation.compare import gl_lit

    scene, dirs, dni, hours, c = small
    top = np.flatnonzero(scene.terrain.kind == TOP)
    lit, times = gl_lit(scene.terrain, scene.trees, scene.origin, dirs, Render(), faces=top, all_faces=False)
    assert times["refined_faces"] < c.times["refined_faces"] / 10
    np.testing.assert_array_equal(lit, c.gl[:, top])
