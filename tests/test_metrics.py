"""The ranking's metrics (issue 22, item 4): known values on result files written by the real output
code, the ground region from a DSM and a DEM, the hot-hours window in local solar time far from UTC's
meridian, the tree counts, and `uhi-sim rank --metric`."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pandas.testing as pdt
import pytest
import xarray as xr
from _builders import cli, one_error_line
from click.testing import CliRunner
from scene_helpers import box, run_config, write_dsm, write_obj

from uhi_sim import metrics as registry
from uhi_sim.cli import cli as cli_group
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.output import grid_dataset, write_atomic
from uhi_sim.prepare import prepare
from uhi_sim.ranking import rank_folder
from uhi_sim.run import run
from uhi_sim.scene.dsm import read_dsm
from uhi_sim.sun import solar_hour, window_share

#: the hand-made results' grid: 2 x 3 cells of 2 m (4 m2 each)
CELL = 2.0
#: direct irradiation [Wh m-2] per configuration; the baseline's top-right cell is nodata
DIRECT = {"baseline": [[100.0, 200.0, np.nan], [400.0, 500.0, 600.0]],
          "few": [[90.0, 180.0, 270.0], [360.0, 450.0, 540.0]],
          "many": [[10.0, 20.0, 30.0], [40.0, 50.0, 600.0]]}
#: hours of the hot-hours window in shade, of 4 sunshine hours
SHADED = {"baseline": [[0.0, 1.0, np.nan], [2.0, 3.0, 4.0]],
          "few": [[0.0, 2.0, 2.0], [1.9, 4.0, 4.0]],
          "many": [[4.0, 4.0, 4.0], [4.0, 4.0, 0.0]]}
TREES = {"baseline": 0, "few": 2, "many": 20}
#: the region ground: the left column and the bottom-middle cell
GROUND = np.array([[1, 0, 0], [1, 1, 0]], dtype=np.int8)


def _hand_made(folder, tmp_path, trees=TREES):
    """Three results written by the real output code (grid_dataset, write_atomic) on a real DSM's grid."""
    dsm = read_dsm(write_dsm(tmp_path / "grid.tif", np.zeros((2, 3)), cell=CELL))
    attrs = {k: "same" for k in ("period_start", "scene_digest", "effects")}
    for name, direct in DIRECT.items():
        cells = {"direct_irradiation": np.array(direct), "sun_hours": np.full((2, 3), 5.0),
                 "hot_hours_shaded": np.array(SHADED[name])}
        ds = grid_dataset(dsm, cells, {**attrs, "period_start": "2026-06-21T00:00:00+00:00", "configuration": name,
                                       **({"tree_count": trees[name]} if trees else {})})
        ds["hot_hours_shaded"].attrs["window_sunshine_hours"] = 4.0
        ds["ground"] = (("y", "x"), GROUND, {"flag_values": np.array([0, 1], np.int8)})
        write_atomic(ds, folder / f"{name}.nc")
    return folder


def _p95(values) -> float:
    """The 95th percentile by hand: linear interpolation between the closest ranks."""
    v = sorted(values)
    pos = 0.95 * (len(v) - 1)
    lo = int(pos)
    return v[lo] + (pos - lo) * (v[min(lo + 1, len(v) - 1)] - v[lo])


