"""Vector inputs through GDAL (pyogrio): tree positions, areas and output points given as GeoPackage,
Shapefile, FlatGeobuf or one layer of a multi-layer GeoPackage, in the DSM's CRS or another one, land
in exactly the cells the same CSV, GeoJSON or YAML input gives; a geometry of the wrong type, a
multi-layer file without ``layer`` and an unknown layer are one-line errors naming the file, layer
and feature (exit status 2 through the CLI, the project untouched)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pyogrio
import pyogrio.raw
import pytest
import shapely
import yaml
from _builders import REPO, X0, Y0, one_error_line, small_project, snapshot, write_config
from click.testing import CliRunner
from pyproj import CRS, Transformer
from scenes import write_epw

from uhi_sim import demo
from uhi_sim.areas import Grid, area_mask
from uhi_sim.cli import cli as cli_group
from uhi_sim.config import PointSpec, parse_config
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.prepare import prepare
from uhi_sim.scene.dsm import read_dsm
from uhi_sim.scene.instances import positions_in_dsm_crs, read_positions
from uhi_sim.scene.points import read_points
from uhi_sim.scene.vector import split_layer

UTM = "EPSG:32632"  #: the small project's DSM
MODEL = REPO / "data" / "trees" / "kenney" / "tree.obj"
#: three trees in the small project's 40 x 40 m scene, 0.2-0.4 m from cell edges: cells (row, col)
#: (30, 5), (25, 20), (5, 35); heights [m], rotations [deg]
TREES = np.array([[X0 + 5.3, Y0 - 30.6], [X0 + 20.7, Y0 - 25.25], [X0 + 35.5, Y0 - 5.8]])
TREE_CELLS = [(30, 5), (25, 20), (5, 35)]
HEIGHT, ROTATION = np.array([6.0, 8.5, 11.0]), np.array([0.0, 45.0, 90.0])
#: a rectangle with a hole (edges 0.2-0.3 m from cell centres): columns 5-12 of rows 18-28, less
#: columns 8-9 of rows 22-23
RECT = [(X0 + 5.3, Y0 - 28.7), (X0 + 12.6, Y0 - 28.7), (X0 + 12.6, Y0 - 18.2), (X0 + 5.3, Y0 - 18.2)]
HOLE = [(X0 + 8.2, Y0 - 23.8), (X0 + 8.2, Y0 - 22.3), (X0 + 9.7, Y0 - 22.3), (X0 + 9.7, Y0 - 23.8)]
#: the files written (GeoPackage, Shapefile, FlatGeobuf, a layer of a two-layer GeoPackage) and their CRS
FORMATS = [("trees.gpkg", "EPSG:4326"), ("trees.shp", UTM), ("trees.fgb", "EPSG:3857"), ("plan.gpkg", "EPSG:4326")]


def _want_area() -> np.ndarray:
    m = np.zeros((40, 40), bool)
    m[18:29, 5:13] = True
    m[22:24, 8:10] = False
    return m


def _to(crs: str, xy: np.ndarray) -> np.ndarray:
    """(n, 2) positions moved from the DSM's CRS into ``crs`` (x = easting or longitude)."""
    if crs == UTM:
        return np.asarray(xy, np.float64)
    t = Transformer.from_crs(UTM, crs, always_xy=True)
    return np.column_stack(t.transform(np.asarray(xy)[:, 0], np.asarray(xy)[:, 1]))


def _write(path: Path, geoms, crs: str, layer: str | None = None, append: bool = False, **fields) -> Path:
    kind = shapely.get_type_id(geoms[0])
    geometry_type = {0: "Point", 1: "LineString", 3: "Polygon", 4: "MultiPoint", 6: "MultiPolygon"}[int(kind)]
    if any(shapely.has_z(geoms)):
        geometry_type += " Z"
    pyogrio.raw.write(path, geometry=shapely.to_wkb(geoms), field_data=list(fields.values()), fields=list(fields),
                      geometry_type=geometry_type, crs=crs, layer=layer, append=append)
    return path


