"""The bundled demo data (data/demo/) is reproducible and consistent with its README."""

from __future__ import annotations

import csv
import hashlib
import math
import pathlib

import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine

from uhi_sim import demo

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "data" / "demo"
FACES_PER_TREE = 560
TREE_COUNTS = {"park": 30, "street": 20}


def _sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_csv(plan: str) -> list[dict[str, float]]:
    with open(DATA / f"{plan}_trees.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and list(rows[0]) == ["x", "y", "z", "height", "rotation"]
    return [{k: float(v) for k, v in r.items()} for r in rows]


def _read_obj(path: pathlib.Path) -> tuple[np.ndarray, list[tuple[str, str, list[int]]]]:
    """Vertices and (object, material, face) records, parsed by hand."""
    verts, faces = [], []
    obj = mat = None
    for line in path.read_text(encoding="utf-8").splitlines():
        p = line.split()
        if not p:
            continue
        if p[0] == "v":
            verts.append([float(v) for v in p[1:4]])
        elif p[0] == "o":
            obj = p[1]
        elif p[0] == "usemtl":
            mat = p[1]
        elif p[0] == "f":
            assert len(p) == 4, "faces must be triangles"
            faces.append((obj, mat, [int(i) - 1 for i in p[1:]]))
    return np.asarray(verts), faces


@pytest.fixture(scope="module")
def dsm():
    with rasterio.open(DATA / "dsm.tif") as ds:
        return ds.read(1).astype(np.float64), ds.profile.copy(), ds.transform


def test_regenerating_gives_byte_identical_files(tmp_path):
    paths = demo.make_demo_data(tmp_path)
    assert set(paths) >= {"dsm", "park_obj", "street_obj", "park_csv", "street_csv", "mtl", "readme"}
    different = []
    for new in paths.values():
        assert new.parent == tmp_path / "demo"
        bundled = DATA / new.name
        assert bundled.is_file(), f"{bundled} is missing: run `python -m uhi_sim.demo`"
        if _sha256(new) != _sha256(bundled):
            different.append(new.name)
    assert not different, f"regenerated files differ from data/demo/: {different}"
    # rasterio must not have left a PAM sidecar
    assert not list((tmp_path / "demo").glob("*.aux.xml"))


def test_dsm_has_documented_grid(dsm):
    a, profile, transform = dsm
    assert a.shape == (200, 200)
    assert profile["count"] == 1
    assert profile["dtype"] == "float32"
    assert profile["nodata"] == -9999.0
    assert profile["crs"].to_epsg() == 27700
    assert transform == Affine(1.0, 0.0, 530000.0, 0.0, -1.0, 181200.0)
    assert np.isfinite(a).all() and not (a == -9999.0).any()


def test_dsm_scene_matches_layout(dsm):
    a, _, _ = dsm
    ground = demo.ground_heights()
    assert 14.5 <= ground.min() and ground.max() <= 25.5
    gy, gx = np.gradient(ground)
    assert 5.0 < math.degrees(math.atan(np.hypot(gx, gy).max())) <= 10.5
    above = a - ground
    assert np.allclose(above[~demo.building_mask()], 0.0, atol=1e-4)
    courtyard = next(b.hole for b in demo.BUILDINGS if b.hole is not None)
    assert courtyard.r1 - courtyard.r0 == 20 and courtyard.c1 - courtyard.c0 == 20
    for rect in (demo.STREET, demo.SIDE_STREET, demo.PARK, courtyard):
        assert np.allclose(above[rect.r0 : rect.r1, rect.c0 : rect.c1], 0.0, atol=1e-4)
    assert demo.PARK.r1 - demo.PARK.r0 == 70 and demo.PARK.c1 - demo.PARK.c0 == 70
    assert demo.STREET.r1 - demo.STREET.r0 == 15
    for b in demo.BUILDINGS:
        fp = b.footprint(a.shape)
        roof = a[fp]
        assert np.ptp(roof) == 0.0, f"{b.name}: roof is not flat"
        assert above[fp].min() >= b.height - 1e-3
        assert 6.0 <= b.height <= 25.0 or b.name == "T"
    tower = next(b for b in demo.BUILDINGS if b.name == "T")
    assert 38.0 <= tower.height <= 42.0


@pytest.mark.parametrize("plan", ["park", "street"])
def test_tree_bases_on_open_ground(dsm, plan):
    a, _, transform = dsm
    trees = _read_csv(plan)
    assert len(trees) == TREE_COUNTS[plan]
    for t in trees:
        col = (t["x"] - transform.c) / transform.a
        row = (t["y"] - transform.f) / transform.e
        assert 1.0 <= col <= 199.0 and 1.0 <= row <= 199.0, f"tree at {t} is outside the DSM"
        r, c = int(row), int(col)
        assert abs(a[r, c] - t["z"]) <= 0.5, f"tree at {t} is not at ground level (DSM {a[r, c]:.2f})"
        # no wall right next to the trunk
        near = a[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3]
        assert near.max() <= t["z"] + 1.0, f"tree at {t} stands next to a building"
        assert 7.0 <= t["height"] <= 10.0
        assert 0.0 <= t["rotation"] < 360.0


def test_park_trees_are_spaced_in_the_park():
    xy = np.array([[t["x"], t["y"]] for t in _read_csv("park")])
    xmin, ymin, xmax, ymax = demo.PARK.bounds()
    assert ((xy[:, 0] > xmin) & (xy[:, 0] < xmax) & (xy[:, 1] > ymin) & (xy[:, 1] < ymax)).all()
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices(len(xy))] = np.inf
    assert d.min() >= 8.0


