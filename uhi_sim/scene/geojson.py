"""GeoJSON input: features and the CRS their coordinates are in.

RFC 7946 GeoJSON is WGS84 longitude/latitude (:data:`LONLAT`). The 2008 specification's named
``crs`` member, which QGIS and GDAL write for layers in any other CRS, says otherwise:
``{"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::27700"}}``. A file without one
whose coordinates cannot be longitude/latitude is taken to be in the DSM's CRS, with a warning.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS

#: longitude/latitude on WGS84, longitude first (RFC 7946 GeoJSON; CSV columns lon, lat)
LONLAT = "OGC:CRS84"

#: file name endings read as GeoJSON
SUFFIXES = (".geojson", ".json")


def is_geojson(path: Path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


def read_features(path: Path) -> tuple[list[dict], str | None]:
    """The features of a GeoJSON file (a FeatureCollection, one Feature or one bare geometry) and the
    CRS its ``crs`` member names (None without one).

    Raises
    ------
    ValueError, UnicodeDecodeError
        Not JSON, not GeoJSON, or a ``crs`` member that names no CRS (the caller names the file).
    """
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(doc, dict):
        raise ValueError("not a GeoJSON object")
    kind = doc.get("type")
    if kind == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list):
            raise ValueError("a FeatureCollection without a 'features' list")
    elif kind == "Feature":
        feats = [doc]
    elif isinstance(kind, str) and "coordinates" in doc or kind == "GeometryCollection":
        feats = [{"type": "Feature", "geometry": doc, "properties": {}}]
    else:
        raise ValueError(f"GeoJSON type {kind!r} is not a FeatureCollection, Feature or geometry")
    if not all(isinstance(f, dict) for f in feats):
        raise ValueError("a feature that is not a JSON object")
    return feats, crs_member(doc)


def crs_member(doc: dict) -> str | None:
    """The CRS a GeoJSON's (2008 specification) ``crs`` member names, e.g. ``urn:ogc:def:crs:EPSG::27700``."""
    member = doc.get("crs")
    if member is None:
        return None
    name = (member.get("properties") or {}).get("name") if isinstance(member, dict) else None
    if not isinstance(name, str) or member.get("type") != "name":
        raise ValueError(f"'crs' member {member!r} is not a named CRS "
                         '({"type": "name", "properties": {"name": "EPSG:..."}})')
    return name


def not_lonlat(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """bool, the shape of ``x``: the positions that cannot be longitude/latitude [deg]."""
    return (np.abs(np.asarray(x, np.float64)) > 180) | (np.abs(np.asarray(y, np.float64)) > 90)


def parse_crs(text: str):
    """The :class:`rasterio.crs.CRS` that ``text`` names ('EPSG:4326', an OGC URN, WKT), with GDAL's
    errors raised only (``rasterio.errors.CRSError`` or ``ValueError``), not also printed on stderr."""
    with rasterio.Env():
        return CRS.from_user_input(text)


def coordinates_crs(named: str | None, x: np.ndarray, y: np.ndarray, path: Path,
                    warn: Callable[[str], None] | None = None, hint: str = "a 'crs' member") -> str | None:
    """The CRS of a GeoJSON's coordinates ``x``, ``y`` (any shape): the ``crs`` member's ``named``;
    without one, :data:`LONLAT` (RFC 7946), unless they cannot be longitude/latitude: then None (the
    DSM's CRS) and a warning through ``warn`` that ends with ``hint``, how to say the CRS."""
    if named is not None:
        return named
    if not_lonlat(x, y).any():
        if warn is not None:
            warn(f"{Path(path).name}: no 'crs' member and coordinates that are not longitude/latitude "
                 f"(up to x={np.abs(np.asarray(x, np.float64)).max():.1f}): read in the DSM's CRS (RFC 7946 GeoJSON is WGS84; "
                 f"say which CRS with {hint})")
        return None
    return LONLAT
