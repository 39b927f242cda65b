"""Meteorological records of a weather file (EPW or UMEP/SUEWS met file) and their means over steps.

Both formats give one :class:`MetRecords`: intervals ``[start, end)`` in UTC and, per interval, the
mean irradiance (global, direct normal, diffuse, sky longwave), air temperature, relative humidity,
wind speed and pressure; NaN where the file has no value.

**EPW** (read by :func:`pvlib.iotools.read_epw`, see :mod:`uhi_sim.weather`): a typical year. Record
``hour = h`` covers ``[h - 1, h)`` local standard time (header ``TZ``); the file's years do not count,
an instant takes the record of the same month, day and hour (Feb 29 reuses Feb 28). Fields used:
``ghi``, ``dni``, ``dhi``, ``ghi_infrared`` (field 12, horizontal infrared radiation from the sky),
``temp_air``, ``relative_humidity``, ``wind_speed``, ``atmospheric_pressure``; missing codes 9999
(radiation), 99.9 (temperature), 999 (RH, wind), 999999 (pressure) (EnergyPlus Auxiliary Programs,
"Weather Converter Program", data field descriptions).

**UMEP/SUEWS met file** (SUEWS manual, "Meteorological input file"; the file SOLWEIG reads):
whitespace-separated, a header line ``%iy id it imin ...`` naming the columns, -999 missing. Columns
read by name: ``Kdn`` (global) ``Kdiff`` (diffuse) ``Kdir`` (direct beam, normal to the beam)
``ldown`` [W m-2], ``Td`` (air temperature) [degC], ``RH`` [%], ``Wind`` [m s-1], ``press`` [kPa].
A row stamped year ``iy``, day of year ``id``, hour ``it``, minute ``imin`` covers the time step
*before* its stamp, ``[stamp - step, stamp)``, as SOLWEIG reads it: SOLWEIG computes the sun of a row
at ``stamp - step / 2`` (UMEP ``Solweig_2015a_metdata_noload``: ``YMDHM = YMD + H + M - half``;
umep-rust ``Weather.compute_derived``: ``sun_time = datetime - timestep/2``, "timestamps represent
the end of an interval"), with ``step`` the difference of the first two stamps (a one-row file: 1 h,
SOLWEIG's default ``timestep_minutes``). The minute counts: a row stamped 12:07 covers 11:07-12:07.
The stamps are in the file's time zone, which the file does not hold: the caller gives it (key
``irradiance.timezone``: hours from UTC, or an IANA name whose clock, daylight saving included, the
stamps follow). A met file is a real period: its years count, and a step it does not cover is NaN.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np
import pandas as pd

from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.weather import epw_field, hour_of_year, read_epw_records, year_integral, year_slots

#: the quantities of a :class:`MetRecords`, in this order, with their units
QUANTITIES = {"ghi": "W m-2", "dni": "W m-2", "dhi": "W m-2", "ldown": "W m-2", "ta": "degC", "rh": "%",
              "wind": "m s-1", "pressure": "hPa"}

#: UMEP column -> (quantity, factor to QUANTITIES' unit); press is kPa in UMEP files (SUEWS manual)
UMEP_COLUMNS = {"Kdn": ("ghi", 1.0), "Kdir": ("dni", 1.0), "Kdiff": ("dhi", 1.0), "ldown": ("ldown", 1.0),
                "Td": ("ta", 1.0), "RH": ("rh", 1.0), "Wind": ("wind", 1.0), "press": ("pressure", 10.0)}
UMEP_TIME = ("iy", "id", "it", "imin")
#: columns a UMEP file must have (the others are NaN when absent)
UMEP_REQUIRED = (*UMEP_TIME, "Kdn")
UMEP_MISSING = -999.0

#: EPW field (pvlib name) -> (quantity, missing code, lowest valid value, factor to QUANTITIES' unit)
EPW_FIELDS = {"ghi": ("ghi", 9999.0, 0.0, 1.0), "dni": ("dni", 9999.0, 0.0, 1.0), "dhi": ("dhi", 9999.0, 0.0, 1.0),
              "ghi_infrared": ("ldown", 9999.0, 0.0, 1.0), "temp_air": ("ta", 99.9, -math.inf, 1.0),
              "relative_humidity": ("rh", 999.0, 0.0, 1.0), "wind_speed": ("wind", 999.0, 0.0, 1.0),
              "atmospheric_pressure": ("pressure", 999999.0, 0.0, 0.01)}


@dataclass(frozen=True)
class MetRecords:
    """The records of one weather file.

    Attributes
    ----------
    path : Path
    kind : str
        ``"epw"`` or ``"umep"``.
    typical_year : bool
        True for EPW: an instant of any year takes the record of its month, day and hour.
    starts, ends : (n,) pandas.DatetimeIndex, UTC
        Interval ``[start, end)`` of each record, in file order (EPW: labelled with the file's years).
    ghi, dni, dhi, ldown : (n,) float64
        [W m-2] interval means of global horizontal, direct normal, diffuse horizontal and sky
        longwave (downward, on a horizontal plane) irradiance; NaN = missing.
    ta : (n,) float64
        [degC] air temperature.
    rh : (n,) float64
        [%] relative humidity.
    wind : (n,) float64
        [m s-1] wind speed.
    pressure : (n,) float64
        [hPa] air pressure.
    latitude, longitude : float
        [deg] of the station (EPW header); NaN for a UMEP file.
    hour_of_year : (n,) int64 or None
        EPW: hour of the non-leap year ``[0, 8760)`` of each record (local standard time), -1 for
        Feb 29; None for a UMEP file.
    tz_hours : float
        [h] EPW: local standard time minus UTC (header). UMEP: NaN (see the time zone given to the reader).
    """

    path: Path
    kind: str
    typical_year: bool
    starts: pd.DatetimeIndex
    ends: pd.DatetimeIndex
    ghi: np.ndarray
    dni: np.ndarray
    dhi: np.ndarray
    ldown: np.ndarray
    ta: np.ndarray
    rh: np.ndarray
    wind: np.ndarray
    pressure: np.ndarray
    latitude: float = math.nan
    longitude: float = math.nan
    hour_of_year: np.ndarray | None = None
    tz_hours: float = math.nan

    def values(self, quantity: str) -> np.ndarray:
        """(n,) float64: one of :data:`QUANTITIES` by name."""
        if quantity not in QUANTITIES:
            raise ValueError(f"unknown quantity {quantity!r}; choose one of {', '.join(QUANTITIES)}")
        return getattr(self, quantity)


# ----------------------------------------------------------------------------------------------
# reading


def read_met(path: str | Path, timezone: str | float | None = None) -> MetRecords:
    """Read an EPW or UMEP/SUEWS met file (key ``irradiance.file``), told apart by their first line.

    Parameters
    ----------
    path : str or Path
    timezone : str, float or None
        UMEP files: the stamps' time zone (key ``irradiance.timezone``), hours from UTC (``1``,
        ``"+1"``, ``"-3.5"``) or an IANA name (``"Europe/Stockholm"``, daylight saving followed).
        Required for a UMEP file. An EPW file's header holds its time zone (standard time): None, or
        the same hours.

    Raises
    ------
    InputFileError
        Missing file, unknown header, missing columns, a non-numeric field or impossible time (the
        message names the file and line).
    ConfigError
        ``timezone`` missing for a UMEP file, unknown, or for an EPW file other than its header's.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: weather file not found (key 'irradiance.file')")
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        first = fh.readline().strip()
    if first.startswith("%iy"):
        if timezone is None:
            raise ConfigError(f"irradiance.timezone: {path} is a UMEP met file, which holds no time zone; "
                              "give the stamps' zone (hours from UTC, e.g. 1, or an IANA name, e.g. Europe/Stockholm)")
        return read_umep(path, timezone)
    if first.upper().startswith("LOCATION"):
        met = read_epw_met(path)
        if timezone is not None and parse_timezone(timezone) != met.tz_hours:
            raise ConfigError(f"irradiance.timezone: {path} is an EPW file, whose header gives its time zone "
                              f"(UTC{met.tz_hours:+g}, standard time); leave the key out")
        return met
    raise InputFileError(f"{path}:1: unknown weather file header {first[:40]!r} (an EPW file starts with "
                         "'LOCATION', a UMEP met file with '%iy id it imin')")


