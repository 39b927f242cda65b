"""YAML -> validated, frozen run configuration.

Every error is a :class:`~uhi_sim.errors.ConfigError` with one line that names the offending key
(``configurations[1].obj[0]``), the file and what would be valid. Relative paths resolve against the
config file's folder.
"""

from __future__ import annotations

import difflib
import os
import re
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, Literal

import pandas as pd
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from uhi_sim.errors import ConfigError

#: Configuration names become file names: letters, digits, '.', '_' and '-', not starting with '.'.
SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,99}$")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)


class Site(_Model):
    """Where the sun is computed. Optional when the DSM has a CRS (then: the DSM's centre)."""

    latitude: float = Field(ge=-90, le=90, description="[deg] north positive")
    longitude: float = Field(ge=-180, le=180, description="[deg] east positive")
    altitude: float | None = Field(default=None, description="[m] default: mean DSM height")


class DsmSource(_Model):
    """The digital surface model raster."""

    path: Path
    band: int | None = Field(default=None, ge=1, description="1-based band; required for multi-band rasters")


class Period(_Model):
    """A simulated period, sampled at interval midpoints."""

    start: pd.Timestamp
    end: pd.Timestamp
    step: pd.Timedelta
    timezone: str = Field(default="UTC", description="IANA zone for naive start/end; default UTC")

    @field_validator("start", "end", mode="before")
    @classmethod
    def _parse_time(cls, v: Any) -> pd.Timestamp:
        if isinstance(v, (datetime, str, pd.Timestamp)):
            try:
                return pd.Timestamp(v)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"not an ISO 8601 date/time: {v!r}") from exc
        raise ValueError(f"not an ISO 8601 date/time: {v!r}")

    @field_validator("step", mode="before")
    @classmethod
    def _parse_step(cls, v: Any) -> pd.Timedelta:
        try:
            td = pd.Timedelta(str(v)) if not isinstance(v, pd.Timedelta) else v
        except (ValueError, TypeError) as exc:
            raise ValueError(f"not a duration like '1h', '30min', '15min': {v!r}") from exc
        if pd.isna(td) or td <= pd.Timedelta(0):
            raise ValueError(f"must be > 0, got {v!r}")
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
        start, end = (self._to_utc(t) for t in (self.start, self.end))
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        if end <= start:
            raise ValueError(f"end ({end}) must be after start ({start})")
        return self

    def _to_utc(self, t: pd.Timestamp) -> pd.Timestamp:
        if t.tzinfo is None:
            t = t.tz_localize(self.timezone, nonexistent="raise", ambiguous="raise")
        return t.tz_convert("UTC")


class SunPosition(_Model):
    """A design-sun position."""

    azimuth: float = Field(ge=0, le=360, description="[deg] clockwise from true north")
    elevation: float = Field(gt=0, le=90, description="[deg] above the horizon")
    hours: float = Field(default=1.0, gt=0, description="[h] duration this position stands for")
    dni: float = Field(default=1000.0, ge=0, description="[W m-2] direct normal irradiance")
    dhi: float = Field(default=0.0, ge=0, description="[W m-2] diffuse horizontal irradiance")


class DesignSun(_Model):
    positions: list[SunPosition] = Field(min_length=1)


class TreePositions(_Model):
    """Trees given as positions plus one model (drawn with instancing by ``render.strategy: instanced``)."""

    positions: Path = Field(description="CSV (columns x, y [m], optional z [m], height [m] or scale, "
                            "rotation [deg] counter-clockwise about +z) or GeoJSON points")
    model: Path = Field(description="one Wavefront OBJ tree model; scaled by height / model height")
    up: Literal["y", "z"] = Field(default="y", description="the model's up axis")


class Configuration(_Model):
    """One tree configuration (scenario)."""

    name: str
    obj: list[Path] = Field(default_factory=list, description="Wavefront OBJ files, DSM CRS, z up [m]")
    trees: TreePositions | None = Field(default=None, description="instanced trees: positions + one model")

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


