"""Areas of interest (``ranking.areas``, ``uhi-sim rank --area``): polygons become exactly the cells
whose centres they contain, in any CRS; mask rasters must lie on the DSM's grid; each area gets its
own ranking, equal to the means over its cells of the NetCDF results, and leaves every result file
and the whole-grid ranking as they are."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyogrio.raw
import pytest
import shapely
import xarray as xr
import yaml
from _builders import X0, Y0, cli, dsm_file, one_error_line, small_project, write_config
from rasterio.crs import CRS
from rasterio.warp import transform

from uhi_sim.areas import Grid, area_mask
from uhi_sim.config import load_config
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.scene.dsm import read_dsm

UTM = "EPSG:32632"
#: a rectangle in the 40 x 40 m scene around the box tree of configuration c1 (rows 26-29, columns
#: 7-9), its edges 0.2-0.3 m from cell centres: columns 5-12, rows 18-28
RECT = [(X0 + 5.3, Y0 - 28.7), (X0 + 12.6, Y0 - 28.7), (X0 + 12.6, Y0 - 18.2), (X0 + 5.3, Y0 - 18.2)]
#: a hole in it: columns 8-9, rows 22-23
HOLE = [(X0 + 8.2, Y0 - 23.8), (X0 + 8.2, Y0 - 22.3), (X0 + 9.7, Y0 - 22.3), (X0 + 9.7, Y0 - 23.8)]


def _want() -> np.ndarray:
    m = np.zeros((40, 40), bool)
    m[18:29, 5:13] = True
    m[22:24, 8:10] = False
    return m


def _ring(pts, crs: str | None):
    if crs is None:
        return [list(p) for p in pts] + [list(pts[0])]
    xs, ys = transform(CRS.from_user_input(UTM), CRS.from_user_input(crs), [p[0] for p in pts], [p[1] for p in pts])
    return [[a, b] for a, b in zip(xs, ys)] + [[xs[0], ys[0]]]


def _geojson(path: Path, crs: str | None = UTM, member: bool = True, geometry_type="Polygon") -> Path:
    rings = [_ring(RECT, None if crs == UTM else crs), _ring(HOLE, None if crs == UTM else crs)]
    geom = {"type": "Polygon", "coordinates": rings}
    if geometry_type == "MultiPolygon":
        geom = {"type": "MultiPolygon", "coordinates": [rings]}
    elif geometry_type == "Point":
        geom = {"type": "Point", "coordinates": rings[0][0]}
    doc = {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": geom, "properties": {}}]}
    if member and crs is not None:
        doc["crs"] = {"type": "name", "properties": {"name": crs}}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def grid(tmp_path) -> Grid:
    small_project(tmp_path)
    return Grid.of_dsm(read_dsm(tmp_path / "dsm.tif"))


@pytest.mark.parametrize("crs, member, kind", [
    (UTM, True, "Polygon"),               # the DSM's CRS, named
    (UTM, True, "MultiPolygon"),
    ("EPSG:4326", False, "Polygon"),      # RFC 7946: WGS84 longitude/latitude, no member
    ("EPSG:3857", True, "Polygon"),       # another projected CRS, named
])
def test_a_polygon_is_the_cells_whose_centres_it_contains(grid, tmp_path, crs, member, kind):
    notes = []
    mask = area_mask(_geojson(tmp_path / "a.geojson", crs, member, kind), grid, "ranking.areas.a", notes.append)
    assert mask.dtype == bool and mask.shape == (40, 40)
    np.testing.assert_array_equal(mask, _want())
    assert not notes


def test_projected_coordinates_without_a_crs_member_are_the_dsms_with_a_warning(grid, tmp_path):
    notes = []
    mask = area_mask(_geojson(tmp_path / "a.geojson", UTM, member=False), grid, "ranking.areas.a", notes.append)
    np.testing.assert_array_equal(mask, _want())
    assert len(notes) == 1 and notes[0].startswith("a.geojson: no 'crs' member and coordinates that are not "
                                                   "longitude/latitude")


def test_a_mask_raster_on_the_dsm_grid(grid, tmp_path):
    values = np.zeros((40, 40))
    values[3:7, 20:25] = 2.0
    values[5, 22] = np.nan  # nodata: outside
    dsm_file(tmp_path / "m.tif", values)
    want = values > 0
    np.testing.assert_array_equal(area_mask(tmp_path / "m.tif", grid, "ranking.areas.m"), want & np.isfinite(values))
    dsm_file(tmp_path / "shifted.tif", values, x0=X0 + 0.5)
    with pytest.raises(InputFileError, match=r"shifted\.tif: the area ranking\.areas\.m is a raster on another grid "
                                             r"than the DSM's \(40 x 40 cells from \(690000\.50, 5336040\.00\) at 1 m "
                                             r"vs 40 x 40 from \(690000\.00, 5336040\.00\) at 1 m\); warp it"):
        area_mask(tmp_path / "shifted.tif", grid, "ranking.areas.m")


@pytest.mark.parametrize("make, match", [
    (lambda d: _geojson(d / "p.geojson", geometry_type="Point"),
     r"p\.geojson: feature 1 of layer 'p' \(the area ranking\.areas\.a\) is a 'Point', not a Polygon or MultiPolygon"),
    (lambda d: (d / "e.geojson").write_text('{"type": "FeatureCollection", "features": []}') and d / "e.geojson",
     r"e\.geojson: the area ranking\.areas\.a has no polygon"),
    (lambda d: (d / "j.geojson").write_text("{not json") and d / "j.geojson",
     r"j\.geojson: cannot read the area ranking\.areas\.a as a vector file \(not recognized as being in a "
     r"supported file format\.\)$"),
    (lambda d: (d / "t.tif").write_text("not a raster") and d / "t.tif",
     r"t\.tif: cannot read the area ranking\.areas\.a as a raster or a vector file"),
    (lambda d: (d / "streets.gpkg").write_bytes(b"SQLite format 3\x00") and d / "streets.gpkg",
     r"streets\.gpkg: cannot read the area ranking\.areas\.a as a vector file \(not recognized"),
    (lambda d: _geojson(d / "far.geojson", crs=UTM, member=False).write_text(
        (d / "far.geojson").read_text().replace("6900", "6700")) and d / "far.geojson",
     r"far\.geojson: the area ranking\.areas\.a covers no cell centre of the DSM \(x 690000\.0\.\.690040\.0, "
     r"y 5336000\.0\.\.5336040\.0\); check its CRS"),
])
def test_bad_areas_name_the_file_and_the_key(grid, tmp_path, make, match):
    with pytest.raises(InputFileError, match=match):
        area_mask(make(tmp_path), grid, "ranking.areas.a")


def _areas_project(folder: Path) -> Path:
    """The small scene, a box tree, and two areas: the rectangle around the tree (polygons) and the
    building's roof (a mask raster)."""
    cfg = small_project(folder, configurations=2)
    roof = np.zeros((40, 40))
    roof[10:14, 5:30] = 1.0
    dsm_file(folder / "roof.tif", roof)
    _geojson(folder / "yard.geojson")
    raw = yaml.safe_load(cfg.read_text())
    raw["ranking"] = {"areas": {"yard": "yard.geojson", "roof": "roof.tif"}}
    return write_config(cfg, raw)