def read_epw_met(path: str | Path) -> MetRecords:
    """Read every quantity of an EPW file (see the module docstring for fields and missing codes)."""
    path = Path(path)
    data, meta, pos, keep = read_epw_records(path)
    tz = float(meta["TZ"])
    out = {}
    for key, (name, missing, low, factor) in EPW_FIELDS.items():
        out[name] = epw_field(data, key, missing, low) * factor
    # pvlib labels each record with its interval start in local standard time (a fixed offset)
    starts = pd.DatetimeIndex(data.index).tz_convert("UTC")
    return MetRecords(path, "epw", True, starts, starts + pd.Timedelta(hours=1), **out,
                      latitude=float(meta["latitude"]), longitude=float(meta["longitude"]),
                      hour_of_year=np.where(keep, pos, -1).astype(np.int64), tz_hours=tz)


def parse_timezone(timezone: str | float) -> float | ZoneInfo:
    """Hours from UTC [h] or a :class:`zoneinfo.ZoneInfo` (key ``irradiance.timezone``).

    Raises
    ------
    ConfigError
        Neither a number of hours in [-14, 14] nor a known IANA name.
    """
    if isinstance(timezone, (int, float)) and not isinstance(timezone, bool):
        hours = float(timezone)
    elif isinstance(timezone, str) and re.fullmatch(r"\s*[+-]?\d+(\.\d*)?\s*", timezone):
        hours = float(timezone)
    else:
        try:
            return ZoneInfo(str(timezone))
        except (ZoneInfoNotFoundError, ValueError):
            raise ConfigError(f"irradiance.timezone: unknown time zone {timezone!r} (give hours from UTC, "
                              "e.g. 1 or -3.5, or an IANA name, e.g. Europe/Stockholm)") from None
    if not -14.0 <= hours <= 14.0:
        raise ConfigError(f"irradiance.timezone: {hours:g} h from UTC is outside -14..14")
    return hours


