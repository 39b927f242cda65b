"""The sun and the beam as functions of quantities, against published values: the NREL Solar Position
Algorithm's reference example (Reda & Andreas 2004/2008, NREL/TP-560-34302, Table A4.1: Golden,
Colorado, 2003-10-17 12:30:30 -07:00), the Ineichen clear sky at a high sun, and the beam's step
weights from their definition."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from uhi_sim.effects.direct import beam_steps
from uhi_sim.sun import SiteInfo, SunPath, design_path, solar_path, solar_position

#: NREL SPA's example: place, time and atmosphere (delta T 67 s is pvlib's default too)
SPA_TIME = pd.DatetimeIndex([pd.Timestamp("2003-10-17 12:30:30", tz="Etc/GMT+7")])
SPA_SITE = dict(latitude=39.742476, longitude=-105.1786, altitude=1830.14)
#: [deg] the published topocentric zenith (refracted) and azimuth (from north, eastward)
SPA_ZENITH, SPA_AZIMUTH = 50.11162, 194.34024


def test_nrel_spa_reference_example():
    azimuth, elevation = solar_position(SPA_TIME, **SPA_SITE, pressure=82000.0, temperature=11.0)
    assert 90.0 - elevation[0] == pytest.approx(SPA_ZENITH, abs=1e-4)
    assert azimuth[0] == pytest.approx(SPA_AZIMUTH, abs=1e-4)


def test_the_sun_path_takes_the_positions_at_the_step_midpoints():
    """solar_path's sun at each step is the SPA sun at the step's midpoint (UTC), every step [1 h]."""
    site = SiteInfo(SPA_SITE["latitude"], SPA_SITE["longitude"], SPA_SITE["altitude"])
    start = SPA_TIME[0].tz_convert("UTC") - pd.Timedelta("30min")
    path = solar_path(start, start + pd.Timedelta("3h"), "1h", site)
    assert len(path) == 3 and path.times[0] == SPA_TIME[0]
    az, el = solar_position(path.times, *SPA_SITE.values())
    np.testing.assert_allclose(path.azimuth, az, rtol=0, atol=1e-9)
    np.testing.assert_allclose(path.elevation, el, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(path.hours, [1.0, 1.0, 1.0])
    # a clear October noon in Golden: 800-1000 W m-2 of beam (Ineichen-Perez with pvlib's Linke turbidity)
    assert path.up.all() and (path.dni > 800).all() and (path.dni < 1000).all()


def test_beam_steps_from_their_definition():
    """Clear sky: every step with the sun up is rendered, all of it sunshine; measured irradiance:
    only steps with some beam, sunshine where DNI >= the threshold [W m-2] (WMO: 120)."""
    sun = design_path(azimuth=[90, 180, 270, 0], elevation=[10, 50, 20, -5], dni=[100, 800, 0, 0],
                      dhi=[50, 100, 80, 0], hours=[0.5, 1.0, 2.0, 1.0])
    assert isinstance(sun, SunPath)
    clear = beam_steps(sun)
    np.testing.assert_array_equal(clear.render, [True, True, True, False])
    np.testing.assert_array_equal(clear.sunshine_hours, [0.5, 1.0, 2.0, 0.0])
    np.testing.assert_array_equal(clear.beam_wh, [50.0, 800.0, 0.0, 0.0])
    measured = beam_steps(sun, sunshine_threshold=120.0)
    np.testing.assert_array_equal(measured.render, [True, True, False, False])
    np.testing.assert_array_equal(measured.sunshine_hours, [0.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(measured.beam_wh, [50.0, 800.0, 0.0, 0.0])
