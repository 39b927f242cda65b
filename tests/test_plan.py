"""The plan decides the renders: counts asserted on real runs (SunViewRenderer frames, EGL)."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner
from scenes import X0, Y0, box_faces, config, write_obj, write_raster

from uhi_sim.cli import cli
from uhi_sim.config import parse_config
from uhi_sim.effects import resolve
from uhi_sim.errors import ConfigError
from uhi_sim.plan import TERRAIN, make_plan
from uhi_sim.prepare import prepare
from uhi_sim.run import run

DAY = {"start": "2026-03-20T00:00:00Z", "end": "2026-03-21T00:00:00Z", "step": "1h"}  # equator: 12 h of sun


@pytest.fixture
def block(tmp_path):
    """A 20 x 20 m plane with one building; a tree OBJ (canopy 'grass' + trunk 'dirt') and a copy."""
    h = np.zeros((20, 20))
    h[2:6, 2:6] = 10.0
    dsm = write_raster(tmp_path / "dsm.tif", h)
    tree = write_obj(tmp_path / "tree.obj", [("grass", box_faces(X0 + 10, X0 + 14, Y0 - 14, Y0 - 10, 3, 6)),
                                             ("dirt", box_faces(X0 + 11.5, X0 + 12.5, Y0 - 12.5, Y0 - 11.5, 0, 3))])
    shutil.copy(tree, tmp_path / "same_tree.obj")
    return tmp_path, dsm, tree, tmp_path / "same_tree.obj"


def _run(tmp, dsm, confs, **extra):
    extra.setdefault("period", DAY)
    cfg = parse_config(config(tmp, dsm, confs, **extra))
    scene = prepare(cfg)
    plan = make_plan(scene)
    summary = run(cfg, progress=False, scene=scene, echo=lambda *a: None)
    assert summary.renders == summary.passes.renders == plan.n_renders  # the plan is what ran
    return plan, summary


def test_night_steps_make_no_renders(block):
    tmp, dsm, _, _ = block
    plan, summary = _run(tmp, dsm, [{"name": "baseline"}])
    assert summary.sun_positions == 24 and summary.sun_up == 12 and summary.renders == 12
    night = {"start": "2026-03-20T20:00:00Z", "end": "2026-03-21T04:00:00Z", "step": "1h"}
    plan, summary = _run(tmp / "night", dsm, [{"name": "baseline"}], period=night)
    assert summary.renders == 0 and plan.n_renders == 0
    with xr.open_dataset(tmp / "night" / "out" / "baseline.nc") as ds:
        assert float(ds["sun_hours"].max()) == 0.0


def test_scene_without_trees_makes_no_tree_draws(block):
    tmp, dsm, _, _ = block
    _, summary = _run(tmp, dsm, [{"name": "baseline"}, {"name": "also_bare"}],
                      effects=["direct", "transmission", "sky"], sky={"directions": 16})
    assert summary.passes.tree_renders == 0 and summary.passes.uploads == 0
    assert summary.renders == 12 + 16  # the DSM alone, once, for both configurations


def test_terrain_only_result_is_computed_once_per_run(block):
    tmp, dsm, tree, _ = block
    confs = [{"name": "a"}, {"name": "trees", "obj": [str(tree)]}, {"name": "b"}, {"name": "c"}]
    plan, summary = _run(tmp, dsm, confs)
    assert list(plan.geometries)[0] == TERRAIN and plan.geometries[TERRAIN].users == ["a", "b", "c"]
    assert summary.renders == 2 * 12
    assert summary.computed == ["a", "trees"] and summary.reused == ["b", "c"]
    values = [xr.open_dataset(tmp / "out" / f"{n}.nc")["direct_irradiation"].values for n in "abc"]
    np.testing.assert_array_equal(values[0], values[1])
    np.testing.assert_array_equal(values[0], values[2])


def test_identical_configuration_is_computed_once(block):
    tmp, dsm, tree, same = block
    confs = [{"name": "baseline"}, {"name": "t1", "obj": [str(tree)]}, {"name": "t2", "obj": [str(same)]}]
    plan, summary = _run(tmp, dsm, confs, effects=["direct", "transmission"])
    # DSM; the tree; its opaque trunk: 3 geometries for 3 configurations, none for t2
    assert len(plan.geometries) == 3 and summary.renders == 3 * 12 and summary.passes.uploads == 2
    assert summary.reused == ["t2"]
    with xr.open_dataset(tmp / "out" / "t1.nc") as a, xr.open_dataset(tmp / "out" / "t2.nc") as b:
        np.testing.assert_array_equal(a["direct_irradiation"].values, b["direct_irradiation"].values)
        assert a.attrs["input_hash"] == b.attrs["input_hash"]


def test_effect_not_asked_makes_no_renders_and_writes_no_variable(block):
    tmp, dsm, tree, _ = block
    confs = [{"name": "baseline"}, {"name": "trees", "obj": [str(tree)]}]
    _, summary = _run(tmp / "d", dsm, confs)
    assert summary.passes.sky_renders == 0 and summary.renders == 2 * 12
    with xr.open_dataset(tmp / "d" / "out" / "trees.nc") as ds:
        assert sorted(v for v in ds.data_vars if v != "spatial_ref") == ["direct_irradiation", "hot_hours_shaded",
                                                                          "sun_hours"]
    _, summary = _run(tmp / "s", dsm, confs, effects=["sky"], sky={"directions": 16})
    assert summary.passes.sun_renders == 0 and summary.renders == 2 * 16
    with xr.open_dataset(tmp / "s" / "out" / "trees.nc") as ds:
        assert sorted(v for v in ds.data_vars if v != "spatial_ref") == ["diffuse_irradiation", "sky_view_factor"]
    assert (tmp / "s" / "out" / "ranking.csv").is_file()
    # asking for a variable turns on what it needs, and only that variable is written
    _, summary = _run(tmp / "g", dsm, confs, sky={"directions": 16},
                      output={"dir": str(tmp / "g" / "out"), "maps": False, "variables": ["global_irradiation"]})
    assert summary.passes.sun_renders == 2 * 12 and summary.passes.sky_renders == 2 * 16
    with xr.open_dataset(tmp / "g" / "out" / "trees.nc") as ds:
        assert [v for v in ds.data_vars if v != "spatial_ref"] == ["global_irradiation"]
        assert ds["global_irradiation"].attrs["units"] == "W h m-2"


def test_resolve_effects(block):
    tmp, dsm, _, _ = block

    def fx(**extra):
        cfg = parse_config(config(tmp, dsm, [{"name": "a"}], **extra))
        return resolve(cfg.effects, cfg.output.variables)

    assert fx().ordered == ("direct",) and fx().variables == ("sun_hours", "direct_irradiation", "hot_hours_shaded")
    assert fx(effects=["global"]).ordered == ("direct", "sky", "global")
    assert fx(effects=["transmission"]).ordered == ("direct", "transmission")
    assert fx(effects=["sky", "transmission"]).ordered == ("transmission", "sky")
    assert "transmitted_irradiation" not in fx(effects=["sky", "transmission"]).variables
    v = fx(output={"variables": ["transmitted_irradiation"]})
    assert v.ordered == ("direct", "transmission") and v.variables == ("transmitted_irradiation",)
    with pytest.raises(ConfigError, match=r"effects\[0\]: Input should be 'direct', 'transmission', 'sky', 'global', "
                       r"'reflected', 'longwave', 'surface_temperature', 'tmrt' or 'utci'"):
        fx(effects=["diffuse"])
    # the thermal effects close over each other and over the shortwave they absorb
    for asked in (["longwave"], ["reflected", "surface_temperature"]):
        t = resolve(asked)
        assert t.ordered == ("direct", "sky", "reflected", "longwave", "surface_temperature")
    assert resolve(["reflected"]).ordered == ("direct", "sky", "reflected")
    assert resolve(["direct"], ["surface_temperature_max"]).variables == ("surface_temperature_max",)
    # ... and need the air: a clear-sky run asking for one is refused, naming the key
    with pytest.raises(ConfigError, match=r"irradiance.model: the thermal effect 'reflected' needs air temperature"):
        fx(effects=["reflected"])
    with pytest.raises(ConfigError, match=r"irradiance.model: the thermal effect 'surface_temperature'"):
        fx(output={"variables": ["surface_temperature_mean"]})
    with pytest.raises(ConfigError, match=r"output.variables\[0\]: Input should be 'sun_hours'"):
        fx(output={"variables": ["shade"]})
    with pytest.raises(ConfigError, match=r"sky.directions: Input should be greater than or equal to 4"):
        fx(sky={"directions": 2})


def test_plan_command_prints_passes_and_an_estimate(block):
    tmp, dsm, tree, _ = block
    import yaml

    data = config(tmp, dsm, [{"name": "baseline"}, {"name": "trees", "obj": [str(tree)]}], period=DAY,
                  effects=["direct", "transmission", "sky"], sky={"directions": 16})
    path = tmp / "run.yaml"
    path.write_text(yaml.safe_dump(data))
    res = CliRunner().invoke(cli, ["plan", str(path)])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "1. terrain" in out and "2. trees" in out and "3. trees (opaque parts)" in out
    assert "renders: 84 (36 sun + 48 sky), tree uploads: 2" in out
    assert "12 night steps" in out and "estimated time:" in out
    assert "passes (render.order: configuration-major;" in out
    assert re.search(r"then \d sun views of the run's loop \(configuration-major, strategy orphan\) over its "
                     r"geometries: [\d.]+ s, [\d.]+x the DSM-only fit", out), out
    assert not (tmp / "out").exists()  # nothing was run
    res = CliRunner().invoke(cli, ["plan", "--no-calibrate", str(path)])
    assert res.exit_code == 0 and "estimated time" not in res.output


def test_plan_command_says_how_a_time_major_loop_runs(block):
    tmp, dsm, tree, _ = block
    import yaml

    for share, want in ((False, "each sun view renders every geometry in turn"),
                        (True, "the DSM drawn once per sun view, each configuration over a copy of it")):
        data = config(tmp, dsm, [{"name": "baseline"}, {"name": "trees", "obj": [str(tree)]}], period=DAY,
                      render={"order": "time-major", "share_static": share})
        path = tmp / "tm.yaml"
        path.write_text(yaml.safe_dump(data))
        res = CliRunner().invoke(cli, ["plan", "--no-calibrate", str(path)])
        assert res.exit_code == 0, res.output
        assert f"geometries (render.order: time-major, all uploaded first; {want}" in res.output, res.output
        assert "passes (render.order: configuration-major" not in res.output


def test_the_estimate_scales_the_dsm_fit_by_the_pilot(block, monkeypatch):
    """Without tree faces the estimate is the DSM-only fit; with them a pilot runs the run's own loop
    (its order and shared static scene) over every geometry, and the fit is scaled by what it took."""
    from uhi_sim import estimate
    from uhi_sim.estimate import Calibration, calibrate, render_pixels

    tmp, dsm, tree, _ = block
    seen = []
    real = estimate.execute

    def spy(plan, *a, **k):
        seen.append((len(plan.geometries), len(plan.sky_directions), k.get("order"), k.get("share_static")))
        return real(plan, *a, **k)

    monkeypatch.setattr(estimate, "execute", spy)  # the loop the pilot runs
    data = config(tmp, dsm, [{"name": "baseline"}, {"name": "trees", "obj": [str(tree)]}], period=DAY,
                  render={"order": "time-major", "share_static": True})
    scene = prepare(parse_config(data))
    plan = make_plan(scene)
    cal = calibrate(scene, plan)
    # a warm-up draw of one tree geometry, then the pilot: both geometries, 3 views, the run's loop
    assert seen == [(1, 1, "time-major", True), (2, 3, "time-major", True)]
    assert cal.pilot_s > 0 and cal.pilot_views == 3
    px = render_pixels(plan, scene.config.render.pixel_size)
    model = len(px) * cal.fixed + cal.per_pixel * px.sum()
    assert cal.estimate(plan, scene.config.render.pixel_size) == pytest.approx(
        cal.pilot_factor * model + cal.pilot_upload_s, rel=1e-12)
    bare = Calibration(0.01, 2e-9, 0.5, "x", 3)
    assert bare.estimate(plan, 1.0) == pytest.approx(len(px) * 0.01 + 2e-9 * render_pixels(plan, 1.0).sum()
                                                     + 0.5 * plan.n_uploads, rel=1e-12)
    seen.clear()
    no_trees = prepare(parse_config(config(tmp, dsm, [{"name": "baseline"}], period=DAY)))
    assert calibrate(no_trees, make_plan(no_trees)).pilot_s is None and not seen