def _umep_header(path: Path, line: str) -> dict[str, int]:
    names = line.lstrip("%").split()
    cols: dict[str, int] = {}
    lower = {}
    for i, name in enumerate(names):
        cols.setdefault(name, i)
        lower.setdefault(name.lower(), i)
    wanted = (*UMEP_TIME, *UMEP_COLUMNS)
    found = {w: cols.get(w, lower.get(w.lower())) for w in wanted}
    missing = [w for w in UMEP_REQUIRED if found[w] is None]
    if missing:
        raise InputFileError(f"{path}:1: the UMEP met file header lacks column(s) {', '.join(missing)} "
                             f"(found: {' '.join(names)})")
    return {w: i for w, i in found.items() if i is not None}


def read_umep(path: str | Path, timezone: str | float) -> MetRecords:
    """Read a UMEP/SUEWS met file whose stamps are in ``timezone`` (see :func:`read_met`)."""
    path = Path(path)
    zone = parse_timezone(timezone)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    cols = _umep_header(path, lines[0].strip())
    need = max(cols.values()) + 1
    rows, numbers = [], []
    for lineno, text in enumerate(lines[1:], start=2):
        fields = text.split()
        if not fields:
            continue
        if len(fields) < need:
            raise InputFileError(f"{path}:{lineno}: {len(fields)} fields, the header names at least {need}")
        row = []
        for name, i in cols.items():
            try:
                row.append(float(fields[i]))
            except ValueError:
                raise InputFileError(f"{path}:{lineno}: column {name} is {fields[i]!r}, not a number") from None
        rows.append(row)
        numbers.append(lineno)
    if not rows:
        raise InputFileError(f"{path}: the UMEP met file has no data rows")
    table = np.array(rows, dtype=np.float64)
    col = {name: table[:, k] for k, name in enumerate(cols)}
    ends_local = _umep_stamps(path, col, numbers)
    ends = _to_utc(path, ends_local, zone, numbers)
    step = _umep_step(path, ends, numbers)
    out = {}
    for name, (quantity, factor) in UMEP_COLUMNS.items():
        v = col[name].copy() if name in col else np.full(len(rows), np.nan)
        v[np.isclose(v, UMEP_MISSING)] = np.nan
        out[quantity] = v * factor
    return MetRecords(path, "umep", False, ends - step, ends, **out)


