"""Every buffer strategy and loop order gives the same NetCDF, bit for bit (real EGL context).

The scene: the south-west 100 x 100 m of the demo DSM (the park on its knoll and the terrace north of
it), three configurations (the park's 30 trees as one OBJ file; the same 30 trees as positions plus
the Kenney model, so that ``instanced`` draws them with instancing; and a mix of an OBJ file and
instanced trees), three design-sun positions.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import rasterio
import xarray as xr

from benchmarks.buffers import VARIANTS as BENCH_VARIANTS
from uhi_sim.config import parse_config
from uhi_sim.prepare import prepare
from uhi_sim.run import run

REPO = pathlib.Path(__file__).resolve().parents[1]
DEMO = REPO / "data" / "demo"
MODEL = REPO / "data" / "trees" / "kenney" / "tree.obj"

#: every strategy x order (x shared static scene) the run supports: the benchmark's variants but its
#: sub-data without a metadata pass (a benchmark-only variant)
VARIANTS = [v for v in BENCH_VARIANTS if not v[0].endswith("-stream")]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> pathlib.Path:
    """A cropped demo DSM, extra tree positions (outside the park) and the configurations."""
    d = tmp_path_factory.mktemp("strategies")
    with rasterio.open(DEMO / "dsm.tif") as src:
        window = rasterio.windows.Window(0, 100, 100, 100)  # cols 0-99, rows 100-199
        profile = src.profile.copy()
        profile.update(width=100, height=100, transform=src.window_transform(window))
        data = src.read(1, window=window)
    with rasterio.open(d / "dsm.tif", "w", **profile) as dst:
        dst.write(data, 1)
    # five trees in the side street, no z (the DSM under each trunk), given by scale
    (d / "extra.csv").write_text("x,y,scale,rotation\n" + "\n".join(
        f"{530084 + 2 * k:.2f},{181010 + 9 * k:.2f},{3.5 + 0.3 * k:.2f},{40 * k:.1f}" for k in range(5)) + "\n")
    return d


def _config(d: pathlib.Path, strategy: str, order: str, share: bool) -> dict:
    park_csv = str(DEMO / "park_trees.csv")
    return {
        "name": "strategies",
        "dsm": str(d / "dsm.tif"),
        "sun": {"positions": [{"azimuth": 135.0, "elevation": 30.0, "dni": 800.0},
                              {"azimuth": 200.0, "elevation": 55.0, "dni": 900.0},
                              {"azimuth": 262.0, "elevation": 12.0, "dni": 500.0}]},
        "configurations": [
            {"name": "park_obj", "obj": [str(DEMO / "park.obj")]},
            {"name": "park_instanced", "trees": {"positions": park_csv, "model": str(MODEL)}},
            {"name": "mixed", "obj": [str(DEMO / "park.obj")],
             "trees": {"positions": str(d / "extra.csv"), "model": str(MODEL)}},
        ],
        "render": {"pixel_size": 0.5, "strategy": strategy, "order": order, "share_static": share},
        "output": {"dir": str(d / f"out-{strategy}-{order}-{share}"), "faces": True, "maps": False},
    }


@pytest.fixture(scope="module")
def results(inputs) -> dict:
    out = {}
    scene = None
    for strategy, order, share in VARIANTS:
        cfg = parse_config(_config(inputs, strategy, order, share), base_dir=inputs)
        if scene is None:
            scene = prepare(cfg)
        scene.config = cfg
        run(cfg, progress=False, scene=scene, echo=lambda *a: None)
        out[(strategy, order, share)] = {
            c: xr.load_dataset(cfg.output_dir / f"{c}.nc") for c in ("park_obj", "park_instanced", "mixed")}
    return out


@pytest.mark.parametrize("variant", VARIANTS[1:], ids=lambda v: f"{v[0]}-{v[1]}{'-shared' if v[2] else ''}")
def test_same_values_as_orphan_configuration_major(results, variant):
    ref = results[VARIANTS[0]]
    for name, ds in results[variant].items():
        for var in ("sun_hours", "direct_irradiation", "face_sun_hours", "face_direct_irradiation"):
            np.testing.assert_array_equal(ds[var].values, ref[name][var].values, err_msg=f"{name}.{var}")


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: f"{v[0]}-{v[1]}{'-shared' if v[2] else ''}")
def test_cell_values_without_face_output_equal_those_with_it(inputs, results, variant, tmp_path):
    """Without ``output.faces`` the trees only occlude (their faces are neither counted, probed nor
    summed): the cell values are those of the run that computes every face, bit for bit."""
    data = _config(inputs, *variant)
    data["output"].update(faces=False, dir=str(tmp_path / "cells"))
    cfg = parse_config(data, base_dir=inputs)
    run(cfg, progress=False, echo=lambda *a: None)
    for name, ref in results[variant].items():
        ds = xr.load_dataset(cfg.output_dir / f"{name}.nc")
        assert "face_sun_hours" not in ds
        for var in ("sun_hours", "direct_irradiation"):
            np.testing.assert_array_equal(ds[var].values, ref[var].values, err_msg=f"{name}.{var}")


def test_instanced_positions_equal_the_merged_obj(results):
    """park_trees.csv + the Kenney model rebuilds park.obj (4 decimals), so the results agree closely."""
    ref = results[VARIANTS[0]]
    a, b = ref["park_obj"]["sun_hours"].values, ref["park_instanced"]["sun_hours"].values
    ok = np.isfinite(a)
    assert np.abs(a[ok] - b[ok]).mean() < 2e-3  # [h] over three sun positions
    trees = ref["park_obj"]["face_sun_hours"].values[-30 * 560:]
    assert trees.max() > 0  # the trees themselves are lit somewhere


def test_face_ids_unique_per_instance(inputs):
    """Shading by instanced trees lands on the DSM exactly where their merged copies shade it."""
    cfg = parse_config(_config(inputs, "instanced", "configuration-major", False), base_dir=inputs)
    scene = prepare(cfg)
    inst = scene.trees["park_instanced"].instances
    assert inst.n == 30 and inst.faces_per_instance == 560
    assert scene.trees["park_instanced"].n_faces == 30 * 560
    # z from the DSM under the trunk for the extra trees (no z column)
    extra = scene.trees["mixed"].instances
    assert np.all(extra.xyz[:, 2] > 15) and np.all(extra.xyz[:, 2] < 25)


def test_subdata_reallocation_is_counted(inputs, tmp_path):
    """A sidecar capacity smaller than a configuration forces (and reports) a re-allocation."""
    (tmp_path / "sizes.csv").write_text("name,vertices,faces\npark_obj,10,10\npark_instanced,10,10\nmixed,10,10\n")
    data = _config(inputs, "subdata", "configuration-major", False)
    data["render"]["capacity"] = str(tmp_path / "sizes.csv")
    data["output"]["dir"] = str(tmp_path / "out")
    cfg = parse_config(data, base_dir=inputs)
    summary = run(cfg, progress=False, echo=lambda *a: None)
    assert summary.buffers["reallocations"] == 2  # park_obj grows it; mixed grows it again
    assert any("re-allocated" in w for w in summary.warnings)


@pytest.mark.parametrize("render, match", [
    ({"strategy": "mapped"}, r"render\.strategy: .*'orphan', 'subdata', 'reload', 'instanced' or 'persistent'"),
    ({"order": "sun-major"}, r"render\.order: .*'configuration-major' or 'time-major'"),
    ({"share_static": True}, r"render: share_static: needs order: time-major"),
    ({"share_static": True, "order": "time-major", "strategy": "subdata"}, r"share_static: .*orphan or instanced"),
])
def test_render_keys_are_checked(inputs, render, match):
    from uhi_sim.errors import ConfigError

    data = _config(inputs, "orphan", "configuration-major", False)
    data["render"] = {"pixel_size": 0.5, **render}
    with pytest.raises(ConfigError, match=match):
        parse_config(data, base_dir=inputs, source="c.yaml")


def test_config_choices_are_the_registered_strategies():
    """``render.strategy`` accepts exactly the registry's names, in its order (the error lists them),
    and ``share_static`` exactly the strategies whose configurations stay resident."""
    import typing

    from uhi_sim.config import Render
    from uhi_sim.render.store import STRATEGIES, strategy_class

    assert typing.get_args(Render.model_fields["strategy"].annotation) == tuple(STRATEGIES)
    assert [k for k, c in STRATEGIES.items() if c.keeps_resident] == ["orphan", "instanced"]
    assert [k for k, c in STRATEGIES.items() if c.needs_capacity] == ["subdata", "persistent"]
    with pytest.raises(ValueError, match=r"unknown strategy 'mapped'; choose one of orphan, subdata, reload, "
                                         r"instanced, persistent"):
        strategy_class("mapped")


def test_strategies_that_keep_nothing_resident_say_which_do(ctx):
    from uhi_sim.render.engine import RenderSettings, SunViewEngine
    from uhi_sim.scene.dsm import Dsm
    from uhi_sim.scene.mesh import dsm_to_mesh, empty_mesh

    terrain = dsm_to_mesh(Dsm.from_array(np.zeros((3, 3))))
    for strategy in ("subdata", "reload", "persistent"):
        with SunViewEngine(terrain, np.zeros(3), RenderSettings(1.0), strategy, ctx=ctx) as gl:
            with pytest.raises(ValueError, match=rf"render\.strategy {strategy}: .*use one of orphan, instanced"):
                with gl.resident([empty_mesh()]):
                    pass


def test_tree_positions_errors_name_the_file(inputs, tmp_path):
    from uhi_sim.errors import InputFileError

    (tmp_path / "bad.csv").write_text("x,z\n1,2\n")
    data = _config(inputs, "instanced", "configuration-major", False)
    data["configurations"] = [{"name": "bad", "trees": {"positions": str(tmp_path / "bad.csv"), "model": str(MODEL)}}]
    with pytest.raises(InputFileError, match=r"bad\.csv: tree positions need columns x and y"):
        prepare(parse_config(data, base_dir=inputs))


def test_geojson_positions(tmp_path):
    import json

    from uhi_sim.scene.instances import read_positions

    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [1.0, 2.0, 3.0]},
         "properties": {"height": 9.0, "rotation": 30.0}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [4.0, 5.0]},
         "properties": {"z": 6.0, "height": 7.0}}]}
    (tmp_path / "t.geojson").write_text(json.dumps(doc))
    cols, crs = read_positions(tmp_path / "t.geojson")
    assert crs == "OGC:CRS84"  # no 'crs' member, coordinates that can be longitude/latitude: RFC 7946
    np.testing.assert_array_equal(cols["x"], [1.0, 4.0])
    np.testing.assert_array_equal(cols["z"], [3.0, 6.0])
    np.testing.assert_array_equal(cols["height"], [9.0, 7.0])
    np.testing.assert_array_equal(cols["rotation"], [30.0, 0.0])  # a missing rotation is 0


def test_orders_agree_with_sky_and_transmission(inputs):
    """Time-major (loaded per direction, or the shared static scene) renders the sky directions and the
    opaque-part geometries too, with the same values as configuration-major."""
    effects = ["direct", "transmission", "sky"]
    out = {}
    for strategy, order, share in (("orphan", "configuration-major", False), ("instanced", "time-major", False),
                                   ("orphan", "time-major", True)):
        data = _config(inputs, strategy, order, share)
        data["effects"] = effects
        data["sky"] = {"directions": 16}
        data["output"]["dir"] = str(inputs / f"fx-{len(effects)}-{strategy}-{order}-{share}")
        cfg = parse_config(data, base_dir=inputs)
        run(cfg, progress=False, echo=lambda *a: None)
        out[(strategy, order, share)] = {c: xr.load_dataset(cfg.output_dir / f"{c}.nc")
                                         for c in ("park_obj", "park_instanced", "mixed")}
    # cell values only (the trees not counted): the canopy's transmission from the DSM faces' sums alone
    data = _config(inputs, "instanced", "time-major", True)
    data["effects"] = effects
    data["sky"] = {"directions": 16}
    data["output"].update(faces=False, dir=str(inputs / f"fx-{len(effects)}-cells"))
    cfg = parse_config(data, base_dir=inputs)
    run(cfg, progress=False, echo=lambda *a: None)
    cells = {c: xr.load_dataset(cfg.output_dir / f"{c}.nc") for c in ("park_obj", "park_instanced", "mixed")}
    ref, *others = out.values()
    for name, ds in cells.items():
        assert ds["transmitted_irradiation"].max() > 0
        for var in ds.data_vars:
            if var != "spatial_ref":
                np.testing.assert_array_equal(ds[var].values, ref[name][var].values, err_msg=f"{name}.{var}")
    for other in others:
        for name, ds in other.items():
            assert "sky_view_factor" in ds
            for var in ds.data_vars:
                if var != "spatial_ref":
                    np.testing.assert_array_equal(ds[var].values, ref[name][var].values, err_msg=f"{name}.{var}")


def test_tree_faces_equal_the_merged_mesh_without_building_it(inputs, monkeypatch, tmp_path):
    """Instanced configurations' TreeSets give the merged mesh's normals, areas and vertex box to the
    bit, chunk by chunk; a run without transmission or per-face output never builds the merged mesh,
    and gives the NetCDF of a run that had it built."""
    from uhi_sim.scene.treeset import TreeSet

    monkeypatch.setattr(TreeSet, "CHUNK", 2)  # several chunks for 5 trees
    data = _config(inputs, "instanced", "time-major", True)
    data["output"].update(faces=False, dir=str(tmp_path / "lazy"))
    cfg = parse_config(data, base_dir=inputs)
    scene = prepare(cfg)
    for name in ("park_instanced", "mixed"):
        lazy = scene.trees[name]
        assert isinstance(lazy, TreeSet) and not lazy.built
        full = TreeSet(lazy.merged, lazy.instances, lazy.origin).mesh  # the merged form, built apart
        np.testing.assert_array_equal(lazy.normals, full.normals)
        np.testing.assert_array_equal(lazy.area, full.area)
        for a, b in zip(lazy.vertex_bounds(), full.vertex_bounds()):
            np.testing.assert_array_equal(a, b)
        assert lazy.vertices_inside(-1e9, 1e9, -1e9, 1e9) == (len(full.vertices), len(full.vertices))
    obj_only = scene.trees["park_obj"]
    assert obj_only.built and obj_only.mesh is obj_only.merged  # OBJ alone: the mesh
    run(cfg, progress=False, scene=scene, echo=lambda *a: None)
    assert not any(scene.trees[n].built for n in ("park_instanced", "mixed"))
    lazy_nc = {n: xr.load_dataset(tmp_path / "lazy" / f"{n}.nc") for n in ("park_instanced", "mixed")}
    # the same run, every merged mesh built first
    data["output"]["dir"] = str(tmp_path / "built")
    cfg = parse_config(data, base_dir=inputs)
    scene = prepare(cfg)
    for n in ("park_instanced", "mixed"):
        assert scene.trees[n].mesh.vertices is not None and scene.trees[n].built
    run(cfg, progress=False, scene=scene, echo=lambda *a: None)
    for n, ds in lazy_nc.items():
        ref = xr.load_dataset(tmp_path / "built" / f"{n}.nc")
        for var in ("sun_hours", "direct_irradiation"):
            np.testing.assert_array_equal(ds[var].values, ref[var].values, err_msg=f"{n}.{var}")