def test_metrics_of_hand_made_results(tmp_path):
    folder = _hand_made(tmp_path / "out", tmp_path)
    # mean direct over every valid cell (the baseline's nodata cell left out)
    table, regions = rank_folder(folder, metric="direct_mean")
    t = table.set_index("name")
    assert t.loc["baseline", "value"] == pytest.approx((100 + 200 + 400 + 500 + 600) / 5)
    assert t.loc["many", "value"] == pytest.approx((10 + 20 + 30 + 40 + 50 + 600) / 6)
    assert list(table["name"]) == ["many", "few", "baseline"]  # lowest first: 125, 315, 360
    assert set(table["metric"]) == {"direct_mean"} and set(table["unit"]) == {"W h m-2"}
    assert set(table["region"]) == {"all"} and set(table["ranked_by"]) == {"direct_mean"}
    # change, %, and per tree: (value - baseline's) / (trees - baseline's trees)
    base = 1800 / 5
    few = (90 + 180 + 270 + 360 + 450 + 540) / 6
    assert t.loc["few", "change"] == pytest.approx(few - base)
    assert t.loc["few", "change_pct"] == pytest.approx(100 * (few - base) / base)
    assert t.loc["few", "per_tree"] == pytest.approx((few - base) / 2)
    assert t.loc["many", "per_tree"] == pytest.approx((750 / 6 - base) / 20)
    assert np.isnan(t.loc["baseline", "per_tree"]) and t.loc["baseline", "change"] == 0
    assert list(t["trees"]) == [20, 2, 0]
    # the region ground: its own file, its cells only
    g = pd.read_csv(folder / "ranking_ground.csv").set_index("name")
    assert set(g["region"]) == {"ground"}
    assert g.loc["few", "value"] == pytest.approx((90 + 360 + 450) / 3)
    assert regions["ground"].attrs["cells"] == 3
    # the whole-grid CSV is the table, with the metric, its unit and the region in every row
    pdt.assert_frame_equal(pd.read_csv(folder / "ranking.csv"), table, check_dtype=False, rtol=1e-5)

    # the 95th percentile
    t = rank_folder(folder, metric="direct_p95")[0].set_index("name")
    assert t.loc["many", "value"] == pytest.approx(_p95([10, 20, 30, 40, 50, 600]))  # 462.5
    assert t.loc["many", "value"] == pytest.approx(462.5)
    assert t.loc["baseline", "value"] == pytest.approx(_p95([100, 200, 400, 500, 600]))

    # shaded area in the hot hours: cells shaded >= half of the window's 4 h, times 4 m2; higher first
    table, regions = rank_folder(folder, metric="hot_shade_area")
    t = table.set_index("name")
    assert t.loc["baseline", "value"] == 3 * 4.0  # 2, 3, 4 h (not 0, 1, nor the nodata cell)
    assert t.loc["few", "value"] == 4 * 4.0  # 2, 2, 4, 4 (1.9 h is under half)
    assert t.loc["many", "value"] == 5 * 4.0
    assert list(table["name"]) == ["many", "few", "baseline"] and set(table["unit"]) == {"m2"}
    assert t.loc["many", "per_tree"] == pytest.approx((20.0 - 12.0) / 20)
    assert regions["ground"].set_index("name").loc["few", "value"] == 4.0  # of 0 h, 1.9 h and 4 h, one

    # ranked by the benefit per tree: the fewer trees give the larger drop per tree here
    table = rank_folder(folder, metric="direct_mean_per_tree")[0]
    assert list(table["name"]) == ["few", "many", "baseline"]  # -22.5 and -11.75 per tree; the baseline none
    assert set(table["ranked_by"]) == {"direct_mean_per_tree"} and set(table["metric"]) == {"direct_mean"}


def test_a_metric_the_results_cannot_give_is_one_error_line(tmp_path):
    folder = _hand_made(tmp_path / "out", tmp_path)
    with pytest.raises(InputFileError, match=r"baseline\.nc: cannot rank by 'global_mean': it needs the variable "
                                             r"'global_irradiation'"):
        rank_folder(folder, metric="global_mean", write=False)
    r = cli("rank", str(folder), "--metric", "direct_maen")
    assert r.returncode == 2
    assert one_error_line(r.stderr).startswith("uhi-sim: error: --metric: unknown metric 'direct_maen' (did you mean "
                                               "'direct_mean'?); metrics: direct_mean, direct_p95, ")
    r = CliRunner().invoke(cli_group, ["rank", str(folder), "--metric", "sun_hours_mean_change_pct"])
    assert r.exit_code == 0, r.output
    assert r.output.startswith("ranked by sun_hours_mean_change_pct [%], lower first")
    assert "hot_shade_area [m2]: area in shade" in CliRunner().invoke(cli_group, ["rank", "--help"]).output


