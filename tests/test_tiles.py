"""Spatial tiles (``render.tile``, :mod:`uhi_sim.tiles`): halos by the shadow formula, results equal to
the untiled run's within the render's own precision, windowed reads, parts assembled on the full grid,
crash safety and resume, bad input."""

from __future__ import annotations

import gc
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import rasterio
import xarray as xr
import yaml
from _builders import REPO, X0, Y0, cli, cli_command, cli_env, dsm_file, one_error_line, snapshot, write_config
from click.testing import CliRunner

from uhi_sim.cli import cli as cli_group
from uhi_sim.config import load_config
from uhi_sim.errors import ConfigError
from uhi_sim.prepare import Scene
from uhi_sim.run import run
from uhi_sim.scene.mesh import TriangleMesh
from uhi_sim.scene.dsm import read_dsm, summarise_heights
from uhi_sim.tiles import MIN_HALO, compute_tile, part_path, prepare_city, tile_scene

TREE = REPO / "uhi_sim" / "data" / "kenney" / "tree.obj"


def synthetic_city(folder: Path, n: int, seed: int = 1, trees: int = 40) -> tuple[Path, Path]:
    """An ``n`` x ``n`` m city at 1 m: gentle ground, flat-roofed blocks 6-30 m high on a street grid,
    ``trees`` trees of the bundled model along the streets (positions CSV, heights 6-12 m)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n]
    h = 20.0 + 0.01 * xx + 0.005 * yy
    for r in range(4, n - 12, 20):
        for c in range(4, n - 12, 20):
            if rng.random() < 0.7:
                dr, dc = rng.integers(6, 13, 2)
                h[r:r + dr, c:c + dc] += rng.uniform(6, 30)
    dsm = dsm_file(folder / "dsm.tif", h)
    # trees in the streets (rows and columns 16..19 of each 20 m block)
    tr = rng.integers(0, n // 20, trees) * 20 + 17.5
    tc = rng.uniform(2, n - 2, trees)
    x, y = X0 + tc, Y0 - tr
    rows = ["x,y,height,rotation"] + [f"{a:.3f},{b:.3f},{hh:.2f},{rot:.1f}" for a, b, hh, rot in
                                      zip(x, y, rng.uniform(6, 12, trees), rng.uniform(0, 360, trees))]
    pos = folder / "trees.csv"
    pos.write_text("\n".join(rows) + "\n")
    return dsm, pos


def city_config(folder: Path, dsm: Path, pos: Path, out: str, tile: dict | None = None, **extra) -> Path:
    cfg = {"name": "city", "dsm": str(dsm),
           "period": {"start": "2026-06-21T05:00:00Z", "end": "2026-06-21T17:00:00Z", "step": "2h"},
           "configurations": [{"name": "bare"},
                              {"name": "trees", "trees": {"positions": str(pos), "model": str(TREE), "up": "y"}}],
           "render": {"pixel_size": 0.5, **({"tile": tile} if tile else {})},
           "output": {"dir": str(folder / out), "maps": False}}
    cfg.update(extra)
    return write_config(folder / f"{out}.yaml", cfg)


def quiet_run(cfg_path: Path, **kw):
    return run(load_config(cfg_path), progress=False, echo=lambda *a: None, warn=lambda *a: None, **kw)


def compare(a_dir: Path, b_dir: Path, names, step_h: float):
    """Per-cell comparison of two runs' results: (cells compared, cells differing, largest difference
    of sun_hours [h]) over every variable; asserts the grids and NaN masks are the same."""
    n = differ = 0
    worst = 0.0
    for name in names:
        with xr.open_dataset(a_dir / f"{name}.nc") as a, xr.open_dataset(b_dir / f"{name}.nc") as b:
            assert np.array_equal(a["x"].values, b["x"].values) and np.array_equal(a["y"].values, b["y"].values)
            assert a["spatial_ref"].attrs == b["spatial_ref"].attrs
            assert set(a.data_vars) == set(b.data_vars)
            for v in a.data_vars:
                if a[v].ndim != 2:
                    continue
                x, y = a[v].values, b[v].values
                assert np.array_equal(np.isnan(x), np.isnan(y)), v
                ok = np.isfinite(x)
                n += int(ok.sum())
                differ += int((x[ok] != y[ok]).sum())
                if v == "sun_hours":
                    worst = max(worst, float(np.abs(x[ok] - y[ok]).max()))
    return n, differ, worst


# ------------------------------------------------------------------------------------------------
# the halo


def test_halo_is_the_shadow_of_the_highest_surface_in_its_ring_at_the_lowest_sun(tmp_path):
    """Flat ground at 10 m, one 30 m tower: design suns at 20 and 60 deg; the tiles near the tower get
    (40 - 10) / tan(20 deg) = 82.4 m -> 83 + 1 cells, tiles whose ring misses the tower only the
    minimum, and a max_halo below that shadow names the cut."""
    h = np.full((300, 300), 10.0)
    h[20:24, 20:24] = 40.0
    dsm = dsm_file(tmp_path / "dsm.tif", h)
    sun = {"positions": [{"azimuth": 180.0, "elevation": 20.0, "dni": 800.0, "hours": 1.0},
                         {"azimuth": 200.0, "elevation": 60.0, "dni": 800.0, "hours": 1.0}]}
    cfg = write_config(tmp_path / "c.yaml", {"name": "h", "dsm": str(dsm), "sun": sun,
                                               "configurations": [{"name": "a"}],
                                               "render": {"tile": {"size": 50}},
                                               "output": {"dir": str(tmp_path / "o")}})
    city = prepare_city(load_config(cfg))
    assert city.lowest_elevation == pytest.approx(20.0, abs=1e-9)
    by = {(t.row, t.col): t for t in city.tiles}
    expect = (40.0 - 10.0) / math.tan(math.radians(20.0))
    assert by[0, 0].halo_m == pytest.approx(expect, rel=1e-9)
    assert by[0, 0].halo == math.ceil(expect) + 1 and not by[0, 0].cut
    # 150 cells from the tower: the first ring (from the DSM's highest point) reaches it, the second does not
    far = by[5, 5]
    assert far.halo_m == 0.0 and far.halo == MIN_HALO
    assert len(city.tiles) == 36
    capped = write_config(tmp_path / "k.yaml", {**yaml.safe_load(cfg.read_text()),
                                                "render": {"tile": {"size": 50, "max_halo": 40.0}}})
    city = prepare_city(load_config(capped))
    t = {(t.row, t.col): t for t in city.tiles}[0, 0]
    assert t.cut and t.halo == 41
    warning = [w for w in city.warnings if "max_halo" in w]
    assert len(warning) == 1
    assert "cuts the shadows of surfaces 30.0 m" in warning[0] and "suns below 36.9 deg" in warning[0]
    assert "1 sun step(s)" in warning[0]  # the 20 deg sun; the 60 deg one is not cut


def test_height_summary_in_strips_equals_the_whole_raster(tmp_path):
    rng = np.random.default_rng(3)
    h = rng.uniform(0, 50, (130, 97))
    h[5:9, 60:70] = np.nan
    path = dsm_file(tmp_path / "d.tif", h)
    probe = read_dsm(path, window=(0, 0, 1, 1))
    s = summarise_heights(probe, None, 16, strip_cells=97 * 16)  # strips of one block row
    whole = read_dsm(path).heights
    assert s.lowest == np.nanmin(whole) and s.highest == np.nanmax(whole)
    assert s.mean == pytest.approx(np.nanmean(whole), rel=1e-12) and s.valid == np.isfinite(whole).sum()
    assert s.coarse_max.shape == (9, 7)
    assert s.coarse_max[2, 3] == np.nanmax(whole[32:48, 48:64])
    assert s.coarse_min[8, 6] == np.nanmin(whole[128:, 96:])


def test_a_tile_scene_is_its_window_and_halo_read_by_window(tmp_path):
    dsm, pos = synthetic_city(tmp_path, 120)
    cfg = city_config(tmp_path, dsm, pos, "t", tile={"size": 50, "halo": 7})
    city = prepare_city(load_config(cfg))
    t = {(t.row, t.col): t for t in city.tiles}[1, 1]
    assert t.read == (43, 43, 64, 64) and t.halo == 7
    scene = tile_scene(city, t)
    assert scene.dsm.shape == (64, 64) and scene.dsm.window[:2] == (43, 43)
    whole = read_dsm(dsm).heights
    assert np.array_equal(scene.dsm.heights, whole[43:107, 43:107])
    # the trees whose crowns touch the window or halo, not all of them
    n_all, n_tile = city.trees["trees"].instances.n, scene.trees["trees"].instances.n
    assert 0 < n_tile < n_all
    assert np.array_equal(scene.origin, city.origin)


def test_a_task_leaves_nothing_of_its_tile_alive(tmp_path):
    """A worker runs many tasks: each one's scene, meshes and plan (held together in reference cycles)
    are freed when it ends, not at some later collection, so memory does not grow task by task."""
    dsm, pos = synthetic_city(tmp_path, 120)
    city = prepare_city(load_config(city_config(tmp_path, dsm, pos, "t", tile={"size": 50, "halo": 7})))
    names = [c.name for c in city.config.configurations]
    gc.collect()
    gc.disable()  # only the task's own collection may free its cycles
    try:
        before = sum(issubclass(type(o), (Scene, TriangleMesh)) for o in gc.get_objects())  # type(): no proxy deref
        for t in city.tiles[:3]:
            compute_tile(city, t, names)
        after = sum(issubclass(type(o), (Scene, TriangleMesh)) for o in gc.get_objects())
    finally:
        gc.enable()
    assert after == before


# ------------------------------------------------------------------------------------------------
# identical results


def _assert_like_untiled(tmp_path, dsm, pos, size, names=("bare", "trees")):
    u = city_config(tmp_path, dsm, pos, "untiled")
    t = city_config(tmp_path, dsm, pos, "tiled", tile={"size": size, "halo": "auto"})
    quiet_run(u)
    s = quiet_run(t)
    assert not (tmp_path / "tiled" / ".uhi-sim-tiles").exists()  # the parts are gone once assembled
    n, differ, worst = compare(tmp_path / "untiled", tmp_path / "tiled", names, 2.0)
    return n, differ, worst, s


def test_tiled_run_equals_the_untiled_run_within_the_render_precision(tmp_path):
    """A 120 x 120 m city with trees in tiles of 50 (9 tiles, edges inside buildings and streets):
    every cell's value is the untiled one's, but for pixel flips of float32 rounding (the view of a
    tile is a different sub-rectangle of the same pixel lattice): at most 0.2% of the cells, each by
    at most one 2 h step."""
    dsm, pos = synthetic_city(tmp_path, 120)
    n, differ, worst, s = _assert_like_untiled(tmp_path, dsm, pos, 50)
    assert len(s.tile_tasks) == 9
    assert differ <= 0.002 * n, (differ, n)
    assert worst <= 2.0
    with netCDF4.Dataset(tmp_path / "tiled" / "trees.nc") as nc:
        assert nc["sun_hours"].chunking() == [50, 50]
        assert "tile" not in nc.ncattrs()


@pytest.mark.slow
def test_tiled_600m_city_and_the_demo_equal_their_untiled_runs(tmp_path):
    dsm, pos = synthetic_city(tmp_path, 600, trees=300)
    n, differ, worst, _ = _assert_like_untiled(tmp_path, dsm, pos, 200)
    assert differ <= 0.002 * n and worst <= 2.0
    demo = tmp_path / "demo"
    demo.mkdir()
    n, differ, worst, _ = _assert_like_untiled(demo, REPO / "data" / "demo" / "dsm.tif",
                                               REPO / "data" / "demo" / "park_trees.csv", 64)
    assert differ <= 0.002 * n and worst <= 2.0


# ------------------------------------------------------------------------------------------------
# crash safety and resume


def test_a_partial_tiled_output_never_looks_finished_and_resume_skips_finished_tiles(tmp_path):
    dsm, pos = synthetic_city(tmp_path, 120)
    cfg = city_config(tmp_path, dsm, pos, "tiled", tile={"size": 50})
    first = quiet_run(cfg)
    out = tmp_path / "tiled"
    want = {n: xr.open_dataset(out / f"{n}.nc").load() for n in ("bare", "trees")}
    # a run killed after some tiles: its parts, no result of that name
    city = prepare_city(load_config(cfg))
    for n in ("bare", "trees"):
        (out / f"{n}.nc").unlink()
    for t in city.tiles[:4]:
        compute_tile(city, t, ["bare", "trees"])
    assert part_path(city.config, "bare", city.tiles[0]).is_file()
    assert not (out / "bare.nc").exists()
    lines = []
    s = run(load_config(cfg), resume=True, progress=False, echo=lines.append, warn=lambda *a: None)
    assert any("keeping 0 finished configuration(s) and 8 finished tile part(s); 5 tile task(s)" in ln
               for ln in lines), lines
    assert len(s.tile_tasks) == 5 and len(first.tile_tasks) == 9
    for n in ("bare", "trees"):
        with xr.open_dataset(out / f"{n}.nc") as ds:
            for v in ("sun_hours", "direct_irradiation"):
                assert np.array_equal(ds[v].values, want[n][v].values, equal_nan=True)


# ------------------------------------------------------------------------------------------------
# bad input: one line, exit status 2, nothing written


@pytest.mark.parametrize("tile, extra, message", [
    ({"size": 49}, {}, "render.tile.size"),
    ({"size": 100, "halo": -1}, {}, "render.tile.halo"),
    ({"size": 100}, {"effects": ["surface_temperature"], "irradiance": {
        "model": "weather", "file": str(REPO / "data" / "demo" / "weather.epw")}}, "render.tile: the thermal effect"),
    ({"size": 100}, {"output": {"dir": "o", "faces": True}}, "render.tile: output.faces is not tiled"),
], ids=["small", "negative-halo", "thermal", "faces"])
def test_bad_tiles_are_one_line_and_write_nothing(tmp_path, tile, extra, message):
    dsm, pos = synthetic_city(tmp_path, 60)
    cfg = city_config(tmp_path, dsm, pos, "o", tile=tile, **extra)
    before = snapshot(tmp_path)
    r = CliRunner().invoke(cli_group, ["run", str(cfg), "--no-progress"])
    assert r.exit_code == 2, r.output
    assert message in one_error_line(r.stderr)
    assert snapshot(tmp_path) == before


def test_thermal_tiles_are_refused_by_the_library_too(tmp_path):
    dsm, pos = synthetic_city(tmp_path, 60)
    cfg = city_config(tmp_path, dsm, pos, "o", tile={"size": 50}, effects=["sky"])
    city = prepare_city(load_config(cfg))  # sky is tiled: its halo is the lowest sky direction's
    assert city.lowest_elevation < 10.0
    bad = city_config(tmp_path, dsm, pos, "o2", tile={"size": 50}, effects=["longwave"],
                      irradiance={"model": "weather", "file": str(REPO / "data" / "demo" / "weather.epw")})
    with pytest.raises(ConfigError, match="render.tile: the thermal effect"):
        prepare_city(load_config(bad))


@pytest.mark.slow
def test_a_tiled_run_on_a_cluster_without_workers_is_one_line_and_writes_nothing(tmp_path):
    distributed = pytest.importorskip("distributed")
    dsm, pos = synthetic_city(tmp_path, 60)
    cfg = city_config(tmp_path, dsm, pos, "o", tile={"size": 50})
    before = snapshot(tmp_path)
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster:
        r = cli("run", cfg, "--scheduler", cluster.scheduler_address, "--no-progress")
    assert r.returncode == 2
    assert "has no workers" in one_error_line(r.stderr)
    assert snapshot(tmp_path) == before


def test_plan_prints_the_tiles_halos_tasks_and_memory_per_worker(tmp_path):
    dsm, pos = synthetic_city(tmp_path, 120)
    cfg = city_config(tmp_path, dsm, pos, "o", tile={"size": 50})
    before = snapshot(tmp_path)
    r = CliRunner().invoke(cli_group, ["plan", str(cfg), "--workers", "2", "--no-calibrate"])
    assert r.exit_code == 0, r.output
    assert "tiles: 9 (3 x 3 of 50 cells; 0 without data), halo auto (lowest rendered elevation 24.5 deg)" in r.output
    assert "tasks: 18 (tiles x 2 configurations)" in r.output and "2 worker(s)" in r.output
    assert "memory per worker: about" in r.output
    assert snapshot(tmp_path) == before  # plan writes nothing
    r = CliRunner().invoke(cli_group, ["validate", str(cfg), "--no-gl"])
    assert r.exit_code == 0 and "in 9 tiles" in r.output


@pytest.mark.slow
def test_a_worker_killed_mid_task_has_its_task_run_again_and_nothing_counted_twice(tmp_path):
    """``run --workers 2`` on tiles x configurations; once parts are being written, one worker process
    is killed (SIGKILL). Dask runs its task again on a new worker; the results equal a run in one
    process bit for bit, every tile once."""
    pytest.importorskip("distributed")
    psutil = pytest.importorskip("psutil")
    dsm, pos = synthetic_city(tmp_path, 120)
    period = {"start": "2026-06-21T03:00:00Z", "end": "2026-06-21T20:00:00Z", "step": "1h"}
    serial = city_config(tmp_path, dsm, pos, "serial", tile={"size": 50}, period=period)
    quiet_run(serial)
    cfg = city_config(tmp_path, dsm, pos, "dask", tile={"size": 50}, period=period)
    proc = subprocess.Popen(cli_command("run", cfg, "--workers", "2", "--no-progress"), cwd=REPO, env=cli_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parts = tmp_path / "dask" / ".uhi-sim-tiles"
    killed = None
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if parts.is_dir() and any(parts.rglob("*.nc")):
            # the Dask workers: the run's child processes (its nannies' workers); a busy one is rendering a task
            busy = [p for p in psutil.Process(proc.pid).children(recursive=True) if p.cpu_percent(interval=0.2) > 10]
            if busy:
                killed = busy[0].pid
                os.kill(killed, signal.SIGKILL)
                break
        time.sleep(0.1)
    out, err = proc.communicate(timeout=300)
    assert killed is not None, "no worker was busy to kill"
    assert proc.returncode == 0, err
    assert "tiles: 18 task(s)" in out
    n, differ, _ = compare(tmp_path / "serial", tmp_path / "dask", ["bare", "trees"], 1.0)
    assert n > 0 and differ == 0
    assert not parts.exists()


def test_a_tile_too_large_for_the_memory_is_refused_naming_a_smaller_tile(tmp_path, monkeypatch):
    """The memory check of a tiled run is the largest task's (its window, halo, trees), not the city's."""
    dsm, pos = synthetic_city(tmp_path, 120)
    cfg = city_config(tmp_path, dsm, pos, "o", tile={"size": 50})
    monkeypatch.setenv("UHI_SIM_MEMORY_LIMIT", "0.2G")
    with pytest.raises(ConfigError, match=r"one tile's task \(the largest, with its halo\) would need about .* "
                                          r"or a smaller render\.tile\.size"):
        prepare_city(load_config(cfg))
    monkeypatch.setenv("UHI_SIM_MEMORY_LIMIT", "4G")
    assert len(prepare_city(load_config(cfg)).tiles) == 9


def test_a_tile_of_nodata_renders_nothing_and_stays_nan(tmp_path):
    dsm, pos = synthetic_city(tmp_path, 120)
    with rasterio.open(dsm, "r+") as f:  # the north-west 60 x 60 cells: nodata
        h = f.read(1)
        h[:60, :60] = f.nodata
        f.write(h, 1)
    rows = pos.read_text().splitlines()
    keep = [r for r in rows[1:] if not (float(r.split(",")[0]) < X0 + 62 and float(r.split(",")[1]) > Y0 - 62)]
    pos.write_text("\n".join([rows[0], *keep]) + "\n")
    cfg = city_config(tmp_path, dsm, pos, "tiled", tile={"size": 50})
    city = prepare_city(load_config(cfg))
    empty = [t.name for t in city.tiles if not t.halo]
    assert empty == ["r0000c0000"]
    s = quiet_run(cfg)
    assert len(s.tile_tasks) == 9 and [d.rendered_cells for d in s.tile_tasks][0] == 0
    quiet_run(city_config(tmp_path, dsm, pos, "untiled"))
    n, differ, _ = compare(tmp_path / "untiled", tmp_path / "tiled", ["bare", "trees"], 2.0)
    assert differ <= 0.002 * n
    with xr.open_dataset(tmp_path / "tiled" / "bare.nc") as ds:
        assert np.isnan(ds["sun_hours"].values[:60, :60]).all()
