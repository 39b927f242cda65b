"""Results -> xarray Dataset with CF attributes -> NetCDF4, written atomically.

Each configuration's file is on the DSM's own grid (same shape, transform and CRS): coordinates ``x``
and ``y`` at cell centres, a grid-mapping variable ``spatial_ref`` carrying ``crs_wkt`` (CF) plus
``spatial_ref`` and ``GeoTransform`` (GDAL), so QGIS and ``gdalinfo NETCDF:file.nc:sun_hours`` place
it correctly.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from uhi_sim import __version__
from uhi_sim.errors import OutputError
from uhi_sim.scene.dsm import Dsm

#: variable name -> (units, long_name, CF standard_name or None)
VARIABLES: dict[str, tuple[str, str, str | None]] = {
    "sun_hours": ("h", "hours of direct sun on the cell's own top surface", "duration_of_sunshine"),
    "direct_irradiation": (
        "Wh m-2", "direct (beam) irradiation per m2 of the cell's own (inclined) top surface",
        "integral_wrt_time_of_surface_direct_downwelling_shortwave_flux_in_air"),
    "transmitted_irradiation": (
        "Wh m-2", "part of direct_irradiation that reached the cell's top surface through tree canopy", None),
    "sky_view_factor": (
        "1", "sky view factor of the cell's top surface: isotropic diffuse irradiance received relative "
        "to an unobstructed horizontal surface (canopy opaque)", None),
    "diffuse_irradiation": (
        "Wh m-2", "isotropic diffuse irradiation (sky view factor x DHI, light through canopy included) per m2 "
        "of the cell's own top surface",
        "integral_wrt_time_of_surface_diffuse_downwelling_shortwave_flux_in_air"),
    "global_irradiation": (
        "Wh m-2", "global irradiation (direct + diffuse, no ground reflection) per m2 of the cell's own top surface",
        "integral_wrt_time_of_surface_downwelling_shortwave_flux_in_air"),
}
FACE_VARIABLES: dict[str, tuple[str, str]] = {
    "face_sun_hours": ("h", "hours of direct sun per face"),
    "face_direct_irradiation": ("Wh m-2", "direct irradiation per m2 of the face"),
    "face_transmitted_irradiation": ("Wh m-2", "direct irradiation through tree canopy per m2 of the face"),
    "face_sky_view_factor": ("1", "sky view factor of the face (open horizontal surface = 1)"),
    "face_diffuse_irradiation": ("Wh m-2", "isotropic diffuse irradiation per m2 of the face"),
    "face_global_irradiation": ("Wh m-2", "global irradiation (direct + diffuse) per m2 of the face"),
}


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
    coords = {
        "y": ("y", dsm.y, {"units": "m", "standard_name": "projection_y_coordinate", "axis": "Y",
                           "long_name": "y coordinate of cell centre"}),
        "x": ("x", dsm.x, {"units": "m", "standard_name": "projection_x_coordinate", "axis": "X",
                           "long_name": "x coordinate of cell centre"}),
    }
    data_vars: dict[str, Any] = {}
    gm: dict[str, Any] = {"GeoTransform": " ".join(repr(float(v)) for v in dsm.transform)}
    if dsm.crs_wkt:
        gm.update(crs_wkt=dsm.crs_wkt, spatial_ref=dsm.crs_wkt)
    data_vars["spatial_ref"] = ((), np.int32(0), gm)
    nodata = ~dsm.valid
    for name, arr in cells.items():
        units, long_name, std = VARIABLES.get(name, ("1", name, None))
        a = np.where(nodata, np.nan, arr).astype(np.float32)
        va = {"units": units, "long_name": long_name, "grid_mapping": "spatial_ref"}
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
    ds = ds.assign_coords(face=np.arange(len(kind)))
    ds["face_x"] = ("face", centroids[:, 0], {"units": "m", "long_name": "face centroid x"})
    ds["face_y"] = ("face", centroids[:, 1], {"units": "m", "long_name": "face centroid y"})
    ds["face_z"] = ("face", centroids[:, 2], {"units": "m", "long_name": "face centroid z"})
    ds["face_kind"] = ("face", kind.astype(np.uint8), {
        "long_name": "face kind", "flag_values": np.array(sorted(kind_names), dtype=np.uint8),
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
    return enc


def _file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_atomic(ds: xr.Dataset, path: Path) -> Path:
    """Write ``ds`` as NetCDF4 to ``path`` atomically (temporary file, fsync, rename).

    A crash at any moment leaves either the old file or the complete new one, never a partial file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, format="NETCDF4", engine="netcdf4", encoding=_encoding(ds))
        os.chmod(tmp, _file_mode())  # mkstemp's 0600 would hide the results from colleagues
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write result ({exc})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_text_atomic(text: str, path: Path) -> Path:
    """Write a small text file atomically (temporary file, fsync, rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
