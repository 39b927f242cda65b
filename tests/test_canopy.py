"""Canopy rasters (SOLWEIG's CDSM) -> canopy geometry with an open trunk zone."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from scenes import X0, Y0, box_faces, config, write_obj, write_raster
from uhi_sim.config import parse_config
from uhi_sim.errors import InputFileError
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.plan import TERRAIN, make_plan
from uhi_sim.scene.canopy import canopy_mesh, read_canopy_height
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import TREE

GOTHENBURG_NODATA = -3.4028234663852886e38


def _edges(mesh):
    e = np.sort(np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


def _volume(mesh):
    t = mesh.triangles
    return np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0


@pytest.mark.parametrize("block,faces", [((1, 1), 12), ((3, 3), 9 * 4 + 12 * 2), ((2, 5), 10 * 4 + 14 * 2)])
def test_flat_block_is_a_closed_box_with_walls_only_at_its_edges(block, faces):
    ground = np.full((8, 8), 3.0)
    h = np.zeros((8, 8))
    h[2:2 + block[0], 3:3 + block[1]] = 10.0
    m = canopy_mesh(Dsm.from_array(ground), h, trunk_fraction=0.25)
    assert m.n_faces == faces
    assert (m.kind == TREE).all() and m.material_names == ["canopy"]
    assert (_edges(m) == 2).all()  # watertight
    assert _volume(m) == pytest.approx(0.75 * 10.0 * block[0] * block[1])  # outward normals, trunk zone open
    z = m.vertices[:, 2]
    assert z.min() == pytest.approx(3.0 + 2.5) and z.max() == pytest.approx(13.0)


def test_uneven_canopy_shares_corners_and_conserves_volume_roughly():
    rng = np.random.default_rng(1)
    h = np.where(rng.random((20, 20)) < 0.6, rng.uniform(2, 15, (20, 20)), 0.0)
    m = canopy_mesh(Dsm.from_array(np.zeros((20, 20))), h, 0.25)
    cells = int((h > 0).sum())
    counts = _edges(m)
    assert set(np.unique(counts)) <= {2, 4}  # 4: two canopy cells touching at one corner only
    assert m.n_faces < 12 * cells * 0.7  # far fewer faces than one box per cell
    assert _volume(m) > 0
    assert (m.area > 0).all()


def test_read_float64_with_huge_nodata_and_grid_checks(tmp_path):
    dsm = Dsm.from_array(np.zeros((6, 5)), x0=X0, y0=Y0)
    h = np.full((6, 5), GOTHENBURG_NODATA)
    h[2, 3] = 7.5
    h[4, 1] = -2.0
    path = write_raster(tmp_path / "cdsm.tif", h, dtype="float64", nodata=GOTHENBURG_NODATA)
    got = read_canopy_height(path, dsm)
    assert got.dtype == np.float64 and got[2, 3] == 7.5 and (np.delete(got.ravel(), 13) == 0).all()
    # the same values without a nodata tag: -3.4e38 still means no vegetation
    got = read_canopy_height(write_raster(tmp_path / "c2.tif", h, dtype="float64", nodata=None), dsm)
    assert got[2, 3] == 7.5 and got.sum() == 7.5
    with pytest.raises(InputFileError, match=r"6 x 4 cells, the DSM 6 x 5.*'cdsm'"):
        read_canopy_height(write_raster(tmp_path / "c3.tif", h[:, :4]), dsm)
    with pytest.raises(InputFileError, match="is not the DSM's"):
        read_canopy_height(write_raster(tmp_path / "c4.tif", h, x0=X0 + 0.5), dsm)
    with pytest.raises(InputFileError, match="canopy raster not found"):
        read_canopy_height(tmp_path / "none.tif", dsm)


def _cdsm_run(tmp_path, trunk_fraction, sun, effects=("direct",), name="cdsm"):
    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((40, 40)))
    h = np.zeros((40, 40))
    h[15:25, 15:25] = 8.0
    cdsm = write_raster(tmp_path / "cdsm.tif", h, dtype="float64", nodata=GOTHENBURG_NODATA)
    data = config(tmp_path, dsm, [{"name": name, "cdsm": {"path": str(cdsm), "trunk_fraction": trunk_fraction}}],
                  sun={"positions": [sun]}, effects=list(effects))
    run(parse_config(data), progress=False, echo=lambda *a: None)
    with xr.open_dataset(tmp_path / "out" / f"{name}.nc") as ds:
        assert ds.attrs["canopy_trunk_fraction"] == trunk_fraction
        return ds["direct_irradiation"].values.astype(float)


def test_cdsm_canopy_shades_like_the_same_box_as_an_obj(tmp_path):
    sun = {"azimuth": 200.0, "elevation": 50.0, "dni": 1000.0}
    a = _cdsm_run(tmp_path / "a", 0.5, sun)
    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((40, 40)))
    obj = write_obj(tmp_path / "box.obj", [("leaf", box_faces(X0 + 15, X0 + 25, Y0 - 25, Y0 - 15, 4.0, 8.0))])
    run(parse_config(config(tmp_path / "b", dsm, [{"name": "obj", "obj": [str(obj)]}], sun={"positions": [sun]})),
        progress=False, echo=lambda *a: None)
    with xr.open_dataset(tmp_path / "b" / "out" / "obj.nc") as ds:
        b = ds["direct_irradiation"].values.astype(float)
    assert (a < a.max() * 0.01).sum() > 80  # a real shadow
    np.testing.assert_allclose(a, b, atol=1e-3 * a.max())


def test_trunk_zone_is_open(tmp_path):
    """Sun from the south at 30 deg: under a 10 m canopy from 4 to 8 m the ground sees the sun below
    the canopy wherever its south edge is < 4 / tan 30 = 6.9 m away; with no trunk zone it is dark."""
    sun = {"azimuth": 180.0, "elevation": 30.0, "dni": 1000.0}
    open_zone = _cdsm_run(tmp_path / "open", 0.5, sun)
    closed = _cdsm_run(tmp_path / "closed", 0.0, sun)
    south = open_zone[19:24, 15:25]  # rows 19..23: 1..6 m north of the canopy's south edge (row 24)
    lit = 1000.0 * 0.5
    np.testing.assert_allclose(south, lit, rtol=1e-4)
    np.testing.assert_allclose(closed[19:24, 15:25], 0.0, atol=1e-6)


def test_cdsm_opaque_part_is_the_shared_terrain(tmp_path):
    """A canopy raster has no trunks: with transmission its opaque-only scene is the DSM itself, the
    same geometry as the baseline's: two geometries rendered, not three."""
    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((20, 20)))
    h = np.zeros((20, 20))
    h[5:10, 5:10] = 6.0
    cdsm = write_raster(tmp_path / "cdsm.tif", h)
    data = config(tmp_path, dsm, [{"name": "baseline"}, {"name": "trees", "cdsm": str(cdsm)}],
                  effects=["direct", "transmission"])
    plan = make_plan(prepare(parse_config(data)))
    assert list(plan.geometries) == [TERRAIN, plan.recipes["trees"].whole]
    assert plan.recipes["trees"].opaque == TERRAIN and plan.n_renders == 2


def test_cdsm_config_keys(tmp_path):
    from uhi_sim.errors import ConfigError

    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((4, 4)))
    cfg = parse_config(config(tmp_path, dsm, [{"name": "a", "cdsm": "c.tif"}]), base_dir=tmp_path)
    assert cfg.configurations[0].cdsm.path == tmp_path / "c.tif"  # relative to the config's folder
    assert cfg.configurations[0].cdsm.trunk_fraction == 0.25
    with pytest.raises(ConfigError, match=r"configurations\[0\].cdsm.trunk_fraction: Input should be less than 1"):
        parse_config(config(tmp_path, dsm, [{"name": "a", "cdsm": {"path": "c.tif", "trunk_fraction": 1.0}}]))
    with pytest.raises(ConfigError, match=r"unknown key 'configurations\[0\].cdsm.trunk'.*trunk_fraction"):
        parse_config(config(tmp_path, dsm, [{"name": "a", "cdsm": {"path": "c.tif", "trunk": 0.3}}]))
    with pytest.raises(InputFileError, match=r"configurations\[0\].cdsm: file not found: .*c.tif"):
        prepare(parse_config(config(tmp_path, dsm, [{"name": "a", "cdsm": "c.tif"}]), base_dir=tmp_path))
