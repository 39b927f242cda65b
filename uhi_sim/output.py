"""Results -> xarray Dataset with CF attributes -> NetCDF4, written atomically.

Each configuration's file is on the DSM's own grid (same shape, transform and CRS): coordinates ``x``
and ``y`` at cell centres and a scalar grid-mapping coordinate ``spatial_ref`` (:func:`grid_mapping`:
CF's ``grid_mapping_name`` and projection parameters from pyproj's ``CRS.to_cf()``, ``crs_wkt``, plus
GDAL's ``spatial_ref`` and ``GeoTransform``), so QGIS, ``gdalinfo NETCDF:file.nc:sun_hours`` and
``xarray.open_dataset(file).sun_hours.rio.crs`` place it correctly. The files follow CF-1.8 (units in
UDUNITS form, ``standard_name`` only where the CF standard-name table has the quantity, CF-1.8 data
types); ``tests/test_cf.py`` runs the IOOS compliance checker on every variable a run can write.

Files of the earlier layout (uhi-sim 0.1.0 before issue 22: ``spatial_ref`` a data variable without
``grid_mapping_name``, ``Wh m-2``) are read as before: readers take the CRS from
``spatial_ref.attrs["crs_wkt"]``, which both layouts hold.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr
from pyproj import CRS

from uhi_sim import __version__
from uhi_sim.config import Configuration, RunConfig
from uhi_sim.errors import WriteError
from uhi_sim.exposure import FaceAccumulator, cell_values
from uhi_sim.prepare import Scene
from uhi_sim.provenance import input_files
from uhi_sim.runfolder import add_checksum, file_mode
from uhi_sim.scene.dsm import Dsm
from uhi_sim.scene.mesh import KIND_NAMES, TriangleMesh
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.sun import SunBins
from uhi_sim.thermal import person

#: variable name -> (units, long_name, CF standard_name or None)
VARIABLES: dict[str, tuple[str, str, str | None]] = {
    "sun_hours": ("h", "hours of direct sun on the cell's own top surface", "duration_of_sunshine"),
    "direct_irradiation": (
        "W h m-2", "direct (beam) irradiation per m2 of the cell's own (inclined) top surface", None),
    "hot_hours_shaded": (
        "h", "sunshine hours of the daily hot-hours window (attribute window) during which the cell's top surface "
        "is in shade", None),
    "transmitted_irradiation": (
        "W h m-2", "part of direct_irradiation that reached the cell's top surface through tree canopy", None),
    "sky_view_factor": (
        "1", "sky view factor of the cell's top surface: isotropic diffuse irradiance received relative "
        "to an unobstructed horizontal surface (canopy opaque)", None),
    "diffuse_irradiation": (
        "W h m-2", "isotropic diffuse irradiation (sky view factor x DHI, light through canopy included) per m2 "
        "of the cell's own top surface", None),
    "global_irradiation": (
        "W h m-2", "global irradiation (direct + diffuse, no ground reflection) per m2 of the cell's own top surface",
        "integral_wrt_time_of_surface_downwelling_shortwave_flux_in_air"),
    "reflected_irradiation": (
        "W h m-2", "shortwave reflected onto the cell's top surface by the surfaces and canopy it sees (first "
        "bounce), per m2 of the surface", None),
    "longwave_in_mean": (
        "W m-2", "mean incoming longwave on the cell's top surface over the period (sky, canopy and the surfaces it "
        "sees at their modelled temperatures)", None),
    "longwave_out_mean": (
        "W m-2", "mean longwave leaving the cell's top surface over the period (emitted and reflected)", None),
    "surface_temperature_mean": (
        "degC", "mean temperature of the cell's top surface over the period", "surface_temperature"),
    "surface_temperature_max": (
        "degC", "highest temperature of the cell's top surface over the period's steps", "surface_temperature"),
    "tmrt_mean": ("degC", "mean radiant temperature of a standing person at output.height above the ground, mean over "
                  "the period (NaN off the ground: roofs, nodata)", None),
    "tmrt_max": ("degC", "highest mean radiant temperature of a standing person at output.height over the period's "
                 "steps", None),
    "utci_mean": ("degC", "Universal Thermal Climate Index at output.height, mean over the period's steps where it is "
                  "defined", None),
    "utci_max": ("degC", "highest Universal Thermal Climate Index at output.height over the period's steps", None),
    "heat_stress_hours": ("h", "hours with the Universal Thermal Climate Index above the category's threshold "
                          "(moderate 26, strong 32, very strong 38, extreme 46 degC)", None),
}
FACE_VARIABLES: dict[str, tuple[str, str]] = {
    "face_sun_hours": ("h", "hours of direct sun per face"),
    "face_direct_irradiation": ("W h m-2", "direct irradiation per m2 of the face"),
    "face_hot_hours_shaded": ("h", "sunshine hours of the hot-hours window in shade, per face"),
    "face_transmitted_irradiation": ("W h m-2", "direct irradiation through tree canopy per m2 of the face"),
    "face_sky_view_factor": ("1", "sky view factor of the face (open horizontal surface = 1)"),
    "face_diffuse_irradiation": ("W h m-2", "isotropic diffuse irradiation per m2 of the face"),
    "face_global_irradiation": ("W h m-2", "global irradiation (direct + diffuse) per m2 of the face"),
    "face_reflected_irradiation": ("W h m-2", "reflected shortwave received per m2 of the face (first bounce)"),
    "face_longwave_in_mean": ("W m-2", "mean incoming longwave on the face"),
    "face_longwave_out_mean": ("W m-2", "mean longwave leaving the face (emitted and reflected)"),
    "face_surface_temperature_mean": ("degC", "mean surface temperature of the face (tree faces: air temperature)"),
    "face_surface_temperature_max": ("degC", "highest surface temperature of the face"),
}


#: the name of the grid-mapping coordinate (rioxarray's and GDAL's)
GRID_MAPPING = "spatial_ref"


def grid_mapping(crs_wkt: str | None, transform) -> dict[str, Any] | None:
    """The attributes of the grid-mapping coordinate :data:`GRID_MAPPING`, or None without a CRS.

    Parameters
    ----------
    crs_wkt : str or None
        The DSM's CRS (WKT). None: no grid mapping (a CF grid mapping needs ``grid_mapping_name``);
        GDAL then takes the grid from the ``x``, ``y`` coordinates alone.
    transform : (6,) float
        The DSM's GDAL geotransform ``(x0, dx, 0, y0, 0, -dy)`` [m] (:attr:`~uhi_sim.scene.dsm.Dsm.transform`).

    Returns
    -------
    dict
        pyproj's ``CRS.to_cf()`` (``grid_mapping_name``, the ellipsoid and projection parameters;
        a CRS with no CF grid mapping gives ``crs_wkt`` alone) with ``crs_wkt`` and GDAL's
        ``spatial_ref`` both the DSM's own WKT, and ``GeoTransform``.
    """
    if not crs_wkt:
        return None
    gm: dict[str, Any] = dict(CRS.from_wkt(crs_wkt).to_cf())
    gm.update(crs_wkt=crs_wkt, spatial_ref=crs_wkt,
              GeoTransform=" ".join(repr(float(v)) for v in transform))
    return gm


def grid_dataset(dsm: Dsm, cells: dict[str, np.ndarray], attrs: dict[str, Any]) -> xr.Dataset:
    """A Dataset of (y, x) float32 variables on the DSM grid.

    Parameters
    ----------
    dsm : Dsm
        Grid, CRS and nodata mask (NaN where the DSM is nodata).
    cells : dict of (rows, cols) float64
        Keys from :data:`VARIABLES` (others are written with ``units`` taken from ``attrs``).
    attrs : dict
        Global attributes (period, site, software, ...).
    """
    coords: dict[str, Any] = {
        "y": ("y", dsm.y, {"units": "m", "standard_name": "projection_y_coordinate", "axis": "Y",
                           "long_name": "y coordinate of cell centre"}),
        "x": ("x", dsm.x, {"units": "m", "standard_name": "projection_x_coordinate", "axis": "X",
                           "long_name": "x coordinate of cell centre"}),
    }
    gm = grid_mapping(dsm.crs_wkt, dsm.transform)
    if gm is not None:  # a scalar coordinate: every variable lists it in its 'coordinates' (rioxarray's layout)
        coords[GRID_MAPPING] = ((), np.int32(0), {"long_name": "grid mapping: the DSM's CRS", **gm})
    data_vars: dict[str, Any] = {}
    nodata = ~dsm.valid
    for name, arr in cells.items():
        units, long_name, std = VARIABLES.get(name, ("1", name, None))
        a = np.where(nodata, np.nan, arr).astype(np.float32)
        va = {"units": units, "long_name": long_name}
        if gm is not None:
            va["grid_mapping"] = GRID_MAPPING
        if std:
            va["standard_name"] = std
        data_vars[name] = (("y", "x"), a, va)
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update({"Conventions": "CF-1.8", "source": f"uhi-sim {__version__}", **attrs})
    return ds


def add_faces(ds: xr.Dataset, faces: dict[str, np.ndarray], centroids: np.ndarray, kind: np.ndarray,
              kind_names: dict[int, str]) -> xr.Dataset:
    """Per-face results on a ``face`` dimension (DSM faces first, then the configuration's trees)."""
    ds = ds.copy()
    ds = ds.assign_coords(face=("face", np.arange(len(kind), dtype=np.int32), {"long_name": "face index (DSM faces "
                                                                               "first, then the trees')", "units": "1"}))
    ds["face_x"] = ("face", centroids[:, 0], {"units": "m", "long_name": "face centroid x"})
    ds["face_y"] = ("face", centroids[:, 1], {"units": "m", "long_name": "face centroid y"})
    ds["face_z"] = ("face", centroids[:, 2], {"units": "m", "long_name": "face centroid z"})
    ds["face_kind"] = ("face", kind.astype(np.int8), {  # byte: CF-1.8 has no unsigned types
        "long_name": "face kind", "flag_values": np.array(sorted(kind_names), dtype=np.int8),
        "flag_meanings": " ".join(kind_names[k] for k in sorted(kind_names))})
    for name, arr in faces.items():
        units, long_name = FACE_VARIABLES[name]
        ds[name] = ("face", arr.astype(np.float32), {"units": units, "long_name": long_name})
    return ds


def _encoding(ds: xr.Dataset) -> dict[str, dict]:
    enc: dict[str, dict] = {}
    for name, var in ds.data_vars.items():
        if var.dtype.kind == "f" and var.ndim:
            enc[name] = {"zlib": True, "complevel": 4, "_FillValue": np.float32(np.nan)
                         if var.dtype == np.float32 else np.nan}
    for name in ds.coords:
        enc[name] = {"_FillValue": None}
    for name in ("point_name", "utci_category_name"):  # char arrays: CF-1.8 checkers refuse variable-length strings
        if name in ds.variables:
            enc[name] = {"dtype": "S1"}
    for name in ("time", "time_bnds", "day"):  # one CF time unit for a step and its bounds
        if name in ds.variables:
            enc.setdefault(name, {}).update(units="seconds since 1970-01-01 00:00:00", calendar="standard",
                                           dtype="float64")
            enc[name]["_FillValue"] = None
    return enc


def write_atomic(ds: xr.Dataset, path: Path) -> Path:
    """Write ``ds`` as NetCDF4 to ``path`` atomically (temporary file, checksum, fsync, rename).

    A crash at any moment leaves either the old file or the complete new one, never a partial file.
    The data checksum (:func:`uhi_sim.runfolder.add_checksum`) is the last thing written into the
    temporary file, before the rename.

    Raises
    ------
    WriteError
        An I/O error (disk full, permissions): one line naming the file and the reason; the
        temporary file is removed, an older file at ``path`` is left as it was.
    """
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        ds.to_netcdf(tmp, format="NETCDF4", engine="netcdf4", encoding=_encoding(ds))
        add_checksum(Path(tmp))
        os.chmod(tmp, file_mode())  # mkstemp's 0600 would hide the results from colleagues
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except (OSError, RuntimeError) as exc:  # netCDF4 reports a full disk as RuntimeError('NetCDF: HDF error')
        reason = getattr(exc, "strerror", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise WriteError(f"{path}: cannot write result ({reason})") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return path


# ----------------------------------------------------------------------------------------------
# a configuration's result


def result_dataset(scene: Scene, conf: Configuration, faces: dict | FaceAccumulator, trees: TreeSet,
                   bins: SunBins | None = None, heat=None, hot_window_hours: float | None = None) -> xr.Dataset:
    """The NetCDF dataset of one configuration.

    ``faces``: dict of variable name -> (n_faces,) float64 per-face values (or a FaceAccumulator: sun
    hours and direct irradiation). ``bins``: the run's :class:`~uhi_sim.sun.SunBins` (recorded in the
    attributes when ``render.sun_bin`` is on). ``heat``: the thermal effects' daily values and point
    series (:class:`~uhi_sim.heat.ConfigurationHeat`), whose per-face variables are in ``faces``.
    ``hot_window_hours`` [h]: the sunshine hours of the hot-hours window (:attr:`uhi_sim.plan.Plan.hot_window_hours`),
    recorded with ``hot_hours_shaded``. With a DEM, the ranking's region ``ground`` (``scene.ground``) is
    written as the flag variable ``ground``.
    """
    if isinstance(faces, FaceAccumulator):
        faces = {"sun_hours": faces.sun_hours, "direct_irradiation": faces.direct}
    shape = scene.dsm.shape
    cells = {k: cell_values(scene.terrain, v, shape) for k, v in faces.items()}
    ds = grid_dataset(scene.dsm, cells, result_attrs(scene, conf, bins))
    if "hot_hours_shaded" in ds:
        start, end = scene.config.ranking.hot_hours
        ds["hot_hours_shaded"].attrs.update(
            window=f"[{start:g} h, {end:g} h) local apparent solar time (ranking.hot_hours)", window_start_h=start,
            window_end_h=end, window_sunshine_hours=float(hot_window_hours) if hot_window_hours is not None else np.nan)
    if scene.ground is not None:
        ds["ground"] = (("y", "x"), scene.ground.astype(np.int8), {
            "long_name": "the ranking's region ground: cells whose DSM is within ground_tolerance_m of the DEM",
            "flag_values": np.array([0, 1], dtype=np.int8), "flag_meanings": "not_ground ground",
            "grid_mapping": "spatial_ref", "ground_tolerance_m": scene.config.ranking.ground_tolerance})
    if scene.config.output.faces:
        allm = TriangleMesh.concatenate([scene.terrain, trees.mesh]) if trees.n_faces else scene.terrain
        ds = add_faces(ds, {f"face_{k}": v for k, v in faces.items()}, allm.centroids, allm.kind, KIND_NAMES)
    if heat is not None:
        ds = add_heat(ds, scene, heat)
    return ds


#: daily variable -> (units, long_name)
DAILY_VARIABLES: dict[str, tuple[str, str]] = {
    "surface_temperature_daily_mean": ("degC", "daily mean temperature of the cell's top surface"),
    "surface_temperature_daily_max": ("degC", "daily highest temperature of the cell's top surface"),
    "longwave_in_daily_mean": ("W m-2", "daily mean incoming longwave on the cell's top surface"),
    "longwave_out_daily_mean": ("W m-2", "daily mean longwave leaving the cell's top surface"),
    "tmrt_daily_mean": ("degC", "daily mean radiant temperature of a standing person at output.height"),
    "tmrt_daily_max": ("degC", "daily highest mean radiant temperature of a standing person at output.height"),
    "utci_daily_mean": ("degC", "daily mean Universal Thermal Climate Index at output.height (steps where defined)"),
    "utci_daily_max": ("degC", "daily highest Universal Thermal Climate Index at output.height"),
    "heat_stress_hours_daily": ("h", "hours of the day with the Universal Thermal Climate Index above the category's "
                                "threshold"),
}
#: point variable -> (units, long_name)
POINT_VARIABLES: dict[str, tuple[str, str]] = {
    "point_kdown": ("W m-2", "shortwave received by an upward-facing horizontal sensor at the point (sun, sky, "
                    "reflected by the surfaces it sees)"),
    "point_kup": ("W m-2", "shortwave received by a downward-facing horizontal sensor at the point"),
    "point_ldown": ("W m-2", "longwave received by an upward-facing horizontal sensor at the point (sky, canopy, "
                    "surfaces at their modelled temperatures)"),
    "point_lup": ("W m-2", "longwave received by a downward-facing horizontal sensor at the point"),
    "point_sunlit": ("1", "share of the sun's beam reaching the point itself (crowns and buildings above count; "
                     "through a crown: its transmissivity)"),
    "point_surface_temperature": ("degC", "modelled temperature of the ground surface under the point"),
    "point_air_temperature": ("degC", "air temperature (weather file) at the step"),
    "point_tmrt": ("degC", "mean radiant temperature of a standing person at the point (six directions, the beam on "
                   "a vertical cylinder)"),
    "point_utci": ("degC", "Universal Thermal Climate Index at the point (NaN outside its validity)"),
    **{f"point_{b}{d}": ("W m-2", f"{what} received by a vertical sensor at the point facing grid {way}"
                         + (" (sun, sky, reflected: what a radiometer measures; the person's Tmrt takes the beam on "
                            "its cylinder instead)" if b == "k" else " (sky, canopy, surfaces)"))
       for b, what in (("k", "shortwave"), ("l", "longwave"))
       for d, way in (("n", "north"), ("e", "east"), ("s", "south"), ("w", "west"))},
}
_POINT_FIELDS = {"point_kdown": "kdown", "point_kup": "kup", "point_ldown": "ldown", "point_lup": "lup",
                 "point_sunlit": "sunlit", "point_surface_temperature": "surface_temperature",
                 "point_air_temperature": "air_temperature", "point_tmrt": "tmrt", "point_utci": "utci",
                 **{f"point_{b}{d}": f"{b}{d}" for b in "kl" for d in "nesw"}}
#: the heat-stress categories of ``heat_stress_hours`` (:data:`uhi_sim.thermal.person.UTCI_CATEGORIES`)
UTCI_CATEGORY = ("utci_category", "heat stress category (UTCI above the threshold utci_threshold)")


def add_heat(ds: xr.Dataset, scene: Scene, heat) -> xr.Dataset:
    """The thermal effects' daily values (dimension ``day``), point series (``time``, ``point``) and the
    person grid's variables (``heat.cells``; ``heat_stress_hours`` on dimension ``utci_category``)."""
    ds = ds.copy()
    setup = scene.heat
    f = setup.forcing
    rec = f.recorded
    cells = getattr(heat, "cells", {})
    if any(v.ndim == 3 for v in cells.values()) or any(v.ndim == 4 for v in getattr(heat, "cells_daily", {}).values()):
        ds = ds.assign_coords(
            # names as an auxiliary coordinate (a char array): a string-valued coordinate variable is not CF
            utci_category_name=("utci_category", np.array(person.UTCI_CATEGORIES, dtype=object),
                                {"long_name": UTCI_CATEGORY[1]}),
            utci_threshold=("utci_category", np.array(person.UTCI_THRESHOLDS),
                            {"units": "degC", "long_name": "UTCI above which a category's hours are counted "
                             "(Broede et al. 2012)"}))
    for name, values in cells.items():
        units, long_name, _ = VARIABLES[name]
        dims = ("utci_category", "y", "x") if values.ndim == 3 else ("y", "x")
        ds[name] = (dims, values.astype(np.float32), {"units": units, "long_name": long_name,
                                                      "grid_mapping": "spatial_ref"})
    if heat.daily or getattr(heat, "cells_daily", None):
        n_days = f.n_days
        day0 = pd.Timestamp(scene.config.period.start)
        days = pd.DatetimeIndex([day0 + pd.Timedelta(days=i) for i in range(n_days)]).tz_convert(None)
        ds = ds.assign_coords(day=("day", days.to_numpy(), {"long_name": "start of the day (UTC), from the period's "
                                                              "start in steps of 24 h"}))
        nodata = ~scene.dsm.valid
        for name, values in heat.daily.items():
            units, long_name = DAILY_VARIABLES[name]
            cells = np.stack([cell_values(scene.terrain, v.astype(np.float64), scene.dsm.shape) for v in values])
            cells[:, nodata] = np.nan
            ds[name] = (("day", "y", "x"), cells.astype(np.float32),
                        {"units": units, "long_name": long_name,
                         **({"grid_mapping": GRID_MAPPING} if GRID_MAPPING in ds.coords else {})})
            if scene.config.output.faces:
                ds[f"face_{name}"] = (("day", "face"), values, {"units": units, "long_name": long_name + " (per face)"})
        for name, values in getattr(heat, "cells_daily", {}).items():
            units, long_name = DAILY_VARIABLES[name]
            dims = ("day", "utci_category", "y", "x") if values.ndim == 4 else ("day", "y", "x")
            ds[name] = (dims, values.astype(np.float32), {"units": units, "long_name": long_name,
                                                          "grid_mapping": "spatial_ref"})
    if heat.points is not None:
        pts = setup.points
        start = pd.DatetimeIndex(f.start[rec])
        step = pd.to_timedelta(f.hours[rec], unit="h")
        mid = start + step / 2
        ds = ds.assign_coords(
            time=("time", mid.to_numpy(), {"long_name": "middle of the step's interval [start, end) in time_bnds (UTC)",
                                           "standard_name": "time", "bounds": "time_bnds"}),
            point=("point", np.arange(len(pts), dtype=np.int32), {"long_name": "point index (output.points' order)",
                                                                         "units": "1"}),
            point_name=("point", np.array(pts.names, dtype=object), {"long_name": "name of the point"}),
            point_x=("point", pts.xyz[:, 0], {"units": "m", "long_name": "x of the point (the DSM's CRS)"}),
            point_y=("point", pts.xyz[:, 1], {"units": "m", "long_name": "y of the point (the DSM's CRS)"}),
            point_z=("point", pts.xyz[:, 2], {"units": "m", "long_name": f"height of the point ({pts.height:g} m above "
                                              "the ground under it)"}))
        # a bounds variable carries no attributes of its own (CF 7.1): time's describe it
        ds["time_bnds"] = (("time", "nv"), np.stack([start.to_numpy(), (start + step).to_numpy()], axis=1))
        for name, field_name in _POINT_FIELDS.items():
            units, long_name = POINT_VARIABLES[name]
            if getattr(heat.points, field_name) is None:  # the person's only with effect tmrt (utci)
                continue
            ds[name] = (("time", "point"), getattr(heat.points, field_name).astype(np.float32),
                        {"units": units, "long_name": long_name, "coordinates": "point_name point_x point_y point_z"})
    return ds


def result_attrs(scene: Scene, conf: Configuration, bins: SunBins | None = None) -> dict:
    """The NetCDF global attributes; ``bins`` (:class:`~uhi_sim.sun.SunBins`): the run's sun bins."""
    cfg = scene.config
    a = {
        "title": f"uhi-sim result: run {cfg.name!r}, configuration {conf.name!r}",
        "run": cfg.name,
        "configuration": conf.name,
        **input_files(cfg, conf, scene.effects),
        "paths_relative_to": "the folder of the run's configuration file",
        "tree_count": int(scene.tree_counts.get(conf.name, 0)),
        "site_latitude_deg": scene.site.latitude,
        "site_longitude_deg": scene.site.longitude,
        "site_altitude_m": scene.site.altitude,
        "grid_north_offset_deg": scene.site.grid_north_offset,
        "pixel_size_m": cfg.render.pixel_size,
        "refine": cfg.render.refine,
        "refine_below_px": cfg.render.refine_below,
        "sun_bin_deg": cfg.render.sun_bin,
        "wall_angle_deg": cfg.mesh.wall_angle,
        "sun_positions": len(scene.sun),
        "sun_positions_up": int(scene.sun.up.sum()),
        "sampling": "each interval [t, t+step) is represented by the sun at t + step/2 (pvlib apparent "
                    "elevation > 0 = sun up); " + _irradiance_note(cfg),
        "input_hash": scene.hashes[conf.name],
        "scene_digest": scene.scene_digest,
        "software": f"uhi-sim {__version__}",
    }
    if bins is not None and bins.size > 0:
        a.update(sun_bin_directions=len(bins), sun_bin_max_deviation_deg=bins.max_deviation)
    fx = scene.effects
    a["effects"] = ", ".join(fx.ordered)
    if conf.cdsm is not None:
        a["canopy_trunk_fraction"] = conf.cdsm.trunk_fraction
    if "transmission" in fx:
        t = cfg.transmissivity_for(conf)
        a.update(transmissivity_leaf_on=t.leaf_on, transmissivity_leaf_off=t.leaf_off,
                 leaf_on_days=f"after day {t.first_leaf_day}, before day {t.last_leaf_day}"
                 + (" (evergreen: always)" if t.evergreen else ""),
                 trunk_materials=", ".join(t.trunk_materials))
    if "sky" in fx:
        a.update(sky_directions=cfg.sky.directions, sky_model="isotropic (SVF x DHI), no ground reflection")
    if cfg.period is not None:
        a.update(period_start=cfg.period.start.isoformat(), period_end=cfg.period.end.isoformat(),
                 period_step=cfg.period.step.isoformat(), time_reference="UTC")
    else:
        a.update(period="design-sun positions (config key 'sun.positions')")
    return a


def _irradiance_note(cfg: RunConfig) -> str:
    if cfg.period is None:
        return "DNI and DHI as given per design-sun position"
    if cfg.irradiance.model == "weather":
        return ("DNI and DHI from the weather file (attribute irradiance_file; EPW, hour-ending records in local "
                "standard time, time-weighted onto each step; the file's year ignored)")
    return "DNI and DHI from pvlib Ineichen clear sky"