def _trees_file(folder: Path, name: str, crs: str) -> tuple[Path, str | None]:
    """The three trees as points in ``crs``, with heights and rotations; ``plan.gpkg``: the
    layer ``trees`` of a GeoPackage that also holds the layer ``park`` (polygons). Returns (file, layer)."""
    xy = _to(crs, TREES)
    path = folder / name
    layer = "trees" if name == "plan.gpkg" else None
    _write(path, shapely.points(xy), crs, layer=layer, height=HEIGHT, rotation=ROTATION)
    if layer is not None:
        _write(path, [shapely.Polygon(_to(crs, RECT), [_to(crs, HOLE)])], crs, layer="park", append=True)
    return path, layer


def test_tree_points_of_every_format_land_where_the_csv_trees_stand(tmp_path):
    (tmp_path / "t.csv").write_text("x,y,height,rotation\n" + "".join(
        f"{float(x)!r},{float(y)!r},{h},{r}\n" for (x, y), h, r in zip(TREES, HEIGHT, ROTATION)))
    want, crs = read_positions(tmp_path / "t.csv")
    assert crs is None
    for name, file_crs in FORMATS:
        path, layer = _trees_file(tmp_path, name, file_crs)
        cols, crs = read_positions(path, layer=layer)
        assert crs == file_crs, name
        cols = positions_in_dsm_crs(cols, crs, CRS.from_user_input(UTM).to_wkt(), path)
        order = np.argsort(cols["x"])  # FlatGeobuf stores features in its spatial index's order; TREES go west to east
        cols = {k: v[order] for k, v in cols.items()}
        np.testing.assert_allclose(cols["x"], want["x"], rtol=0, atol=1e-6, err_msg=name)  # [m]
        np.testing.assert_allclose(cols["y"], want["y"], rtol=0, atol=1e-6, err_msg=name)
        cells = list(zip(np.floor(Y0 - cols["y"]).astype(int), np.floor(cols["x"] - X0).astype(int)))
        assert cells == TREE_CELLS, name
        np.testing.assert_array_equal(cols["height"], HEIGHT)
        np.testing.assert_array_equal(cols["rotation"], ROTATION)
        assert "z" not in cols  # neither a z attribute nor 3D points: the DSM under the trunk


def test_a_point_z_is_the_trunk_foot_unless_a_z_attribute_says_otherwise(tmp_path):
    pts = shapely.points([[X0 + 1, Y0 - 1, 501.0], [X0 + 2, Y0 - 2, 502.0]])
    _write(tmp_path / "z.gpkg", pts, UTM, z=np.array([np.nan, 510.0]))
    cols, _ = read_positions(tmp_path / "z.gpkg")
    np.testing.assert_array_equal(cols["z"], [501.0, 510.0])
    _write(tmp_path / "some_z.gpkg", shapely.points(TREES[:2]), UTM, z=np.array([np.nan, 510.0]))
    with pytest.raises(InputFileError, match=r"some_z\.gpkg: column 'z' has empty or non-finite values"):
        read_positions(tmp_path / "some_z.gpkg")  # as in a CSV: a z for every tree or for none


def test_configured_layers_place_the_trees_and_areas_in_the_cells_of_the_csv_and_geojson(tmp_path):
    """Through the config (``{path, layer}``): a multi-layer GeoPackage in WGS84 gives the scene the
    CSV's trees and the GeoJSON's area."""
    small_project(tmp_path, configurations=1)
    path, _ = _trees_file(tmp_path, "plan.gpkg", "EPSG:4326")
    (tmp_path / "t.csv").write_text("x,y,height,rotation\n" + "".join(
        f"{float(x)!r},{float(y)!r},{h},{r}\n" for (x, y), h, r in zip(TREES, HEIGHT, ROTATION)))
    doc = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": UTM}},
           "features": [{"type": "Feature", "properties": {},
                         "geometry": {"type": "Polygon", "coordinates": [[list(p) for p in RECT + RECT[:1]],
                                                                         [list(p) for p in HOLE + HOLE[:1]]]}}]}
    (tmp_path / "park.geojson").write_text(json.dumps(doc))
    cfg = yaml.safe_load((tmp_path / "run.yaml").read_text())
    cfg["configurations"] = [
        {"name": "csv", "trees": {"positions": "t.csv", "model": str(MODEL)}},
        {"name": "gpkg", "trees": {"positions": {"path": "plan.gpkg", "layer": "trees"}, "model": str(MODEL)}}]
    cfg["ranking"] = {"areas": {"geojson": "park.geojson", "gpkg": {"path": "plan.gpkg", "layer": "park"}}}
    scene = prepare(parse_config(cfg, base_dir=tmp_path))
    a, b = scene.trees["csv"].instances, scene.trees["gpkg"].instances
    np.testing.assert_allclose(b.xyz[:, :2], a.xyz[:, :2], rtol=0, atol=1e-6)  # [m]
    np.testing.assert_array_equal(b.xyz[:, 2], a.xyz[:, 2])  # the DSM under the trunk
    np.testing.assert_array_equal(b.scale, a.scale)
    np.testing.assert_array_equal(b.rotation, a.rotation)
    np.testing.assert_array_equal(scene.areas["gpkg"], scene.areas["geojson"])
    np.testing.assert_array_equal(scene.areas["gpkg"], _want_area())


