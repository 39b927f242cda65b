"""YAML -> validated, frozen run configuration.

Every error is a :class:`~uhi_sim.errors.ConfigError` with one line that names the offending key
(``configurations[1].obj[0]``), the file and what would be valid. Relative paths resolve against the
config file's folder.
"""

from __future__ import annotations

import difflib
import importlib.util
import os
import re
from datetime import date
from pathlib import Path
from typing import Annotated, Any, Literal

import pandas as pd
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pyproj.exceptions import CRSError

from uhi_sim.decomposition import MODELS as DECOMPOSITIONS
from uhi_sim.effects import THERMAL
from uhi_sim.effects import resolve as resolve_effects
from uhi_sim.errors import ConfigError
from uhi_sim.metrics import GROUND_TOLERANCE, HOT_HOURS
from uhi_sim.metrics import get as metric_named
from uhi_sim.render.store import STRATEGIES, strategy_class
from uhi_sim.scene.vector import parse_crs
from uhi_sim.skylongwave import SKY_MODELS

#: Configuration names become file names: letters, digits, '.', '_' and '-', not starting with '.'.
SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,99}$")


#: the most sun positions one period may have (a year at 1 min steps is 525,600)
MAX_STEPS = 1_000_000


def duration_text(td: pd.Timedelta) -> str:
    """A duration the way a config writes it: '1h', '30min', '90s', '1d12h'."""
    secs = int(round(td.total_seconds()))
    parts = []
    for unit, n in (("d", 86400), ("h", 3600), ("min", 60), ("s", 1)):
        if secs >= n:
            parts.append(f"{secs // n}{unit}")
            secs %= n
    return "".join(parts) or str(td)


def _scalar_kind(annotation: Any) -> type | None:
    """``bool``, ``int`` or ``float`` when a field's type is that scalar (or that scalar or None)."""
    args = [a for a in (getattr(annotation, "__args__", None) or (annotation,)) if a is not type(None)]
    return args[0] if len(args) == 1 and args[0] in (bool, int, float) else None


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _strict_scalars(cls, v: Any, info: ValidationInfo) -> Any:
        """Numbers and true/false are taken as written, never converted: ``true`` is not 1.0, ``1`` or
        ``'yes'`` is not true, ``'0.5'`` (text) is not 0.5."""
        kind = _scalar_kind(cls.model_fields[info.field_name].annotation)
        if kind is None or v is None:
            return v
        if kind is bool:
            if not isinstance(v, bool):
                raise ValueError(f"Input should be true or false (got {v!r})")
        elif isinstance(v, bool):
            raise ValueError(f"Input should be a number, not {str(v).lower()} (got {v!r})")
        elif isinstance(v, str):
            hint = (" (YAML reads a number with an exponent as text unless it has a dot: write 2.0e9)"
                    if re.fullmatch(r"[+-]?\d+[eE][+-]?\d+", v.strip()) else "")
            raise ValueError(f"Input should be a valid number, not text (got {v!r}){hint}")
        return v


class Site(_Model):
    """Where the sun is computed. Optional when the DSM has a CRS (then: the DSM's centre)."""

    latitude: float = Field(ge=-90, le=90, description="[deg] WGS84 latitude, north positive")
    longitude: float = Field(ge=-180, le=180, description="[deg] WGS84 longitude, east positive")
    altitude: float | None = Field(default=None, ge=-500, le=9000,
                                   description="[m] for pvlib's air pressure and clear-sky model; default: the mean "
                                   "DSM height")


class DsmSource(_Model):
    """The digital surface model raster."""

    path: Path = Field(description="the DSM raster file (any GDAL format)")
    band: int | None = Field(default=None, ge=1, description="1-based band; required for multi-band rasters")


