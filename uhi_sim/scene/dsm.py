"""Digital surface model: raster file -> heights on a north-up grid.

File reading stays here; the rest of the package works on :class:`Dsm`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uhi_sim.errors import InputFileError


@dataclass(frozen=True)
class Dsm:
    """A north-up height raster.

    Attributes
    ----------
    heights : (rows, cols) float64
        Surface height [m]; NaN where the raster is nodata. Row 0 is the north edge.
    x0, y0 : float
        Projected coordinates [m] of the raster's top-left (north-west) corner.
    cell_size : float
        Cell side [m] (square cells).
    crs_wkt : str or None
        The raster's CRS as WKT (None when the file has none).
    crs_is_geographic : bool
        True when the CRS is in degrees.
    path : Path or None
        The file it came from.
    """

    heights: np.ndarray
    x0: float
    y0: float
    cell_size: float
    crs_wkt: str | None = None
    crs_is_geographic: bool = False
    path: Path | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape  # type: ignore[return-value]

    @property
    def x(self) -> np.ndarray:
        """(cols,) float64: cell-centre x coordinates [m]."""
        return self.x0 + (np.arange(self.shape[1]) + 0.5) * self.cell_size

    @property
    def y(self) -> np.ndarray:
        """(rows,) float64: cell-centre y coordinates [m], decreasing (row 0 = north)."""
        return self.y0 - (np.arange(self.shape[0]) + 0.5) * self.cell_size

    @property
    def valid(self) -> np.ndarray:
        """(rows, cols) bool: cells with data."""
        return np.isfinite(self.heights)

    @property
    def centre(self) -> tuple[float, float]:
        """Projected coordinates [m] of the raster's centre."""
        rows, cols = self.shape
        return self.x0 + cols * self.cell_size / 2, self.y0 - rows * self.cell_size / 2

    @property
    def transform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform (x0, dx, 0, y0, 0, -dy)."""
        return (self.x0, self.cell_size, 0.0, self.y0, 0.0, -self.cell_size)

    @classmethod
    def from_array(cls, heights: np.ndarray, x0: float = 0.0, y0: float | None = None,
                   cell_size: float = 1.0, crs_wkt: str | None = None) -> "Dsm":
        """Build a DSM from an array (tests, synthetic scenes). ``y0`` defaults to rows*cell_size."""
        h = np.asarray(heights, dtype=np.float64)
        if h.ndim != 2:
            raise ValueError(f"heights must be 2-D (rows, cols), got shape {h.shape}")
        if y0 is None:
            y0 = h.shape[0] * cell_size
        return cls(heights=h, x0=float(x0), y0=float(y0), cell_size=float(cell_size), crs_wkt=crs_wkt)


def read_dsm(path: str | Path, band: int | None = None) -> Dsm:
    """Read band ``band`` of a GDAL raster as a :class:`Dsm`.

    Parameters
    ----------
    path : path-like
        Any raster GDAL reads (GeoTIFF, ...). Nodata is honoured (becomes NaN).
    band : int, optional
        1-based band; required when the raster has more than one band.

    Raises
    ------
    InputFileError
        Missing or unreadable file, multi-band raster without ``band``, rotated or non-square grid,
        or a raster with no valid cell.
    """
    import rasterio
    from rasterio.errors import RasterioError

    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: DSM file not found (key 'dsm')")
    try:
        with rasterio.open(path) as src:
            if band is None:
                if src.count != 1:
                    raise InputFileError(
                        f"{path}: the DSM has {src.count} bands; say which one with 'dsm: {{path: ..., band: N}}' (1..{src.count})"
                    )
                band = 1
            if not 1 <= band <= src.count:
                raise InputFileError(f"{path}: band {band} does not exist (the raster has {src.count})")
            t = src.transform
            if abs(t.b) > 1e-12 or abs(t.d) > 1e-12:
                raise InputFileError(f"{path}: rotated rasters are not supported; warp it north-up first (gdalwarp)")
            if t.e >= 0:
                raise InputFileError(f"{path}: the raster is not north-up (row 0 must be the north edge)")
            if not math.isclose(t.a, -t.e, rel_tol=1e-6):
                raise InputFileError(f"{path}: cells must be square, got {t.a} x {-t.e}")
            masked = src.read(band, masked=True)
            crs = src.crs
            crs_wkt = crs.to_wkt() if crs is not None else None
            geographic = bool(crs is not None and crs.is_geographic)
    except InputFileError:
        raise
    except (RasterioError, OSError, ValueError) as exc:
        raise InputFileError(f"{path}: cannot read the DSM as a raster ({str(exc).splitlines()[0]})") from None
    heights = np.ma.filled(masked.astype(np.float64), np.nan)
    heights[~np.isfinite(heights)] = np.nan
    if not np.isfinite(heights).any():
        raise InputFileError(f"{path}: every cell of the DSM is nodata")
    return Dsm(heights=heights, x0=float(t.c), y0=float(t.f), cell_size=float(t.a), crs_wkt=crs_wkt,
               crs_is_geographic=geographic, path=path)
