"""The development benchmarks (``python -m benchmarks.NAME``) run end to end at toy sizes (real EGL context, real Embree): every variant
is measured, the counters they report hold their known values, and the files they promise exist.

They time nothing here (timings are the benchmarks' business, not the tests'); this keeps the
commands the README quotes from rotting between benchmark runs.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from benchmarks import buffers, frame, throughput, workers
from benchmarks.buffers import VARIANTS, variant_name
from uhi_sim.bench.results import read_result

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {"buffers": buffers.command, "throughput": throughput.command, "frame": frame.command,
            "workers": workers.command}


def _bench(name: str, *args: str) -> None:
    res = CliRunner().invoke(COMMANDS[name], list(args), catch_exceptions=False)
    assert res.exit_code == 0, res.output


def _result(path: Path, name: str) -> dict:
    """The numbers of a result file, after checking it says what ran, where and when."""
    doc = read_result(path)
    assert doc["benchmark"] == name and doc["command"].startswith(f"python -m benchmarks.{name}")
    assert doc["commit"] and doc["date"].endswith("Z") and doc["machine"]["cores"] >= 1
    assert doc["machine"]["gl_renderer"] and "numpy" in doc["machine"]["packages"]
    return doc["results"]


def test_bench_buffers_every_variant(tmp_path):
    configs, suns = 3, 2
    _bench("buffers", "--dsm-cells", "30", "--configs", str(configs), "--trees", "200", "--suns", str(suns),
           "--pixel-size", "4", "--reps", "1", "--out", str(tmp_path))
    for name in ("buffers.csv", "buffers.json", "buffers.png"):
        assert (tmp_path / name).stat().st_size > 0
    rows = pd.read_csv(tmp_path / "buffers.csv", dtype={"sums_digest": str})
    names = {variant_name(*v) for v in VARIANTS}
    assert set(rows["scenario"]) == {"same", "ascending"}
    for scenario, group in rows.groupby("scenario"):
        assert set(group["variant"]) == names, scenario
        assert (group["frames"] == configs * suns).all()  # every configuration at every sun position
        by = group.set_index("variant")
        # orphaning: one orphan per configuration load; reload rebuilds the static buffers too
        assert by.loc["orphan/cfg", "orphans"] == configs
        assert by.loc["orphan/time", "orphans"] == configs * suns
        assert by.loc["reload/cfg", "reloads"] == configs
        # sub-data with c_max from the metadata pass never re-allocates
        assert by.loc["subdata/cfg", "reallocations"] == 0
        # instanced trees take far less buffer memory than the same trees merged
        assert by.loc["instanced/cfg", "buffer_mib"] < by.loc["orphan/cfg", "buffer_mib"]
        assert group["sums_digest"].nunique() == 1, scenario  # every variant gives the same sums, bit for bit
        phases = [c for c in group.columns if c.endswith("_ms") and c != "frame_ms"]
        assert (group[phases] >= 0).all().all()
        assert ((group["non_draw_share"] >= 0) & (group["non_draw_share"] <= 1)).all()
    asc = rows[rows["scenario"] == "ascending"].set_index("variant")
    # streaming 100, 150, 200 trees without the metadata pass: each larger configuration re-allocates
    assert asc.loc["subdata-stream/cfg", "reallocations"] == configs - 1
    same = rows[rows["scenario"] == "same"].set_index("variant")
    assert same.loc["subdata-stream/cfg", "reallocations"] == 0  # equal sizes: the first allocation fits all
    table = _result(tmp_path / "buffers.json", "buffers")
    assert table["renderer"]


def test_bench_throughput_reports_the_bar(tmp_path):
    pytest.importorskip("embreex")
    _bench("throughput", "--cells", "60", "--trees", "30", "--configs", "2", "--pixel-sizes", "1.0,0.5",
           "--out", str(tmp_path))
    res = _result(tmp_path / "throughput.json", "throughput")
    assert [r["pixel_size"] for r in res["gl"]] == [1.0, 0.5]
    for r in res["gl"]:
        assert 0.0 <= r["mae_max"] < 0.2 and r["fps"] > 0
        assert 0.0 < r["mae_max_se"] < r["mae_max"]  # the sampling spread of the mean, smaller than it
    emb = res["embree"]
    accs = [a["mae_max"] for a in emb["accuracy"]]
    # Embree stops at the fewest rays meeting the bar (or its largest count)
    assert emb["samples"] == emb["accuracy"][-1]["samples"]
    assert all(a > res["bar"] for a in accs[:-1])
    assert res["fps_ratio_gl_over_embree"] > 0 and res["fps_ratio_shared_over_embree"] > 0
    # Embree with the static scene shared casts the same rays: the same fractions as the whole scene's
    assert emb["shared"]["max_abs_diff_vs_whole_scene"] == 0.0
    assert res["fps_ratio_shared_over_embree_shared"] > 0
    # cells only: GL at a swept pixel size, its DSM-face MAE the one it was chosen by; Embree's shared
    # rays from the DSM faces alone give the whole scene's fractions
    co = res["cells_only"]
    row = next(r for r in res["gl"] if r["pixel_size"] == co["pixel_size"])
    assert co["mae_terrain"] == max(t for t, _ in row["mae_terrain_trees"])
    assert co["embree_shared"]["max_abs_diff_vs_whole_scene"] == 0.0
    assert co["ratio_gl_over_embree"] > 0 and co["ratio_shared_over_embree_shared"] > 0
    assert co["embree_samples"] == co["embree_accuracy"][-1]["samples"]
    season = res["season"]
    # binning the sun's directions renders fewer views, never more
    renders = [season["renders"][k] for k in ("0.0", "1.0", "2.0", "4.0")]
    assert renders == sorted(renders, reverse=True) and renders[-1] < renders[0]
    assert (tmp_path / "season.csv").stat().st_size > 0
    # the plot's bars are the side-by-side times, each loop's phases adding up to its time
    from benchmarks.throughput import frame_bars

    totals = [sum(phases.values()) for _, phases in frame_bars(res)]
    assert totals[0] == pytest.approx(res["gl_chosen"]["frame_s"])
    assert totals[1] == pytest.approx(res["shared"]["frame_s_at_configs"])
    assert totals[2] == res["embree"]["frame_s"] and totals[6] == co["embree_frame_s"]
    assert totals[5] == pytest.approx(co["shared"]["frame_s_at_configs"])
    assert (tmp_path / "throughput.png").stat().st_size > 10_000


def test_bench_frame_on_the_demo(tmp_path):
    _bench("frame", str(REPO / "configs" / "demo.yaml"), "--suns", "2", "--reps", "1", "--out", str(tmp_path / "frame"))
    res = _result(tmp_path / "frame" / "frame.json", "frame")
    assert 0.0 < res["non_draw_share"] < 1.0
    # the demo refines small top faces: merging the finer view's blocks never adds tiles
    assert 1 <= res["median_fine_tiles"] <= res["median_fine_tiles_unmerged"]
    assert res["median_of_best_ms"]["frame-unmerged"] > 0


def test_embree_shared_static_equals_the_whole_scene():
    """Occlusion over the DSM's BVH and the trees' BVH, in two passes, is occlusion over the whole
    scene: every face's fraction is the same, and the trees do shade the DSM (the passes are not
    trivially equal)."""
    pytest.importorskip("embreex")
    import numpy as np

    from benchmarks._common import QUATERNIUS
    from benchmarks.throughput import EmbreeFrame, street_trees, sun_dir, urban_dsm
    from uhi_sim.scene.mesh import TriangleMesh, dsm_to_mesh, empty_mesh
    from uhi_sim.scene.instances import read_tree_model
    from uhi_sim.scene.treeset import TreeSet

    dsm, open_mask = urban_dsm(80)
    terrain = dsm_to_mesh(dsm)
    model = read_tree_model(QUATERNIUS, "y")
    origin = np.array([*dsm.centre, 0.0])
    ts = TreeSet(empty_mesh(), street_trees(model, dsm, open_mask, 40), origin)
    allm = TriangleMesh.concatenate([terrain, ts.mesh])
    normals, n_static = allm.normals, terrain.n_faces
    frame = EmbreeFrame(allm.triangles, 4, n_static=n_static, threads=2)
    bare = EmbreeFrame(terrain.triangles, 4)
    for d in (sun_dir(135.0, 25.0), sun_dir(250.0, 8.0)):
        facing = np.flatnonzero(normals @ d > 0)
        _, whole = frame.frame(facing, d, normals, chunk=4096, keep=True)
        _, state = frame.static_pass(facing[facing < n_static], d, normals, chunk=4096)
        _, shared = frame.configuration_pass(state, facing[facing >= n_static], d, normals, chunk=4096, keep=True)
        np.testing.assert_array_equal(shared, whole)
        dsm_facing = facing[facing < n_static]
        _, no_trees = bare.frame(dsm_facing, d, normals[:n_static], chunk=4096, keep=True)
        assert (whole[:n_static] < no_trees - 0.2).sum() > 20  # the trees shade some DSM faces
        assert np.all(whole[:n_static] <= no_trees + 1e-12)


def test_bench_workers_runs_every_variant_and_checks_their_files(tmp_path):
    pytest.importorskip("distributed")
    _bench("workers", "--workers", "2", "--cells", "80", "--trees", "20", "--configs", "2", "--days", "1",
           "--reps", "1", "--out", str(tmp_path))
    for name in ("workers.csv", "workers.json", "workers.png"):
        assert (tmp_path / name).stat().st_size > 0
    rows = pd.read_csv(tmp_path / "workers.csv")
    assert list(rows["variant"]) == ["one process", "--workers 2"]
    assert rows["renders"].nunique() == 1 and rows["renders"].iloc[0] > 0  # the same renders, shared out
    assert (rows.loc[rows["workers"] == 2, "worker prepare_s"] > 0).all()  # each worker read the inputs itself
    res = _result(tmp_path / "workers.json", "workers")
    assert res["identical_netcdf"] is True
    assert [t["variant"] for t in res["table"]] == ["one process", "--workers 2"]
    assert res["table"][0]["speedup"] == 1.0
