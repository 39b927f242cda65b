"""Small scenes and runs shared by the hard-case and property tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uhi_sim.scene.mesh import TriangleMesh
from uhi_sim.scene.obj import mesh_from_triangles


def quad(p0, p1, p2, p3) -> np.ndarray:
    """(2, 3, 3) float64: the quad p0-p1-p2-p3 as two triangles, counter-clockwise as given."""
    p0, p1, p2, p3 = (np.asarray(p, np.float64) for p in (p0, p1, p2, p3))
    return np.array([[p0, p1, p2], [p0, p2, p3]])


def grid(x0, x1, y0, y1, nx, ny, z=0.0) -> np.ndarray:
    """(2 nx ny, 3, 3) float64: a flat grid of triangles at height ``z``, normals up."""
    xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y, np.full_like(X, z)], axis=-1)
    a, b, c, d = P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)])


def box(x0, x1, y0, y1, z0, z1) -> np.ndarray:
    """(12, 3, 3) float64: a closed box, faces outward."""
    return np.concatenate([
        quad([x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]),  # top
        quad([x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]),  # bottom
        quad([x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]),  # south
        quad([x1, y1, z0], [x0, y1, z0], [x0, y1, z1], [x1, y1, z1]),  # north
        quad([x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]),  # east
        quad([x0, y1, z0], [x0, y0, z0], [x0, y0, z1], [x0, y1, z1]),  # west
    ])


def soup(triangles: np.ndarray) -> TriangleMesh:
    """A mesh of exactly these triangles, in this order (no merging of faces)."""
    t = np.asarray(triangles, np.float64)
    return TriangleMesh(t.reshape(-1, 3), np.arange(3 * len(t)).reshape(-1, 3), np.full(len(t), 3, np.uint8),
                        np.full(len(t), -1, np.int64))


def trees(triangles: np.ndarray) -> TriangleMesh:
    return mesh_from_triangles(np.asarray(triangles, np.float64))


def write_dsm(path: Path, heights: np.ndarray, x0: float = 500000.0, y0: float = 6400000.0,
              cell: float = 1.0, epsg: int | None = 32633, nodata: float = -9999.0) -> Path:
    """A north-up GeoTIFF DSM (NaN -> nodata)."""
    import rasterio
    from rasterio.crs import CRS
    from rasterio.transform import Affine

    h = np.where(np.isfinite(heights), heights, nodata).astype(np.float32)
    profile = dict(driver="GTiff", width=h.shape[1], height=h.shape[0], count=1, dtype="float32",
                   transform=Affine(cell, 0.0, x0, 0.0, -cell, y0), nodata=nodata)
    if epsg is not None:
        profile["crs"] = CRS.from_epsg(epsg)
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(h, 1)
    return path


def write_obj(path: Path, triangles: np.ndarray) -> Path:
    t = np.asarray(triangles, np.float64).reshape(-1, 3)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in t]
    lines += [f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}" for i in range(len(t) // 3)]
    path.write_text("\n".join(lines) + "\n")
    return path


def run_config(tmp: Path, dsm: Path, configurations: list[dict], out: str = "out", **extra):
    """Parse a run configuration (maps off) writing into ``tmp / out``."""
    from uhi_sim.config import parse_config

    doc = {"name": "t", "dsm": str(dsm), "configurations": configurations,
           "output": {"dir": str(tmp / out), "maps": False}}
    doc.update(extra)
    return parse_config(doc, base_dir=tmp)


def run_values(cfg) -> dict[str, dict[str, np.ndarray]]:
    """Run the pipeline quietly; ``{configuration: {variable: (rows, cols) array}}``."""
    import xarray as xr

    from uhi_sim.run import run

    run(cfg, progress=False, echo=lambda *a: None)
    out = {}
    for c in cfg.configurations:
        with xr.open_dataset(cfg.output_dir / f"{c.name}.nc") as ds:
            out[c.name] = {k: ds[k].values.copy() for k in ("sun_hours", "direct_irradiation")}
    return out
