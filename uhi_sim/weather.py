"""Measured or typical weather: DNI and DHI per sun step from an EPW (EnergyPlus/TMY) file.

File reading goes through :func:`pvlib.iotools.read_epw`. EPW conventions handled here:

* each record is the mean over the hour *ending* at its ``hour`` field (1..24), in the file's local
  standard time (header field ``TZ`` [h from UTC], no daylight saving time): record ``hour = h`` of
  a day covers ``[h - 1, h)`` local standard time (pvlib labels it with the interval start);
* the file's years do not matter (a TMY mixes years): an instant takes the record for the same
  month, day and hour, whatever the year of the period; leap days (Feb 29) reuse Feb 28;
* 9999 marks a missing value.

Each sun step ``[t, t + step)`` (UTC) gets the time-weighted mean of the records it overlaps: a
15-min step inside an hour takes that hour's value, a 3-hour step the mean of three records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from pvlib.iotools import read_epw

from uhi_sim.errors import InputFileError

HOURS_PER_YEAR = 8760
_MONTH_START = np.cumsum([0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30])  # day of a non-leap year


@dataclass(frozen=True)
class WeatherFile:
    """Hourly irradiance of a typical (non-leap) year, local standard time.

    Attributes
    ----------
    path : Path
    latitude, longitude : float
        [deg] of the station (file header).
    tz_hours : float
        [h] local standard time minus UTC.
    dni, dhi : (8760,) float64
        [W m-2] mean over hour ``k`` of the year (``[k, k+1)`` h after Jan 1 00:00 LST); NaN = missing.
    """

    path: Path
    latitude: float
    longitude: float
    tz_hours: float
    dni: np.ndarray
    dhi: np.ndarray

    @property
    def covered(self) -> int:
        """Hours of the year with both DNI and DHI."""
        return int((np.isfinite(self.dni) & np.isfinite(self.dhi)).sum())


def read_weather(path: str | Path) -> WeatherFile:
    """Read an EPW file (key ``irradiance.file``).

    Raises
    ------
    InputFileError
        Missing or unparsable file, or a file without DNI/DHI.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: weather file not found (key 'irradiance.file')")
    try:
        with open(path, "rb") as fh:
            first = fh.readline()
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the weather file ({exc.strerror or exc})") from None
    if not first.strip():
        raise InputFileError(f"{path}: the weather file is empty (key 'irradiance.file'); an EPW file starts with "
                             "a LOCATION line, then 7 more header lines and 8760 hourly records")
    first = first.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte order mark
    if not first.upper().startswith(b"LOCATION,") or first.count(b",") < 9:
        raise InputFileError(f"{path}: not an EPW weather file: its first line is not 'LOCATION,city,state,country,"
                             "source,WMO,latitude,longitude,time zone,elevation' (key 'irradiance.file')")
    try:
        data, meta = read_epw(str(path))
    except Exception as exc:  # pandas / pvlib raise many types for a malformed file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputFileError(f"{path}: cannot read as an EPW weather file ({first})") from None
    if data.empty:
        raise InputFileError(f"{path}: the EPW file has no data records")
    month = data["month"].to_numpy(int)
    day = data["day"].to_numpy(int)
    hour = data["hour"].to_numpy(int)
    bad = (month < 1) | (month > 12) | (day < 1) | (day > 31) | (hour < 1) | (hour > 24)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFileError(f"{path}: data record {i + 1} has month/day/hour {month[i]}/{day[i]}/{hour[i]} "
                             "(EPW: month 1-12, day 1-31, hour 1-24 ending the interval)")
    keep = ~((month == 2) & (day == 29))
    pos = (_MONTH_START[month - 1] + day - 1) * 24 + (hour - 1)
    out = {}
    for key in ("dni", "dhi"):
        v = pd.to_numeric(data[key], errors="coerce").to_numpy(np.float64, copy=True)
        v[(v >= 9999) | (v < 0)] = np.nan
        arr = np.full(HOURS_PER_YEAR, np.nan)
        arr[pos[keep][::-1]] = v[keep][::-1]  # the first record wins for repeated hours
        out[key] = arr
    return WeatherFile(path, float(meta["latitude"]), float(meta["longitude"]), float(meta["TZ"]),
                       out["dni"], out["dhi"])


