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

from uhi_sim.config import DesignSun, Period, RunConfig
from uhi_sim.errors import ConfigError
from uhi_sim.scene.dsm import Dsm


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


def resolve_site(config: RunConfig, dsm: Dsm) -> SiteInfo:
    """The site from the config, or else from the DSM's centre (needs a CRS)."""
    site = config.site
    if dsm.crs_is_geographic:
        raise ConfigError(
            f"{dsm.path}: the DSM's CRS is geographic (degrees); uhi-sim needs a projected CRS in metres "
            "(reproject with gdalwarp -t_srs EPSG:<UTM zone>)"
        )
    offset = 0.0
    if site is None:
        if dsm.crs_wkt is None:
            raise ConfigError(f"{dsm.path}: the DSM has no CRS; give 'site: {{latitude: ..., longitude: ...}}'")
        cx, cy = dsm.centre
        lon, lat = _to_lonlat(dsm.crs_wkt, [cx], [cy])
        lat_, lon_ = float(lat[0]), float(lon[0])
    else:
        lat_, lon_ = site.latitude, site.longitude
    if dsm.crs_wkt is not None:
        offset = grid_north_offset(dsm.crs_wkt, lat_, lon_)
    alt = site.altitude if site is not None and site.altitude is not None else float(np.nanmean(dsm.heights))
    return SiteInfo(lat_, lon_, alt, offset)


def _to_lonlat(crs_wkt: str, xs, ys):
    from rasterio.crs import CRS
    from rasterio.warp import transform

    return transform(CRS.from_wkt(crs_wkt), CRS.from_epsg(4326), list(xs), list(ys))


def grid_north_offset(crs_wkt: str, latitude: float, longitude: float) -> float:
    """[deg] bearing of true north clockwise from grid north at a point (meridian convergence)."""
    from rasterio.crs import CRS
    from rasterio.warp import transform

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


def interval_midpoints(period: Period) -> pd.DatetimeIndex:
    """(n,) UTC midpoints of the intervals [t, t+step) covering [start, end)."""
    starts = pd.date_range(period.start, period.end, freq=period.step, inclusive="left")
    return starts + period.step / 2


def solar_path(period: Period, site: SiteInfo) -> SunPath:
    """pvlib sun positions and Ineichen clear-sky irradiance at interval midpoints."""
    import pvlib

    times = interval_midpoints(period)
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
    hours = np.full(len(times), period.step / pd.Timedelta(hours=1))
    return SunPath(times, az, el, np.nan_to_num(dni), np.nan_to_num(dhi), hours, up)


def design_path(sun: DesignSun) -> SunPath:
    """Explicit design-sun positions (each weighted by its ``hours``)."""
    p = sun.positions
    el = np.array([s.elevation for s in p], dtype=np.float64)
    return SunPath(None, np.array([s.azimuth for s in p], dtype=np.float64), el,
                   np.array([s.dni for s in p], dtype=np.float64), np.array([s.dhi for s in p], dtype=np.float64),
                   np.array([s.hours for s in p], dtype=np.float64), el > 0)


def sun_path(config: RunConfig, site: SiteInfo, weather=None) -> SunPath:
    """The sun path a configuration asks for.

    With ``irradiance.model: weather`` DNI and DHI come from the weather file (``weather``: an already
    read :class:`uhi_sim.weather.WeatherFile`, else the file is read here): DNI only while the sun is
    up at the step's midpoint, DHI at every step.
    """
    if config.period is not None:
        path = solar_path(config.period, site)
        if config.irradiance.model == "weather":
            from uhi_sim.weather import read_weather, step_means

            weather = weather or read_weather(config.irradiance.file)
            assert path.times is not None
            dni, dhi = step_means(weather, path.times - config.period.step / 2, config.period.step)
            path = dataclasses.replace(path, dni=np.where(path.up, dni, 0.0), dhi=dhi)
        return path
    assert config.sun is not None
    return design_path(config.sun)