def test_results_without_tree_counts_have_no_per_tree_values(tmp_path):
    folder = _hand_made(tmp_path / "out", tmp_path, trees=None)
    t = rank_folder(folder, metric="direct_mean")[0]
    assert t["trees"].isna().all() and t["per_tree"].isna().all() and t["change"].notna().all()


def test_the_registry_refuses_a_taken_name_and_the_change_suffixes():
    m = registry.METRICS["direct_mean"]
    with pytest.raises(ValueError, match="exists already"):
        registry.register(m)
    with pytest.raises(ValueError, match="suffixes"):
        registry.register(registry.Metric("x_change", "1", "x", (), "lower", lambda d: 0.0))
    assert registry.METRICS["surface_temperature_mean_change"].unit == "K"
    assert registry.METRICS["direct_mean_per_tree"].unit == "W h m-2 per tree"


def test_ground_is_the_dsm_within_the_tolerance_of_the_dem():
    dem = np.array([[10.0, 10.0, 10.0, 10.0], [10.0, 10.0, 10.0, np.nan]])
    dsm = np.array([[10.0, 10.4, 10.6, 25.0], [9.5, 10.5, np.nan, 10.0]])  # kerb, car, roof, dip, edge, holes
    want = np.array([[True, True, False, False], [True, True, False, False]])
    np.testing.assert_array_equal(registry.ground_cells(dsm, dem, 0.5), want)
    np.testing.assert_array_equal(registry.ground_cells(dsm, dem, 2.0)[0], [True, True, True, False])


def test_a_run_with_a_dem_ranks_its_ground_and_counts_its_trees(tmp_path):
    h = np.full((20, 20), 100.0)
    h[2:8, 2:8] = 112.0  # a building
    h[15, 15] = 100.3  # a kerb: ground
    h[15, 5] = 101.5  # a car: not ground
    dsm = write_dsm(tmp_path / "dsm.tif", h)
    dem = write_dsm(tmp_path / "dem.tif", np.full((20, 20), 100.0))
    tree = write_obj(tmp_path / "two.obj", np.concatenate([box(500010, 500013, 6399990, 6399993, 103, 107),
                                                          box(500014, 500017, 6399990, 6399993, 103, 107)]))
    text = tree.read_text()  # two objects
    tree.write_text("o first\n" + text.replace("f 37 ", "o second\nf 37 ", 1))
    cfg = run_config(tmp_path, dsm, [{"name": "baseline"}, {"name": "two", "obj": [str(tree)]},
                                     {"name": "said", "obj": [str(tree)], "tree_count": 5}],
                     dem=str(dem), period={"start": "2026-06-21T00:00:00Z", "end": "2026-06-22T00:00:00Z",
                                           "step": "2h"}, render={"pixel_size": 0.5})
    scene = prepare(cfg)
    want = np.ones((20, 20), bool)
    want[2:8, 2:8] = False
    want[15, 5] = False
    np.testing.assert_array_equal(scene.ground, want)
    assert scene.tree_counts == {"baseline": 0, "two": 2, "said": 5}
    lines = []
    run(cfg, progress=False, echo=lines.append, warn=lambda *a: None)
    out = tmp_path / "out"
    with xr.open_dataset(out / "two.nc") as ds:
        assert ds.attrs["tree_count"] == 2
        np.testing.assert_array_equal(ds["ground"].values == 1, want)
        direct = ds["direct_irradiation"].values.astype(np.float64)
    g = pd.read_csv(out / "ranking_ground.csv").set_index("name")
    assert g.loc["two", "value"] == pytest.approx(np.mean(direct[want]), rel=1e-5)
    assert g.loc["two", "per_tree"] == pytest.approx(g.loc["two", "change"] / 2, rel=1e-5)
    assert g.loc["said", "per_tree"] == pytest.approx(g.loc["said", "change"] / 5, rel=1e-5)
    assert f"ground (the DSM near the DEM), {int(want.sum())} cells:" in "\n".join(lines)
    # uhi-sim rank without --metric ranks by the run's own ranking.metric (its run.json), as the run did
    cfg2 = run_config(tmp_path / "by-sun", dsm, [{"name": "baseline"}, {"name": "two", "obj": [str(tree)]}],
                      dem=str(dem), period={"start": "2026-06-21T00:00:00Z", "end": "2026-06-22T00:00:00Z",
                                            "step": "2h"}, render={"pixel_size": 0.5},
                      ranking={"metric": "sun_hours_mean"})
    run(cfg2, progress=False, echo=lambda *a: None, warn=lambda *a: None)
    r = CliRunner().invoke(cli_group, ["rank", str(tmp_path / "by-sun" / "out")])
    assert r.exit_code == 0, r.output
    assert "ranked by sun_hours_mean [h]" in r.output
    assert set(pd.read_csv(tmp_path / "by-sun" / "out" / "ranking.csv")["metric"]) == {"sun_hours_mean"}
    with pytest.raises(ConfigError, match=r"ranking\.areas: .*'ground' is the name of a built-in region"):
        run_config(tmp_path, dsm, [{"name": "b"}], ranking={"areas": {"ground": str(dem)}},
                   period={"start": "2026-06-21T00:00:00Z", "end": "2026-06-22T00:00:00Z", "step": "2h"})


