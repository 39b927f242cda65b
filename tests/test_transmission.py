"""Trees that let light through: analytic shadows of a box canopy over a plane (real EGL renders)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from scenes import X0, Y0, box_faces, config, write_obj, write_raster
from uhi_sim.config import Transmissivity, parse_config
from uhi_sim.effects.transmission import canopy_faces, leaf_on, transmissivity_series
from uhi_sim.prepare import prepare
from uhi_sim.run import run
from uhi_sim.plan import make_plan
from uhi_sim.scene.obj import read_obj

EL = 60.0
OPEN = 1000.0 * math.sin(math.radians(EL))  # [Wh m-2] one hour of 1000 W m-2 beam on the plane


def _scene(tmp_path, building=True, trunk=True):
    """40 x 40 m plane; canopy box (material 'grass') rows 15..24 x cols 15..24 at 4..8 m; a trunk
    ('dirt') at cols 22..23, rows 19..20, 0..4 m; a 26 m building at rows 30..33 x cols 15..19."""
    h = np.zeros((40, 40))
    if building:
        h[30:34, 15:20] = 26.0
    dsm = write_raster(tmp_path / "dsm.tif", h)
    parts = [("grass", box_faces(X0 + 15, X0 + 25, Y0 - 25, Y0 - 15, 4.0, 8.0))]
    if trunk:
        parts.append(("dirt", box_faces(X0 + 22, X0 + 24, Y0 - 21, Y0 - 19, 0.0, 4.0)))
    obj = write_obj(tmp_path / "tree.obj", parts)
    return dsm, obj


def _expected_masks():
    """Cells wholly inside each analytic shadow (sun from the south at 60 deg)."""
    rows, cols = np.mgrid[0:40, 0:40]
    canopy = (rows >= 11) & (rows <= 21) & (cols >= 15) & (cols <= 24)  # y in [-22.69, -10.38]
    building = (rows >= 15) & (rows <= 29) & (cols >= 15) & (cols <= 19)  # up to y = -14.99
    trunk = (rows >= 17) & (rows <= 20) & (cols >= 22) & (cols <= 23)  # trunk foot + shadow
    edge = np.zeros_like(canopy)  # cells the shadows' edges cross
    for r in (10, 22):
        edge[r, 14:26] = True
    edge[9:23, 14] = edge[9:23, 25] = True
    edge[14, 14:21] = True  # building shadow's north edge at y = -14.99
    edge[16, 21:25] = True  # trunk shadow's north edge at y = -16.69
    edge[17:21, 21] = edge[17:21, 24] = True
    edge[30:34, 14:21] = True  # around the building itself
    edge[29:35, 14] = edge[29:35, 20] = True
    return canopy, building, trunk, edge


@pytest.mark.parametrize("tau", [0.03, 0.5])
def test_box_canopy_transmits_tau_of_the_beam_not_behind_buildings_or_trunks(tmp_path, tau):
    dsm, obj = _scene(tmp_path)
    sun = {"positions": [{"azimuth": 180.0, "elevation": EL, "hours": 1.0, "dni": 1000.0}]}
    data = config(tmp_path, dsm, [{"name": "trees", "obj": [str(obj)]}], sun=sun,
                  effects=["direct", "transmission"], transmissivity={"leaf_on": tau})
    summary = run(parse_config(data), progress=False, echo=lambda *a: None)
    assert summary.passes.sun_renders == 2  # whole scene + opaque parts
    with xr.open_dataset(tmp_path / "out" / "trees.nc") as ds:
        direct = ds["direct_irradiation"].values.astype(float)
        through = ds["transmitted_irradiation"].values.astype(float)
        assert ds["transmitted_irradiation"].attrs["units"] == "W h m-2"
    canopy, building, trunk, edge = _expected_masks()
    in_building = building & ~edge
    only_canopy = canopy & ~building & ~trunk & ~edge
    behind_trunk = trunk & ~edge & (np.mgrid[0:40, 0:40][0] <= 18)  # the trunk's shadow on the ground
    open_ = ~canopy & ~building & ~edge & ~trunk
    assert only_canopy.sum() > 40 and in_building.sum() > 30 and behind_trunk.sum() == 4
    np.testing.assert_allclose(direct[only_canopy], tau * OPEN, rtol=1e-4)
    np.testing.assert_allclose(through[only_canopy], tau * OPEN, rtol=1e-4)
    np.testing.assert_allclose(direct[in_building], 0.0, atol=1e-6)  # behind a building: none
    np.testing.assert_allclose(through[in_building], 0.0, atol=1e-6)
    np.testing.assert_allclose(direct[behind_trunk], 0.0, atol=1e-6)  # behind a trunk: none
    np.testing.assert_allclose(direct[open_], OPEN, rtol=1e-4)
    np.testing.assert_allclose(through[open_], 0.0, atol=1e-6)


@pytest.mark.parametrize("pixel", [0.5, 0.1])
def test_shadow_area_integral_without_building(tmp_path, pixel):
    """Beam lost over the plane = (1 - tau) x open beam x canopy shadow area 10 x (10 + 4 / tan 60),
    to within the pixel quantisation of the shadow's outline (perimeter x pixel / 2)."""
    tau = 0.03
    dsm, obj = _scene(tmp_path, building=False, trunk=False)
    data = config(tmp_path, dsm, [{"name": "trees", "obj": [str(obj)]}],
                  sun={"positions": [{"azimuth": 180.0, "elevation": EL, "dni": 1000.0}]},
                  effects=["transmission"], transmissivity={"leaf_on": tau}, render={"pixel_size": pixel})
    run(parse_config(data), progress=False, echo=lambda *a: None)
    with xr.open_dataset(tmp_path / "out" / "trees.nc") as ds:
        lost = 1600.0 * OPEN - float(ds["direct_irradiation"].sum())
        through = float(ds["transmitted_irradiation"].sum())
    shadow = 10.0 * (10.0 + 4.0 / math.tan(math.radians(EL)))
    quantisation = 2 * (10.0 + 10.0 + 4.0 / math.tan(math.radians(EL))) * pixel / 2
    assert abs(lost / ((1 - tau) * OPEN) - shadow) <= quantisation
    assert through / (tau * OPEN) == pytest.approx(lost / ((1 - tau) * OPEN), rel=1e-4)  # same shadow