def hour_of_year(times: pd.DatetimeIndex, tz_hours: float) -> np.ndarray:
    """(n,) float64 [h]: position of UTC instants in a non-leap year, local standard time."""
    local = times.tz_convert("UTC").tz_localize(None) + pd.Timedelta(hours=tz_hours)
    month = local.month.to_numpy()
    day = np.where((month == 2) & (local.day.to_numpy() == 29), 28, local.day.to_numpy())
    frac = (local - local.normalize()) / pd.Timedelta(hours=1)
    return (_MONTH_START[month - 1] + day - 1) * 24.0 + np.asarray(frac, dtype=np.float64)


def _integral(values: np.ndarray, p: np.ndarray) -> np.ndarray:
    """integral from 0 to p [h] of the periodic (8760 h) piecewise-constant ``values``."""
    c = np.concatenate([[0.0], np.cumsum(values)])
    k = np.floor(p / HOURS_PER_YEAR)
    q = p - k * HOURS_PER_YEAR
    i = np.minimum(np.floor(q).astype(np.int64), HOURS_PER_YEAR - 1)
    return k * c[-1] + c[i] + (q - i) * values[i]


def step_means(weather: WeatherFile, starts: pd.DatetimeIndex, step: pd.Timedelta) -> tuple[np.ndarray, np.ndarray]:
    """(dni, dhi), each (n,) float64 [W m-2]: the mean over each step ``[start, start + step)``.

    Raises
    ------
    InputFileError
        A step overlaps an hour the file has no value for.
    """
    hours = step / pd.Timedelta(hours=1)
    a = hour_of_year(starts, weather.tz_hours)
    b = a + hours
    missing = ~(np.isfinite(weather.dni) & np.isfinite(weather.dhi))
    gap = _integral(missing.astype(np.float64), b) - _integral(missing.astype(np.float64), a)
    if (gap > 1e-9).any():
        i = int(np.flatnonzero(gap > 1e-9)[0])
        t = starts[i] + pd.Timedelta(hours=weather.tz_hours)
        raise InputFileError(
            f"{weather.path}: no DNI/DHI for the step starting {starts[i].isoformat()} "
            f"({t.tz_localize(None):%m-%d %H:%M} local standard time, UTC{weather.tz_hours:+g}); the file covers "
            f"{weather.covered} of {HOURS_PER_YEAR} hours (key 'irradiance.file')")
    out = []
    for v in (weather.dni, weather.dhi):
        filled = np.where(missing, 0.0, v)
        out.append((_integral(filled, b) - _integral(filled, a)) / hours)
    return out[0], out[1]


def distance_km(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Great-circle distance [km] (spherical Earth, R = 6371 km)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6371.0 * math.asin(min(1.0, math.sqrt(h)))


_EPW_HEADER = (
    "LOCATION,{name},-,-,uhi-sim,000000,{lat:.4f},{lon:.4f},{tz:g},{alt:.1f}",
    "DESIGN CONDITIONS,0",
    "TYPICAL/EXTREME PERIODS,0",
    "GROUND TEMPERATURES,0",
    "HOLIDAYS/DAYLIGHT SAVINGS,No,0,0,0",
    "COMMENTS 1,written by uhi-sim: only DNI, DHI and GHI are meaningful",
    "COMMENTS 2,",
    "DATA PERIODS,1,1,Data,Sunday, 1/ 1,12/31",
)


def write_epw(path: str | Path, records, latitude: float, longitude: float, tz_hours: float,
              altitude: float = 0.0, name: str = "uhi-sim") -> Path:
    """Write a (partial) EPW file that :func:`read_weather` and pvlib read.

    Parameters
    ----------
    records : iterable of (year, month, day, hour, dni, dhi)
        ``hour`` 1..24 ends the record's hour, local standard time; dni, dhi [W m-2] hourly means.
    latitude, longitude : float
        [deg] of the station.
    tz_hours : float
        [h] local standard time minus UTC.
    """
    lines = [h.format(name=name, lat=latitude, lon=longitude, tz=tz_hours, alt=altitude) for h in _EPW_HEADER]
    for y, m, d, h, dni, dhi in records:
        ghi = dhi  # not used by uhi-sim; a plausible value for other readers
        fields = [y, m, d, h, 60, "?9?9?9?9E0?9?9?9?9?9?9?9?9?9?9?9?9?9?9?9*9*9?9?9?9", 20.0, 10.0, 50, 101325,
                  0, 0, 350, f"{ghi:.1f}", f"{dni:.1f}", f"{dhi:.1f}", 0, 0, 0, 0, 180, 2.0, 5, 5, 20.0, 77777,
                  9, 999999999, 10, 0.1, 0, 88, 0.2, 0, 0]
        lines.append(",".join(str(f) for f in fields))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
