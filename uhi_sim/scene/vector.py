"""Vector inputs (tree positions, areas of interest, output points) read through GDAL (pyogrio).

Any vector format GDAL reads works: GeoJSON, GeoPackage, Shapefile, FlatGeobuf, KML, ... A file
with several layers (a GeoPackage of trees, streets and parks) needs the ``layer`` to read, given
next to the path in the config (``{path: plan.gpkg, layer: trees}``). Each layer's own CRS is
honoured: its coordinates are moved into the DSM's CRS with pyproj.

GeoJSON: RFC 7946 GeoJSON is WGS84 longitude/latitude, and GDAL reads a file without a ``crs``
member (or with one it cannot read) as such. The 2008 specification's named ``crs`` member, which
QGIS and GDAL write for layers in any other CRS, says otherwise. A GeoJSON that GDAL reads as WGS84
but whose coordinates cannot be longitude/latitude is taken to be in the DSM's CRS, with a warning
(:func:`coordinates_crs`). A file of another format without a CRS (a Shapefile without its .prj) is
read in the DSM's CRS, with a warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyogrio
import pyogrio.errors
import pyogrio.raw
import pyproj
import shapely
from shapely.errors import GEOSException

from uhi_sim.errors import InputFileError

#: longitude/latitude on WGS84, longitude first (RFC 7946 GeoJSON; CSV columns lon, lat)
LONLAT = "OGC:CRS84"

#: GDAL's (pyogrio's) errors for a file, a layer, a feature or a field it cannot read
OGR_ERRORS = (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError, pyogrio.errors.FeatureError,
              pyogrio.errors.FieldError, pyogrio.errors.GeometryError, pyogrio.errors.CRSError)

#: file name endings that are vector files, whatever else GDAL could read them as
VECTOR_SUFFIXES = (".geojson", ".json", ".gpkg", ".shp", ".fgb", ".kml", ".kmz", ".gml", ".sqlite", ".tab",
                   ".mif", ".dxf", ".geojsonl", ".geojsons")

#: GDAL's drivers of RFC 7946 GeoJSON (and RFC 8142 GeoJSON text sequences)
GEOJSON_DRIVERS = ("GeoJSON", "GeoJSONSeq")
#: the EPSG codes GDAL gives a GeoJSON without a 'crs' member (2D and 3D WGS84)
WGS84 = (4326, 4979)

#: shapely's geometry type names, by its type id (:func:`shapely.get_type_id`)
GEOMETRY_TYPES = ("Point", "LineString", "LinearRing", "Polygon", "MultiPoint", "MultiLineString", "MultiPolygon",
                  "GeometryCollection")

#: the CLI's form of a layer in a file argument, as QGIS writes a layer's source: ``plan.gpkg|layername=trees``
LAYER_SEPARATOR = "|layername="


@dataclass(frozen=True)
class Layer:
    """One layer of a vector file.

    Attributes
    ----------
    path : Path
    name : str
        The layer's name (a GeoJSON's or Shapefile's: the file's stem).
    geometries : (n,) object
        shapely geometries, None where a feature has none.
    attributes : dict of str -> (n,) array
        The attribute columns, names lower-cased, values as GDAL gives them (NaN or None where null).
    crs : str or None
        The layer's CRS as GDAL reports it (``EPSG:27700`` or WKT); None: the file says none.
    driver : str
        GDAL's driver (``GeoJSON``, ``GPKG``, ``ESRI Shapefile``, ``FlatGeobuf``, ...).
    """

    path: Path
    name: str
    geometries: np.ndarray
    attributes: dict[str, np.ndarray]
    crs: str | None
    driver: str

    def __len__(self) -> int:
        return len(self.geometries)

    def feature(self, i: int, what: str) -> str:
        """'plan.gpkg: feature 3 of layer 'trees' (the tree positions)', for messages; ``i`` 0-based."""
        return f"{self.path}: feature {i + 1} of layer {self.name!r} ({what})"

    def check_types(self, allowed: tuple[str, ...], what: str) -> None:
        """Every feature has a non-empty geometry of one of the ``allowed`` types (shapely's names:
        'Point', 'Polygon').

        Raises
        ------
        InputFileError
            Naming the file, the layer, the first other feature and its type.
        """
        g = self.geometries
        kinds = np.asarray(shapely.get_type_id(g))  # -1: no geometry
        ok = np.isin(kinds, [GEOMETRY_TYPES.index(k) for k in allowed]) & ~shapely.is_empty(g)
        if ok.all():
            return
        i = int(np.flatnonzero(~ok)[0])
        if g[i] is None:
            raise InputFileError(f"{self.feature(i, what)} has no geometry")
        kind = g[i].geom_type
        if kind in allowed:
            raise InputFileError(f"{self.feature(i, what)} is an empty {kind}")
        multi = kind == "MultiPoint" and "Point" in allowed
        parts = f" of {len(g[i].geoms)} points" if multi else ""
        hint = "; split it into single points (QGIS: Vector > Geometry Tools > Multipart to Singleparts)" if multi else ""
        raise InputFileError(f"{self.feature(i, what)} is a {kind!r}{parts}, not a {' or '.join(allowed)}{hint}")


def split_layer(text: str) -> tuple[str, str | None]:
    """``'plan.gpkg|layername=trees'`` -> ``('plan.gpkg', 'trees')``; a plain path -> ``(path, None)``."""
    path, sep, layer = text.partition(LAYER_SEPARATOR)
    return path, (layer if sep else None)


def layer_names(path: Path) -> list[str]:
    """The names of a vector file's layers (GDAL's order).

    Raises
    ------
    pyogrio.errors.DataSourceError
        Not a vector file GDAL reads.
    """
    return [name for name, _ in _layers(path)]


def _layers(path: Path) -> list[tuple[str, str]]:
    """(name, GDAL's geometry type: 'Point', 'MultiPolygon Z', 'Unknown', ...) of each layer."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # GDAL's warnings about the file: read_layer reports them
        return [(str(n), str(t)) for n, t in pyogrio.list_layers(path)]


def read_layer(path: str | Path, layer: str | None, allowed: tuple[str, ...], what: str, key: str,
               warn: Callable[[str], None] | None = None) -> Layer:
    """One layer of a vector file: its geometries (each of an ``allowed`` type), attributes and CRS.

    Parameters
    ----------
    path : path-like
    layer : str or None
        The layer to read; None: the file's only layer.
    allowed : tuple of str
        The geometry types a feature may have (shapely's names: ``("Point",)``).
    what : str
        What the file holds, for messages (``the area ranking.areas.park``).
    key : str
        The config key that names the file (``ranking.areas.park``), for the hint on ``layer``.
    warn : callable, optional
        Gets GDAL's warnings about the file, one line each.

    Raises
    ------
    InputFileError
        Not a vector file, several layers and no ``layer``, no such layer, a geometry GDAL or
        shapely cannot read or of another type (:meth:`Layer.check_types`).
    """
    path = Path(path)
    try:
        layers = _layers(path)
    except OGR_ERRORS as exc:
        raise InputFileError(f"{path}: cannot read {what} as a vector file ({_one_line(exc, path)})") from None
    names = [n for n, _ in layers]
    if not names:
        raise InputFileError(f"{path}: the file has no vector layer ({what})")
    if layer is None and len(names) > 1:
        fits = [n for n, kind in layers if kind.split()[0].removeprefix("Multi") in allowed] or names
        raise InputFileError(f"{path}: {len(names)} layers ({', '.join(names)}); say which holds {what} with "
                             f"{_layer_hint(key, path, fits[0])}")
    if layer is not None and layer not in names:
        raise InputFileError(f"{path}: no layer {layer!r} ({what}); the file's layers: {', '.join(names)}")
    name = layer if layer is not None else names[0]
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            meta, _, wkb, values = pyogrio.raw.read(path, layer=name)
            driver = pyogrio.read_info(path, layer=name)["driver"]
        geoms = np.asarray(shapely.from_wkb(wkb), dtype=object)  # None where a feature has no geometry
    except OGR_ERRORS as exc:
        raise InputFileError(f"{path}: cannot read layer {name!r} ({what}): {_one_line(exc, path)}") from None
    except GEOSException as exc:
        raise InputFileError(f"{path}: layer {name!r} ({what}) has a geometry shapely cannot read ({exc}); "
                             "curved geometries: convert them to lines (QGIS: Vector > Geometry Tools > "
                             "Segmentize)") from None
    for w in caught:
        if warn is not None and issubclass(w.category, RuntimeWarning):
            warn(f"{path.name}: GDAL: {_one_line(w.message, path)}")
    attrs = {str(f).strip().lower(): np.asarray(v) for f, v in zip(meta["fields"], values)}
    out = Layer(path, name, geoms, attrs, meta.get("crs") or None, str(driver))
    out.check_types(allowed, what)
    return out


def _layer_hint(key: str, path: Path, example: str) -> str:
    if key.startswith("--"):
        return f"{key}='{path}{LAYER_SEPARATOR}{example}'"
    return f"'{key}: {{path: {path.name}, layer: {example}}}'"


def _one_line(exc, path: Path | None = None) -> str:
    """GDAL's message on one line, without the path it repeats (``path``) or its advice on driver prefixes."""
    text = " ".join(str(exc).split()).split("; It might help to specify the correct driver")[0]
    if path is not None:
        text = text.replace(f"'{path}' ", "").replace(str(path), path.name)
    return text


def point_xyz(points: np.ndarray) -> np.ndarray:
    """(n, 3) float64: the coordinates of ``n`` non-empty shapely Points [m or deg]; z NaN where a point has none."""
    return shapely.get_coordinates(points.astype(object), include_z=True).reshape(len(points), 3)


def not_lonlat(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """bool, the shape of ``x``: the positions that cannot be longitude/latitude [deg]."""
    return (np.abs(np.asarray(x, np.float64)) > 180) | (np.abs(np.asarray(y, np.float64)) > 90)


def parse_crs(text: str) -> pyproj.CRS:
    """The :class:`pyproj.CRS` that ``text`` names ('EPSG:4326', an OGC URN, WKT).

    Raises
    ------
    pyproj.exceptions.CRSError
        ``text`` names no CRS.
    """
    return pyproj.CRS.from_user_input(text)


def coordinates_crs(layer: Layer, x: np.ndarray, y: np.ndarray, warn: Callable[[str], None] | None = None,
                    hint: str = "a 'crs' member") -> str | None:
    """The CRS of a layer's coordinates ``x``, ``y`` (any shape) [m or deg]; None: the DSM's.

    The layer's own CRS; a GeoJSON that GDAL reads as WGS84 (RFC 7946) is :data:`LONLAT`, unless its
    coordinates cannot be longitude/latitude: then None and a warning through ``warn`` that ends with
    ``hint``, how to say the CRS. A layer without a CRS: None, with a warning.
    """
    name = layer.path.name
    if layer.crs is None:
        if warn is not None:
            warn(f"{name}: layer {layer.name!r} has no CRS (a Shapefile without its .prj?): read in the DSM's CRS")
        return None
    if layer.driver not in GEOJSON_DRIVERS or parse_crs(layer.crs).to_epsg() not in WGS84:
        return layer.crs
    if not_lonlat(x, y).any():
        if warn is not None:
            warn(f"{name}: no 'crs' member and coordinates that are not longitude/latitude (up to "
                 f"x={np.abs(np.asarray(x, np.float64)).max():.1f}): read in the DSM's CRS (RFC 7946 GeoJSON is "
                 f"WGS84, and so is one whose 'crs' member GDAL cannot read; say which CRS with {hint})")
        return None
    return LONLAT


def transformer(crs: str, dsm_crs_wkt: str) -> pyproj.Transformer | None:
    """The pyproj transformer from ``crs`` into the DSM's CRS (x = easting or longitude first); None when
    the two are the same CRS.

    Raises
    ------
    pyproj.exceptions.CRSError, pyproj.exceptions.ProjError
    """
    src, dst = parse_crs(crs), pyproj.CRS.from_wkt(dsm_crs_wkt)
    if src.equals(dst, ignore_axis_order=True):
        return None
    return pyproj.Transformer.from_crs(src, dst, always_xy=True)

