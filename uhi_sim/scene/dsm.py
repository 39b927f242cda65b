"""Digital surface model: raster file -> heights on a north-up grid.

File reading stays here; the rest of the package works on :class:`Dsm`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.errors import NotGeoreferencedWarning, RasterioError
from rasterio.transform import Affine
from rasterio.windows import Window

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
    window : (row_off, col_off, file_rows, file_cols) or None
        Where these cells lie in the file when :func:`read_dsm` cropped a large raster to the box of
        its valid cells (:data:`CROP_ABOVE`); None: the whole raster.
    """

    heights: np.ndarray
    x0: float
    y0: float
    cell_size: float
    crs_wkt: str | None = None
    crs_is_geographic: bool = False
    path: Path | None = None
    window: tuple[int, int, int, int] | None = None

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


#: [m] heights outside this range are not a surface on Earth: an undeclared nodata value (-9999, -3.4e38)
HEIGHT_RANGE = (-500.0, 9000.0)
#: [m] the tallest tree a canopy raster or a tree position may describe: above the tallest tree
#: measured, a coast redwood of 115.9 m ("Hyperion", Redwood National Park, 2006; Sillett et al.), with
#: a margin; taller is a unit or column mistake (cm, an absolute elevation)
TREE_HEIGHT_MAX = 150.0

_METRES = {"metre", "meter", "metres", "meters", "m"}

#: [cells] a raster larger than this (4096 x 4096, the largest render target's side squared; 134 MB as
#: float64) is cropped to the box of its valid cells when that box holds less than half of it: memory
#: follows the valid cells, not the raster's extent
CROP_ABOVE = 4096 * 4096
def valid_box(src, band: int) -> tuple[int, int, int, int] | None:
    """(row_off, col_off, rows, cols): the smallest window of an open raster that holds every valid
    cell of ``band`` (GDAL's mask: nodata, per-dataset masks), read block by block; None when no cell
    is valid. The blocks a sparse GeoTIFF does not store (no ``BLOCK_OFFSET``: nodata throughout)
    are not read."""
    sparse = src.driver == "GTiff"
    r0 = c0 = None
    r1 = c1 = -1
    for (bi, bj), win in src.block_windows(band):
        if sparse and src.get_tag_item(f"BLOCK_OFFSET_{bj}_{bi}", "TIFF", bidx=band) is None:
            continue
        m = src.read_masks(band, window=win) > 0
        rr, cc = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        if not len(rr):
            continue
        top, left = int(win.row_off), int(win.col_off)
        r0 = top + int(rr[0]) if r0 is None else min(r0, top + int(rr[0]))
        c0 = left + int(cc[0]) if c0 is None else min(c0, left + int(cc[0]))
        r1, c1 = max(r1, top + int(rr[-1])), max(c1, left + int(cc[-1]))
    return None if r0 is None else (r0, c0, r1 - r0 + 1, c1 - c0 + 1)