def test_leaf_off_by_day_of_year(tmp_path):
    """Equator, noon: the sun near the zenith. Day 80 (leaf off) lets 50 % through, day 190 3 %."""
    h = np.zeros((40, 40))
    dsm = write_raster(tmp_path / "dsm.tif", h)
    obj = write_obj(tmp_path / "tree.obj", [("Leaves", box_faces(X0 + 10, X0 + 30, Y0 - 30, Y0 - 10, 4.0, 8.0))])
    out = {}
    for day, start in (("spring", "2026-03-21T11:30:00"), ("summer", "2026-07-09T11:30:00")):
        data = config(tmp_path / day, dsm, [{"name": "trees", "obj": [str(obj)]}],
                      period={"start": start, "end": pd.Timestamp(start) + pd.Timedelta("1h"), "step": "1h"},
                      effects=["transmission"])
        run(parse_config(data), progress=False, echo=lambda *a: None)
        with xr.open_dataset(tmp_path / day / "out" / "trees.nc") as ds:
            d = ds["direct_irradiation"].values.astype(float)
        out[day] = d[18:22, 18:22].mean() / d[0:3, 0:3].mean()  # under the canopy / open ground
    assert out["spring"] == pytest.approx(0.5, rel=1e-4)
    assert out["summer"] == pytest.approx(0.03, rel=1e-3)


