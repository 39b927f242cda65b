"""Nothing silently wrong: inputs that still run get a warning (exit 0) that names what is affected
and the fix; polygons are triangulated, not rejected; the grid's convergence is corrected for."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml
from click.testing import CliRunner

from _builders import X0, Y0, box_obj_text, dsm_file, small_project, write_config
from uhi_sim.cli import cli as cli_group
from uhi_sim.config import load_config
from uhi_sim.plan import plan_views
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.scene.obj import read_obj


def validate(cfg: Path):
    """``uhi-sim validate CFG`` in-process: (stdout, the warning lines)."""
    result = CliRunner().invoke(cli_group, ["validate", str(cfg)])
    assert result.exit_code == 0, result.output
    warnings = [ln.removeprefix("uhi-sim: warning: ") for ln in result.stderr.splitlines() if ln.strip()]
    assert all(ln.startswith(("uhi-sim: warning: ",)) for ln in result.stderr.splitlines() if ln.strip())
    return result.stdout, warnings


def _edit(cfg_path: Path, change) -> Path:
    cfg = yaml.safe_load(cfg_path.read_text())
    change(cfg)
    return write_config(cfg_path, cfg)


def test_plain_project_warns_about_nodata_and_grid_north_only(tmp_path):
    out, warnings = validate(small_project(tmp_path))
    assert "OK" in out and "2 warning(s)" in out
    assert warnings[0] == ("DSM: 1 nodata cells (0.1%) are holes: no geometry, no shadow, NaN in the results")
    assert re.fullmatch(r"grid north differs from true north by -1\.\d\d deg at the site; sun azimuths are turned "
                        r"into the grid's frame", warnings[1])


def test_missing_material_library_is_a_warning(tmp_path):
    cfg = small_project(tmp_path)
    (tmp_path / "t1.obj").write_text(box_obj_text(X0 + 3, X0 + 6, Y0 - 30, Y0 - 26, 502, 506, mtllib="nope.mtl"))
    out, warnings = validate(cfg)
    assert "(12 tree faces)" in out
    (w,) = [w for w in warnings if "material library" in w]
    assert re.search(r"t1\.obj:1: material library 'nope\.mtl' not found next to the OBJ; faces keep their usemtl "
                     r"names", w)
    assert read_obj(tmp_path / "t1.obj", warn=lambda m: None).material_names == ["leaves"]


def test_polygons_are_triangulated_not_rejected(tmp_path):
    box = tmp_path / "box.obj"
    box.write_text(box_obj_text(0, 3, 0, 4, 0, 5))
    mesh = read_obj(box)
    assert mesh.n_faces == 12  # 6 quads -> 12 triangles
    assert mesh.area.sum() == pytest.approx(2 * (3 * 4 + 3 * 5 + 4 * 5))
    # negative (relative) indices are valid OBJ and give the same mesh
    rel = tmp_path / "rel.obj"
    rel.write_text(box_obj_text(0, 3, 0, 4, 0, 5, relative=True))
    mr = read_obj(rel)
    np.testing.assert_array_equal(mr.triangles, mesh.triangles)
    # a pentagon and a hexagon (regular, convex): k - 2 triangles each, the polygon's area
    poly = tmp_path / "poly.obj"
    lines = []
    for k, z in ((5, 0.0), (6, 1.0)):
        lines += [f"v {math.cos(2 * math.pi * i / k):.9f} {math.sin(2 * math.pi * i / k):.9f} {z}" for i in range(k)]
    lines += ["f 1 2 3 4 5", "f -6 -5 -4 -3 -2 -1"]
    poly.write_text("\n".join(lines) + "\n")
    mp = read_obj(poly)
    assert mp.n_faces == 3 + 4
    regular = lambda k: 0.5 * k * math.sin(2 * math.pi / k)  # noqa: E731
    assert mp.area.sum() == pytest.approx(regular(5) + regular(6), rel=1e-6)


def test_concave_polygon_is_ear_clipped_and_ignored_statements_warn(tmp_path):
    p = tmp_path / "odd.obj"
    # an L-shaped hexagon listed from its reflex corner's neighbour: its fan would cover 4 m2 instead of
    # 3 and turn one triangle over; ear clipping tiles it, every face turning up like the polygon
    p.write_text("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 0\n"
                 "f 2 3 4 5 6 1\nl 1 2\nvv 1 2 3\nvv 1 2 3\n")
    notes = []
    mesh = read_obj(p, warn=notes.append)
    assert mesh.n_faces == 4
    assert mesh.area.sum() == pytest.approx(3.0, rel=1e-12)
    np.testing.assert_allclose(mesh.normals, np.tile([0.0, 0.0, 1.0], (4, 1)), atol=1e-12)
    assert any(re.search(r"odd\.obj:9: unknown statements 'vv' ignored \(line 9 and 1 more\)", n) for n in notes), notes
    assert any(re.search(r"odd\.obj:8: polylines ignored", n) for n in notes), notes
    assert not any("convex" in n or "cross" in n for n in notes), notes


def test_concave_polygons_are_ear_clipped_in_place_under_every_material(tmp_path):
    """Concave polygons before any usemtl (PyWavefront's default material), under a material used
    again after another, and with negative indices: each is tiled where its fan was, with its own
    material, and the faces around it keep their order."""
    L = "v 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 0\n"
    p = tmp_path / "mats.obj"
    p.write_text(L + "f 1 2 3\nf 2 3 4 5 6 1\n"               # no usemtl yet
                 "usemtl bark\nf 1 2 3\nusemtl leaf\nf 1 3 5\n"
                 "usemtl bark\nf -5 -4 -3 -2 -1 -6\nf 1 2 3\n")  # the L again, relative indices
    notes = []
    mesh = read_obj(p, warn=notes.append)
    assert not notes
    assert mesh.n_faces == 1 + 4 + 1 + 1 + 4 + 1
    names = [mesh.material_names[i] for i in mesh.material]
    area = mesh.area
    # f 1 2 3: 1 m2; f 1 3 5: 1.5 m2; the L: 3 m2 (its fan: 4)
    for name, want in (("bark", 1.0 + 3.0 + 1.0), ("leaf", 1.5)):
        assert area[[n == name for n in names]].sum() == pytest.approx(want, rel=1e-12)
    assert area.sum() == pytest.approx(1.0 + 3.0 + 5.0 + 1.5, rel=1e-12)
    assert (mesh.normals[:, 2] > 0.999).all()


def test_a_polygon_whose_edges_cross_keeps_its_fan_and_warns(tmp_path):
    p = tmp_path / "bow.obj"
    p.write_text("v 0 0 0\nv 1 1 0\nv 1 0 0\nv 0 1 0\nv 0.5 -1 0\nf 1 2 3 4\nf 1 3 2 4 5\n")
    notes = []
    mesh = read_obj(p, warn=notes.append)
    assert mesh.n_faces == 2 + 3
    assert any(re.search(r"bow\.obj:6: a polygon whose edges cross \(line 6 and 1 more\); no triangulation "
                         r"covers it, its fan is used", n) for n in notes), notes


def test_trees_outside_the_dsm_warn_naming_the_configuration(tmp_path):
    cfg = small_project(tmp_path, configurations=3)
    (tmp_path / "t1.obj").write_text(box_obj_text(X0 + 900, X0 + 903, Y0 - 30, Y0 - 26, 502, 506))
    (tmp_path / "t2.obj").write_text(box_obj_text(X0 + 38, X0 + 43, Y0 - 30, Y0 - 26, 502, 506))
    _, warnings = validate(cfg)
    assert any(re.fullmatch(r"configuration 'c1': all its trees lie outside the DSM \(x 690000\.0\.\.690040\.0, "
                            r"y 5336000\.0\.\.5336040\.0\); check their CRS", w) for w in warnings), warnings
    assert any(re.fullmatch(r"configuration 'c2': 4 of its 8 tree vertices \(50%\) lie outside the DSM", w)
               for w in warnings), warnings


def test_dsm_without_crs_but_with_site_warns(tmp_path):
    cfg = small_project(tmp_path, site={"latitude": 48.1, "longitude": 11.6})
    dsm_file(tmp_path / "dsm.tif", np.full((40, 40), 500.0), crs=None)
    _, warnings = validate(cfg)
    assert any("has no CRS: its y axis is taken as true north and the results carry no CRS" in w for w in warnings)


def test_many_faces_smaller_than_a_pixel_warn_with_share_and_fix(tmp_path):
    """Tree faces too small for a value of their own, where their values are written (output.faces); a run
    that writes cell values only does not count them (the trees only occlude) and is not warned."""
    cfg = small_project(tmp_path, output={"dir": "out", "maps": False, "faces": True},
                        render={"pixel_size": 0.5, "refine": 1})
    # 400 leaves of 0.01 m2 (a 0.5 m pixel is 0.25 m2) and 100 faces of a big box
    rng = np.random.default_rng(1)
    lines, n = [], 0
    for _ in range(400):
        x, y = X0 + 10 + rng.uniform(0, 5), Y0 - 30 + rng.uniform(0, 5)
        lines += [f"v {x:.4f} {y:.4f} 505", f"v {x + 0.1414:.4f} {y:.4f} 505", f"v {x:.4f} {y + 0.1414:.4f} 505.05"]
        n += 3
        lines.append(f"f {n - 2} {n - 1} {n}")
    (tmp_path / "t1.obj").write_text("\n".join(lines) + "\n")
    _, warnings = validate(cfg)
    (w,) = [w for w in warnings if "smaller than one sun-view pixel" in w]
    assert re.fullmatch(r"trees: 100% of the 400 tree faces \(configurations 'c1'\) are smaller than one sun-view "
                        r"pixel \(0\.5 m x 0\.5 m\): each is decided from a pixel or two or its probe points; "
                        r"render\.pixel_size: 0\.1 would give 90% of them at least one pixel \(more pixels per view, "
                        r"slower\)", w), w
    cells = _edit(cfg, lambda c: c["output"].update(faces=False))
    _, warnings = validate(cells)
    assert not [w for w in warnings if "smaller than one sun-view pixel" in w], warnings


def test_tiled_sun_views_warn(tmp_path):
    cfg = _edit(small_project(tmp_path), lambda c: c["render"].update(max_tile=64))
    _, warnings = validate(cfg)
    (w,) = [w for w in warnings if "tiles" in w]
    assert re.fullmatch(r"render: 100% of the sun views \(sun elevations up to \d+\.\d deg\) are larger than "
                        r"render\.max_tile = 64 px and are split into tiles \(up to \d+, \d+ x \d+ px in all\); "
                        r"results are the same, rendering is slower", w), w


def test_tile_note_of_a_binned_run_looks_at_the_bins_it_renders(tmp_path, monkeypatch):
    """With render.sun_bin the views rendered are the bins' directions, not every step's: the tile
    note samples those (the unbinned steps include lower suns, whose views are larger)."""
    from uhi_sim import checks
    from uhi_sim.config import load_config
    from uhi_sim.prepare import prepare
    from uhi_sim.plan import make_plan

    def change(c):
        c["render"].update(max_tile=64, sun_bin=6.0)
        c["period"] = {"start": "2026-06-18T00:00:00Z", "end": "2026-06-23T00:00:00Z", "step": "1h"}

    cfg = _edit(small_project(tmp_path), change)
    seen = []
    real = checks.tile_notes
    monkeypatch.setattr(checks, "tile_notes", lambda lo, hi, dirs, *a: seen.append(dirs) or real(lo, hi, dirs, *a))
    scene = prepare(load_config(cfg))
    plan = make_plan(scene)
    (dirs,) = seen
    assert 0 < len(dirs) < int(scene.sun.up.sum())  # fewer bins than sun-up steps
    np.testing.assert_array_equal(dirs, plan.bins.directions)


def test_view_size_limit_of_a_binned_run_looks_at_the_bins_it_renders(tmp_path):
    """render.max_pixels is checked against the views a run renders: with render.sun_bin, the bins'
    directions. A limit the lowest hourly step exceeds but every bin's view fits: refused unbinned,
    accepted binned; a limit below the lowest bin's view: refused binned too, naming the bin."""
    from uhi_sim.errors import ConfigError
    from uhi_sim.plan import scene_box
    from uhi_sim.plan import make_plan
    from uhi_sim.render.projection import image_size

    def change(c, **render):
        c["render"].update(render)
        c["period"] = {"start": "2026-06-18T00:00:00Z", "end": "2026-06-23T00:00:00Z", "step": "1h"}

    scene = prepare(load_config(_edit(small_project(tmp_path / "a"), lambda c: change(c, sun_bin=6.0))))
    lo, hi = scene_box(scene.terrain, scene.trees, scene.origin)
    p = scene.config.render.pixel_size

    def pixels(dirs):
        return max(int(np.prod(image_size(lo, hi, d, p))) for d in dirs)

    steps = pixels(scene.sun.directions(scene.site.grid_north_offset)[scene.sun.up])
    bins = pixels(make_plan(scene).bins.directions)
    assert bins < steps  # the lowest hour's view is larger than any bin's
    limit = float((bins + steps) // 2)
    with pytest.raises(ConfigError, match=r"px sun view at the lowest sun \("):
        plan_views(prepare(load_config(_edit(small_project(tmp_path / "b"), lambda c: change(c, max_pixels=limit)))))
    plan_views(prepare(load_config(_edit(small_project(tmp_path / "c"),
                                         lambda c: change(c, max_pixels=limit, sun_bin=6.0)))))
    with pytest.raises(ConfigError, match=r"px sun view at the lowest sun bin \("):
        plan_views(prepare(load_config(_edit(small_project(tmp_path / "d"),
                                             lambda c: change(c, max_pixels=bins / 2, sun_bin=6.0)))))


def test_partial_last_step_and_polar_night_warn(tmp_path):
    # a DSM without a CRS: a site far from a DSM with one is an error (issue 24)
    project = small_project(tmp_path)
    dsm_file(tmp_path / "dsm.tif", np.full((40, 40), 500.0), crs=None)
    cfg = _edit(project, lambda c: c.update(
        site={"latitude": 80.0, "longitude": 11.6},
        period={"start": "2026-12-20T00:00:00Z", "end": "2026-12-21T01:00:00Z", "step": "2h"}))
    _, warnings = validate(cfg)
    assert ("period: 1d1h from start to end is not a whole number of 2h steps; the last step runs 1h past "
            "period.end (each step stands for a full step of sun)") in warnings
    assert "the sun is below the horizon at every step (polar night?): every result will be 0" in warnings


# ------------------------------------------------------------------------------------------------
# grid north: sun azimuths are against true north, the grid's y axis against grid north


@pytest.mark.parametrize("crs, lon, lat, lon0", [
    ("EPSG:32633", 9.0, 60.0, 15.0),     # UTM 33N, 6 deg west of its central meridian
    ("EPSG:2154", -4.4, 48.4, 3.0),      # Lambert-93 (a conic) at Brest, far west of its 3 E meridian
])
def test_pole_shadow_points_to_true_north_at_solar_noon(tmp_path, crs, lon, lat, lon0):
    from rasterio.crs import CRS
    from rasterio.warp import transform

    (x,), (y,) = transform(CRS.from_epsg(4326), CRS.from_string(crs), [lon], [lat])
    n, pole_h, c = 81, 30.0, 40  # a 3 m x 3 m tower on flat ground, centred on cell (40, 40)
    h = np.full((n, n), 10.0)
    h[c - 1:c + 2, c - 1:c + 2] = pole_h
    x0, y0 = round(x) - n / 2, round(y) + n / 2
    dsm_file(tmp_path / "dsm.tif", h, x0=x0, y0=y0, crs=crs, nodata=None)
    cfg = write_config(tmp_path / "run.yaml", {
        "name": "north", "dsm": "dsm.tif",
        # solar noon: the sun due (true) south
        "sun": {"positions": [{"azimuth": 180.0, "elevation": 30.0, "hours": 1.0}]},
        "configurations": [{"name": "bare"}], "render": {"pixel_size": 0.25},
        "output": {"dir": "out", "maps": False}})
    config = load_config(cfg)
    scene = prepare(config)
    offset = scene.site.grid_north_offset
    # the transverse-Mercator / conic convergence, independently: true north lies at -gamma from grid north
    if crs == "EPSG:32633":
        gamma = math.degrees(math.atan(math.tan(math.radians(lon - lon0)) * math.sin(math.radians(lat))))
        assert offset == pytest.approx(-gamma, abs=0.01)
    assert abs(offset) > 4.5
    assert any(w.startswith(f"grid north differs from true north by {offset:.2f} deg") for w in scene.warnings)

    shown = []
    run(config, progress=False, scene=scene, echo=lambda *a: None, warn=shown.append)
    with xr.open_dataset(tmp_path / "out" / "bare.nc") as ds:
        sun = ds["sun_hours"].values.astype(np.float64)
        assert ds.attrs["grid_north_offset_deg"] == pytest.approx(offset)
    shade = 1.0 - sun
    shade[c - 1:c + 2, c - 1:c + 2] = 0.0  # the tower's own roof
    rows, cols = np.nonzero(shade > 0.01)
    w = shade[rows, cols]
    dx = np.sum(w * (cols - c)) / w.sum()          # east [cells]
    dy = np.sum(w * (c - rows)) / w.sum()          # grid north [cells]
    bearing = math.degrees(math.atan2(dx, dy))     # clockwise from grid north
    assert bearing == pytest.approx(offset, abs=0.3)  # along true north, not along the grid's y axis
    length = (pole_h - 10.0) / math.tan(math.radians(30.0))
    a = math.radians(offset)
    assert w.sum() == pytest.approx(length * 3 * (abs(math.cos(a)) + abs(math.sin(a))), rel=0.1)
    assert math.hypot(dx, dy) == pytest.approx(1.5 + length / 2, rel=0.1)