class Render(_Model):
    pixel_size: float = Field(default=0.5, gt=0, description="[m] ground size of a sun-view pixel")
    max_tile: int = Field(default=4096, ge=64, le=16384, description="[px] largest render target side; larger views are tiled")
    max_pixels: float = Field(default=2.0e9, gt=0, description="[px] refuse sun views larger than this")
    strategy: Literal["orphan", "subdata", "reload", "instanced"] = Field(
        default="orphan",
        description="how tree configurations reach the GPU: orphan (static DSM buffers + orphaned tree "
        "buffers), subdata (one buffer per component sized for DSM + largest configuration), reload "
        "(everything rebuilt per configuration), instanced (one model + per-tree transforms)")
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
        description="subdata: sidecar CSV (columns name, vertices, faces) giving each configuration's size; "
        "default: a metadata pass over the configurations")

    @model_validator(mode="after")
    def _combination(self) -> "Render":
        if self.share_static and self.order != "time-major":
            raise ValueError("share_static: needs order: time-major (the DSM is drawn once per sun position "
                             "for all configurations)")
        if self.share_static and self.strategy not in ("orphan", "instanced"):
            raise ValueError(f"share_static: keeps every configuration on the GPU; use strategy orphan or "
                             f"instanced, not {self.strategy!r}")
        return self


class Output(_Model):
    dir: Path | None = None
    faces: bool = Field(default=False, description="also write per-face results (face dimension)")
    maps: bool = Field(default=True, description="write PNG maps next to the NetCDF files")


class RunConfig(_Model):
    """The whole validated run configuration (frozen)."""

    name: str
    dsm: DsmSource
    site: Site | None = None
    period: Period | None = None
    sun: DesignSun | None = None
    configurations: list[Configuration] = Field(min_length=1)
    mesh: Mesh = Mesh()
    render: Render = Render()
    output: Output = Output()
    #: folder of the config file; relative paths were resolved against it
    base_dir: Path = Path(".")

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        return Configuration._safe(v)

    @field_validator("dsm", mode="before")
    @classmethod
    def _dsm_str(cls, v: Any) -> Any:
        return {"path": v} if isinstance(v, (str, Path)) else v

    @model_validator(mode="after")
    def _checks(self) -> "RunConfig":
        if (self.period is None) == (self.sun is None):
            raise ValueError("give exactly one of 'period' (a sun path from pvlib) or 'sun' (design-sun positions)")
        seen: set[str] = set()
        for i, c in enumerate(self.configurations):
            if c.name in seen:
                raise ValueError(f"configurations[{i}].name: duplicate configuration name {c.name!r}")
            seen.add(c.name)
        return self

    @property
    def output_dir(self) -> Path:
        return self.output.dir if self.output.dir is not None else self.base_dir / "outputs" / self.name


# ----------------------------------------------------------------------------------------------
# loading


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
    return [k for k in cur.model_fields if k != "base_dir"] if hasattr(cur, "model_fields") else []


def _first_model(ann: Any) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        m = _first_model(arg)
        if m is not None:
            return m
    return None


def _format_error(err: dict[str, Any], source: str) -> str:
    loc = tuple(err.get("loc", ()))
    where = _loc(loc) or "(top level)"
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
    text = err.get("msg", "invalid value")
    text = text.removeprefix("Value error, ")
    if err["type"] in ("literal_error", "enum"):
        text = f"{text}"
    value = err.get("input")
    shown = "" if isinstance(value, (dict, list)) or value is None else f" (got {value!r})"
    if "(got" in text:
        shown = ""
    return f"{source}: {where}: {text}{shown}"


def _resolve_paths(data: dict[str, Any], base: Path) -> None:
    def res(p: Any) -> Any:
        if isinstance(p, str) and p:
            q = Path(p).expanduser()
            return os.path.normpath(q if q.is_absolute() else (base / q))
        return p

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
            trees = conf.get("trees")
            if isinstance(trees, dict):
                conf["trees"] = {k: (res(v) if k in ("positions", "model") else v) for k, v in trees.items()}
    rnd = data.get("render")
    if isinstance(rnd, dict) and isinstance(rnd.get("capacity"), str):
        rnd = data["render"] = dict(rnd)
        rnd["capacity"] = res(rnd["capacity"])
    out = data.get("output")
    if isinstance(out, dict) and isinstance(out.get("dir"), str):
        out["dir"] = res(out["dir"])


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
    if "base_dir" in data:
        raise ConfigError(f"{source}: unknown key 'base_dir'")
    _resolve_paths(data, Path(base_dir))
    data["base_dir"] = Path(base_dir)
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        raise ConfigError(_format_error(errors[0], source)) from None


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
        raise ConfigError(f"{path}: cannot read config file ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}: {problem}") from None
    return parse_config(data, base_dir=path.resolve().parent, source=str(path))