@pytest.mark.parametrize("name, crs", FORMATS)
def test_polygons_of_every_format_are_the_cells_whose_centres_they_contain(tmp_path, name, crs):
    small_project(tmp_path, configurations=1)
    grid = Grid.of_dsm(read_dsm(tmp_path / "dsm.tif"))
    path = tmp_path / name.replace("trees", "area")
    layer = None
    poly = shapely.Polygon(_to(crs, RECT), [_to(crs, HOLE)])
    if name == "plan.gpkg":  # the polygons in the second of two layers, as a MultiPolygon
        _trees_file(tmp_path, name, crs)
        _write(path, [shapely.MultiPolygon([poly])], crs, layer="streets", append=True)
        layer = "streets"
    else:
        _write(path, [poly], crs)
    notes = []
    np.testing.assert_array_equal(area_mask(path, grid, "ranking.areas.a", notes.append, layer=layer), _want_area())
    assert not notes


def test_output_points_from_a_geopackage_in_wgs84_are_the_yaml_points(tmp_path):
    small_project(tmp_path, configurations=1)
    dsm = read_dsm(tmp_path / "dsm.tif")
    names = np.array(["yard", "street", "corner"], dtype=object)
    _write(tmp_path / "people.gpkg", shapely.points(_to("EPSG:4326", TREES)), "EPSG:4326", layer="people",
           NAME=names)  # an upper-case column, as a Shapefile or an ArcGIS export has it
    _write(tmp_path / "people.gpkg", shapely.points(TREES[:1]), UTM, layer="other", append=True,
           name=np.array(["x"], dtype=object))
    got = read_points(tmp_path / "people.gpkg", dsm, 1.1, layer="people")
    want = read_points([PointSpec(name=n, x=x, y=y) for n, (x, y) in zip(names, TREES)], dsm, 1.1)
    assert got.names == want.names == tuple(names)
    np.testing.assert_array_equal(got.row, want.row)
    np.testing.assert_array_equal(got.col, want.col)
    assert list(zip(got.row, got.col)) == TREE_CELLS
    np.testing.assert_allclose(got.xyz, want.xyz, rtol=0, atol=1e-6)
    with pytest.raises(InputFileError, match=r"people\.gpkg: 2 layers \(people, other\); say which holds "
                                             r"output\.points with 'output\.points: \{path: people\.gpkg, layer: "
                                             r"people\}'$"):
        read_points(tmp_path / "people.gpkg", dsm, 1.1)


def test_the_configured_layer_of_output_points_is_the_one_read(tmp_path):
    """``output.points: {path, layer}`` reaches the reader: the layer 'far' (a point 1 km east of the
    DSM), not the file's first layer, is placed and refused."""
    small_project(tmp_path, configurations=1)
    _write(tmp_path / "people.gpkg", shapely.points(_to("EPSG:4326", TREES)), "EPSG:4326", layer="people",
           name=np.array(["a", "b", "c"], dtype=object))
    _write(tmp_path / "people.gpkg", shapely.points(_to("EPSG:4326", TREES + [1000.0, 0.0])[:1]), "EPSG:4326",
           layer="far", append=True, name=np.array(["far"], dtype=object))
    weather = write_epw(tmp_path / "w.epw", demo.design_weather(), lat=48.15, lon=11.55, tz=1.0)
    cfg = yaml.safe_load((tmp_path / "run.yaml").read_text())
    cfg.update(irradiance={"model": "weather", "file": str(weather)}, effects=["surface_temperature"],
               period={"start": "2026-06-15T00:00:00Z", "end": "2026-06-16T00:00:00Z", "step": "1h"})
    cfg["output"]["points"] = {"path": "people.gpkg", "layer": "far"}
    with pytest.raises(InputFileError, match=r"people\.gpkg: point 'far' at x=691005\.30, y=5336009\.40 is outside "
                                             r"the DSM"):
        prepare(parse_config(cfg, base_dir=tmp_path))