class Period(_Model):
    """A simulated period, sampled at interval midpoints."""

    start: pd.Timestamp = Field(description="first instant, inclusive (ISO 8601, e.g. 2026-06-01T00:00:00Z; "
                                "without a UTC offset it is in period.timezone)")
    end: pd.Timestamp = Field(description="end of the period, exclusive (ISO 8601)")
    step: pd.Timedelta = Field(description="interval length with a unit (30min, 1h, ...), at least 1s; each "
                               "interval is represented by the sun at its midpoint; at most 1,000,000 steps")
    timezone: str = Field(default="UTC", description="IANA zone (Europe/London) of a start or end given without "
                          "a UTC offset")

    @field_validator("start", "end", mode="before")
    @classmethod
    def _parse_time(cls, v: Any) -> pd.Timestamp:
        hint = "an ISO 8601 date/time like '2026-06-01' or '2026-06-01T12:00:00Z'"
        if isinstance(v, (date, str, pd.Timestamp)) and not isinstance(v, bool):
            try:
                t = pd.Timestamp(v)
            except (ValueError, TypeError, OverflowError) as exc:
                raise ValueError(f"not {hint}: {v!r}") from exc
            if not pd.isna(t):
                return t
        raise ValueError(f"not {hint}: {v!r}")

    @field_validator("step", mode="before")
    @classmethod
    def _parse_step(cls, v: Any) -> pd.Timedelta:
        hint = "a duration with a unit like '1h', '30min', '15min'"
        if isinstance(v, (bool, int, float)):
            raise ValueError(f"needs a unit: {hint}, got the bare number {v!r}")
        try:
            td = pd.Timedelta(str(v)) if not isinstance(v, pd.Timedelta) else v
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"not {hint}: {v!r}") from exc
        if pd.isna(td) or td <= pd.Timedelta(0):
            raise ValueError(f"must be > 0, got {v!r}")
        if td < pd.Timedelta(seconds=1):
            raise ValueError(f"must be at least 1s, got {v!r}")
        return td

    @field_validator("timezone")
    @classmethod
    def _check_tz(cls, v: str) -> str:
        try:
            pd.Timestamp("2000-01-01").tz_localize(v)
        except Exception as exc:  # pytz / zoneinfo raise different types
            raise ValueError(f"unknown timezone {v!r} (use an IANA name like 'Europe/London' or 'UTC')") from exc
        return v

    @model_validator(mode="after")
    def _utc_and_order(self) -> "Period":
        start, end = (self._to_utc(t, k) for t, k in ((self.start, "start"), (self.end, "end")))
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        if end <= start:
            raise ValueError(f"end ({end}) must be after start ({start})")
        if end - start < self.step:
            raise ValueError(f"the period from {start} to {end} is shorter than one step ({duration_text(self.step)}): "
                             "no sun position to simulate; make end later or step shorter")
        n = (end - start) / self.step
        if n > MAX_STEPS:
            raise ValueError(f"{int(n):,} steps of {duration_text(self.step)} from start to end, more than {MAX_STEPS:,}; "
                             "use a longer step or a shorter period")
        return self

    def _to_utc(self, t: pd.Timestamp, key: str) -> pd.Timestamp:
        if t.tzinfo is None:
            try:
                t = t.tz_localize(self.timezone, nonexistent="raise", ambiguous="raise")
            except Exception as exc:  # pytz NonExistentTimeError / AmbiguousTimeError, zoneinfo ValueError
                raise ValueError(f"{key}: {t} does not exist or is ambiguous in {self.timezone} (a clock change); "
                                 f"give a UTC offset, e.g. '{t.isoformat()}+00:00'") from exc
        try:
            return t.tz_convert("UTC")
        except Exception as exc:  # out of pandas' datetime range after the conversion
            raise ValueError(f"{key}: {t} is out of range") from exc


class SunPosition(_Model):
    """A design-sun position."""

    azimuth: float = Field(ge=0, le=360, description="[deg] clockwise from true north")
    elevation: float = Field(gt=0, le=90, description="[deg] above the horizon")
    hours: float = Field(default=1.0, gt=0, le=8784, description="[h] duration this position stands for")
    dni: float = Field(default=1000.0, ge=0, le=1500, description="[W m-2] direct normal irradiance (at most "
                       "about the solar constant, 1361)")
    dhi: float = Field(default=0.0, ge=0, le=1000, description="[W m-2] diffuse horizontal irradiance")


class DesignSun(_Model):
    positions: list[SunPosition] = Field(min_length=1, description="the design-sun positions, each rendered once")


#: region names of the ranking that ranking.areas may not take (ranking.csv, ranking_ground.csv)
RESERVED_REGIONS = ("all", "ground")
#: the physical effects a run can simulate (see :mod:`uhi_sim.effects`)
EffectName = Literal["direct", "transmission", "sky", "global", "reflected", "longwave", "surface_temperature", "tmrt",
                     "utci"]
#: the per-cell result variables (see :data:`uhi_sim.output.VARIABLES`)
VariableName = Literal["sun_hours", "direct_irradiation", "hot_hours_shaded", "transmitted_irradiation", "sky_view_factor",
                       "diffuse_irradiation", "global_irradiation", "reflected_irradiation", "longwave_in_mean",
                       "longwave_out_mean", "surface_temperature_mean", "surface_temperature_max", "tmrt_mean",
                       "tmrt_max", "utci_mean", "utci_max", "heat_stress_hours"]


class Transmissivity(_Model):
    """How much of the beam (and of the sky) passes through tree canopy (effect ``transmission``).

    Defaults are SOLWEIG's: 3 % in leaf (Lindberg & Grimmond 2011), 50 % out of leaf, leaves on
    after day 100 and before day 300 of the year. Faces whose OBJ material is a trunk material are
    opaque; every other tree face (and every canopy-raster face) is canopy.
    """

    leaf_on: float = Field(default=0.03, ge=0, le=1, description="[1] canopy transmissivity in leaf")
    leaf_off: float = Field(default=0.5, ge=0, le=1, description="[1] canopy transmissivity out of leaf")
    first_leaf_day: int = Field(default=100, ge=1, le=366,
                                description="[day of year] leaves are on after this day and before "
                                "last_leaf_day (SOLWEIG's rule; first > last wraps the year end)")
    last_leaf_day: int = Field(default=300, ge=1, le=366,
                               description="[day of year] leaves are on before this day")
    evergreen: bool = Field(default=False, description="always in leaf (conifers)")
    trunk_materials: tuple[str, ...] = Field(
        default=("dirt", "tree", "trunk", "bark", "wood"),
        description="OBJ material names (case-insensitive) of opaque tree parts: Kenney 'dirt', Quaternius 'Tree'")


class CanopyRaster(_Model):
    """A canopy height raster (SOLWEIG's CDSM) on the DSM's grid."""

    path: Path = Field(description="canopy height raster [m above ground] on the DSM's grid; nodata, negative "
                       "values and -3.4e38 mean no canopy")
    band: int | None = Field(default=None, ge=1, description="1-based band; required for multi-band rasters")
    trunk_fraction: float = Field(default=0.25, ge=0, lt=1,
                                  description="[1] trunk zone (open below the canopy) as a share of the height (SOLWEIG/UMEP default)")