def _umep_stamps(path: Path, col: dict[str, np.ndarray], numbers: list[int]) -> pd.DatetimeIndex:
    """(n,) naive local stamps ``iy``-01-01 + (``id`` - 1) d + ``it`` h + ``imin`` min."""
    iy, doy, hour, minute = (col[k] for k in UMEP_TIME)
    leap = ((iy % 4 == 0) & (iy % 100 != 0)) | (iy % 400 == 0)
    bad = ((iy != np.round(iy)) | (doy != np.round(doy)) | (hour != np.round(hour)) | (minute != np.round(minute))
           | (iy < 1900) | (iy > 2200) | (doy < 1) | (doy > 365 + leap) | (hour < 0) | (hour > 24)
           | (minute < 0) | (minute > 59))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFileError(f"{path}:{numbers[i]}: impossible time iy {iy[i]:g} id {doy[i]:g} it {hour[i]:g} "
                             f"imin {minute[i]:g} (id 1-366, it 0-24, imin 0-59)")
    years = pd.to_datetime(iy.astype(np.int64).astype(str), format="%Y")
    offset = pd.to_timedelta((doy - 1) * 1440 + hour * 60 + minute, unit="min")
    return pd.DatetimeIndex(years + offset)


def _to_utc(path: Path, local: pd.DatetimeIndex, zone: float | ZoneInfo, numbers: list[int]) -> pd.DatetimeIndex:
    if isinstance(zone, float):
        return (local - pd.Timedelta(hours=zone)).tz_localize("UTC")
    try:
        return local.tz_localize(zone, ambiguous="infer", nonexistent="raise").tz_convert("UTC")
    except Exception as exc:  # pytz/pandas raise several types for ambiguous and nonexistent local times
        first = str(exc).splitlines()[0]
        raise InputFileError(f"{path}: the stamps do not follow the clock of {zone.key} ({first}); give "
                             "irradiance.timezone as hours from UTC if the file is in standard time") from None


