"""Provenance: what a result was made from (the input hashes) and which results a resumed run keeps.

A result file records the sha256 of everything that changes its values (:func:`input_hashes`, the
``input_hash`` attribute) and, apart from it, the sha256 of what makes results comparable: the scene
(``scene_digest``: the DSM's bytes and so its grid, the site, the period, the effects and every
setting that changes values, the weather file; not the configuration's own trees). ``uhi-sim run
--resume`` keeps exactly the results whose recorded hash equals the current one and whose data
checksum holds (:func:`plan_resume`), so results from different inputs are never mixed into one run,
and ``uhi-sim rank`` ranks only results of one scene together.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import xarray as xr

from uhi_sim import __version__
from uhi_sim.config import Configuration, RunConfig, VectorFile
from uhi_sim.effects import THERMAL, EffectSet
from uhi_sim.runfolder import damage
from uhi_sim.scene.obj import material_libraries


def _file_digest(path: Path, h: "hashlib._Hash") -> None:
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)


def relative_path(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (a run's config folder, ``RunConfig.base_dir``), with ``/`` separators:
    what result attributes record, so that a project moved as a whole keeps its provenance."""
    try:
        return Path(os.path.relpath(path, base)).as_posix()
    except ValueError:  # another drive (Windows): no relative path exists
        return Path(path).as_posix()


@functools.lru_cache(maxsize=256)
def _sha256_of(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    _file_digest(Path(path), h)
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    """The sha256 (hex) of a file's bytes, read once per run for its many configurations (cached by
    path, size and modification time)."""
    st = os.stat(path)
    return _sha256_of(os.path.abspath(path), st.st_size, st.st_mtime_ns)


def input_files(config: RunConfig, conf: Configuration, fx: EffectSet) -> dict[str, str]:
    """The result attributes that name the files a configuration's result was made from, each path
    relative to the config's folder (:func:`relative_path`) beside its sha256 (:func:`file_sha256`).

    ``dsm``; ``tree_files`` (the OBJ files, ``, ``-separated) or, for a configuration with no
    trees at all, ``(none)``; ``tree_positions`` and ``tree_model`` (trees given as positions plus a
    model); ``canopy_raster``; ``irradiance_file`` (a weather file); with the thermal effects
    ``landcover``, ``dem``, ``thermal_parameters`` and ``points_file`` (``output.points`` given as a
    file), where given. Each ``<name>`` has its ``<name>_sha256`` (for ``tree_files``: one per file), and
    a layer of a vector file its ``<name>_layer``.
    """
    base = config.base_dir
    named: list[tuple[str, list[Path]]] = [("dsm", [config.dsm.path])]
    if conf.obj:
        named.append(("tree_files", list(conf.obj)))
    layers: dict[str, str] = {}
    if conf.trees is not None:
        pos = conf.trees.positions
        if isinstance(pos, VectorFile):
            pos, layer = pos.path, pos.layer
            if layer is not None:
                layers["tree_positions_layer"] = layer
        named += [("tree_positions", [pos]), ("tree_model", [conf.trees.model])]
    if conf.cdsm is not None:
        named.append(("canopy_raster", [conf.cdsm.path]))
    if config.irradiance.file is not None:
        named.append(("irradiance_file", [config.irradiance.file]))
    if fx.effects & THERMAL:
        points = config.output.points
        if isinstance(points, VectorFile):
            if points.layer is not None:
                layers["points_file_layer"] = points.layer
            points = points.path
        for key, p in (("landcover", config.landcover), ("dem", config.dem),
                       ("thermal_parameters", config.thermal.parameters),
                       ("points_file", points if isinstance(points, Path) else None)):
            if p is not None:
                named.append((key, [p]))
    out: dict[str, str] = {}
    for key, paths in named:
        out[key] = ", ".join(relative_path(p, base) for p in paths)
        out[f"{key}_sha256"] = ", ".join(file_sha256(p) for p in paths)
    if not (conf.obj or conf.trees or conf.cdsm):
        out["tree_files"] = "(none)"
    out.update(layers)
    return out


def scene_hash(config: RunConfig, fx: EffectSet) -> "hashlib._Hash":
    """The sha256 of the scene every configuration of a run shares (its hex digest: the ``scene_digest``
    attribute): the software version, every setting that changes values (see :func:`input_hashes`), the
    site as configured, the DSM's and the weather file's bytes."""
    common = hashlib.sha256()
    common.update(__version__.encode())
    settings = config.model_dump(mode="json", exclude={"configurations", "output", "ranking", "base_dir", "name",
                                                       "effects"})
    settings.get("dsm", {}).pop("path", None)
    settings["output_faces"] = config.output.faces  # changes what the file holds
    settings["effects"] = sorted(fx.effects)
    settings["variables"] = list(fx.variables)
    if "transmission" not in fx:
        settings.pop("transmissivity")
    if "sky" not in fx:
        settings.pop("sky")
    if settings["irradiance"].pop("file", None) is not None:
        _file_digest(config.irradiance.file, common)
    irr = settings["irradiance"]
    if irr.pop("timezone", None) is None:  # an EPW file (or clear sky): no decomposition either
        irr.pop("decomposition", None)
    else:
        irr["timezone"] = config.irradiance.timezone
    thermal = {k: settings.pop(k, None) for k in ("thermal", "longwave", "landcover", "dem")}
    if fx.effects & THERMAL:  # only a thermal run reads them: other runs keep their hashes
        for key in ("landcover", "dem"):
            if thermal.pop(key) is not None:
                _file_digest(getattr(config, key), common)
                thermal[key] = True
        if thermal["thermal"].pop("parameters", None) is not None:
            _file_digest(config.thermal.parameters, common)
        points = config.output.points
        if isinstance(points, VectorFile):
            _file_digest(points.path, common)
            if points.layer is not None:
                thermal["points_layer"] = points.layer
        elif points is not None:
            thermal["points"] = [p.model_dump(mode="json") for p in points]
        thermal.update(height=config.output.height, daily=config.output.daily)
        settings.update(thermal)
    if config.dem is not None:  # the ranking's region 'ground' is written into every result
        if not fx.effects & THERMAL:
            _file_digest(config.dem, common)
        settings["ground_tolerance"] = config.ranking.ground_tolerance
    if "direct" in fx and config.period is not None:  # the window of hot_hours_shaded
        settings["hot_hours"] = list(config.ranking.hot_hours)
    for key in ("strategy", "order", "share_static", "capacity"):  # how, not what: every choice gives the same values
        settings.get("render", {}).pop(key, None)
    if not config.render.sun_bin:  # off: the values (and so the hash) of a config without the key
        settings.get("render", {}).pop("sun_bin", None)
    common.update(json.dumps(settings, sort_keys=True, default=str).encode())
    _file_digest(config.dsm.path, common)
    return common


def input_hashes(config: RunConfig, fx: EffectSet, scene: "hashlib._Hash | None" = None
                 ) -> tuple[dict[str, str], dict[str, str]]:
    """(result hash, geometry key) per configuration.

    The result hash covers the software version, every setting that changes values (the effects and
    variables, the settings of the effects computed; not the buffer strategy or loop order, which give
    identical values), the DSM's and the weather file's bytes and the configuration's OBJ,
    tree-position, tree-model and canopy-raster bytes; the geometry key covers only the configuration's
    tree geometry (OBJ bytes, positions + model, canopy raster bytes and trunk fraction): configurations
    with the same key are rendered once. ``fx``: the run's effects (:func:`uhi_sim.effects.resolve`);
    ``scene``: its :func:`scene_hash` when already computed.
    """
    common = scene if scene is not None else scene_hash(config, fx)
    out, keys = {}, {}
    for c in config.configurations:
        g = hashlib.sha256()
        paths = list(c.obj) + ([c.trees.positions.path, c.trees.model] if c.trees is not None else [])
        for p in paths:
            fh = hashlib.sha256()
            _file_digest(p, fh)
            for lib in material_libraries(p):  # the materials the OBJ names are part of its content
                fh.update(lib.name.encode())
                _file_digest(lib, fh)
            g.update(fh.digest())
        if c.cdsm is not None:
            fh = hashlib.sha256()
            _file_digest(c.cdsm.path, fh)
            g.update(b"cdsm" + fh.digest())
            g.update(json.dumps([c.cdsm.band, c.cdsm.trunk_fraction]).encode())
        if c.trees is not None:
            g.update(f"trees up={c.trees.up}".encode())
            if c.trees.crs is not None:
                g.update(f"crs={c.trees.crs}".encode())
            if c.trees.positions.layer is not None:
                g.update(f"layer={c.trees.positions.layer}".encode())
        keys[c.name] = g.hexdigest()
        h = common.copy()
        h.update(g.digest())
        if "transmission" in fx:
            h.update(config.transmissivity_for(c).model_dump_json().encode())
        if c.tree_count is not None:  # the attribute tree_count
            h.update(f"tree_count={c.tree_count}".encode())
        out[c.name] = h.hexdigest()
    return out, keys


@dataclass
class ResumePlan:
    """Which configurations a run computes and which it keeps.

    Attributes
    ----------
    todo : list of Configuration
        To compute, in config order.
    kept : list of str
        Finished in an earlier run with the same input hash: left untouched.
    changed : list of str
        A result exists but was made from other inputs (or another uhi-sim version): recomputed.
    unreadable : list of str
        A result file exists but cannot be read, fails its data checksum or has no hash: recomputed.
    why : dict of str -> str
        For each of ``unreadable``: what is wrong with its file.
    overwritten : list of str
        Results that exist and are recomputed because ``resume`` is off.
    """

    todo: list[Configuration] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    changed: list[str] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)
    overwritten: list[str] = field(default_factory=list)
    why: dict[str, str] = field(default_factory=dict)