class VectorFile(_Model):
    """A vector file and the layer of it to read: a path, or this mapping (like ``dsm``'s band)."""

    path: Path = Field(description="the file (the formats of the key above); a vector file (GeoJSON, GeoPackage, "
                       "Shapefile, FlatGeobuf, any format GDAL reads) is read in its own CRS")
    layer: str | None = Field(default=None, min_length=1,
                              description="the layer to read from a file with several (a GeoPackage's table); "
                              "required there")


def _path_or_mapping(v: Any) -> Any:
    """A plain path stands for ``{path: ...}`` (keys ``dsm``, ``cdsm`` and the vector files)."""
    return {"path": v} if isinstance(v, (str, Path)) else v


class TreePositions(_Model):
    """Trees given as positions plus one model (drawn with instancing by ``render.strategy: instanced``)."""

    positions: VectorFile = Field(
        description="CSV (.csv, .txt: columns x, y [m] or lon, lat [deg]; optional z [m], default the DSM under the "
        "trunk; height [m] or scale; rotation [deg] counter-clockwise about +z) or a vector file of points (GeoJSON, "
        "GeoPackage, Shapefile, FlatGeobuf) with the same attributes: a path, or {path, layer}")
    model: Path = Field(description="one Wavefront OBJ tree model drawn at every position, scaled by height / model height; "
                        "its pivot is the centre of its lowest vertices")
    up: Literal["y", "z"] = Field(default="y", description="the model's up axis")
    crs: str | None = Field(default=None, description="CRS of the positions' x, y (e.g. 'EPSG:4326', x = longitude); "
                            "default: the DSM's for CSV x, y, WGS84 for CSV lon, lat, a vector file's own CRS "
                            "(a GeoJSON without a 'crs' member: WGS84, RFC 7946)")

    @field_validator("positions", mode="before")
    @classmethod
    def _positions_str(cls, v: Any) -> Any:
        return _path_or_mapping(v)

    @field_validator("crs")
    @classmethod
    def _check_crs(cls, v: str | None) -> str | None:
        if v is None:
            return v


        try:
            parse_crs(v)
        except (CRSError, ValueError):
            raise ValueError(f"unknown CRS {v!r} (use an authority code like 'EPSG:4326' or 'EPSG:25832')") from None
        return v


class Configuration(_Model):
    """One tree configuration (scenario)."""

    name: str = Field(description="unique, file-safe (letters, digits, _ - .), becomes <name>.nc; a configuration "
                      "named baseline is what the ranking's changes are measured against")
    obj: list[Path] = Field(default_factory=list, description="Wavefront OBJ files in the DSM's CRS, z up [m], "
                            "merged into one mesh")
    cdsm: CanopyRaster | None = Field(
        default=None, description="a canopy height raster (SOLWEIG's CDSM): a path, or the mapping below")
    transmissivity: Transmissivity | None = Field(
        default=None, description="this configuration's own canopy transmissivity")
    trees: TreePositions | None = Field(default=None, description="trees as positions plus one model (combines "
                                        "with obj)")
    tree_count: int | None = Field(default=None, ge=0, le=100_000_000, description="its number of trees (the "
                                   "per-tree metrics divide by it); default: one per position of 'trees' plus one "
                                   "per object ('o' line) of each OBJ file, or one for a file without; a canopy "
                                   "raster counts none")

    @field_validator("cdsm", mode="before")
    @classmethod
    def _cdsm_str(cls, v: Any) -> Any:
        return _path_or_mapping(v)

    @field_validator("name")
    @classmethod
    def _safe(cls, v: str) -> str:
        if not SAFE_NAME.match(v):
            raise ValueError(
                f"{v!r} is not file-safe: use letters, digits, '_', '-', '.' (not first), at most 100 characters"
            )
        return v


class Mesh(_Model):
    """How the DSM raster becomes triangles."""

    wall_angle: float = Field(
        default=75.0, gt=0, lt=90,
        description="[deg] neighbouring cells whose height difference exceeds cell_size*tan(wall_angle) "
        "are separated by a vertical wall; below it the surface is continuous",
    )


#: [cells] the smallest spatial tile side (config key ``render.tile.size``): below it a tile's halo and
#: its per-tile costs (the DSM window read, its mesh, the upload) outweigh its own cells
MIN_TILE_CELLS = 50


class Tiling(_Model):
    """Spatial tiles (config key ``render.tile``): the DSM in square windows, each rendered with a halo."""

    size: int = Field(default=1000, ge=MIN_TILE_CELLS, le=100_000,
                      description="[cells] side of a tile (its own cells; results are written for those only)")
    halo: Literal["auto"] | int = Field(
        default="auto", description="[cells] the ring of neighbouring cells each tile renders around its own: "
        "auto = (highest surface in the ring - lowest of the tile) / tan(lowest rendered elevation), capped by "
        "max_halo; or a number of cells")
    max_halo: float = Field(default=500.0, gt=0, le=100_000,
                            description="[m] cap of the auto halo; shadows longer than this are cut (a warning "
                            "names the hours)")

    @field_validator("halo")
    @classmethod
    def _halo_cells(cls, v: Any) -> Any:
        if isinstance(v, int) and v < 0:
            raise ValueError(f"{v} is not a number of cells (0 or more, or 'auto')")
        return v