def test_street_trees_line_the_canyon():
    xmin, ymin, xmax, ymax = demo.STREET.bounds()
    trees = _read_csv("street")
    for t in trees:
        assert ymin + 2.0 <= t["y"] <= ymax - 2.0
    north = sorted(t["x"] for t in trees if t["y"] > 0.5 * (ymin + ymax))
    south = sorted(t["x"] for t in trees if t["y"] < 0.5 * (ymin + ymax))
    assert len(north) >= 8 and len(south) >= 8
    assert np.allclose(np.diff(north), 10.0)


@pytest.mark.parametrize("plan", ["park", "street"])
def test_obj_loads_with_pywavefront(plan):
    pywavefront = pytest.importorskip("pywavefront")
    scene = pywavefront.Wavefront(str(DATA / f"{plan}.obj"), collect_faces=True, create_materials=True)
    n = TREE_COUNTS[plan]
    assert len(scene.mesh_list) == n
    for mesh in scene.mesh_list:
        assert len(mesh.faces) == FACES_PER_TREE
        assert {m.name for m in mesh.materials} == {"grass", "dirt"}
    assert {"grass", "dirt"} <= set(scene.materials)
    assert not scene.materials["grass"].is_default  # tree.mtl was found next to the OBJ
    assert len(scene.vertices) == n * 126


@pytest.mark.parametrize("plan", ["park", "street"])
def test_obj_trees_match_csv_and_keep_winding(plan):
    verts, faces = _read_obj(DATA / f"{plan}.obj")
    trees = _read_csv(plan)
    by_obj: dict[str, list[tuple[str, list[int]]]] = {}
    for obj, mat, f in faces:
        by_obj.setdefault(obj, []).append((mat, f))
    assert list(by_obj) == [f"tree_{i:03d}" for i in range(len(trees))]
    for t, (name, fl) in zip(trees, by_obj.items()):
        mats = [m for m, _ in fl]
        assert mats.count("grass") == 356 and mats.count("dirt") == 204, name
        tri = verts[np.array([f for _, f in fl])]
        v = verts[np.unique(np.array([f for _, f in fl]))]
        # base at (x, y, z), height as listed
        assert v[:, 2].min() == pytest.approx(t["z"], abs=1e-3)
        assert v[:, 2].max() - v[:, 2].min() == pytest.approx(t["height"], abs=1e-3)
        trunk = verts[np.unique(np.array([f for m, f in fl if m == "dirt"]))]
        low = trunk[trunk[:, 2] <= trunk[:, 2].min() + 1e-3]
        assert low[:, 0].mean() == pytest.approx(t["x"], abs=1e-3)
        assert low[:, 1].mean() == pytest.approx(t["y"], abs=1e-3)
        # counter-clockwise seen from outside, as in the Y-up source: positive signed volume
        rel = tri - np.array([t["x"], t["y"], t["z"]])
        vol = np.einsum("ij,ij->i", rel[:, 0], np.cross(rel[:, 1], rel[:, 2])).sum() / 6.0
        assert vol > 0.0, f"{name}: winding flipped"


def test_tree_model_conversion_is_a_proper_rotation():
    model = demo.load_tree_model()
    assert model.height == pytest.approx(1.941, abs=1e-3)
    assert model.base_obj[0] == pytest.approx(0.5) and model.base_obj[2] == pytest.approx(-0.5)
    assert sum(len(f) for f in model.faces.values()) == FACES_PER_TREE
    assert len(model.faces["grass"]) == 356 and len(model.faces["dirt"]) == 204
    assert model.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    # placing with height H gives a tree H tall, base at the given point
    w = demo.place_tree(model, 10.0, 20.0, 30.0, 8.0, 45.0)
    assert w[:, 2].min() == pytest.approx(30.0) and w[:, 2].max() == pytest.approx(38.0)