def test_solar_time_far_from_the_utc_meridian():
    """At 100 E the sun crosses the meridian near 05:20 UTC; the window's shares add up to its length."""
    times = pd.date_range("2026-06-21 00:30", periods=24, freq="1h", tz="UTC")
    hour = solar_hour(times, 100.0)
    eot = -1.34  # [min] on 2026-06-21, day 172 (Spencer 1971)
    assert hour[5] == pytest.approx((5.5 + 100 / 15 + eot / 60) % 24, abs=0.01)
    share = window_share(times, np.ones(24), 100.0, 12.0, 16.0)
    assert share.sum() == pytest.approx(4.0, abs=1e-3)
    start = 12.0 - 100 / 15 - eot / 60  # [h UTC] the window's start
    assert share[5] == pytest.approx(6.0 - start, abs=0.01)  # [05:00, 06:00) UTC: from the start on
    assert share[6:9].tolist() == [1.0, 1.0, 1.0] and share[9] == pytest.approx(start + 4 - 9, abs=0.01)
    assert share[:5].sum() == 0 and share[10:].sum() == 0
    # a step longer than a day covers every window it spans
    assert window_share(times[:1], np.array([48.0]), 100.0, 12.0, 16.0)[0] == pytest.approx(8 / 48)


def test_the_hot_hours_are_local_solar_time(tmp_path):
    """West of a north-south wall the ground is in shade all morning, east of it in sun, in solar time:
    at 100 E the solar morning 8-11 h is 01:20-04:20 UTC (the same hours in UTC would be afternoon,
    the sun in the west, the shade east of the wall)."""
    h = np.zeros((30, 30))
    h[:, 20] = 30.0  # a 30 m wall along column 20, at 50 N, 100 E
    dsm = write_dsm(tmp_path / "wall.tif", h, epsg=None)
    cfg = run_config(tmp_path, dsm, [{"name": "baseline"}], site={"latitude": 50.0, "longitude": 100.0},
                     period={"start": "2026-06-21T00:00:00Z", "end": "2026-06-21T12:00:00Z", "step": "1h"},
                     render={"pixel_size": 1.0}, ranking={"hot_hours": [8, 11]})
    run(cfg, progress=False, echo=lambda *a: None, warn=lambda *a: None)
    with xr.open_dataset(tmp_path / "out" / "baseline.nc") as ds:
        var = ds["hot_hours_shaded"]
        shaded, total = var.values.astype(np.float64), float(var.attrs["window_sunshine_hours"])
        assert var.attrs["window"].startswith("[8 h, 11 h) local apparent solar time")
        sun = ds["sun_hours"].values.astype(np.float64)
    assert total == pytest.approx(3.0, abs=1e-3)  # the sun is up all through the window
    assert shaded[15, 18] == pytest.approx(total, rel=1e-3)  # 2 m west of the wall: shaded the whole window
    assert shaded[15, 25] == pytest.approx(0.0, abs=0.05)  # east of it: in the sun
    assert sun[15, 18] > 3.0  # and yet in the sun for hours: in the solar afternoon