class Render(_Model):
    """How the sun views are rendered."""

    pixel_size: float = Field(default=0.5, ge=1e-4, le=1000, description="[m] ground size of a sun-view pixel")
    max_tile: int = Field(default=4096, ge=64, le=16384, description="[px] largest render target side; larger views are tiled")
    max_pixels: float = Field(default=2.0e9, gt=0, description="[px] refuse sun views larger than this (a pixel_size too small for the scene)")
    refine: int = Field(
        default=4, ge=1, le=16,
        description="faces whose values are written (the DSM's top faces; every face with output.faces) "
        "that are smaller than refine_below pixels are counted again in a view with pixels this many times "
        "smaller, rendered only around them; 1 = off",
    )
    refine_below: float = Field(
        default=1.0, ge=0,
        description="[px] a sun-facing face whose projection covers fewer pixels than this is refined",
    )
    sun_bin: float = Field(
        default=0.0, ge=0, le=10,
        description="[deg] angular size of the sky bins sun steps are grouped into: every bin is rendered once, "
        "at the mean direction of its steps, and each step keeps its own incidence angle and weights (no step "
        "is rendered more than sun_bin from its own direction); 0 = off, one render per step",
    )
    strategy: Literal["orphan", "subdata", "reload", "instanced", "persistent"] = Field(
        default="orphan",
        description="how tree configurations reach the GPU: orphan (static DSM buffers + orphaned tree "
        "buffers), subdata (one buffer per component sized for DSM + largest configuration), reload "
        "(everything rebuilt per configuration), instanced (one model + per-tree transforms), persistent "
        "(tree buffers mapped once, persistent and coherent, sized for the largest configuration, written "
        "in place)")
    order: Literal["configuration-major", "time-major"] = Field(
        default="configuration-major",
        description="configuration-major: each configuration loaded once, every sun position rendered "
        "(the paper's Algorithm 2); time-major: every configuration per sun position (Algorithm 1)")
    share_static: bool = Field(
        default=False,
        description="time-major only: render the DSM once per sun position and draw each configuration "
        "over a copy of its depth and index buffers (all configurations stay on the GPU)")
    capacity: Path | None = Field(
        default=None,
        description="subdata, persistent: sidecar CSV (columns name, vertices, faces) giving each "
        "configuration's size; "
        "default: a metadata pass over the configurations")
    tile: Tiling | None = Field(default=None, description="split the DSM into spatial tiles with shadow halos "
                                "(a city that does not fit one process); default: one piece")

    @model_validator(mode="after")
    def _combination(self) -> "Render":
        if self.share_static and self.order != "time-major":
            raise ValueError("share_static: needs order: time-major (the DSM is drawn once per sun position "
                             "for all configurations)")
        if self.share_static and not strategy_class(self.strategy).keeps_resident:
            resident = [name for name, cls in STRATEGIES.items() if cls.keeps_resident]
            raise ValueError(f"share_static: keeps every configuration on the GPU; use strategy "
                             f"{' or '.join(resident)}, not {self.strategy!r}")
        return self


#: the tags of a key that takes a vector file or a list (``output.points``): parts of pydantic's error
#: locations that are no key (spaces: never a config key)
_FILE, _LIST = "vector file", "list of points"


def _file_or_list(v: Any) -> str:
    """Which member of ``output.points``' union validates ``v``: only that one reports errors."""
    return _LIST if isinstance(v, (list, tuple)) else _FILE


class Output(_Model):
    """Where the results go and what they hold."""

    dir: Path | None = Field(default=None, description="results folder; default: <config folder>/outputs/<name>")

    @field_validator("dir", mode="before")
    @classmethod
    def _not_empty(cls, v: Any) -> Any:
        if isinstance(v, str) and not v.strip():
            raise ValueError("is empty: give a folder, or leave the key out for <config folder>/outputs/<name> "
                             "(an empty path would write into whatever folder uhi-sim runs from)")
        return v
    faces: bool = Field(default=False, description="also write per-face results (face dimension); every face is "
                        "then counted and refined, the trees' too, which is slower")
    maps: bool = Field(default=True, description="write PNG maps (maps.png) and the ranking as bars (ranking.png)")
    variables: list[VariableName] | None = Field(
        default=None, description="write only these variables (they also turn on the effects they need)")
    points: Annotated[Annotated[VectorFile, Tag(_FILE)] | Annotated[list[PointSpec], Tag(_LIST)],
                      Discriminator(_file_or_list)] | None = Field(
        default=None, description="thermal effects: time series at these points (a vector file of points with a "
        "'name' attribute: a path, or {path, layer}; or a list of {name, x, y} in the DSM's CRS), written into each "
        "configuration's NetCDF")
    height: float = Field(default=1.1, gt=0, le=100, description="[m] height of the points above the ground under them")
    daily: bool = Field(default=False, description="thermal effects: also write daily means and maxima (dimension day)")

    @field_validator("points", mode="before")
    @classmethod
    def _points_str(cls, v: Any) -> Any:
        return _path_or_mapping(v)

    @field_validator("points")
    @classmethod
    def _unique_points(cls, v: Any) -> Any:
        if isinstance(v, list):
            if not v:
                raise ValueError("give at least one point, or leave 'points' out")
            names = [p.name for p in v]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ValueError(f"duplicate point name {dup[0]!r}; names must be unique")
        return v