def plan_resume(config: RunConfig, hashes: dict[str, str], resume: bool) -> ResumePlan:
    """Compare each configuration's recorded input hash with the current one (reads, writes nothing).

    With ``resume``, a result whose ``input_hash`` equals the current hash and whose data checksum
    holds (:func:`uhi_sim.runfolder.damage`) is kept; any other is recomputed (results from different inputs are never mixed into one run). Without ``resume``
    every configuration is computed. ``hashes``: name -> the current input hash (:func:`input_hashes`).
    """
    out = ResumePlan()
    for c in config.configurations:
        path = config.output_dir / f"{c.name}.nc"
        if not resume:
            if path.exists():
                out.overwritten.append(c.name)
            out.todo.append(c)
            continue
        old = existing_hash(path)
        bad = damage(path) if path.is_file() else None
        if old is not None and old == hashes[c.name] and bad is None:
            out.kept.append(c.name)
            continue
        if bad is not None or (old is None and path.exists()):
            out.unreadable.append(c.name)
            out.why[c.name] = bad or "it has no input hash"
        elif old is not None:
            out.changed.append(c.name)
        out.todo.append(c)
    return out


def existing_hash(path: Path) -> str | None:
    """The input hash recorded in a finished result file, or None."""
    if not path.is_file():
        return None
    try:
        with xr.open_dataset(path) as ds:
            value = ds.attrs.get("input_hash")
    except Exception:  # noqa: BLE001 - a damaged file of any kind is simply not a finished result
        return None
    return str(value) if value else None


