"""Weather records for the thermal model: the UMEP/SUEWS met file reader (SOLWEIG's interval
convention, time zones, bad files), the EPW reader's extra fields, time-weighted step means and
coverage. The Kronenhuset met file is read from ../shared/real-data (GPL, not shipped)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scenes import write_epw

from benchmarks._common import GOTHENBURG
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.met import QUANTITIES, covered_days, covers, met_step_means, parse_timezone, read_met, span
from uhi_sim.weather import read_weather, step_means

KRONENHUSET = GOTHENBURG / "MetFile_Prepared.txt"
HOUR = pd.Timedelta(hours=1)
HEADER = ("%iy id it imin Q* QH QE Qs Qf Wind RH Td press rain Kdn snow ldown fcld wuh xsmd lai_hr "
          "Kdiff Kdir Wd")


def umep_row(year, doy, hour, minute, kdn=-999, kdiff=-999, kdir=-999, ldown=-999, ta=10.0, rh=80.0,
             wind=2.0, press=-999):
    """One row of a 24-column UMEP met file (the column order of HEADER)."""
    v = [year, doy, hour, minute, -999, -999, -999, -999, -999, wind, rh, ta, press, -999, kdn, -999, ldown,
         -999, -999, -999, -999, kdiff, kdir, -999]
    return " ".join(f"{x:g}" for x in v)


def write_umep(path, rows, header=HEADER):
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def utc(text):
    return pd.Timestamp(text, tz="UTC")


# ----------------------------------------------------------------------------------------------
# the real file


@pytest.mark.realdata
@pytest.mark.skipif(not KRONENHUSET.is_file(), reason="Kronenhuset data absent")
def test_kronenhuset_met_file():
    met = read_met(KRONENHUSET, timezone=1)
    assert met.kind == "umep" and not met.typical_year and len(met.starts) == 24
    # 2005, day 280 = October 7; rows stamped it = 0..23, imin = 7
    assert (met.ends[0], met.ends[-1]) == (utc("2005-10-06T23:07"), utc("2005-10-07T22:07"))
    # the row stamped it=12 (12:07 local, UTC+1) covers the hour before its stamp: 11:07-12:07 local
    i = 12
    assert (met.starts[i], met.ends[i]) == (utc("2005-10-07T10:07"), utc("2005-10-07T11:07"))
    got = [met.ghi[i], met.dhi[i], met.dni[i], met.ta[i], met.rh[i], met.wind[i]]
    assert got == [419.9, 59.8, 802.2, 18.9, 59.0, 2.0]  # Kdn, Kdiff, Kdir, Td, RH, Wind of that row
    assert np.isnan(met.ldown).all() and np.isnan(met.pressure).all()  # -999 in the file
    assert span(met) == (utc("2005-10-06T22:07"), utc("2005-10-07T22:07"))
    # an IANA zone follows daylight saving: Stockholm is UTC+2 on October 7
    assert read_met(KRONENHUSET, timezone="Europe/Stockholm").ends[i] == utc("2005-10-07T10:07")
    # a step straddling two records takes their time-weighted mean (Kdn 418.8 in it=11, 419.9 in it=12)
    means = met_step_means(met, pd.DatetimeIndex([utc("2005-10-07T09:37")]), HOUR)
    assert means["ghi"][0] == pytest.approx((418.8 + 419.9) / 2)
    assert means["ta"][0] == pytest.approx((18.0 + 18.9) / 2)
    # the years count: the same hour a year later is outside the file
    later = met_step_means(met, pd.DatetimeIndex([utc("2006-10-07T10:07")]), HOUR)
    assert all(np.isnan(v[0]) for v in later.values())


def test_a_umep_file_without_time_zone_is_an_error_naming_the_key(tmp_path):
    path = write_umep(tmp_path / "met.txt", [umep_row(2020, 1, 1, 0, kdn=0)])
    with pytest.raises(ConfigError, match=r"irradiance.timezone: .*met.txt is a UMEP met file"):
        read_met(path)
    with pytest.raises(ConfigError, match="irradiance.timezone: unknown time zone 'Mars/Olympus'"):
        read_met(path, timezone="Mars/Olympus")
    with pytest.raises(ConfigError, match="outside -14..14"):
        read_met(path, timezone=20)
    epw = write_epw(tmp_path / "w.epw", [(2001, 6, 15, 12, 100.0, 50.0)])
    with pytest.raises(ConfigError, match=r"irradiance.timezone: .*EPW file, whose header .*\(UTC\+0, standard"):
        read_met(epw, timezone="Europe/London")
    assert read_met(epw, timezone=0).tz_hours == 0.0


def test_timezone_forms():
    assert parse_timezone(1) == 1.0 and parse_timezone("+5.5") == 5.5 and parse_timezone("-3") == -3.0
    assert parse_timezone("Europe/Stockholm").key == "Europe/Stockholm"


# ----------------------------------------------------------------------------------------------
# synthetic UMEP files


@pytest.fixture
def ten_minutes(tmp_path):
    """Day 32 of 2021 (Feb 1), 10-min rows stamped 10:10 ... 12:00 at UTC-3; Kdn = 10 x row number;
    the row stamped 11:00 is missing (-999) in Kdn and the row stamped 11:30 is absent."""
    rows = []
    for k in range(1, 13):
        stamp = 10 * 60 + 10 * k
        if stamp == 11 * 60 + 30:
            continue
        rows.append(umep_row(2021, 32, stamp // 60, stamp % 60, kdn=-999 if stamp == 660 else 10.0 * k,
                             ta=float(k), press=101.3))
    return write_umep(tmp_path / "ten.txt", rows)


def test_ten_minute_rows_cover_the_ten_minutes_before_their_stamp(ten_minutes):
    met = read_met(ten_minutes, timezone=-3)
    assert met.starts[0] == utc("2021-02-01T13:00") and met.ends[0] == utc("2021-02-01T13:10")
    assert met.pressure[0] == pytest.approx(1013.0)  # kPa in the file, hPa here
    starts = pd.DatetimeIndex([utc("2021-02-01T13:00"), utc("2021-02-01T13:30"), utc("2021-02-01T14:00"),
                               utc("2021-02-01T12:50")])
    means = met_step_means(met, starts, pd.Timedelta(minutes=30))
    # 13:00-13:30: rows 1-3, Kdn 10, 20, 30; the 13:30-14:00 step holds the missing Kdn (row 6);
    # 14:00-14:30 holds the absent row 9; 12:50-13:20 starts before the file
    np.testing.assert_allclose(means["ghi"], [20.0, np.nan, np.nan, np.nan])
    np.testing.assert_allclose(means["ta"], [2.0, 5.0, np.nan, np.nan])
    assert np.isnan(means["ldown"]).all()
    ok = covers(met, starts, pd.Timedelta(minutes=30), quantities=("ta",))
    assert ok.tolist() == [True, True, False, False]
    assert len(covered_days(met)) == 0  # two hours, no whole day


def test_covered_days_of_a_real_period(tmp_path):
    # Dec 31 2020 00:00 to Jan 2 2021 00:00 UTC (hour-ending stamps 01:00 ... 24:00 as it 1..23 and the next day's 0)
    rows = [umep_row(2020, 366, h, 0) for h in range(1, 24)] + [umep_row(2021, 1, h, 0) for h in range(0, 24)]
    rows.append(umep_row(2021, 2, 0, 0, ta=-999))
    met = read_met(write_umep(tmp_path / "nye.txt", rows), timezone=0)
    days = covered_days(met)
    assert days.tolist() == [utc("2020-12-31")]  # Jan 1's last hour has no Ta
    assert covered_days(met, quantities=("rh",)).tolist() == [utc("2020-12-31"), utc("2021-01-01")]


def test_columns_are_found_by_name_in_any_order(tmp_path):
    path = write_umep(tmp_path / "short.txt", ["2020 100 13 0 22.5 450 40 1.5", "2020 100 14 0 23.5 460 45 2.5"],
                      header="%iy id it imin Td Kdn RH Wind")
    met = read_met(path, timezone=0)
    assert met.ta.tolist() == [22.5, 23.5] and met.ghi.tolist() == [450, 460] and met.rh.tolist() == [40, 45]
    assert np.isnan(met.dni).all() and np.isnan(met.dhi).all()  # Kdir, Kdiff absent: NaN
    assert met.starts[0] == utc("2020-04-09T12:00")  # 2020 is a leap year: day 100 = April 9


@pytest.mark.parametrize("header, rows, match", [
    ("%iy id it imin Td RH", ["2020 1 1 0 5 80"], r"bad.txt:1: .*lacks column\(s\) Kdn"),
    (HEADER, [umep_row(2020, 1, 1, 0), umep_row(2020, 1, 2, 0).replace(" 80 ", " eighty ")],
     r"bad.txt:3: column RH is 'eighty', not a number"),
    (HEADER, [umep_row(2020, 1, 1, 0), "2020 1 2 0 -999"], r"bad.txt:3: 5 fields"),
    (HEADER, [umep_row(2020, 1, 2, 0), umep_row(2020, 1, 1, 0)], r"bad.txt:3: the stamp is not after"),
    (HEADER, [umep_row(2021, 366, 1, 0)], r"bad.txt:2: impossible time"),
    ("Date,Time,Temp", ["2020-01-01,00:00,5"], r"bad.txt:1: unknown weather file header"),
])
def test_bad_umep_files_name_the_file_and_line(tmp_path, header, rows, match):
    path = write_umep(tmp_path / "bad.txt", rows, header=header)
    with pytest.raises(InputFileError, match=match):
        read_met(path, timezone=1)


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="weather file not found"):
        read_met(tmp_path / "nope.txt", timezone=1)


# ----------------------------------------------------------------------------------------------
# EPW


@pytest.fixture
def epw(tmp_path):
    """June 15 (labelled 2001), UTC+1: DNI = 10 x hour, DHI = hour (tests/scenes.write_epw: Ta 20 degC,
    RH 50 %, 101325 Pa, infrared 350 W m-2, wind 2 m s-1, GHI = DHI)."""
    return write_epw(tmp_path / "w.epw", [(2001, 6, 15, h, 10.0 * h, float(h)) for h in range(1, 25)], tz=1.0)


def test_epw_gives_every_quantity(epw):
    met = read_met(epw)
    assert met.kind == "epw" and met.typical_year and met.tz_hours == 1.0
    # record hour 13 covers 12:00-13:00 local standard time = 11:00-12:00 UTC
    assert met.starts[12] == utc("2001-06-15T11:00") and met.ends[12] == utc("2001-06-15T12:00")
    starts = pd.date_range(utc("2030-06-15T00:00"), periods=23, freq="1h")  # any year
    means = met_step_means(met, starts, HOUR)
    np.testing.assert_allclose(means["ta"], 20.0)
    np.testing.assert_allclose(means["rh"], 50.0)
    np.testing.assert_allclose(means["pressure"], 1013.25)
    np.testing.assert_allclose(means["ldown"], 350.0)
    np.testing.assert_allclose(means["wind"], 2.0)
    np.testing.assert_allclose(means["ghi"], np.arange(23) + 2.0)
    # DNI and DHI are the existing reader's, bit for bit
    dni, dhi = step_means(read_weather(epw), starts, HOUR)
    assert np.array_equal(means["dni"], dni) and np.array_equal(means["dhi"], dhi)
    # a 3-hour step: the mean of three records; outside the file's hours: NaN
    three = met_step_means(met, pd.DatetimeIndex([utc("2030-06-15T00:00"), utc("2030-06-16T12:00")]), 3 * HOUR)
    assert three["dni"][0] == pytest.approx(30.0) and np.isnan(three["dni"][1])
    assert span(met) is None
    day = pd.Timedelta(days=1)
    assert covers(met, pd.DatetimeIndex([utc("2031-06-14T23:00"), utc("2031-06-14T00:00")]), day).tolist() == [
        True, False]


def test_epw_missing_codes_are_nan(tmp_path):
    path = write_epw(tmp_path / "w.epw", [(2001, 6, 15, h, 0.0, 0.0) for h in range(1, 25)])
    lines = path.read_text().splitlines()
    fields = lines[8 + 4].split(",")  # record hour 5
    fields[6], fields[8], fields[9], fields[12], fields[21] = "99.9", "999", "999999", "9999", "999"
    lines[8 + 4] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    met = read_met(path)
    for q in ("ta", "rh", "pressure", "ldown", "wind"):
        assert np.isnan(met.values(q)[4]) and np.isfinite(met.values(q)[3]), q
    assert met.ta[3] == 20.0 and met.values("ghi")[4] == 0.0
    with pytest.raises(ValueError, match="unknown quantity 'tmrt'; choose one of " + ", ".join(QUANTITIES)):
        met.values("tmrt")