class PointSpec(_Model):
    """A point where the thermal effects write time series (``output.points``)."""

    name: str = Field(min_length=1, description="the point's name (coordinate point_name)")
    x: float = Field(description="[m] x in the DSM's CRS")
    y: float = Field(description="[m] y in the DSM's CRS")


class Ranking(_Model):
    """What the ranking compares, besides the mean over every valid cell."""

    areas: dict[str, VectorFile] = Field(
        default_factory=dict,
        description="named areas of interest, each ranked on its own (ranking_<name>.csv) and outlined on the maps: "
        "polygons in a vector file (holes kept; in its own CRS; a path, or {path, layer}) or a mask raster on the "
        "DSM's grid (non-zero = inside); a cell is inside when its centre is; areas change no result file")

    @field_validator("areas", mode="before")
    @classmethod
    def _areas_str(cls, v: Any) -> Any:
        return {k: _path_or_mapping(f) for k, f in v.items()} if isinstance(v, dict) else v

    metric: str | None = Field(
        default=None, description="what the configurations are ranked by (uhi-sim rank --help lists the metrics); "
        "default: strong_heat_stress_hours with utci, tmrt_mean with tmrt, surface_temperature_mean with the "
        "thermal effects, else direct_mean; every region (all cells, ground, each area) is ranked by it")
    hot_hours: tuple[float, float] = Field(
        default=HOT_HOURS, description="[h] [start, end) of the daily hot hours in local apparent solar time (12 = "
        "solar noon): the window of the result variable hot_hours_shaded and the metric hot_shade_area")
    ground_tolerance: float = Field(
        default=GROUND_TOLERANCE, gt=0, le=100, description="[m] with a dem, the region 'ground' (ranking_ground.csv) "
        "is the cells whose DSM is within this of the DEM: kerbs, steps, grass and the two surveys' noise stay, "
        "cars, walls, crowns and roofs do not (SOLWEIG's building mask: 2)")

    @field_validator("areas")
    @classmethod
    def _safe_names(cls, v: dict[str, VectorFile]) -> dict[str, VectorFile]:
        for name in v:
            Configuration._safe(name)  # the name is part of a file name
            if name in RESERVED_REGIONS:
                raise ValueError(f"{name!r} is the name of a built-in region ({', '.join(RESERVED_REGIONS)}); "
                                 "name the area otherwise")
        return v

    @field_validator("metric")
    @classmethod
    def _known_metric(cls, v: str | None) -> str | None:
        if v is not None:
            try:
                metric_named(v)
            except KeyError as exc:
                raise ValueError(exc.args[0]) from None
        return v

    @field_validator("hot_hours")
    @classmethod
    def _window(cls, v: tuple[float, float]) -> tuple[float, float]:
        start, end = v
        if not (0 <= start < end <= 24):
            raise ValueError(f"give [start, end] hours of solar time with 0 <= start < end <= 24 (got [{start:g}, "
                             f"{end:g}])")
        return v


class Sky(_Model):
    """The isotropic sky (effect ``sky``)."""

    directions: int = Field(default=145, ge=4, le=4096,
                            description="hemisphere directions rendered for the sky view factor (accuracy knob): "
                            "equal-solid-angle cells in equal-elevation bands, like SOLWEIG's patches")


def _one_of(name: str, choices, what: str) -> str:
    """``name`` if it is one of ``choices`` (a registry of named models), else the error listing them."""
    if name not in choices:
        raise ValueError(f"unknown {what} {name!r}; choose one of {', '.join(choices)}")
    return name


class Irradiance(_Model):
    """Where the sun's and the sky's radiation (and, for the thermal effects, the air) come from."""

    model: Literal["clearsky", "weather"] = Field(
        default="clearsky", description="'clearsky' (pvlib Ineichen) or 'weather' (an EPW or a UMEP/SUEWS met file)")
    file: Path | None = Field(default=None, description="weather file for model 'weather': EPW (record hour h = mean over "
                              "[h-1, h) local standard time; the file's year is ignored, 29 February reuses 28 February) "
                              "or UMEP/SUEWS met file (a row stamped it:imin covers the hour before; its years count)")
    timezone: str | float | None = Field(
        default=None, description="UMEP met files: the file's time zone, an IANA name (Europe/Stockholm) or hours from "
        "UTC (1); the file holds none")
    decomposition: str = Field(
        default="reindl", description="model splitting global shortwave into beam and diffuse where the file gives only "
        "global (UMEP Kdn without Kdiff/Kdir): reindl (SOLWEIG's) or one of pvlib's")
    sunshine_threshold: float = Field(
        default=120.0, ge=0, description="[W m-2] weather: a step counts as sunshine when DNI >= this (WMO)")

    @field_validator("decomposition")
    @classmethod
    def _known_decomposition(cls, v: str) -> str:
        return _one_of(v, DECOMPOSITIONS, "decomposition model")

    @model_validator(mode="after")
    def _file_for_weather(self) -> "Irradiance":
        if self.model == "weather" and self.file is None:
            raise ValueError("model 'weather' needs 'file: <weather file>.epw'")
        if self.model == "clearsky" and self.file is not None:
            raise ValueError("'file' is only read with model 'weather' (got model 'clearsky')")
        return self


