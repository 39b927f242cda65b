"""Tree positions in another CRS than the DSM's: GeoJSON in WGS84 (RFC 7946), a GeoJSON ``crs`` member,
CSV ``lon, lat`` columns and the ``trees.crs`` key all place the trees where the same trees given in
the DSM's CRS stand (the demo's park, EPSG:27700), and give the same results.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from rasterio.crs import CRS
from rasterio.warp import transform

from uhi_sim.config import parse_config
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.scene.instances import read_positions
from uhi_sim.scene.vector import LONLAT

REPO = pathlib.Path(__file__).resolve().parents[1]
DEMO = REPO / "data" / "demo"
MODEL = REPO / "data" / "trees" / "kenney" / "tree.obj"
BNG = CRS.from_epsg(27700)


def _park() -> pd.DataFrame:
    return pd.read_csv(DEMO / "park_trees.csv")


def _to(crs: str, x, y):
    xs, ys = transform(BNG, CRS.from_user_input(crs), list(x), list(y))
    return np.asarray(xs), np.asarray(ys)


def _features(x, y, park: pd.DataFrame) -> list[dict]:
    return [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [float(a), float(b)]},
             "properties": {"z": float(r.z), "height": float(r.height), "rotation": float(r.rotation)}}
            for a, b, r in zip(x, y, park.itertuples())]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> pathlib.Path:
    """The park's 30 trees in four other forms."""
    d = tmp_path_factory.mktemp("positions_crs")
    park = _park()
    lon, lat = _to("EPSG:4326", park.x, park.y)
    (d / "rfc7946.geojson").write_text(json.dumps({"type": "FeatureCollection",
                                                   "features": _features(lon, lat, park)}))
    mx, my = _to("EPSG:3857", park.x, park.y)
    (d / "mercator.geojson").write_text(json.dumps({
        "type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3857"}},
        "features": _features(mx, my, park)}))
    park.drop(columns=["x", "y"]).assign(lon=lon, lat=lat).to_csv(d / "lonlat.csv", index=False)
    park.assign(x=lon, y=lat).to_csv(d / "xy_in_4326.csv", index=False)  # a GIS's X/Y export of a WGS84 layer
    (d / "projected.geojson").write_text(json.dumps({"type": "FeatureCollection",
                                                     "features": _features(park.x, park.y, park)}))
    return d


def _config(d: pathlib.Path, trees: dict[str, dict], out: pathlib.Path) -> dict:
    confs = [{"name": "csv", "trees": {"positions": str(DEMO / "park_trees.csv"), "model": str(MODEL)}}]
    confs += [{"name": name, "trees": {"model": str(MODEL), **t}} for name, t in trees.items()]
    return {"name": "crs", "dsm": str(DEMO / "dsm.tif"),
            "sun": {"positions": [{"azimuth": 135.0, "elevation": 30.0, "dni": 800.0},
                                  {"azimuth": 250.0, "elevation": 15.0, "dni": 500.0}]},
            "configurations": confs, "render": {"pixel_size": 0.5, "strategy": "instanced"},
            "output": {"dir": str(out), "maps": False}}


def test_read_positions_reports_the_crs_the_file_gives(files):
    cols, crs = read_positions(files / "rfc7946.geojson")
    assert crs == LONLAT and cols["x"].min() > -1 and cols["y"].min() > 51
    assert read_positions(files / "mercator.geojson")[1] == "EPSG:3857"  # the 'crs' member, as GDAL names it
    cols, crs = read_positions(files / "lonlat.csv")
    assert crs == LONLAT
    np.testing.assert_array_equal(cols["x"], pd.read_csv(files / "lonlat.csv")["lon"])
    assert read_positions(DEMO / "park_trees.csv")[1] is None
    assert read_positions(files / "xy_in_4326.csv")[1] is None  # CSV x, y: the DSM's CRS unless trees.crs
    assert read_positions(files / "xy_in_4326.csv", crs="EPSG:4326")[1] == "EPSG:4326"
    notes = []
    assert read_positions(files / "projected.geojson", warn=notes.append)[1] is None
    assert len(notes) == 1 and "projected.geojson: no 'crs' member and coordinates that are not longitude/latitude" \
        in notes[0] and "read in the DSM's CRS" in notes[0]


