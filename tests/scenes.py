"""Small synthetic scenes for effect tests: rasters, OBJ boxes, EPW files and configs written to tmp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import Affine

X0, Y0 = 1000.0, 2000.0  # top-left corner of every test raster [m]; no CRS, the site is given


def write_raster(path: Path, data: np.ndarray, dtype: str = "float32", nodata: float | None = -9999.0,
                 x0: float = X0, y0: float = Y0, cell: float = 1.0) -> Path:
    """A single-band GeoTIFF (row 0 north) at (x0, y0), no CRS."""
    data = np.asarray(data)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype=dtype, transform=Affine(cell, 0.0, x0, 0.0, -cell, y0), nodata=nodata) as ds:
        ds.write(data.astype(dtype), 1)
    return path


def cell_centre(row: int, col: int, cell: float = 1.0) -> tuple[float, float]:
    return X0 + (col + 0.5) * cell, Y0 - (row + 0.5) * cell


def box_faces(x0, x1, y0, y1, z0, z1) -> list[list[tuple[float, float, float]]]:
    """The 12 triangles of an axis-aligned box, outward CCW."""
    p = [(x, y, z) for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)]
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = []
    for a, b, c, d in quads:
        tris += [[p[a], p[b], p[c]], [p[a], p[c], p[d]]]
    return tris


def write_obj(path: Path, parts: list[tuple[str, list]]) -> Path:
    """An OBJ file of (material, triangles) parts, one ``usemtl`` per part (no mtllib)."""
    lines, n = [], 0
    for material, tris in parts:
        lines.append(f"usemtl {material}")
        for t in tris:
            for v in t:
                lines.append("v {:.6f} {:.6f} {:.6f}".format(*v))
            lines.append(f"f {n + 1} {n + 2} {n + 3}")
            n += 3
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def config(tmp: Path, dsm: Path, configurations: list[dict], **extra) -> dict:
    """A config mapping with the site given, design sun (override with ``sun=`` / ``period=``)."""
    data = {"name": "t", "dsm": str(dsm), "site": {"latitude": 0.0, "longitude": 0.0, "altitude": 0.0},
            "configurations": configurations, "render": {"pixel_size": 0.5},
            "output": {"dir": str(tmp / "out"), "maps": False}}
    if "period" not in extra and "sun" not in extra:
        data["sun"] = {"positions": [{"azimuth": 180.0, "elevation": 60.0, "hours": 1.0, "dni": 1000.0, "dhi": 100.0}]}
    data.update(extra)
    return data


def write_epw(path: Path, records: list[tuple[int, int, int, int, float, float]], lat: float = 0.0,
              lon: float = 0.0, tz: float = 0.0) -> Path:
    """An EPW file of (year, month, day, hour 1..24, dni, dhi) records."""
    from uhi_sim.weather import write_epw as write

    return write(path, records, lat, lon, tz)