class Longwave(_Model):
    """The sky's longwave where the weather file has none (EPW field 12, UMEP ldown)."""

    sky_model: str = Field(default="prata", description="clear-sky emissivity model: prata (SOLWEIG's), brutsaert, "
                           "swinbank or idso")
    sky_distribution: Literal["anisotropic", "isotropic"] = Field(
        default="anisotropic", description="how the sky's longwave spreads over the sky vault: growing toward the "
        "horizon (Martin & Berdahl 1984, SOLWEIG's anisotropic sky) or the same from every direction")
    cloud: Literal["solweig", "crawford_duchon"] = Field(
        default="solweig", description="cloud fraction from the shortwave: SOLWEIG's clearness index (Lindberg et al. "
        "2008) or Crawford & Duchon (1999) against pvlib's clear sky, while the sun is at least 10 deg high; the night "
        "takes the mean of the daylight before it")

    @field_validator("sky_model")
    @classmethod
    def _known_model(cls, v: str) -> str:
        return _one_of(v, SKY_MODELS, "sky longwave model")


class MaterialOverride(_Model):
    """A surface material's properties, each optional: what is given replaces the default."""

    albedo: float | None = Field(default=None, ge=0, le=1, description="[1] shortwave albedo")
    emissivity: float | None = Field(default=None, gt=0, le=1, description="[1] longwave emissivity")
    conductivity: float | None = Field(default=None, gt=0, le=500, description="[W m-1 K-1] thermal conductivity")
    heat_capacity: float | None = Field(default=None, gt=0, le=1e8, description="[J m-3 K-1] volumetric heat capacity")
    depth: float | None = Field(default=None, gt=0, le=50, description="[m] depth of the conduction column (roofs "
                                "and walls: their thickness to the indoor side; ground: to the zero-flux foot)")
    n_layers: int | None = Field(default=None, ge=1, le=64, description="layers of the column, thinner near the surface")
    layers: list[float] | None = Field(default=None, min_length=1, description="[m] explicit layer thicknesses, top "
                                       "first (their sum is the depth)")
    inner_temperature: float | None = Field(default=None, ge=-10, le=60, description="[degC] roofs and walls: the "
                                            "indoor air; water: a fixed surface temperature")


class Thermal(_Model):
    """The surfaces' energy balance (effects reflected, longwave, surface_temperature)."""

    spinup_days: int = Field(default=3, ge=0, le=60, description="days simulated before the period so that the "
                             "materials' temperatures forget their start (accelerated: see docs/method.md); default "
                             "measured on the thermal demo: no longer one changes any face by more than 0.1 K "
                             "(python -m benchmarks.spinup, docs/accuracy.md); where the weather file does not reach "
                             "back, the period's first day is repeated")
    parameters: Path | None = Field(default=None, description="SOLWEIG's parameters JSON (UMEP "
                                    "parametersforsolweig.json): albedo, emissivity and heat properties per land-cover "
                                    "class and for the walls; default: the built-in table (SOLWEIG's values)")
    default_material: int | str = Field(default=1, description="land-cover code or material name of every face "
                                        "where there is no 'landcover' raster (with a warning); 1: paved")
    materials: dict[int | str, MaterialOverride] = Field(
        default_factory=dict, description="per land-cover code (0-7, walls 99) or material name (Dark_asphalt, "
        "Walls, ...; see docs/method.md): properties replacing the defaults")