def test_bad_vector_inputs_name_the_file_layer_and_feature(tmp_path):
    small_project(tmp_path, configurations=1)
    dsm = read_dsm(tmp_path / "dsm.tif")
    grid = Grid.of_dsm(dsm)
    line = shapely.LineString([(X0 + 1, Y0 - 1), (X0 + 5, Y0 - 5)])
    _write(tmp_path / "lines.gpkg", [line], UTM, layer="roads")
    with pytest.raises(InputFileError, match=r"lines\.gpkg: feature 1 of layer 'roads' \(the tree positions\) is a "
                                             r"'LineString', not a Point$"):
        read_positions(tmp_path / "lines.gpkg")
    with pytest.raises(InputFileError, match=r"lines\.gpkg: feature 1 of layer 'roads' \(the area ranking\.areas\.a\) "
                                             r"is a 'LineString', not a Polygon or MultiPolygon$"):
        area_mask(tmp_path / "lines.gpkg", grid, "ranking.areas.a")
    _write(tmp_path / "multi.gpkg", [shapely.MultiPoint(TREES)], UTM)
    with pytest.raises(InputFileError, match=r"multi\.gpkg: feature 1 of layer 'multi' \(output\.points\) is a "
                                             r"'MultiPoint' of 3 points, not a Point; split it into single points "
                                             r"\(QGIS: Vector > Geometry Tools > Multipart to Singleparts\)$"):
        read_points(tmp_path / "multi.gpkg", dsm, 1.1)
    _write(tmp_path / "anon.fgb", shapely.points(TREES), UTM, label=np.array(["a", "b", "c"], dtype=object))
    with pytest.raises(InputFileError, match=r"anon\.fgb: feature 1 of layer 'anon' \(output\.points\) has no 'name' "
                                             r"attribute$"):
        read_points(tmp_path / "anon.fgb", dsm, 1.1)
    path, _ = _trees_file(tmp_path, "plan.gpkg", UTM)
    with pytest.raises(InputFileError, match=r"plan\.gpkg: no layer 'parks' \(the area ranking\.areas\.a\); the "
                                             r"file's layers: trees, park$"):
        area_mask(path, grid, "ranking.areas.a", layer="parks")
    (tmp_path / "t.csv").write_text("x,y\n1,2\n")
    with pytest.raises(InputFileError, match=r"t\.csv: trees\.positions: a CSV file has no layers; leave 'layer' out"):
        read_positions(tmp_path / "t.csv", layer="trees")


def test_a_layer_without_a_crs_is_the_dsms_with_a_warning(tmp_path):
    with pytest.warns(UserWarning, match="'crs' was not provided"):  # pyogrio's, when writing
        pyogrio.raw.write(tmp_path / "noprj.shp", geometry=shapely.to_wkb(shapely.points(TREES)), field_data=[],
                          fields=[], geometry_type="Point")
    notes = []
    cols, crs = read_positions(tmp_path / "noprj.shp", warn=notes.append)
    assert crs is None
    np.testing.assert_array_equal(np.column_stack([cols["x"], cols["y"]]), TREES)
    assert notes == ["noprj.shp: layer 'noprj' has no CRS (a Shapefile without its .prj?): read in the DSM's CRS"]


def test_the_cli_layer_form_is_qgis_s():
    assert split_layer("plan.gpkg|layername=park") == ("plan.gpkg", "park")
    assert split_layer("park.geojson") == ("park.geojson", None)