def test_each_area_is_ranked_by_its_own_cells_and_the_results_stay_the_same(tmp_path):
    cfg = _areas_project(tmp_path / "p")
    out = tmp_path / "p" / "out"
    lines = []
    run(load_config(cfg), progress=False, echo=lines.append)
    text = "\n".join(lines)
    assert "area 'yard', 84 cells:" in text and "area 'roof', 100 cells:" in text
    masks = {"yard": _want(), "roof": np.zeros((40, 40), bool)}
    masks["roof"][10:14, 5:30] = True
    for area, mask in masks.items():
        table = pd.read_csv(out / f"ranking_{area}.csv").set_index("name")
        for name in ("c0", "c1"):
            with xr.open_dataset(out / f"{name}.nc") as ds:
                for var, col in (("sun_hours", "mean_sun_hours_h"),
                                 ("direct_irradiation", "mean_direct_irradiation_Wh_m2")):
                    want = np.nanmean(ds[var].values.astype(np.float64)[mask])
                    assert table.loc[name, col] == pytest.approx(want, rel=1e-5), (area, name, col)  # %.6g
    yard = pd.read_csv(out / "ranking_yard.csv").set_index("name")
    assert yard.loc["c1", "mean_direct_irradiation_Wh_m2"] < yard.loc["c0", "mean_direct_irradiation_Wh_m2"]
    assert list(yard["rank"]) == [1, 2]
    # the tree's shadow never reaches the roof: the same means, one shared rank
    roof = pd.read_csv(out / "ranking_roof.csv")
    assert roof["mean_direct_irradiation_Wh_m2"].nunique() == 1 and list(roof["rank"]) == [1, 1]
    whole, yard_csv = (out / "ranking.csv").read_bytes(), (out / "ranking_yard.csv").read_bytes()
    files = {p.name: p.read_bytes() for p in out.glob("*.nc")}

    # areas change no result: without them the input hashes are the same, --resume keeps every file,
    # the whole-grid ranking is the same, and the area rankings no longer asked for are gone
    raw = yaml.safe_load(cfg.read_text())
    del raw["ranking"]
    write_config(cfg, raw)
    lines = []
    summary = run(load_config(cfg), resume=True, progress=False, echo=lines.append)
    assert sorted(summary.resumed) == ["c0", "c1"]
    assert {p.name: p.read_bytes() for p in out.glob("*.nc")} == files
    assert (out / "ranking.csv").read_bytes() == whole
    assert not list(out.glob("ranking_*.csv"))

    # `uhi-sim rank DIR --area` gives the run's area ranking, byte for byte, and keeps ranking.csv
    r = cli("rank", str(out), "--area", f"yard={tmp_path / 'p' / 'yard.geojson'}")
    assert r.returncode == 0, r.stderr
    assert "area 'yard', 84 cells:" in r.stdout
    assert (out / "ranking_yard.csv").read_bytes() == yard_csv
    assert (out / "ranking.csv").read_bytes() == whole

    # ... and so does the same yard as a layer of a two-layer GeoPackage in WGS84, named as QGIS does
    plan = tmp_path / "p" / "plan.gpkg"
    trees = shapely.points(_ring([(X0 + 1, Y0 - 1), (X0 + 3, Y0 - 1)], "EPSG:4326")[:2])
    yard = shapely.Polygon(_ring(RECT, "EPSG:4326"), [_ring(HOLE, "EPSG:4326")])
    for layer, geoms, kind in (("trees", trees, "Point"), ("yard", [yard], "Polygon")):
        pyogrio.raw.write(plan, geometry=shapely.to_wkb(geoms), field_data=[], fields=[], geometry_type=kind,
                          crs="EPSG:4326", layer=layer, append=layer != "trees")
    r = cli("rank", str(out), "--area", f"yard={plan}|layername=yard")
    assert r.returncode == 0, r.stderr
    assert (out / "ranking_yard.csv").read_bytes() == yard_csv
    r = cli("rank", str(out), "--area", f"yard={plan}")
    assert r.returncode == 2
    assert one_error_line(r.stderr).endswith(f"plan.gpkg: 2 layers (trees, yard); say which holds the area --area "
                                             f"yard with --area yard='{plan}|layername=yard'")

    # without --area, `rank` rewrites ranking.csv alone and says which area ranking it left as it was
    r = cli("rank", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == (f"uhi-sim: warning: {out / 'ranking_yard.csv'}: not updated (an earlier ranking of "
                                "area 'yard'); rank with --area yard=FILE to update it, or delete it")
    assert (out / "ranking_yard.csv").read_bytes() == yard_csv


def test_area_errors_at_the_command_line(tmp_path):
    cfg = _areas_project(tmp_path / "p")
    raw = yaml.safe_load(cfg.read_text())
    raw["ranking"]["areas"]["bad/name"] = "yard.geojson"
    write_config(cfg, raw)
    r = cli("validate", str(cfg), "--no-gl")
    assert r.returncode == 2
    assert "ranking.areas" in one_error_line(r.stderr) and "'bad/name' is not file-safe" in r.stderr
    raw["ranking"]["areas"] = {"gone": "missing.geojson"}
    write_config(cfg, raw)
    r = cli("validate", str(cfg), "--no-gl")
    assert r.returncode == 2
    assert one_error_line(r.stderr).endswith("ranking.areas.gone: file not found: " + str(tmp_path / "p" / "missing.geojson"))
    r = cli("rank", str(tmp_path / "p"), "--area", "yard")
    assert r.returncode == 2 and "--area 'yard': give NAME=FILE" in one_error_line(r.stderr)


def test_an_area_over_nodata_only_is_refused(tmp_path):
    cfg = _areas_project(tmp_path / "p")
    hole = [(X0 + 30.2, Y0 - 30.8), (X0 + 30.8, Y0 - 30.8), (X0 + 30.8, Y0 - 30.2), (X0 + 30.2, Y0 - 30.2)]
    (tmp_path / "p" / "hole.geojson").write_text(json.dumps({
        "type": "Polygon", "coordinates": [[list(p) for p in hole] + [list(hole[0])]],
        "crs": {"type": "name", "properties": {"name": UTM}}}))
    raw = yaml.safe_load(cfg.read_text())
    raw["ranking"]["areas"] = {"hole": "hole.geojson"}
    write_config(cfg, raw)
    with pytest.raises(InputFileError, match=r"hole\.geojson: the area ranking\.areas\.hole covers only nodata cells"):
        prepare(load_config(cfg))
    with pytest.raises(ConfigError):
        raw["ranking"]["areas"] = {"x": 3}
        write_config(cfg, raw)
        load_config(cfg)


def test_equal_means_share_a_rank_and_no_value_ranks_last():
    from uhi_sim.ranking import rank_table

    rows = [{"name": n, "mean_sun_hours_h": 1.0, "mean_direct_irradiation_Wh_m2": v}
            for n, v in (("b", 5.0), ("a", 5.0), ("c", 3.0), ("d", float("nan")), ("baseline", 7.0))]
    df = rank_table(rows)
    assert list(df["name"]) == ["c", "a", "b", "baseline", "d"]
    assert list(df["rank"]) == [1, 2, 2, 4, 5]
    assert df["delta_direct_irradiation_Wh_m2"].tolist()[:4] == [-4.0, -2.0, -2.0, 0.0]


def test_the_ranking_picture_has_a_panel_per_area_and_needs_a_value(tmp_path):
    import matplotlib.image

    from uhi_sim.maps import plot_ranking
    from uhi_sim.ranking import rank_table

    def table(deltas):
        return rank_table([{"name": n, "mean_sun_hours_h": 1.0, "mean_direct_irradiation_Wh_m2": 100.0 + d}
                           for n, d in deltas.items()])

    whole = table({"baseline": 0.0, "park": -3.0, "street": -1.5})
    out = plot_ranking(tmp_path, whole, {"street": table({"baseline": 0.0, "park": 0.0, "street": -25.0})})
    assert out == tmp_path / "ranking.png"
    one = plot_ranking(tmp_path, whole, out=tmp_path / "one.png")
    w2, w1 = matplotlib.image.imread(out).shape[1], matplotlib.image.imread(one).shape[1]
    assert w2 > 1.6 * w1  # a second panel
    assert plot_ranking(tmp_path, table({"park": -3.0, "street": -1.5}), out=tmp_path / "values.png") is not None
    nothing = whole.assign(mean_sun_hours_h=float("nan"), mean_direct_irradiation_Wh_m2=float("nan"), value=float("nan"))
    assert plot_ranking(tmp_path, nothing, out=tmp_path / "none.png") is None  # a run without effect direct
    assert not (tmp_path / "none.png").exists()