def test_all_transmissivities_zero_make_no_extra_pass(tmp_path):
    dsm, obj = _scene(tmp_path)
    data = config(tmp_path, dsm, [{"name": "trees", "obj": [str(obj)]}], effects=["direct", "transmission"],
                  transmissivity={"leaf_on": 0.0, "leaf_off": 0.0})
    scene = prepare(parse_config(data))
    plan = make_plan(scene)
    assert plan.n_renders == 1 and list(plan.geometries) == [plan.recipes["trees"].whole]
    summary = run(scene.config, progress=False, scene=scene, echo=lambda *a: None)
    assert summary.renders == 1
    with xr.open_dataset(tmp_path / "out" / "trees.nc") as ds:
        assert float(np.nanmax(ds["transmitted_irradiation"].values)) == 0.0


def test_materials_leaves_vs_trunk(tmp_path):
    """Kenney: 'grass' canopy, 'dirt' trunk; Quaternius: 'Leaves' canopy, 'Tree' trunk."""
    s = Transmissivity()
    obj = write_obj(tmp_path / "t.obj", [("grass", box_faces(0, 1, 0, 1, 1, 2)), ("dirt", box_faces(0, 1, 0, 1, 0, 1)),
                                         ("Leaves", box_faces(0, 1, 0, 1, 2, 3)), ("Tree", box_faces(0, 1, 0, 1, 3, 4))])
    mesh = read_obj(obj)
    canopy = canopy_faces(mesh, s.trunk_materials)
    names = np.array(mesh.material_names)[mesh.material]
    assert set(names[canopy]) == {"grass", "Leaves"} and set(names[~canopy]) == {"dirt", "Tree"}
    assert canopy_faces(mesh, ()).all()


def test_leaf_season_defaults_and_overrides(tmp_path):
    s = Transmissivity()
    assert (s.leaf_on, s.leaf_off, s.first_leaf_day, s.last_leaf_day) == (0.03, 0.5, 100, 300)
    np.testing.assert_array_equal(leaf_on(np.array([1, 100, 101, 200, 299, 300, 366]), s.first_leaf_day, s.last_leaf_day),
                                  [False, False, True, True, True, False, False])
    np.testing.assert_array_equal(leaf_on(np.array([1, 119, 120, 200, 281]), 280, 120), [True, True, False, False, True])
    assert leaf_on(np.array([1]), s.first_leaf_day, s.last_leaf_day, evergreen=True).all()
    times = pd.DatetimeIndex(["2026-01-15T12:00Z", "2026-07-01T12:00Z"])
    np.testing.assert_allclose(transmissivity_series(times, 2, s.leaf_on, s.leaf_off, s.first_leaf_day, s.last_leaf_day),
                               [0.5, 0.03])
    # a configuration overrides only the keys it gives
    dsm = write_raster(tmp_path / "dsm.tif", np.zeros((4, 4)))
    cfg = parse_config(config(tmp_path, dsm, [{"name": "a"}, {"name": "b", "transmissivity": {"leaf_on": 0.1}}],
                              transmissivity={"leaf_off": 0.4}))
    a, b = (cfg.transmissivity_for(c) for c in cfg.configurations)
    assert (a.leaf_on, a.leaf_off) == (0.03, 0.4) and (b.leaf_on, b.leaf_off) == (0.1, 0.4)


def test_real_tree_models_split_into_canopy_and_trunk():
    """The demo's Kenney tree ('grass' crown, 'dirt' trunk) and, when ../shared has it, the Quaternius
    tree ('Leaves' crown, 'Tree' trunk and branches)."""
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    kenney = read_obj(repo / "data" / "trees" / "kenney" / "tree.obj")
    canopy = canopy_faces(kenney, Transmissivity().trunk_materials)
    names = np.array(kenney.material_names)[kenney.material]
    assert set(names[canopy]) == {"grass"} and set(names[~canopy]) == {"dirt"} and canopy.sum() > (~canopy).sum()
    quaternius = repo.parent / "shared" / "real-data" / "trees" / "quaternius-nature-essentials-vol3" / "Tree1_conv.obj"
    if quaternius.is_file():
        q = read_obj(quaternius)
        names = np.array(q.material_names)[q.material]
        canopy = canopy_faces(q, Transmissivity().trunk_materials)
        assert set(names[canopy]) == {"Leaves"} and set(names[~canopy]) == {"Tree"}