@pytest.mark.parametrize("section, value, match", [
    ("ranking", {"areas": {"a": {"path": "x.gpkg", "layer": ""}}},
     r"ranking\.areas\.a\.layer: String should have at least 1 character"),
    ("output", {"points": {"path": "x.gpkg", "layr": "people"}},
     r"unknown key 'output\.points\.layr' \(did you mean 'layer'\?\); valid keys here: path, layer$"),
    ("output", {"points": [{"name": "p", "x": 1.0}]}, r"missing required key 'output\.points\[0\]\.y'$"),
])
def test_layer_keys_are_checked_like_any_key(tmp_path, section, value, match):
    """Each member of ``output.points``' union (a file, a list) reports its own errors, named by key."""
    small_project(tmp_path, configurations=1)
    cfg = yaml.safe_load((tmp_path / "run.yaml").read_text())
    cfg[section] = value
    with pytest.raises(ConfigError, match=match):
        parse_config(cfg, base_dir=tmp_path)


# --- through the CLI: exit status 2, one line, the project untouched (as tests/test_bad_input.py) ---


def _trees_plan(folder: Path, positions) -> None:
    _trees_file(folder, "plan.gpkg", "EPSG:4326")
    cfg = yaml.safe_load((folder / "run.yaml").read_text())
    cfg["configurations"][1] = {"name": "c1", "trees": {"positions": positions, "model": str(MODEL)}}
    write_config(folder / "run.yaml", cfg)


def _area_plan(folder: Path, area, park_bytes: bytes | None = None) -> None:
    _trees_file(folder, "plan.gpkg", "EPSG:4326")
    if park_bytes is not None:
        (folder / "park.gpkg").write_bytes(park_bytes)
    cfg = yaml.safe_load((folder / "run.yaml").read_text())
    cfg["ranking"] = {"areas": {"park": area}}
    write_config(folder / "run.yaml", cfg)


CLI_CASES = [
    ("trees-layer-missing", lambda f: _trees_plan(f, "plan.gpkg"),
     r"plan\.gpkg: 2 layers \(trees, park\); say which holds the tree positions with "
     r"'configurations\[1\]\.trees\.positions: \{path: plan\.gpkg, layer: trees\}'$"),
    ("trees-layer-unknown", lambda f: _trees_plan(f, {"path": "plan.gpkg", "layer": "tress"}),
     r"plan\.gpkg: no layer 'tress' \(the tree positions\); the file's layers: trees, park$"),
    ("trees-are-polygons", lambda f: _trees_plan(f, {"path": "plan.gpkg", "layer": "park"}),
     r"plan\.gpkg: feature 1 of layer 'park' \(the tree positions\) is a 'Polygon', not a Point$"),
    ("area-layer-missing", lambda f: _area_plan(f, "plan.gpkg"),
     r"plan\.gpkg: 2 layers \(trees, park\); say which holds the area ranking\.areas\.park with "
     r"'ranking\.areas\.park: \{path: plan\.gpkg, layer: park\}'$"),  # the example: the polygon layer
    ("area-layer-unknown", lambda f: _area_plan(f, {"path": "plan.gpkg", "layer": "parks"}),
     r"plan\.gpkg: no layer 'parks' \(the area ranking\.areas\.park\); the file's layers: trees, park$"),
    ("area-is-points", lambda f: _area_plan(f, {"path": "plan.gpkg", "layer": "trees"}),
     r"plan\.gpkg: feature 1 of layer 'trees' \(the area ranking\.areas\.park\) is a 'Point', not a Polygon or "
     r"MultiPolygon$"),
    ("area-not-vector", lambda f: _area_plan(f, "park.gpkg", b"SQLite format 3\x00"),
     r"park\.gpkg: cannot read the area ranking\.areas\.park as a vector file \(not recognized as being in a "
     r"supported file format\.\)$"),
]


@pytest.mark.parametrize("case, pattern", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_bad_vector_inputs_through_the_cli(tmp_path, case, pattern):
    small_project(tmp_path, configurations=2)
    case(tmp_path)
    before = snapshot(tmp_path)
    result = CliRunner().invoke(cli_group, ["run", str(tmp_path / "run.yaml"), "--no-progress"])
    assert isinstance(result.exception, SystemExit), result.exception
    assert result.exit_code == 2, result.stderr
    line = one_error_line(result.stderr)
    assert re.search(pattern, line), f"{line!r} does not match {pattern!r}"
    assert snapshot(tmp_path) == before, "the project changed (a GeoPackage opened for writing?)"