def test_every_form_places_the_trees_where_the_csv_does_and_gives_its_results(files, tmp_path):
    forms = {"rfc7946": {"positions": str(files / "rfc7946.geojson")},
             "mercator": {"positions": str(files / "mercator.geojson")},
             "lonlat": {"positions": str(files / "lonlat.csv")},
             "key": {"positions": str(files / "xy_in_4326.csv"), "crs": "EPSG:4326"},
             "projected": {"positions": str(files / "projected.geojson")}}
    cfg = parse_config(_config(files, forms, tmp_path / "out"), base_dir=files)
    scene = prepare(cfg)
    want = scene.trees["csv"].instances.xyz
    park = _park()
    np.testing.assert_array_equal(want[:, :2], park[["x", "y"]].to_numpy())
    for name in forms:
        got = scene.trees[name].instances.xyz
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-3, err_msg=name)  # [m]: OSGB36 <-> WGS84 and back, to 0.9 mm
        np.testing.assert_array_equal(scene.trees[name].instances.rotation, park.rotation, err_msg=name)
    assert sum("projected.geojson: no 'crs' member" in n for n in scene.warnings) == 1
    run(cfg, progress=False, echo=lambda *a: None)
    with xr.open_dataset(tmp_path / "out" / "csv.nc") as ds:
        base = ds["direct_irradiation"].values
    assert np.nanmax(base) > 0
    for name in forms:
        with xr.open_dataset(tmp_path / "out" / f"{name}.nc") as ds:
            got = ds["direct_irradiation"].values
        if name == "projected":  # the same numbers as the CSV: the same float64 positions
            np.testing.assert_array_equal(got, base)
            continue
        # positions within a millimetre: a few sun-view pixels at crown edges flip, nothing else changes
        differ = ~np.isclose(got, base, rtol=0, atol=1e-3, equal_nan=True)
        assert differ.mean() < 1e-3, (name, differ.sum())
        assert np.nansum(got, dtype=np.float64) == pytest.approx(np.nansum(base, dtype=np.float64), rel=1e-4), name


def test_lonlat_positions_need_a_dsm_with_a_crs(files, tmp_path):
    import rasterio

    with rasterio.open(DEMO / "dsm.tif") as src:
        profile, data = src.profile.copy(), src.read(1)
    profile.pop("crs", None)
    with rasterio.open(tmp_path / "nocrs.tif", "w", **profile) as dst:
        dst.write(data, 1)
    data = _config(files, {"rfc7946": {"positions": str(files / "rfc7946.geojson")}}, tmp_path / "out")
    data.update(dsm=str(tmp_path / "nocrs.tif"), site={"latitude": 51.5, "longitude": -0.12})
    with pytest.raises(InputFileError, match=r"rfc7946\.geojson: the tree positions are in OGC:CRS84, but the DSM "
                                             r"has no CRS to move them into"):
        prepare(parse_config(data, base_dir=files))


def test_xy_in_degrees_without_the_key_names_the_key(files, tmp_path):
    park = _park()
    lon, lat = _to("EPSG:4326", park.x, park.y)
    park.drop(columns=["z"]).assign(x=lon, y=lat).to_csv(tmp_path / "noz.csv", index=False)
    data = _config(files, {"noz": {"positions": str(tmp_path / "noz.csv")}}, tmp_path / "out")
    with pytest.raises(InputFileError, match=r"noz\.csv: 30 tree\(s\) without z lie outside the DSM or on nodata "
                                             r"\(first at x=-0\.\d+, y=51\.\d+\); check their CRS \(key trees\.crs\)"):
        prepare(parse_config(data, base_dir=files))


@pytest.mark.parametrize("crs_member", [
    {"type": "link", "properties": {"href": "x.prj"}},
    {"type": "name", "properties": {"name": "EPSG:nope"}},
])
def test_crs_members_gdal_cannot_read_count_as_none(files, tmp_path, crs_member):
    """GDAL reads a GeoJSON whose 'crs' member names no CRS as RFC 7946 WGS84 (as QGIS does): its projected
    coordinates are then read in the DSM's CRS, with the note that says how to name the CRS."""
    doc = json.loads((files / "projected.geojson").read_text())
    doc["crs"] = crs_member
    (tmp_path / "bad.geojson").write_text(json.dumps(doc))
    notes = []
    cols, crs = read_positions(tmp_path / "bad.geojson", warn=notes.append)
    assert crs is None
    np.testing.assert_array_equal(cols["x"], _park().x)
    assert len(notes) == 1 and notes[0].startswith("bad.geojson: no 'crs' member and coordinates that are not "
                                                   "longitude/latitude") and "GDAL cannot read" in notes[0]


def test_an_unknown_trees_crs_key_is_a_config_error(files, tmp_path):
    data = _config(files, {"k": {"positions": str(files / "lonlat.csv"), "crs": "EPSG:99999999"}}, tmp_path / "o")
    with pytest.raises(ConfigError, match=r"c\.yaml: configurations\[1\]\.trees\.crs: unknown CRS 'EPSG:99999999'"):
        parse_config(data, base_dir=files, source="c.yaml")


def test_projected_positions_said_to_be_degrees_name_the_first_tree(files, tmp_path):
    data = _config(files, {"k": {"positions": str(DEMO / "park_trees.csv"), "crs": "EPSG:4326"}}, tmp_path / "o")
    with pytest.raises(InputFileError, match=r"park_trees\.csv: 30 tree position\(s\) are not longitude/latitude in "
                                             r"EPSG:4326 \(first: tree 1 at x=530068\.81, y=181055\.76\); check their CRS"):
        prepare(parse_config(data, base_dir=files))
