"""Small scenes written by tests (DSM GeoTIFFs, OBJ boxes, YAML configs) and the CLI, run from this
worktree. Shared by the robustness tests (bad input, crash/resume, warnings)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import netCDF4
import numpy as np
import rasterio
import yaml
from rasterio.crs import CRS
from rasterio.transform import from_origin
from scenes import write_epw

from uhi_sim import demo

REPO = Path(__file__).resolve().parents[1]
X0, Y0 = 690000.0, 5336040.0  # UTM 32N (Munich)


def dsm_file(path: Path, heights: np.ndarray, x0=X0, y0=Y0, cell=1.0, crs: str | None = "EPSG:32632",
             nodata: float | None = -9999.0) -> Path:
    """A GeoTIFF DSM; ``heights`` (rows, cols) or (bands, rows, cols); NaN -> nodata."""
    h = np.asarray(heights, dtype=np.float64)
    h = h[None] if h.ndim == 2 else h
    data = np.where(np.isfinite(h), h, nodata if nodata is not None else np.nan).astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", height=h.shape[1], width=h.shape[2], count=h.shape[0],
                       dtype="float32", crs=CRS.from_string(crs) if crs else None,
                       transform=from_origin(x0, y0, cell, cell), nodata=nodata) as dst:
        dst.write(data)
    return path


def box_obj_text(x0, x1, y0, y1, z0, z1, relative: bool = False, mtllib: str | None = None) -> str:
    """An axis-aligned box as 8 vertices and 6 quads (12 triangles once triangulated)."""
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    quads = [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6), (3, 4, 8, 7), (4, 1, 5, 8)]
    lines = [f"mtllib {mtllib}"] if mtllib else []
    lines += [f"v {a:.4f} {b:.4f} {c:.4f}" for a, b, c in v] + ["usemtl leaves"]
    lines += [f"f {' '.join(str(i - 9 if relative else i) for i in q)}" for q in quads]
    return "\n".join(lines) + "\n"


def small_project(folder: Path, configurations: int = 2, period: dict | None = None, **overrides) -> Path:
    """A 40 x 40 m scene (a building, one nodata cell) and ``run.yaml``; returns the config path.

    Configuration ``c0`` is the bare DSM; ``c<i>`` has one box tree ``t<i>.obj`` at its own place.
    ``overrides`` replace top-level keys of the config.
    """
    folder.mkdir(parents=True, exist_ok=True)
    h = np.full((40, 40), 500.0)
    h[10:14, 5:30] = 512.0
    h[30, 30] = np.nan
    dsm_file(folder / "dsm.tif", h)
    confs = [{"name": "c0"}]
    for i in range(1, configurations):
        x = X0 + 3 + 4 * (i % 8)
        (folder / f"t{i}.obj").write_text(box_obj_text(x, x + 3, Y0 - 30, Y0 - 26, 502.0, 506.0 + (i // 8)))
        confs.append({"name": f"c{i}", "obj": [f"t{i}.obj"]})
    cfg = {"name": "robust", "dsm": "dsm.tif",
           "period": period or {"start": "2026-06-21T00:00:00Z", "end": "2026-06-22T00:00:00Z", "step": "2h"},
           "configurations": confs, "render": {"pixel_size": 0.5}, "output": {"dir": "out", "maps": False}}
    cfg.update(overrides)
    return write_config(folder / "run.yaml", cfg)


def write_config(path: Path, cfg: dict) -> Path:
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    """relative path -> (sha256 of the bytes or 'dir', mtime [ns]) of everything under ``folder``."""
    out = {}
    if not folder.exists():
        return out
    for p in sorted(folder.rglob("*")):
        digest = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        out[str(p.relative_to(folder))] = (digest, p.stat().st_mtime_ns)
    return out


def cli_env(**extra: str) -> dict[str, str]:
    """The environment for ``python -m uhi_sim`` that imports this worktree's package."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(extra)
    return env


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "uhi_sim", *map(str, args)]


def cli(*args: str, timeout: float = 300, **env: str) -> subprocess.CompletedProcess:
    """Run ``uhi-sim ARGS`` as a real subprocess (cwd: this worktree)."""
    return subprocess.run(cli_command(*args), cwd=REPO, env=cli_env(**env), capture_output=True, text=True,
                          timeout=timeout)


