"""The sky view factor against closed forms (real EGL renders of the hemisphere directions)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr
from scenes import X0, Y0, config, write_obj, write_raster

from uhi_sim.config import parse_config
from uhi_sim.effects.sky import SkySums, band_counts, hemisphere_directions
from uhi_sim.run import run
from uhi_sim.scene.mesh import TREE
from uhi_sim.validation.sky_closed_forms import canyon_floor, canyon_floor_mean, pit_floor


def _run(tmp_path, heights, directions=400, **extra):
    dsm = write_raster(tmp_path / "dsm.tif", heights)
    confs = extra.pop("configurations", [{"name": "c"}])
    data = config(tmp_path, dsm, confs, effects=extra.pop("effects", ["sky"]), sky={"directions": directions}, **extra)
    summary = run(parse_config(data), progress=False, echo=lambda *a: None)
    return summary, xr.open_dataset(tmp_path / "out" / f"{confs[0]['name']}.nc")


# ------------------------------------------------------------------------------------------
# the quadrature itself (no GL)

@pytest.mark.parametrize("n", [4, 16, 64, 145, 400, 1000])
def test_quadrature_weights(n):
    d, m = hemisphere_directions(n)
    assert d.shape == m.shape == (n, 3) and band_counts(n).sum() == n
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert (d[:, 2] > 0).all()
    assert m[:, 2].sum() == pytest.approx(math.pi)  # projected solid angle of the hemisphere
    np.testing.assert_allclose(m[:, :2].sum(axis=0), 0.0, atol=1e-12)
    # open faces: horizontal 1, vertical 1/2, facing down 0, tilted (1 + cos b) / 2
    normals = np.array([[0, 0, 1], [1, 0, 0], [0, -1, 0], [0, 0, -1], [math.sin(0.5), 0, math.cos(0.5)]])
    sums = SkySums.zeros(normals)
    for dk, mk in zip(d, m):
        sums.add(np.ones(len(normals)), normals @ dk, normals @ mk)
    np.testing.assert_allclose(sums.svf(), [1.0, 0.5, 0.5, 0.0, (1 + math.cos(0.5)) / 2], atol=1e-12)


def test_145_directions_follow_solweig_bands():
    counts = band_counts(145)
    assert len(counts) == 8  # 11.25 deg bands, like SOLWEIG's (Robinson & Stone) 145 patches
    d, _ = hemisphere_directions(145)
    assert np.degrees(np.arcsin(d[:, 2].min())) < 11.25


# ------------------------------------------------------------------------------------------
# rendered

def test_open_plane_is_one_and_diffuse_is_svf_times_dhi(tmp_path):
    summary, ds = _run(tmp_path, np.zeros((20, 20)), directions=64, effects=["direct", "sky", "global"])
    with ds:
        np.testing.assert_allclose(ds["sky_view_factor"].values, 1.0, atol=1e-6)
        np.testing.assert_allclose(ds["diffuse_irradiation"].values, 100.0, rtol=1e-6)  # DHI 100 W m-2, 1 h
        np.testing.assert_allclose(ds["global_irradiation"].values,
                                   ds["direct_irradiation"].values + ds["diffuse_irradiation"].values, rtol=1e-6)
        assert ds["sky_view_factor"].attrs["units"] == "1"
        assert "standard_name" not in ds["diffuse_irradiation"].attrs  # the CF table has no time integral of the diffuse flux
    assert summary.passes.sky_renders == 64 and summary.passes.sun_renders == 1


def test_tilted_plane(tmp_path):
    """An open plane tilted by 30 deg: (1 + cos 30) / 2 on every cell (per-face normals). Border cells
    are left out (the DSM mesh flattens their outer corners); directions grazing the plane cost a few
    thousandths."""
    cols = np.arange(30)
    h = np.tile(cols * math.tan(math.radians(30.0)), (30, 1))
    _, ds = _run(tmp_path, h, directions=64)
    with ds:
        svf = ds["sky_view_factor"].values[1:-1, 1:-1]
    np.testing.assert_allclose(svf, (1 + math.cos(math.radians(30))) / 2, atol=0.005)


def test_street_canyon_floor(tmp_path):
    """Infinitely long canyon, H = W = 10 m: the floor's mean SVF is sqrt(1 + (H/W)^2) - H/W
    (Johnson & Watson 1984); at distance x from a wall (1 m cells, x at cell centres)
    (x / sqrt(x^2 + H^2) + (W - x) / sqrt((W - x)^2 + H^2)) / 2, i.e. 1 / sqrt(1 + (2H/W)^2)
    on the centre line. Roofs see the whole sky."""
    H, W = 10.0, 10
    h = np.zeros((100, 40))
    h[:, :15] = H
    h[:, 15 + W:] = H
    _, ds = _run(tmp_path, h, directions=400)
    with ds:
        svf = ds["sky_view_factor"].values.astype(float)
    floor = svf[40:60, 15:15 + W].mean(axis=0)  # the middle of the 100 m canyon
    assert floor.mean() == pytest.approx(canyon_floor_mean(H, W), abs=0.005)
    np.testing.assert_allclose(floor, canyon_floor(np.arange(W) + 0.5, H, W), atol=0.008)
    assert floor[4:6].mean() == pytest.approx(1 / math.sqrt(1 + (2 * H / W) ** 2), abs=0.006)
    np.testing.assert_allclose(svf[40:60, 2:12], 1.0, atol=1e-6)


def test_square_pit(tmp_path):
    """The floor of a 20 x 20 m pit 10 m deep sees the sky through its square mouth (Howell C-11)."""
    a, D = 10.0, 10.0
    h = np.full((40, 40), D)
    h[10:30, 10:30] = 0.0
    _, ds = _run(tmp_path, h, directions=400)
    with ds:
        svf = ds["sky_view_factor"].values.astype(float)
    expected = np.mean([pit_floor(x, y, a, D) for x in (-0.5, 0.5) for y in (-0.5, 0.5)])  # the 4 centre cells
    assert svf[19:21, 19:21].mean() == pytest.approx(expected, abs=0.006)


def _bowl(center, radius, n_phi=12, n_az=48):
    """Triangles of a hemispherical bowl (open at the top), normals facing its centre."""
    cx, cy, cz = center
    phi = np.linspace(0, math.pi / 2, n_phi + 1)
    az = np.linspace(0, 2 * math.pi, n_az + 1)
    P = np.stack([cx + radius * np.outer(np.sin(phi), np.cos(az)), cy + radius * np.outer(np.sin(phi), np.sin(az)),
                  cz - radius * np.outer(np.cos(phi), np.ones_like(az))], axis=-1)
    tris = []
    for i in range(n_phi):
        for j in range(n_az):
            a, b, c, d = P[i, j], P[i + 1, j], P[i + 1, j + 1], P[i, j + 1]
            for t in ([a, b, c], [a, c, d]):
                t = np.array(t)
                nrm = np.cross(t[1] - t[0], t[2] - t[0])
                if np.linalg.norm(nrm) < 1e-9:
                    continue
                if nrm @ (np.asarray(center) - t.mean(axis=0)) < 0:
                    t = t[[0, 2, 1]]
                tris.append([tuple(v) for v in t])
    return tris


def test_hemisphere_bowl_every_inner_face_sees_half(tmp_path):
    """Inside a sphere the view factor to any part is its share of the area: every face of a
    hemispherical bowl sees the sky (the missing half) with SVF = 1/2, wherever it sits.
    (Faces of ~0.5 m2 need pixels finer than the default 0.5 m: at 0.5 m the median is 0.515.)"""
    obj = write_obj(tmp_path / "bowl.obj", [("bowl", _bowl((X0 + 20, Y0 - 20, 20.0), 8.0))])
    _, ds = _run(tmp_path, np.zeros((40, 40)), directions=400, output={"dir": str(tmp_path / "out"), "maps": False,
                                                                       "faces": True},
                 configurations=[{"name": "bowl", "obj": [str(obj)]}], render={"pixel_size": 0.25})
    with ds:
        tree = ds["face_kind"].values == TREE
        svf = ds["face_sky_view_factor"].values[tree].astype(float)
        z = ds["face_z"].values[tree]
    assert len(svf) > 1000
    assert np.median(svf) == pytest.approx(0.5, abs=0.01)
    low = z < 20.0 - 8.0 * math.cos(math.radians(60))  # away from the rim
    assert svf[low].mean() == pytest.approx(0.5, abs=0.01)
    np.testing.assert_allclose(svf[low], 0.5, atol=0.04)
