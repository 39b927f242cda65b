"""End to end through the CLI: YAML -> DSM + OBJ trees -> pvlib -> EGL renders -> NetCDF + ranking."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rasterio
import xarray as xr
from rasterio.crs import CRS
from rasterio.transform import from_origin

X0, Y0 = 690000.0, 5336040.0  # UTM 32N, Munich


def write_dsm(path: Path, heights: np.ndarray, x0=X0, y0=Y0, cell=1.0, crs="EPSG:32632", nodata=-9999.0):
    h = np.where(np.isfinite(heights), heights, nodata).astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", height=h.shape[0], width=h.shape[1], count=1,
                       dtype="float32", crs=CRS.from_string(crs) if crs else None,
                       transform=from_origin(x0, y0, cell, cell), nodata=nodata) as dst:
        dst.write(h, 1)


def write_box_obj(path: Path, x0, x1, y0, y1, z0, z1):
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    quads = [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6), (3, 4, 8, 7), (4, 1, 5, 8)]
    lines = [f"v {a:.4f} {b:.4f} {c:.4f}" for a, b, c in v] + [f"f {a} {b} {c} {d}" for a, b, c, d in quads]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def project(tmp_path: Path) -> Path:
    h = np.zeros((40, 40)) + 500.0
    h[10:14, 5:30] = 512.0          # a building
    h[30, 30] = np.nan              # a nodata cell
    write_dsm(tmp_path / "dsm.tif", h)
    # a canopy box over the open area south of the building
    write_box_obj(tmp_path / "tree.obj", X0 + 15, X0 + 20, Y0 - 30, Y0 - 25, 503.0, 507.0)
    (tmp_path / "run.yaml").write_text(
        """
name: e2e
dsm: dsm.tif
period: {start: 2026-06-21T00:00:00Z, end: 2026-06-22T00:00:00Z, step: 2h}
configurations:
  - name: baseline
  - name: one-tree
    obj: [tree.obj]
  - name: same-tree
    obj: [tree.obj]
render: {pixel_size: 0.5}
output: {dir: out}
""")
    return tmp_path


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "uhi_sim", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_run_writes_netcdf_on_the_dsm_grid_and_a_ranking(project: Path):
    p = _cli("run", "run.yaml", "--no-progress", cwd=project)
    assert p.returncode == 0, p.stderr
    out = project / "out"
    assert sorted(f.name for f in out.iterdir() if not f.name.startswith(".")) == [
        "baseline.nc", "maps.png", "one-tree.nc", "ranking.csv", "ranking.png", "report.html", "run.json",
        "same-tree.nc"]
    m = re.search(r"sun positions: 12 \((\d+) with the sun up\), renders: (\d+)", p.stdout)
    assert m, p.stdout
    up, renders = int(m[1]), int(m[2])
    assert up == 8  # 2 h steps on midsummer day at 48 N: midpoints 05..19 UTC
    assert renders == 2 * up  # two distinct geometries: same-tree reuses one-tree's result
    with rasterio.open(project / "dsm.tif") as src:
        transform, crs = src.transform, src.crs
    with xr.open_dataset(out / "one-tree.nc") as ds:
        assert ds["sun_hours"].dims == ("y", "x") and ds["sun_hours"].shape == (40, 40)
        assert ds["sun_hours"].dtype == np.float32
        np.testing.assert_allclose(ds["x"].values, X0 + 0.5 + np.arange(40))
        np.testing.assert_allclose(ds["y"].values, Y0 - 0.5 - np.arange(40))
        assert CRS.from_wkt(ds["spatial_ref"].attrs["crs_wkt"]) == crs
        assert ds["sun_hours"].attrs["units"] == "h"
        assert ds["direct_irradiation"].attrs["units"] == "W h m-2"
        assert ds["sun_hours"].attrs["grid_mapping"] == "spatial_ref"
        assert np.isnan(ds["sun_hours"].values[30, 30])
        assert np.isfinite(ds["sun_hours"].values).sum() == 40 * 40 - 1
        assert ds.attrs["period_step"] == "P0DT2H0M0S" and ds.attrs["input_hash"]  # ISO 8601 duration
        tree = ds["direct_irradiation"].values
    with xr.open_dataset(out / "baseline.nc") as ds:
        base = ds["direct_irradiation"].values
        # open ground: every daytime step is lit, 8 steps x 2 h
        assert np.nanmax(ds["sun_hours"].values) == pytest.approx(16.0)
    # removing an occluder never lowers exposure; the canopy shades something
    assert (np.nan_to_num(base) >= np.nan_to_num(tree) - 1e-3).all()
    assert (np.nan_to_num(base - tree) > 100).sum() > 20
    # GIS view: GDAL reads the grid, CRS and transform back
    with rasterio.open(f"netcdf:{out / 'one-tree.nc'}:sun_hours") as src:
        assert src.crs == crs
        assert src.transform.almost_equals(transform)
    rank = pd.read_csv(out / "ranking.csv")
    assert list(rank["name"])[-1] == "baseline"
    assert list(rank["rank"]) == [1, 1, 3]  # one-tree and same-tree are the same geometry: equal, one rank
    row = rank.set_index("name").loc["one-tree"]
    assert row["delta_direct_irradiation_Wh_m2"] < 0
    assert row["mean_direct_irradiation_Wh_m2"] == pytest.approx(np.nanmean(tree), rel=1e-5)
    # `uhi-sim rank DIR` prints the same table
    r = _cli("rank", "out", cwd=project)
    assert r.returncode == 0 and "one-tree" in r.stdout and "baseline" in r.stdout


def test_rank_refuses_results_not_computed_alike(project: Path):
    """`uhi-sim rank DIR` ranks only results of the same period, site, grid and settings: another
    period's file in the folder is named with the attribute that differs (exit status 2, one line)."""
    assert _cli("run", "run.yaml", "--no-progress", cwd=project).returncode == 0
    src = (project / "run.yaml").read_text()
    (project / "later.yaml").write_text(src.replace("2026-06-21T00:00:00Z, end: 2026-06-22T00:00:00Z",
                                                    "2026-07-21T00:00:00Z, end: 2026-07-22T00:00:00Z")
                                        .replace("dir: out", "dir: later"))
    assert _cli("run", "later.yaml", "--no-progress", cwd=project).returncode == 0
    # a result written before period_step became an ISO 8601 duration still ranks with the new ones
    with xr.open_dataset(project / "out" / "same-tree.nc") as ds:
        old = ds.load()
    old.attrs["period_step"] = "0 days 02:00:00"
    old.to_netcdf(project / "out" / "same-tree.nc")
    assert _cli("rank", "out", cwd=project).returncode == 0
    (project / "later" / "one-tree.nc").rename(project / "out" / "july.nc")
    before = (project / "out" / "ranking.csv").read_bytes()
    r = _cli("rank", "out", cwd=project)
    assert r.returncode == 2 and not r.stdout
    assert re.fullmatch(r"uhi-sim: error: out: baseline\.nc and july\.nc were not computed alike \(period_start: "
                        r"2026-06-21T00:00:00\+00:00 vs 2026-07-21T00:00:00\+00:00\); rank the results of one run "
                        r"together, move the others out of the folder, or leave them out with rank --keep-matching\n",
                        r.stderr), r.stderr
    assert (project / "out" / "ranking.csv").read_bytes() == before


