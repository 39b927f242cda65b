"""Hard cases of the period and the accumulation: polar day and night, sunrise inside a step,
daylight-saving changes, a leap day, a single step, 100,000 steps without drift."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from scene_helpers import run_config, run_values, write_dsm
from uhi_sim.config import Period
from uhi_sim.errors import ConfigError
from uhi_sim.exposure import FaceAccumulator
from uhi_sim.sun import SiteInfo, interval_midpoints, solar_path


def block_dsm(tmp_path):
    """20 x 20 m flat ground at 10 m with a 6 m block in the middle; no CRS (the site is given)."""
    h = np.full((20, 20), 10.0)
    h[8:12, 8:12] = 16.0
    return write_dsm(tmp_path / "dsm.tif", h, epsg=None)


def open_cells(values: np.ndarray) -> np.ndarray:
    """The ground cells of :func:`block_dsm` far enough from the block to see any sun (corners)."""
    return np.concatenate([values[:2, :2].ravel(), values[:2, -2:].ravel(), values[-2:, :2].ravel(),
                           values[-2:, -2:].ravel()])


def period(start, end, step="1h", tz="UTC"):
    return {"start": start, "end": end, "step": step, "timezone": tz}


# --------------------------------------------------------------------------------------------
def test_polar_day_78N_june(tmp_path):
    cfg = run_config(tmp_path, block_dsm(tmp_path), [{"name": "bare"}], site={"latitude": 78.0, "longitude": 15.0},
                     period=period("2026-06-21T00:00Z", "2026-06-22T00:00Z"))
    from uhi_sim.prepare import prepare

    assert prepare(cfg).sun.up.all()  # the sun never sets
    v = run_values(cfg)["bare"]
    assert np.isfinite(v["sun_hours"]).all() and np.isfinite(v["direct_irradiation"]).all()
    # the corners see the sun unless the block is between them and it (low sun, long shadows)
    assert open_cells(v["sun_hours"]).max() == pytest.approx(24.0)
    assert (v["sun_hours"] <= 24.0 + 1e-9).all() and (v["sun_hours"] > 0).all()


def test_polar_night_78N_december(tmp_path):
    from uhi_sim.run import run

    cfg = run_config(tmp_path, block_dsm(tmp_path), [{"name": "bare"}, {"name": "again"}],
                     site={"latitude": 78.0, "longitude": 15.0},
                     period=period("2026-12-21T00:00Z", "2026-12-22T00:00Z"))
    summary = run(cfg, progress=False, echo=lambda *a: None)
    assert summary.sun_up == 0 and summary.renders == 0
    import xarray as xr

    for name in ("bare", "again"):
        with xr.open_dataset(cfg.output_dir / f"{name}.nc") as ds:
            for var in ("sun_hours", "direct_irradiation"):
                assert np.isfinite(ds[var].values).all()
                assert (ds[var].values == 0).all()
    assert (cfg.output_dir / "ranking.csv").is_file()


# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("step,tol_h", [("1h", 1.0), ("10min", 1 / 6)])
def test_sunrise_and_sunset_inside_a_step(step, tol_h):
    """Each step stands for the sun at its midpoint: an open face's sun hours are the day length
    within one step (half a step at sunrise, half at sunset)."""
    site = SiteInfo(52.0, 0.0, 0.0)
    p = solar_path("2026-03-20T00:00Z", "2026-03-21T00:00Z", step, site)
    fine = solar_path("2026-03-20T00:00Z", "2026-03-21T00:00Z", "1min", site)
    daylength = fine.up.sum() / 60.0  # [h]
    sun_hours = float(p.hours[p.up].sum())
    assert abs(sun_hours - daylength) <= tol_h
    assert np.isfinite(p.dni).all() and (p.dni >= 0).all() and (p.dni[~p.up] == 0).all()
    first = np.flatnonzero(p.up)[0]
    assert p.elevation[first] < 10.0  # the first step with the sun up is a low-sun one


# --------------------------------------------------------------------------------------------
def test_daylight_saving_changes():
    """Naive local times in a DST zone: the spring day has 23 steps, the autumn day 25, and the
    instants are the UTC ones."""
    spring = Period(start="2026-03-28T00:00", end="2026-03-30T00:00", step="1h", timezone="Europe/London")
    assert len(interval_midpoints(spring.start, spring.end, spring.step)) == 47
    assert spring.end == pd.Timestamp("2026-03-29T23:00Z")
    same = Period(start="2026-03-28T00:00Z", end="2026-03-29T23:00Z", step="1h")
    assert interval_midpoints(spring.start, spring.end, spring.step).equals(interval_midpoints(same.start, same.end, same.step))
    autumn = Period(start="2026-10-24T00:00", end="2026-10-26T00:00", step="1h", timezone="Europe/London")
    assert len(interval_midpoints(autumn.start, autumn.end, autumn.step)) == 49


def test_ambiguous_local_time_is_a_config_error():
    from uhi_sim.config import parse_config

    with pytest.raises(ConfigError, match="period"):
        parse_config({"name": "t", "dsm": "x.tif", "configurations": [{"name": "a"}],
                      "period": period("2026-10-25T01:30", "2026-10-26T00:00", tz="Europe/London")})


def test_leap_day_and_period_split(tmp_path):
    """2024-02-28..03-01 has 48 hourly steps and its sums are the two days' sums (to the float32
    of the result files; the float64 sums are checked in test_properties)."""
    dsm = block_dsm(tmp_path)
    site = {"latitude": 48.0, "longitude": 11.0}
    whole = run_values(run_config(tmp_path, dsm, [{"name": "bare"}], out="whole", site=site,
                                  period=period("2024-02-28T00:00Z", "2024-03-01T00:00Z")))["bare"]
    parts = [run_values(run_config(tmp_path, dsm, [{"name": "bare"}], out=f"p{i}", site=site,
                                   period=period(a, b)))["bare"]
             for i, (a, b) in enumerate((("2024-02-28T00:00Z", "2024-02-29T00:00Z"),
                                         ("2024-02-29T00:00Z", "2024-03-01T00:00Z")))]
    assert len(interval_midpoints("2024-02-28T00:00Z", "2024-03-01T00:00Z", "1h")) == 48
    for var in ("sun_hours", "direct_irradiation"):
        np.testing.assert_allclose(whole[var], parts[0][var] + parts[1][var], rtol=3e-7)
    assert (parts[1]["sun_hours"] > 0).any()  # 29 February had sun


def test_single_step_period(tmp_path):
    site = {"latitude": 48.0, "longitude": 11.0}
    cfg = run_config(tmp_path, block_dsm(tmp_path), [{"name": "bare"}], site=site,
                     period=period("2026-06-21T11:00Z", "2026-06-21T12:00Z"))
    from uhi_sim.prepare import prepare

    sun = prepare(cfg).sun
    assert len(sun) == 1 and sun.up.all()
    v = run_values(cfg)["bare"]
    corners = open_cells(v["sun_hours"])
    np.testing.assert_allclose(corners, 1.0)
    expected = sun.dni[0] * math.sin(math.radians(sun.elevation[0]))  # [Wh m-2] on level ground in 1 h
    np.testing.assert_allclose(open_cells(v["direct_irradiation"]), expected, rtol=1e-6)


# --------------------------------------------------------------------------------------------
def test_100000_steps_without_drift():
    """100,000 accumulated steps stay within 1e-10 of the exactly rounded sum (math.fsum)."""
    rng = np.random.default_rng(7)
    n, steps = 64, 100_000
    acc = FaceAccumulator.zeros(n)
    lit = rng.random((steps, n))
    lit[lit < 0.3] = 0.0
    lit[lit > 0.9] = 1.0
    cos = rng.uniform(-0.2, 1.0, n)
    dni = rng.uniform(0.0, 950.0, steps)
    hours = 1.0 / 6.0  # 10 min steps: 100,000 of them are 1.9 years
    for i in range(steps):
        acc.add(lit[i], cos, float(dni[i]), hours)
    exact_sun = np.array([math.fsum(lit[:, j] * hours) for j in range(n)])
    exact_direct = np.array([math.fsum(lit[:, j] * max(cos[j], 0.0) * (dni * hours)) for j in range(n)])
    np.testing.assert_allclose(acc.sun_hours, exact_sun, rtol=1e-10)
    np.testing.assert_allclose(acc.direct, exact_direct, rtol=1e-10, atol=1e-9)
    assert acc.sun_hours.max() > 5_000  # large sums of small steps: where float32 would drift
    f32 = np.zeros(n, np.float32)
    for i in range(steps):
        f32 += (lit[i] * hours).astype(np.float32)
    assert np.abs(f32 / exact_sun - 1).max() > 1e-6  # (float32 would not have been good enough)