class RunConfig(_Model):
    """The whole validated run configuration (frozen)."""

    name: str = Field(description="run name (file-safe: letters, digits, _ - .)")
    dsm: DsmSource = Field(description="the digital surface model (terrain, buildings, existing vegetation): a "
                           "path, or the mapping below; a projected CRS in metres, north-up, square cells; its grid "
                           "is the output grid")
    site: Site | None = Field(default=None, description="where the sun is computed; default: the DSM's centre "
                              "(needed when the DSM has no CRS)")
    period: Period | None = Field(default=None, description="the simulated period [start, end), a sun position "
                                  "per step from pvlib; give period or sun")
    sun: DesignSun | None = Field(default=None, description="design-sun positions instead of a period")
    configurations: list[Configuration] = Field(min_length=1, description="the tree-planting scenarios compared")
    mesh: Mesh = Field(default=Mesh(), description="how the DSM raster becomes triangles")
    render: Render = Field(default=Render(), description="how the sun views are rendered")
    output: Output = Field(default=Output(), description="where the results go and what they hold")
    ranking: Ranking = Field(default=Ranking(), description="what the ranking compares, besides every valid cell")
    effects: list[EffectName] = Field(default_factory=lambda: ["direct"], min_length=1,
                                      description="physical effects to simulate (see docs/method.md)")
    transmissivity: Transmissivity = Field(default=Transmissivity(),
                                           description="canopy transmissivity (effect transmission); a "
                                           "configuration may override it")
    sky: Sky = Field(default=Sky(), description="the isotropic sky (effect sky)")
    irradiance: Irradiance = Field(default=Irradiance(), description="where DNI and DHI come from")
    thermal: Thermal = Field(default=Thermal(), description="the surfaces' energy balance (thermal effects)")
    longwave: Longwave = Field(default=Longwave(), description="the sky's longwave (thermal effects)")
    landcover: Path | None = Field(default=None, description="UMEP land-cover raster on the DSM's grid (0 cobble stone, 1 "
                                   "paved, 2 buildings, 3 evergreen, 4 deciduous trees, 5 grass, 6 bare soil, 7 water): "
                                   "each face's material for the thermal effects")
    dem: Path | None = Field(default=None, description="ground heights [m] on the DSM's grid (DSM without buildings): "
                             "the ground under output.points")
    #: folder of the config file; relative paths were resolved against it
    base_dir: Path = Path(".")
    #: the config file's name, for messages (not a key, not hashed)
    _source: str = PrivateAttr(default="<config>")

    @property
    def source(self) -> str:
        """The config file (or ``<config>``), for messages that name a key."""
        return self._source

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        return Configuration._safe(v)

    @field_validator("dsm", mode="before")
    @classmethod
    def _dsm_str(cls, v: Any) -> Any:
        return _path_or_mapping(v)

    @model_validator(mode="after")
    def _checks(self) -> "RunConfig":
        if (self.period is None) == (self.sun is None):
            raise ValueError("give exactly one of 'period' (a sun path from pvlib) or 'sun' (design-sun positions)")
        seen: dict[str, str] = {}
        for i, c in enumerate(self.configurations):
            key = c.name.casefold()  # the result files <name>.nc must differ on case-insensitive disks too
            if key in seen:
                same = "" if seen[key] == c.name else f" (same file name as {seen[key]!r} on case-insensitive disks)"
                raise ValueError(f"configurations[{i}].name: duplicate configuration name {c.name!r}{same}; "
                                 "names must be unique")
            seen[key] = c.name
        fx = resolve_effects(self.effects, self.output.variables)
        if self.ranking.metric is not None:  # before any render: a metric of variables the run writes
            written = set(fx.variables) - ({"hot_hours_shaded"} if self.period is None else set())
            missing = [v for v in metric_named(self.ranking.metric).needs if v not in written]
            if missing:
                raise ValueError(f"ranking.metric: {self.ranking.metric!r} needs the variable {missing[0]!r}, which "
                                 "this run does not write (see effects, output.variables"
                                 + (", and a period for the hot hours)" if missing[0] == "hot_hours_shaded" else ")"))
        thermal = [e for e in fx.asked + fx.ordered if e in THERMAL]  # what was asked for first
        if thermal and self.irradiance.model != "weather":
            raise ValueError(f"irradiance.model: the thermal effect {thermal[0]!r} needs air temperature and humidity: "
                             "use model 'weather' with an EPW or UMEP met file (clear sky has no air)")
        if thermal and self.period is None:
            raise ValueError(f"period: the thermal effect {thermal[0]!r} steps temperatures through time and needs a "
                             "'period' (design-sun positions have no time order)")
        if "utci" in fx.effects and importlib.util.find_spec("pythermalcomfort") is None:
            raise ValueError("effects: 'utci' needs the package pythermalcomfort: pip install 'uhi-sim[heat]' (or drop "
                             "'utci', and the utci variables, for Tmrt alone)")
        if self.irradiance.model == "weather" and self.period is None:
            raise ValueError("irradiance.model: 'weather' needs a 'period' "
                             "(design-sun positions carry their own dni/dhi)")
        return self

    @property
    def output_dir(self) -> Path:
        return self.output.dir if self.output.dir is not None else self.base_dir / "outputs" / self.name

    def transmissivity_for(self, conf: Configuration) -> Transmissivity:
        """The run's ``transmissivity`` with configuration ``conf``'s own overrides applied."""
        own = conf.transmissivity
        if own is None:
            return self.transmissivity
        return self.transmissivity.model_copy(update={k: getattr(own, k) for k in own.model_fields_set})


# ----------------------------------------------------------------------------------------------
# loading


#: RunConfig fields that are not configuration keys
_INTERNAL = ("base_dir",)


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _known_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """The valid keys of the model at ``loc`` (for "did you mean")."""
    cur: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = cur.model_fields.get(part) if hasattr(cur, "model_fields") else None
        if field is None:
            return []
        ann = field.annotation
        cur = _first_model(ann)
        if cur is None:
            return []
    return [k for k in cur.model_fields if k not in _INTERNAL] if hasattr(cur, "model_fields") else []


def _first_model(ann: Any) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        m = _first_model(arg)
        if m is not None:
            return m
    return None


def _format_error(err: dict[str, Any], source: str) -> str:
    loc = tuple(p for p in err.get("loc", ()) if p not in (_FILE, _LIST))
    where = _loc(loc)
    if err["type"] == "extra_forbidden":
        key = str(loc[-1])
        valid = _known_keys(RunConfig, loc)
        hint = difflib.get_close_matches(key, valid, n=1)
        msg = f"{source}: unknown key '{where}'"
        if hint:
            msg += f" (did you mean '{hint[0]}'?)"
        if valid:
            msg += f"; valid keys here: {', '.join(valid)}"
        return msg
    if err["type"] == "missing":
        return f"{source}: missing required key '{where}'"
    if err["type"] == "literal_error" and isinstance(err.get("input"), str):
        choices = re.findall(r"'([^']*)'", str((err.get("ctx") or {}).get("expected", "")))
        hint = difflib.get_close_matches(err["input"], choices, n=1)
        if hint:
            text = err.get("msg", "invalid value")
            return f"{source}: {where}: {text} (got {err['input']!r}; did you mean {hint[0]!r}?)"
    text = err.get("msg", "invalid value").removeprefix("Value error, ")
    text = re.sub(r"a valid dictionary or instance of \w+", "a mapping of keys ({key: value, ...})", text)
    text = text.replace("Input is not a valid path for <class 'pathlib.Path'>", "Input should be a file path (text)")
    value = err.get("input")
    shown = "" if isinstance(value, (dict, list)) or value is None else f" (got {value!r})"
    if "(got" in text or "got " in text or (shown and re.search(rf"(^|[\s:]){re.escape(repr(value))}($|[\s),;])", text)):
        shown = ""  # the message shows the value already
    return f"{source}: {where}: {text}{shown}" if where else f"{source}: {text}"


