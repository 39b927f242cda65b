"""The sun over the period: pvlib positions and clear-sky irradiance, or design-sun positions.

Sampling convention: each interval ``[t, t + step)`` in ``[start, end)`` is represented by the sun at
its midpoint ``t + step/2``. The sun is up when pvlib's *apparent* elevation is > 0. Directions use the
apparent elevation and the azimuth (clockwise from true north), turned into the grid's frame with the
grid convergence at the site.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pvlib
from rasterio.crs import CRS
from rasterio.warp import transform

from uhi_sim.decomposition import decompose
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.met import MetRecords, met_step_means
from uhi_sim.scene.dsm import Dsm
from uhi_sim.weather import WeatherFile, step_means


@dataclass(frozen=True)
class SiteInfo:
    """Where the sun is computed.

    Attributes
    ----------
    latitude, longitude : float
        [deg] WGS84.
    altitude : float
        [m] above sea level.
    grid_north_offset : float
        [deg] bearing of true north measured clockwise from the grid's y axis (the meridian
        convergence with its sign). A true azimuth ``A`` is the grid azimuth ``A + grid_north_offset``.
    """

    latitude: float
    longitude: float
    altitude: float
    grid_north_offset: float = 0.0


def resolve_site(dsm: Dsm, latitude: float | None = None, longitude: float | None = None,
                 altitude: float | None = None) -> SiteInfo:
    """The site: the given latitude and longitude [deg], or else the DSM's centre (needs a CRS);
    ``altitude`` [m] default: the mean DSM height. The grid north offset comes from the DSM's CRS."""
    if dsm.crs_is_geographic:
        raise ConfigError(
            f"{dsm.path}: the DSM's CRS is geographic (degrees); uhi-sim needs a projected CRS in metres "
            "(reproject with gdalwarp -t_srs EPSG:<UTM zone>)"
        )
    offset = 0.0
    if latitude is None or longitude is None:
        if dsm.crs_wkt is None:
            raise ConfigError(f"{dsm.path}: the DSM has no CRS; give 'site: {{latitude: ..., longitude: ...}}'")
        cx, cy = dsm.centre
        lon, lat = _to_lonlat(dsm.crs_wkt, [cx], [cy])
        lat_, lon_ = float(lat[0]), float(lon[0])
    else:
        lat_, lon_ = float(latitude), float(longitude)
    if dsm.crs_wkt is not None:
        offset = grid_north_offset(dsm.crs_wkt, lat_, lon_)
    alt = altitude if altitude is not None else float(np.nanmean(dsm.heights))
    return SiteInfo(lat_, lon_, alt, offset)


def _to_lonlat(crs_wkt: str, xs, ys):
    return transform(CRS.from_wkt(crs_wkt), CRS.from_epsg(4326), list(xs), list(ys))


def grid_north_offset(crs_wkt: str, latitude: float, longitude: float) -> float:
    """[deg] bearing of true north clockwise from grid north at a point (meridian convergence)."""
    d = 1e-4
    lat2 = latitude + d if latitude + d <= 90 else latitude - d
    xs, ys = transform(CRS.from_epsg(4326), CRS.from_wkt(crs_wkt), [longitude, longitude], [latitude, lat2])
    dx, dy = xs[1] - xs[0], ys[1] - ys[0]
    if lat2 < latitude:
        dx, dy = -dx, -dy
    return math.degrees(math.atan2(dx, dy))


@dataclass(frozen=True)
class SunPath:
    """Sun positions to render, one per time step (night steps kept, flagged by ``up``).

    Attributes
    ----------
    times : (n,) DatetimeIndex, UTC, or None
        Interval midpoints (None for design-sun positions).
    azimuth : (n,) float64
        [deg] clockwise from true north.
    elevation : (n,) float64
        [deg] apparent elevation.
    dni, dhi : (n,) float64
        [W m-2] direct normal and diffuse horizontal irradiance.
    hours : (n,) float64
        [h] duration each step stands for.
    up : (n,) bool
        The sun is above the horizon.
    """

    times: pd.DatetimeIndex | None
    azimuth: np.ndarray
    elevation: np.ndarray
    dni: np.ndarray
    dhi: np.ndarray
    hours: np.ndarray
    up: np.ndarray

    def __len__(self) -> int:
        return len(self.azimuth)

    def directions(self, grid_north_offset: float = 0.0) -> np.ndarray:
        """(n, 3) float64: unit vectors toward the sun in the grid frame (x east, y grid north, z up)."""
        return sun_vectors(self.azimuth + grid_north_offset, self.elevation)


