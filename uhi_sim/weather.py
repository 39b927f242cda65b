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
    data, meta, pos, keep = read_epw_records(path)
    dni, dhi = (year_slots(epw_field(data, key, 9999.0), pos, keep) for key in ("dni", "dhi"))
    return WeatherFile(path, float(meta["latitude"]), float(meta["longitude"]), float(meta["TZ"]), dni, dhi)


def read_epw_records(path: Path) -> tuple[pd.DataFrame, dict, np.ndarray, np.ndarray]:
    """An EPW file's records as pvlib reads them, and where each goes in a non-leap year.

    Returns
    -------
    data : pandas.DataFrame
        pvlib's fields, one row per record, in file order.
    meta : dict
        pvlib's header fields (``latitude``, ``longitude``, ``TZ`` [h], ...).
    pos : (n,) int64
        Hour of the year ``[0, 8760)`` of each record's interval start, local standard time.
    keep : (n,) bool
        False for Feb 29 records (a non-leap typical year has none).

    Raises
    ------
    InputFileError
        Missing or unparsable file, no records, or a record with an impossible month/day/hour.
    """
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
    return data, meta, pos, keep


def epw_field(data: pd.DataFrame, key: str, missing: float, low: float = 0.0) -> np.ndarray:
    """(n,) float64: field ``key`` of every record, NaN where it is ``>= missing`` (the EPW missing
    code of that field), below ``low`` or not a number."""
    v = pd.to_numeric(data[key], errors="coerce").to_numpy(np.float64, copy=True)
    v[(v >= missing) | (v < low)] = np.nan
    return v


def year_slots(values: np.ndarray, pos: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """(8760,) float64: ``values`` by hour of a non-leap year; NaN where no record; the first record
    wins for a repeated hour."""
    arr = np.full(HOURS_PER_YEAR, np.nan)
    arr[pos[keep][::-1]] = values[keep][::-1]
    return arr


def hour_of_year(times: pd.DatetimeIndex, tz_hours: float) -> np.ndarray:
    """(n,) float64 [h]: position of UTC instants in a non-leap year, local standard time."""
    local = times.tz_convert("UTC").tz_localize(None) + pd.Timedelta(hours=tz_hours)
    month = local.month.to_numpy()
    day = np.where((month == 2) & (local.day.to_numpy() == 29), 28, local.day.to_numpy())
    frac = (local - local.normalize()) / pd.Timedelta(hours=1)
    return (_MONTH_START[month - 1] + day - 1) * 24.0 + np.asarray(frac, dtype=np.float64)


def year_integral(values: np.ndarray, p: np.ndarray) -> np.ndarray:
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
    gap = year_integral(missing.astype(np.float64), b) - year_integral(missing.astype(np.float64), a)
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
        out.append((year_integral(filled, b) - year_integral(filled, a)) / hours)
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
    "COMMENTS 1,written by uhi-sim: synthetic records, not a measurement",
    "COMMENTS 2,",
    "DATA PERIODS,1,1,Data,Sunday, 1/ 1,12/31",
)


def write_epw(path: str | Path, records, latitude: float, longitude: float, tz_hours: float,
              altitude: float = 0.0, name: str = "uhi-sim") -> Path:
    """Write a (partial) EPW file that :func:`read_weather` and pvlib read.

    Parameters
    ----------
    records : iterable of (year, month, day, hour, dni, dhi) or (..., dni, dhi, ghi, ta, rh, wind)
        ``hour`` 1..24 ends the record's hour, local standard time; dni, dhi, ghi [W m-2] hourly means;
        ta [degC] dry bulb, rh [%], wind [m s-1]. Without them: 20 degC, 50 %, 2 m s-1, ghi = dhi and a
        horizontal infrared of 350 W m-2; with them the infrared field is missing (9999).
    latitude, longitude : float
        [deg] of the station.
    tz_hours : float
        [h] local standard time minus UTC.
    """
    lines = [h.format(name=name, lat=latitude, lon=longitude, tz=tz_hours, alt=altitude) for h in _EPW_HEADER]
    for rec in records:
        y, m, d, h, dni, dhi = rec[:6]
        ghi, ta, rh, wind = rec[6:] if len(rec) > 6 else (dhi, 20.0, 50.0, 2.0)
        # dew point from ta and rh (Magnus, Alduchov & Eskridge 1996 coefficients)
        g = math.log(max(rh, 1e-3) / 100.0) + 17.625 * ta / (243.04 + ta)
        dew = 243.04 * g / (17.625 - g) if len(rec) > 6 else 10.0
        fields = [y, m, d, h, 60, "?9?9?9?9E0?9?9?9?9?9?9?9?9?9?9?9?9?9?9?9*9*9?9?9?9", f"{ta:.1f}", f"{dew:.1f}",
                  f"{rh:.0f}", 101325, 0, 0, 9999 if len(rec) > 6 else 350, f"{ghi:.1f}", f"{dni:.1f}", f"{dhi:.1f}", 0, 0, 0, 0, 180,
                  f"{wind:.1f}", 5, 5, 20.0, 77777, 9, 999999999, 10, 0.1, 0, 88, 0.2, 0, 0]
        lines.append(",".join(str(f) for f in fields))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
