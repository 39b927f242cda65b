"""uhi-sim: which tree-planting scenario cools a city best.

The sun's path comes from pvlib, sun-view renders from moderngl (headless EGL), results are
written as CF-style NetCDF on the DSM's own grid, one file per tree configuration, plus a ranking.

Conventions used throughout the package
---------------------------------------
* Times are UTC internally (``pandas.DatetimeIndex`` with ``tz="UTC"``).
* Azimuth [deg] is clockwise from true north; elevation [deg] is above the horizon.
* Scene coordinates are the DSM's projected CRS [m]: x east, y north (grid north), z up.
  Raster row 0 is the north edge.
* Arrays on the CPU are float64; coordinates are recentred on the scene before the float32 upload.
"""

__version__ = "0.1.0"

from uhi_sim.errors import UhiSimError  # noqa: E402,F401