def one_error_line(stderr: str) -> str:
    """The single ``uhi-sim: error:`` line of ``stderr`` (asserts there is exactly one line, no traceback)."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith("uhi-sim: error: "), stderr
    return lines[0]


#: the Kenney tree model (y up) drawn at the positions of :func:`every_output_project`'s point plan
TREE_MODEL = REPO / "data" / "trees" / "kenney" / "tree.obj"


def every_output_project(folder: Path) -> Path:
    """:func:`small_project` with every effect (the thermal ones included: a weather file at the site),
    ``output.faces``, ``output.daily`` and one point, over one day in 2 h steps; returns the config path.

    Configurations: ``c0`` the bare DSM, ``c1`` an OBJ box tree, ``c2`` a point plan (``trees.csv``
    positions plus :data:`TREE_MODEL`). Runs in about 2 s on llvmpipe.
    """
    folder.mkdir(parents=True, exist_ok=True)
    write_epw(folder / "weather.epw", demo.design_weather(), lat=48.13, lon=11.7, tz=1)
    (folder / "trees.csv").write_text(f"x,y,height\n{X0 + 30.5:.1f},{Y0 - 5.5:.1f},6.0\n{X0 + 34.5:.1f},"
                                      f"{Y0 - 5.5:.1f},5.0\n")
    path = small_project(
        folder, configurations=2, effects=["direct", "transmission", "sky", "global", "surface_temperature", "tmrt", "utci"],
        sky={"directions": 17}, irradiance={"model": "weather", "file": "weather.epw"}, thermal={"spinup_days": 1},
        period={"start": "2026-06-15T00:00:00Z", "end": "2026-06-16T00:00:00Z", "step": "2h"},
        output={"dir": "out", "maps": False, "faces": True, "daily": True,
                "points": [{"name": "p1", "x": X0 + 20.5, "y": Y0 - 20.5}]})
    cfg = yaml.safe_load(path.read_text())
    cfg["configurations"].append({"name": "c2", "trees": {"positions": "trees.csv",
                                                          "model": os.path.relpath(TREE_MODEL, folder)}})
    return write_config(path, cfg)


def earlier_layout(path: Path) -> None:
    """Rewrite a result's attributes as uhi-sim 0.1.0 wrote them before CF-1.8 (in place): spatial_ref a
    data variable with crs_wkt, spatial_ref and GeoTransform only, units 'Wh m-2', the two standard
    names not in the CF table, absolute tree and weather-file paths, no input files' hashes. The data
    (and so the data checksum) are untouched."""
    with netCDF4.Dataset(path, "r+") as nc:
        for var in nc.variables.values():
            if "coordinates" in var.ncattrs() and "spatial_ref" in var.getncattr("coordinates").split():
                rest = [c for c in var.getncattr("coordinates").split() if c != "spatial_ref"]
                var.setncattr("coordinates", " ".join(rest)) if rest else var.delncattr("coordinates")
            if "units" in var.ncattrs() and var.getncattr("units") == "W h m-2":
                var.setncattr("units", "Wh m-2")
        gm = nc.variables["spatial_ref"]
        for key in gm.ncattrs():
            if key not in ("crs_wkt", "spatial_ref", "GeoTransform"):
                gm.delncattr(key)
        nc.variables["direct_irradiation"].setncattr(
            "standard_name", "integral_wrt_time_of_surface_direct_downwelling_shortwave_flux_in_air")
        if "tree_files" in nc.ncattrs() and nc.getncattr("tree_files") != "(none)":
            nc.setncattr("tree_files", str(path.parent.parent / nc.getncattr("tree_files")))
        if "irradiance_file" in nc.ncattrs():  # 'sampling' named the weather file's absolute path
            nc.setncattr("sampling", nc.getncattr("sampling").replace(
                "(attribute irradiance_file; EPW", f"{path.parent.parent / nc.getncattr('irradiance_file')} (EPW"))
        for key in [k for k in nc.ncattrs() if k.endswith("_sha256") or k in ("dsm", "irradiance_file")]:
            nc.delncattr(key)