def _resolve_paths(data: dict[str, Any], base: Path) -> None:
    def res(p: Any) -> Any:
        if isinstance(p, str) and p:
            q = Path(p).expanduser()
            return os.path.normpath(q if q.is_absolute() else (base / q))
        return p

    def res_file(v: Any) -> Any:
        """A path, or the ``path`` of a ``{path, ...}`` mapping, resolved."""
        return {**v, "path": res(v["path"])} if isinstance(v, dict) and "path" in v else res(v)

    dsm = data.get("dsm")
    if isinstance(dsm, str):
        data["dsm"] = res(dsm)
    elif isinstance(dsm, dict) and "path" in dsm:
        dsm["path"] = res(dsm["path"])
    for conf in data.get("configurations") or []:
        if isinstance(conf, dict):
            for key in ("obj",):
                if isinstance(conf.get(key), list):
                    conf[key] = [res(p) for p in conf[key]]
                elif isinstance(conf.get(key), str):
                    conf[key] = [res(conf[key])]
            cdsm = conf.get("cdsm")
            if isinstance(cdsm, str):
                conf["cdsm"] = res(cdsm)
            elif isinstance(cdsm, dict) and "path" in cdsm:
                cdsm["path"] = res(cdsm["path"])
            trees = conf.get("trees")
            if isinstance(trees, dict):
                conf["trees"] = {k: (res(v) if k == "model" else res_file(v) if k == "positions" else v)
                                 for k, v in trees.items()}
    rnd = data.get("render")
    if isinstance(rnd, dict) and isinstance(rnd.get("capacity"), str):
        rnd = data["render"] = dict(rnd)
        rnd["capacity"] = res(rnd["capacity"])
    out = data.get("output")
    if isinstance(out, dict) and isinstance(out.get("dir"), str):
        out["dir"] = res(out["dir"])
    irr = data.get("irradiance")
    if isinstance(irr, dict) and isinstance(irr.get("file"), str):
        irr["file"] = res(irr["file"])
    for key in ("landcover", "dem"):
        if isinstance(data.get(key), str):
            data[key] = res(data[key])
    th = data.get("thermal")
    if isinstance(th, dict) and isinstance(th.get("parameters"), str):
        data["thermal"] = {**th, "parameters": res(th["parameters"])}
    if isinstance(out, dict) and "points" in out:
        out["points"] = res_file(out["points"])
    rk = data.get("ranking")
    if isinstance(rk, dict) and isinstance(rk.get("areas"), dict):
        data["ranking"] = {**rk, "areas": {k: res_file(v) for k, v in rk["areas"].items()}}


def parse_config(data: Any, base_dir: Path = Path("."), source: str = "<config>") -> RunConfig:
    """Validate a configuration mapping (as read from YAML).

    Parameters
    ----------
    data : mapping
        The parsed YAML document.
    base_dir : Path
        Folder that relative paths resolve against (the config file's folder).
    source : str
        Name used in error messages (the config file's path).

    Raises
    ------
    ConfigError
        One line naming the key and what would be valid.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the configuration must be a YAML mapping of keys (name, dsm, period, configurations, ...)")
    data = dict(data)
    for key in _INTERNAL:
        if key in data:
            raise ConfigError(f"{source}: unknown key '{key}'")
    bad = [k for k in data if not isinstance(k, str)]
    if bad:
        raise ConfigError(f"{source}: the key {bad[0]!r} is not a name (keys are words like 'name', 'dsm', 'period')")
    try:
        _resolve_paths(data, Path(base_dir))
    except (TypeError, ValueError, AttributeError):
        pass  # odd path values: pydantic reports them by key below
    data["base_dir"] = Path(base_dir)
    try:
        config = RunConfig.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        raise ConfigError(_format_error(errors[0], source)) from None
    config._source = source
    return config


class _Loader(yaml.SafeLoader):
    """Safe YAML without implicit timestamps (dates stay text for pandas; no datetime.date surprises)
    and with duplicate keys refused (PyYAML would silently keep the last one)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: set = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    dup = key in seen
                    seen.add(key)
                except TypeError:  # unhashable key: SafeLoader reports it
                    continue
                if dup:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (each key may appear once)", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:timestamp"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def load_config(path: str | Path) -> RunConfig:
    """Read and validate a YAML run configuration.

    Raises
    ------
    ConfigError
        For a missing or unparsable file, or an invalid key; the message names file:line or the key.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read config file as UTF-8 text ({exc})") from None
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}: {problem}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:  # a constructor on odd text
        raise ConfigError(f"{path}: invalid YAML value ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    return parse_config(data, base_dir=path.resolve().parent, source=str(path))