def test_validate_checks_without_writing(project: Path):
    p = _cli("validate", "run.yaml", cwd=project)
    assert p.returncode == 0, p.stderr
    assert "OK" in p.stdout
    assert not (project / "out").exists()


@pytest.mark.parametrize("edit, needle", [
    ("pixel_size: 0.5", "pixel_sise: 0.5"),
    ("step: 2h", "step: 0h"),
    ("start: 2026-06-21T00:00:00Z, end: 2026-06-22T00:00:00Z", "start: 2026-06-22T00:00:00Z, end: 2026-06-21T00:00:00Z"),
    ("obj: [tree.obj]\n  - name: same-tree", "obj: [missing.obj]\n  - name: same-tree"),
    ("name: same-tree", "name: one-tree"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(project: Path, edit, needle):
    cfg = project / "run.yaml"
    text = cfg.read_text()
    assert edit in text
    cfg.write_text(text.replace(edit, needle, 1))
    p = _cli("run", "run.yaml", cwd=project)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("uhi-sim: error:"), p.stderr
    assert "Traceback" not in p.stderr
    assert not (project / "out").exists()


def test_profile_waits_for_each_pass_and_changes_no_value(project: Path):
    """``run --profile`` times each render pass on its own (the summary says so) and writes the same
    values as a run without it, which says its pass times are only the time to issue them."""
    plain = _cli("run", "run.yaml", "--no-progress", cwd=project)
    assert plain.returncode == 0, plain.stderr
    assert "the GPU's work is in readback" in plain.stdout
    with xr.open_dataset(project / "out" / "one-tree.nc") as ds:
        want = {k: ds[k].values.copy() for k in ("sun_hours", "direct_irradiation")}
    profiled = _cli("run", "run.yaml", "--no-progress", "--profile", cwd=project)
    assert profiled.returncode == 0, profiled.stderr
    assert "each pass waited for (--profile)" in profiled.stdout
    with xr.open_dataset(project / "out" / "one-tree.nc") as ds:
        for k, v in want.items():
            np.testing.assert_array_equal(ds[k].values, v, err_msg=k)