def read_dsm(path: str | Path, band: int | None = None, window: tuple[int, int, int, int] | None = None) -> Dsm:
    """Read band ``band`` of a GDAL raster as a :class:`Dsm`.

    Parameters
    ----------
    path : path-like
        Any raster GDAL reads (GeoTIFF, ...). Nodata is honoured (becomes NaN).
    band : int, optional
        1-based band; required when the raster has more than one band.
    window : (row_off, col_off, rows, cols), optional
        Read only these cells of the file (a spatial tile, :mod:`uhi_sim.tiles`): the result's
        :attr:`Dsm.window` says where they lie, and a window of nodata only is no error.

    Raises
    ------
    InputFileError
        Missing or unreadable file, multi-band raster without ``band``, a raster without
        georeferencing, rotated or non-square grid, a CRS not in metres, heights outside
        :data:`HEIGHT_RANGE` (an undeclared nodata value) or a raster with no valid cell.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a folder, not a raster file" if path.is_dir() else "DSM file not found"
        raise InputFileError(f"{path}: {what} (key 'dsm')")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                if band is None:
                    if src.count != 1:
                        raise InputFileError(
                            f"{path}: the DSM has {src.count} bands; say which one with "
                            f"'dsm: {{path: ..., band: N}}' (N = 1..{src.count})")
                    band = 1
                if not 1 <= band <= src.count:
                    raise InputFileError(f"{path}: band {band} does not exist (key 'dsm.band'; the raster has "
                                         f"{src.count}: 1..{src.count})")
                dtype = src.dtypes[band - 1]
                if np.dtype(dtype).kind not in "iuf":
                    raise InputFileError(f"{path}: band {band} holds {dtype} values; a DSM needs real heights [m]")
                t = src.transform
                crs = src.crs
                if t.is_identity and crs is None and not src.gcps[0]:
                    raise InputFileError(f"{path}: the raster has no georeferencing (no geotransform, no CRS); "
                                         "a DSM needs its grid in a projected CRS in metres (gdal_translate -a_srs "
                                         "EPSG:... -a_ullr ...)")
                if abs(t.b) > 1e-12 or abs(t.d) > 1e-12:
                    raise InputFileError(f"{path}: rotated rasters are not supported; warp it north-up first (gdalwarp)")
                if t.e >= 0:
                    raise InputFileError(f"{path}: the raster is not north-up (row 0 must be the north edge; "
                                         "gdalwarp makes it so)")
                if not math.isclose(t.a, -t.e, rel_tol=1e-6):
                    raise InputFileError(f"{path}: cells must be square, got {t.a} x {-t.e} (resample with gdalwarp -tr)")
                if not (math.isfinite(t.a) and t.a > 0 and math.isfinite(t.c) and math.isfinite(t.f)):
                    raise InputFileError(f"{path}: invalid geotransform {tuple(t)[:6]}")
                geographic = bool(crs is not None and crs.is_geographic)
                if crs is not None and not geographic:
                    units = (crs.linear_units or "").lower()
                    if units and units not in _METRES and units != "unknown":
                        raise InputFileError(f"{path}: the DSM's CRS is in {crs.linear_units}, uhi-sim needs metres "
                                             "(reproject with gdalwarp -t_srs EPSG:<a metric CRS>)")
                if window is not None:
                    box = window
                    window = (box[0], box[1], src.height, src.width)
                    t = t * Affine.translation(box[1], box[0])
                elif src.height * src.width > CROP_ABOVE:
                    box = valid_box(src, band)
                    if box is None:
                        raise InputFileError(f"{path}: every cell of the DSM is nodata; nothing to simulate")
                    if box[2] * box[3] < src.height * src.width / 2:
                        window = (box[0], box[1], src.height, src.width)
                        t = t * Affine.translation(box[1], box[0])
                masked = src.read(band, masked=True,
                                  window=None if window is None else Window(window[1], window[0], box[3], box[2]))
                crs_wkt = crs.to_wkt() if crs is not None else None
    except InputFileError:
        raise
    except MemoryError:
        raise InputFileError(f"{path}: the DSM does not fit in memory; clip it (gdal_translate -projwin)") from None
    except (RasterioError, OSError, ValueError, TypeError, RuntimeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputFileError(f"{path}: cannot read the DSM as a raster ({first}); it must be a GDAL raster "
                             "such as a GeoTIFF") from None
    heights = np.ma.filled(masked.astype(np.float64), np.nan)
    heights[~np.isfinite(heights)] = np.nan
    if not np.isfinite(heights).any() and (window is None or window[2:] == heights.shape):
        raise InputFileError(f"{path}: every cell of the DSM is nodata; nothing to simulate")
    lo, hi = HEIGHT_RANGE
    with np.errstate(invalid="ignore"):
        odd = (heights < lo) | (heights > hi)
    if odd.any():
        example = heights[odd].flat[0]
        raise InputFileError(
            f"{path}: {int(odd.sum())} cells have heights outside {lo:g}..{hi:g} m (e.g. {example:g}): an undeclared "
            f"nodata value? declare it (gdal_edit.py -a_nodata {example:g} {path.name}) or fix the heights")
    return Dsm(heights=heights, x0=float(t.c), y0=float(t.f), cell_size=float(t.a), crs_wkt=crs_wkt,
               crs_is_geographic=geographic, path=path, window=window)


@dataclass(frozen=True)
class HeightSummary:
    """What a spatial tiling needs of a whole DSM, read strip by strip (:func:`summarise_heights`).

    Attributes
    ----------
    block : int
        [cells] side of the coarse blocks.
    coarse_max, coarse_min : (ceil(rows / block), ceil(cols / block)) float64
        [m] highest and lowest valid height of each block; NaN where a block holds no valid cell.
    lowest, highest, mean : float
        [m] over every valid cell.
    valid : int
        Valid cells.
    point_heights : (n,) float64
        [m] height of the cell under each point asked for (NaN outside the raster or on nodata).
    """

    block: int
    coarse_max: np.ndarray
    coarse_min: np.ndarray
    lowest: float
    highest: float
    mean: float
    valid: int
    point_heights: np.ndarray


def summarise_heights(dsm: Dsm, band: int | None, block: int, x: np.ndarray | None = None, y: np.ndarray | None = None,
                      strip_cells: int = 4_000_000) -> HeightSummary:
    """Block maxima and minima, the range and the mean of a DSM file, and its heights under points,
    read in strips of whole rows (at most ``strip_cells`` cells, rounded to whole blocks): memory
    follows the strip, never the raster.

    Parameters
    ----------
    dsm : Dsm
        From :func:`read_dsm` with a ``window`` (its grid and file; its heights are not used).
    band : int, optional
        1-based band (config key ``dsm.band``; default 1).
    block : int
        [cells] coarse block side.
    x, y : (n,) float64, optional
        [m] points (the DSM's CRS) whose cell heights are wanted.

    Raises
    ------
    InputFileError
        Heights outside :data:`HEIGHT_RANGE` (an undeclared nodata value), or no valid cell.
    """
    rows, cols = dsm.window[2:]
    nbr, nbc = -(-rows // block), -(-cols // block)
    cmax, cmin = np.full((nbr, nbc), np.nan), np.full((nbr, nbc), np.nan)
    x = np.zeros(0) if x is None else np.asarray(x, np.float64)
    y = np.zeros(0) if y is None else np.asarray(y, np.float64)
    x0 = dsm.x0 - dsm.window[1] * dsm.cell_size  # the file's corner
    y0 = dsm.y0 + dsm.window[0] * dsm.cell_size
    prow = np.floor((y0 - y) / dsm.cell_size).astype(np.int64)
    pcol = np.floor((x - x0) / dsm.cell_size).astype(np.int64)
    pz = np.full(len(x), np.nan)
    step = max(1, strip_cells // max(cols, 1) // block) * block
    total, n, lo_all, hi_all = 0.0, 0, np.inf, -np.inf
    lo, hi = HEIGHT_RANGE
    with rasterio.open(dsm.path) as src:
        band = band or 1
        for r0 in range(0, rows, step):
            h = src.read(band, window=Window(0, r0, cols, min(step, rows - r0)), masked=True)
            h = np.ma.filled(h.astype(np.float64), np.nan)
            h[~np.isfinite(h)] = np.nan
            with np.errstate(invalid="ignore"):
                odd = (h < lo) | (h > hi)
            if odd.any():
                raise InputFileError(f"{dsm.path}: cells have heights outside {lo:g}..{hi:g} m (e.g. {h[odd].flat[0]:g}): "
                                     "an undeclared nodata value? declare it (gdal_edit.py -a_nodata) or fix the heights")
            ok = np.isfinite(h)
            if ok.any():
                total += float(h[ok].sum())
                n += int(ok.sum())
                lo_all, hi_all = min(lo_all, float(h[ok].min())), max(hi_all, float(h[ok].max()))
            pad = np.full((-(-h.shape[0] // block) * block, nbc * block), np.nan)
            pad[:h.shape[0], :cols] = h
            b = pad.reshape(pad.shape[0] // block, block, nbc, block)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN blocks stay NaN
                cmax[r0 // block:r0 // block + b.shape[0]] = np.nanmax(b, axis=(1, 3))
                cmin[r0 // block:r0 // block + b.shape[0]] = np.nanmin(b, axis=(1, 3))
            sel = np.flatnonzero((prow >= r0) & (prow < r0 + h.shape[0]) & (pcol >= 0) & (pcol < cols))
            pz[sel] = h[prow[sel] - r0, pcol[sel]]
    if not n:
        raise InputFileError(f"{dsm.path}: every cell of the DSM is nodata; nothing to simulate")
    return HeightSummary(block, cmax, cmin, lo_all, hi_all, total / n, n, pz)