def sun_vectors(azimuth, elevation) -> np.ndarray:
    """(n, 3) float64 unit vectors toward the sun; azimuth [deg] clockwise from north, elevation [deg]."""
    az = np.radians(np.asarray(azimuth, dtype=np.float64))
    el = np.radians(np.asarray(elevation, dtype=np.float64))
    return np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)], axis=-1)


def interval_midpoints(start, end, step) -> pd.DatetimeIndex:
    """(n,) UTC midpoints of the intervals [t, t+step) covering [start, end).

    Parameters
    ----------
    start, end : pandas.Timestamp or str
        Time zone aware (UTC).
    step : pandas.Timedelta or str
    """
    step = pd.Timedelta(step)
    starts = pd.date_range(pd.Timestamp(start), pd.Timestamp(end), freq=step, inclusive="left")
    return starts + step / 2


def solar_position(times: pd.DatetimeIndex, latitude: float, longitude: float, altitude: float = 0.0,
                   pressure: float | None = None, temperature: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """Sun azimuth and apparent elevation (NREL SPA through pvlib, ``nrel_numpy``).

    Parameters
    ----------
    times : (n,) DatetimeIndex
        Time zone aware.
    latitude, longitude : float
        [deg] WGS84, north and east positive.
    altitude : float
        [m] above sea level.
    pressure : float, optional
        [Pa] for the refraction; default: from ``altitude`` (pvlib ``alt2pres``).
    temperature : float
        [degC] for the refraction.

    Returns
    -------
    azimuth, elevation : (n,) float64
        [deg] clockwise from true north; [deg] apparent (refracted) elevation.
    """
    pos = pvlib.solarposition.get_solarposition(times, latitude, longitude, altitude=altitude, pressure=pressure,
                                                temperature=temperature)
    return pos["azimuth"].to_numpy(np.float64), pos["apparent_elevation"].to_numpy(np.float64)


def solar_hour(times: pd.DatetimeIndex, longitude: float) -> np.ndarray:
    """(n,) float64 [h] in [0, 24): local apparent solar time of ``times`` (12 h = the sun on the meridian).

    ``12 + H / 15`` for pvlib's hour angle ``H`` [deg] (:func:`pvlib.solarposition.hour_angle`: the UTC
    clock time, the longitude at 4 min per degree and the equation of time of Spencer 1971,
    :func:`pvlib.solarposition.equation_of_time_spencer71`, within about 30 s of the exact one).
    ``longitude`` [deg] east positive.
    """
    times = pd.DatetimeIndex(times)
    eot = pvlib.solarposition.equation_of_time_spencer71(times.day_of_year.to_numpy())
    angle = np.asarray(pvlib.solarposition.hour_angle(times, longitude, eot), dtype=np.float64)
    return np.mod(12.0 + angle / 15.0, 24.0)


def window_share(times: pd.DatetimeIndex, hours: np.ndarray, longitude: float, start_h: float,
                 end_h: float) -> np.ndarray:
    """(n,) float64 in [0, 1]: the share of each step's interval that lies in a daily window of local
    apparent solar time (``ranking.hot_hours``).

    Parameters
    ----------
    times : (n,) DatetimeIndex, UTC
        The steps' midpoints (:attr:`SunPath.times`).
    hours : (n,) float64
        [h] each step's duration; its interval is ``[mid - hours/2, mid + hours/2)``.
    longitude : float
        [deg] east positive.
    start_h, end_h : float
        [h] the window ``[start_h, end_h)`` of solar time, ``0 <= start_h < end_h <= 24``.

    Notes
    -----
    The interval is placed in solar time by its midpoint's :func:`solar_hour` (the equation of time
    changes by under 30 s a day). With ``W(x)`` the hours of window in ``[0, x)`` on the solar-time
    axis (24 h periodic), the share is ``(W(b) - W(a)) / hours`` for the interval ``[a, b)``.
    """
    hours = np.asarray(hours, dtype=np.float64)
    mid = solar_hour(times, longitude)
    a, b = mid - hours / 2, mid + hours / 2
    length = end_h - start_h

    def covered(x: np.ndarray) -> np.ndarray:  # W(x), any real x
        days = np.floor(x / 24.0)
        rest = x - 24.0 * days
        return days * length + np.clip(rest - start_h, 0.0, length)

    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(hours > 0, (covered(b) - covered(a)) / np.where(hours > 0, hours, 1.0), 0.0)
    return np.clip(share, 0.0, 1.0)


def solar_path(start, end, step, site: SiteInfo) -> SunPath:
    """pvlib sun positions and Ineichen clear-sky irradiance at the midpoints of the steps of
    [start, end) (:func:`interval_midpoints`; ``step`` a Timedelta or str)."""
    times = interval_midpoints(start, end, step)
    if len(times) == 0:
        raise ConfigError("period: no time step fits between start and end")
    loc = pvlib.location.Location(site.latitude, site.longitude, altitude=site.altitude, tz="UTC")
    pos = loc.get_solarposition(times)
    cs = loc.get_clearsky(times, model="ineichen", solar_position=pos)
    el = pos["apparent_elevation"].to_numpy(np.float64)
    az = pos["azimuth"].to_numpy(np.float64)
    up = el > 0
    dni = np.where(up, cs["dni"].to_numpy(np.float64), 0.0)
    dhi = np.where(up, cs["dhi"].to_numpy(np.float64), 0.0)
    hours = np.full(len(times), pd.Timedelta(step) / pd.Timedelta(hours=1))
    return SunPath(times, az, el, np.nan_to_num(dni), np.nan_to_num(dhi), hours, up)


def design_path(azimuth, elevation, dni, dhi, hours) -> SunPath:
    """Explicit design-sun positions: (n,) azimuth [deg], elevation [deg], DNI and DHI [W m-2], and
    the hours each stands for [h]."""
    el = np.asarray(elevation, dtype=np.float64)
    return SunPath(None, np.asarray(azimuth, dtype=np.float64), el, np.asarray(dni, dtype=np.float64),
                   np.asarray(dhi, dtype=np.float64), np.asarray(hours, dtype=np.float64), el > 0)


def with_weather(path: SunPath, weather: WeatherFile, step) -> SunPath:
    """``path`` (from :func:`solar_path`, every step ``step`` long) with DNI and DHI from a weather
    file, time-weighted onto each step: DNI only while the sun is up at the step's midpoint, DHI at
    every step."""
    step = pd.Timedelta(step)
    dni, dhi = step_means(weather, path.times - step / 2, step)
    return dataclasses.replace(path, dni=np.where(path.up, dni, 0.0), dhi=dhi)


def with_met(path: SunPath, records: MetRecords, step, decomposition: str = "reindl") -> SunPath:
    """``path`` (from :func:`solar_path`, every step ``step`` long) with DNI and DHI from a UMEP/SUEWS
    met file (a real period), time-weighted onto each step.

    Where the file gives only global shortwave (``Kdn`` with ``Kdir``/``Kdiff`` missing) the named
    ``decomposition`` model splits it (:func:`uhi_sim.decomposition.decompose`, with the file's air
    temperature, humidity and pressure). DNI only while the sun is up at the step's midpoint.

    Raises
    ------
    InputFileError
        A step of the period the file has no shortwave for (outside its records, or missing).
    """
    step = pd.Timedelta(step)
    m = met_step_means(records, path.times - step / 2, step, ("ghi", "dni", "dhi", "ta", "rh", "pressure"))
    dni, dhi = m["dni"].copy(), m["dhi"].copy()
    split = ~(np.isfinite(dni) & np.isfinite(dhi)) & np.isfinite(m["ghi"])
    if split.any():
        d_dni, d_dhi = decompose(m["ghi"][split], 90.0 - path.elevation[split], path.times[split], decomposition,
                                 ta=m["ta"][split], rh=m["rh"][split], pressure=m["pressure"][split])
        dni[split], dhi[split] = d_dni, d_dhi
    bad = ~(np.isfinite(dni) & np.isfinite(dhi))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFileError(f"{records.path}: no shortwave (Kdn, or Kdir and Kdiff) for the step starting "
                             f"{(path.times[i] - step / 2).isoformat()} ({int(bad.sum())} of {len(bad)} steps of the "
                             "period); the met file must cover the whole period")
    return dataclasses.replace(path, dni=np.where(path.up, np.maximum(dni, 0.0), 0.0), dhi=np.maximum(dhi, 0.0))


def clear_sky_ghi(site: SiteInfo, times: pd.DatetimeIndex) -> np.ndarray:
    """(n,) float64 [W m-2]: pvlib's Ineichen clear-sky global horizontal irradiance at ``times`` (UTC)."""
    loc = pvlib.location.Location(site.latitude, site.longitude, altitude=site.altitude, tz="UTC")
    return loc.get_clearsky(pd.DatetimeIndex(times), model="ineichen")["ghi"].to_numpy(np.float64)


# ----------------------------------------------------------------------------------------------
# sun-direction bins (config key ``render.sun_bin``)


@dataclass(frozen=True)
class SunBins:
    """Sun steps grouped into sky bins; each bin is rendered once, at its representative direction.

    Attributes
    ----------
    size : float
        [deg] the bin size asked for (``render.sun_bin``); 0: one bin per step.
    index : (n,) int64
        The bin of each step. Bins are numbered in the order of their first step, so rendering them
        in order stays chronological.
    directions : (n_bins, 3) float64
        Representative unit vector of each bin (grid frame: x east, y north, z up): the normalised
        weighted mean of its steps' vectors. A bin of one step keeps that step's vector, bit for bit.
    order : (n,) int64
        The steps grouped by bin, each bin's steps in time order: bin ``b`` holds
        ``order[starts[b]:starts[b + 1]]``.
    starts : (n_bins + 1,) int64
        Offsets into ``order``.
    deviation : (n,) float64
        [deg] angle between each step's own direction and its bin's representative.
    """

    size: float
    index: np.ndarray
    directions: np.ndarray
    order: np.ndarray
    starts: np.ndarray
    deviation: np.ndarray

    def __len__(self) -> int:
        return len(self.directions)

    def members(self, b: int) -> np.ndarray:
        """(m,) int64: the steps of bin ``b`` in time order (a view, nothing allocated)."""
        return self.order[self.starts[b]:self.starts[b + 1]]

    @property
    def max_deviation(self) -> float:
        """[deg] the largest angle between a step and the direction it is rendered at (0 without steps)."""
        return float(self.deviation.max()) if len(self.deviation) else 0.0

    @property
    def exact(self) -> np.ndarray:
        """(n_bins,) bool: bins rendered at exactly their only step's own direction."""
        return np.diff(self.starts) == 1


def _arc_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[deg] angle between unit vectors (rows of ``a`` and ``b``), accurate at small angles."""
    return np.degrees(2.0 * np.arcsin(np.minimum(np.linalg.norm(a - b, axis=-1) / 2.0, 1.0)))


def _edge_distance(e1, e2, dphi):
    """[deg] angle between the directions (elevation e1, azimuth 0) and (e2, dphi), all in degrees
    (the haversine formula: accurate at small angles)."""
    e1, e2, dphi = np.radians(e1), np.radians(e2), np.radians(dphi)
    hav = np.sin((e2 - e1) / 2) ** 2 + np.cos(e1) * np.cos(e2) * np.sin(dphi / 2) ** 2
    return np.degrees(2.0 * np.arcsin(np.sqrt(np.clip(hav, 0.0, 1.0))))


def _horizon_side(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[deg] a band's edge nearer the horizon and its other edge, mirrored into the upper hemisphere."""
    return np.where(low >= 0, low, -high), np.where(low >= 0, high, -low)


def sky_cell_diameter(low, high, sectors) -> np.ndarray:
    """[deg] angular diameter of a cell of the sky grid (its two farthest points).

    Parameters
    ----------
    low, high : array_like, float
        [deg] the elevation band (in one hemisphere: ``low >= 0`` or ``high <= 0``).
    sectors : array_like, int
        Equal azimuth sectors of the band.

    Returns
    -------
    (...) float64
        [deg]

    Notes
    -----
    Two points of the cell are farthest apart at the largest azimuth difference, ``min(w, 180)`` for
    sectors ``w`` wide (the angle grows with the azimuth difference), and then at band edges: for a
    fixed azimuth difference, ``cos(angle) = sin e1 sin e2 + cos e1 cos e2 cos(dphi)`` is concave
    (``dphi <= 90``) or increasing (``dphi > 90``) in each elevation over a band inside one
    hemisphere, so its minimum lies at an edge. With ``a`` the edge nearer the horizon (the widest)
    and ``b`` the other, the diameter is the larger of the angles (a, a) and (a, b) at that difference.
    """
    a, b = _horizon_side(np.asarray(low, np.float64), np.asarray(high, np.float64))
    dphi = np.minimum(360.0 / np.asarray(sectors, np.float64), 180.0)
    return np.maximum(_edge_distance(a, a, dphi), _edge_distance(a, b, dphi))


def sky_grid(size: float) -> tuple[np.ndarray, np.ndarray]:
    """The sky grid of :func:`bin_sun_directions`: bands and their sectors.

    A Reinhart/Tregenza-like subdivision of the sphere sized so that no cell is wider than ``size``
    across: elevation bands of equal height ``90 / ceil(90 sqrt(2) / size)`` (at most ``size / sqrt(2)``)
    from the horizon up (and down), each split into the fewest equal azimuth sectors that keep its
    cells' angular diameter (:func:`sky_cell_diameter`) within ``size``: about
    ``360 cos(elevation) / (size / sqrt(2))`` sectors, so cells have about equal area.

    Parameters
    ----------
    size : float
        [deg] > 0.

    Returns
    -------
    edges : (2 m + 1,) float64
        [deg] band edges from -90 to 90.
    sectors : (2 m,) int64
        Azimuth sectors per band.
    """
    m = int(math.ceil(90.0 * math.sqrt(2.0) / size - 1e-9))
    edges = np.linspace(-90.0, 90.0, 2 * m + 1)
    low, high = edges[:-1], edges[1:]
    a, b = _horizon_side(low, high)
    ra, rb, cs = np.radians(a), np.radians(b), math.cos(math.radians(size))
    with np.errstate(divide="ignore", invalid="ignore"):  # the polar bands: cos(b) = 0
        c_ab = (cs - np.sin(ra) * np.sin(rb)) / (np.cos(ra) * np.cos(rb))
        c_aa = (cs - np.sin(ra) ** 2) / np.cos(ra) ** 2
    c_ab = np.where(np.isfinite(c_ab), c_ab, -1.0)
    width = np.degrees(np.arccos(np.clip(np.maximum(c_ab, c_aa), -1.0, 1.0)))  # widest sector that fits
    sectors = np.where(width >= 180.0, 1, np.ceil(360.0 / np.maximum(width, 1e-12))).astype(np.int64)
    while (over := sky_cell_diameter(low, high, sectors) > size).any():  # rounding: narrow until it fits
        sectors[over] += 1
    return edges, sectors


def bin_sun_directions(directions: np.ndarray, size: float, weights: np.ndarray | None = None) -> SunBins:
    """Group sun steps into sky bins of at most ``size`` degrees (config key ``render.sun_bin``).

    The sun at one hour on consecutive days moves less than 0.4 deg; rendering one sun view per bin
    instead of one per step cuts the renders of a season several times. Each bin is rendered once,
    at its representative direction; every step keeps its own incidence cosine and weights.

    Parameters
    ----------
    directions : (n, 3) float64
        Unit vectors toward the sun of the steps to render, in time order (grid frame: x east,
        y north, z up).
    size : float
        [deg] bin size, >= 0. Cells of the sky grid (:func:`sky_grid`) are at most ``size`` across,
        so every step is within ``size`` of its bin's representative. 0: one bin per step, each at
        its step's own direction (bit for bit the unbinned renders).
    weights : (n,) float64, optional
        >= 0, weights of the representative mean (e.g. the step durations [h]); default 1. A bin
        whose weights are all 0 takes the plain mean.

    Returns
    -------
    SunBins
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    n = len(d)
    if not (math.isfinite(size) and size >= 0):
        raise ValueError(f"sun bin size must be a finite angle >= 0 [deg], got {size!r}")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (n,) or not np.all(np.isfinite(w) & (w >= 0)):
        raise ValueError(f"weights must be ({n},) finite values >= 0")
    if size == 0 or n == 0:
        steps = np.arange(n, dtype=np.int64)
        return SunBins(float(size), steps, d.copy(), steps.copy(), np.arange(n + 1, dtype=np.int64), np.zeros(n))
    edges, sectors = sky_grid(size)
    el = np.degrees(np.arcsin(np.clip(d[:, 2], -1.0, 1.0)))
    az = np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360.0
    band = np.clip(np.searchsorted(edges, el, side="right") - 1, 0, len(sectors) - 1)
    k = sectors[band]
    sector = np.minimum((az * k / 360.0).astype(np.int64), k - 1)
    cell = np.concatenate([[0], np.cumsum(sectors)])[band] + sector
    _, first, inverse = np.unique(cell, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    index = rank[inverse.reshape(-1)]
    n_bins = len(first)
    order = np.argsort(index, kind="stable")
    starts = np.concatenate([[0], np.cumsum(np.bincount(index, minlength=n_bins))]).astype(np.int64)
    wsum = np.bincount(index, weights=w, minlength=n_bins)
    use = np.where((wsum > 0)[index], w, 1.0)
    mean = np.stack([np.bincount(index, weights=use * d[:, j], minlength=n_bins) for j in range(3)], axis=1)
    reps = mean / np.linalg.norm(mean, axis=1, keepdims=True)
    single = np.diff(starts) == 1
    reps[single] = d[order[starts[:-1][single]]]  # a bin of one step: exactly its own direction
    return SunBins(float(size), index, reps, order, starts, _arc_deg(d, reps[index]))