def _umep_step(path: Path, ends: pd.DatetimeIndex, numbers: list[int]) -> pd.Timedelta:
    if len(ends) == 1:
        return pd.Timedelta(hours=1)
    gaps = ends[1:] - ends[:-1]
    step = gaps[0]
    bad = np.asarray(gaps < step) | (step <= pd.Timedelta(0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFileError(f"{path}:{numbers[i + 1]}: the stamp is not after the previous one by at least the "
                             f"file's time step ({step}, from its first two rows)")
    return step


# ----------------------------------------------------------------------------------------------
# means over steps


def _linear_integral(edges: np.ndarray, values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Integral from ``edges[0]`` to ``x`` of a piecewise-constant function (``values[i]`` on
    ``[edges[i], edges[i+1])``, 0 outside), exact: the cumulative integral is piecewise linear."""
    cum = np.concatenate([[0.0], np.cumsum(values * np.diff(edges))])
    return np.interp(x, edges, cum)


def _segments(met: MetRecords) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints [h from the first start] of the records and, per segment, the record covering it
    (-1 in a gap)."""
    t0 = met.starts[0]
    a = np.asarray((met.starts - t0) / pd.Timedelta(hours=1), dtype=np.float64)
    b = np.asarray((met.ends - t0) / pd.Timedelta(hours=1), dtype=np.float64)
    edges = np.unique(np.concatenate([a, b]))
    mid = 0.5 * (edges[:-1] + edges[1:])
    k = np.searchsorted(a, mid, side="right") - 1
    inside = (k >= 0) & (mid < b[np.maximum(k, 0)])
    return edges, np.where(inside, k, -1)


def _missing_and_sums(met: MetRecords, starts: pd.DatetimeIndex, step: pd.Timedelta,
                      quantities) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """quantity -> (hours of each step without a value [h], integral of the value over the step [unit h])."""
    hours = step / pd.Timedelta(hours=1)
    out = {}
    if met.typical_year:
        a = hour_of_year(starts, met.tz_hours)
        b = a + hours
        keep = met.hour_of_year >= 0
        for q in quantities:
            slots = year_slots(met.values(q), met.hour_of_year, keep)
            missing = (~np.isfinite(slots)).astype(np.float64)
            filled = np.where(np.isfinite(slots), slots, 0.0)
            out[q] = (year_integral(missing, b) - year_integral(missing, a),
                      year_integral(filled, b) - year_integral(filled, a))
        return out
    edges, rec = _segments(met)
    a = np.asarray((starts - met.starts[0]) / pd.Timedelta(hours=1), dtype=np.float64)
    b = a + hours
    outside = np.clip(edges[0] - a, 0.0, hours) + np.clip(b - edges[-1], 0.0, hours)
    for q in quantities:
        v = np.where(rec >= 0, met.values(q)[np.maximum(rec, 0)], np.nan)
        missing = (~np.isfinite(v)).astype(np.float64)
        filled = np.where(np.isfinite(v), v, 0.0)
        gap = _linear_integral(edges, missing, b) - _linear_integral(edges, missing, a) + outside
        out[q] = (gap, _linear_integral(edges, filled, b) - _linear_integral(edges, filled, a))
    return out


#: a step counts as covered when less than this of it [h] lacks a value (rounding of the integrals)
_COVER_TOLERANCE_H = 1e-9


def met_step_means(met: MetRecords, starts: pd.DatetimeIndex, step: pd.Timedelta,
                   quantities=tuple(QUANTITIES)) -> dict[str, np.ndarray]:
    """The time-weighted mean of each quantity over each step ``[start, start + step)``.

    Parameters
    ----------
    met : MetRecords
    starts : (n,) pandas.DatetimeIndex, tz-aware
        Step starts (converted to UTC).
    step : pandas.Timedelta
        Step length (> 0).
    quantities : iterable of str
        Names from :data:`QUANTITIES`.

    Returns
    -------
    dict of str -> (n,) float64
        Quantity -> the mean over each step, in the units of :data:`QUANTITIES`; NaN where any part
        of the step has no value (a gap, a missing value, or outside a UMEP file's period). EPW: by
        hour of the typical year, whatever the year of ``starts``.
    """
    hours = step / pd.Timedelta(hours=1)
    if not hours > 0:
        raise ValueError(f"step must be positive, got {step}")
    starts = pd.DatetimeIndex(starts).tz_convert("UTC")
    out = {}
    for q, (gap, total) in _missing_and_sums(met, starts, step, quantities).items():
        out[q] = np.where(gap > _COVER_TOLERANCE_H, np.nan, total / hours)
    return out


def covers(met: MetRecords, starts: pd.DatetimeIndex, step: pd.Timedelta,
           quantities=("ta", "rh")) -> np.ndarray:
    """(n,) bool: the file has every quantity of ``quantities`` over all of ``[start, start + step)``.

    For spin-up: ``covers(met, pd.date_range(start - k * day, periods=k, freq="1D"), day)`` tells which
    of the ``k`` days before ``start`` the file reaches (a complete typical year reaches every day).
    """
    starts = pd.DatetimeIndex(starts).tz_convert("UTC")
    gaps = _missing_and_sums(met, starts, step, quantities)
    ok = np.ones(len(starts), dtype=bool)
    for gap, _ in gaps.values():
        ok &= gap <= _COVER_TOLERANCE_H
    return ok


def span(met: MetRecords) -> tuple[pd.Timestamp, pd.Timestamp] | None:
    """The UTC interval from a UMEP file's first record start to its last record end; None for a
    typical year (EPW), which repeats every year."""
    if met.typical_year:
        return None
    return met.starts.min(), met.ends.max()



def is_umep(path: str | Path) -> bool:
    """True when ``path`` starts like a UMEP/SUEWS met file (``%iy id it imin ...``); False for anything
    else (EPW, a missing or unreadable file: the EPW reader reports those)."""
    try:
        with Path(path).open("r", encoding="utf-8", errors="replace") as fh:
            return fh.readline().lstrip().startswith("%iy")
    except OSError:
        return False


def covered_days(met: MetRecords, quantities=("ta", "rh")) -> pd.DatetimeIndex | None:
    """UTC midnights of the days ``[d, d + 1 day)`` over which a UMEP file has every quantity of
    ``quantities``; None for a typical year (EPW: see :func:`covers`). A file of one local day is not
    a whole UTC day unless its zone is UTC: for spin-up, ask :func:`covers` about the run's own steps."""
    if met.typical_year:
        return None
    first, last = span(met)
    days = pd.date_range(first.floor("D"), last.ceil("D"), freq="1D", inclusive="left")
    return days[covers(met, days, pd.Timedelta(days=1), quantities)]
