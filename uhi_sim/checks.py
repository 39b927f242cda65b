"""Checks and warnings over a whole run before anything is rendered or written (no GL).

:func:`uhi_sim.prepare.prepare` and :func:`uhi_sim.plan.plan_views` call these. Errors are
:class:`~uhi_sim.errors.UhiSimError` subclasses with one line naming the key or file; warnings are
one-line strings (the run still goes ahead) that name what is affected and how to fix it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from uhi_sim.config import RunConfig, duration_text
from uhi_sim.effects import resolve as resolve_effects
from uhi_sim.errors import ConfigError, InputFileError
from uhi_sim.render.projection import image_size
from uhi_sim.runfolder import MANIFEST_NAME, foreign_files
from uhi_sim.scene.mesh import TriangleMesh

#: a group of faces is worth a warning when at least this share of it is smaller than one pixel ...
SMALL_FACE_SHARE = 0.10
#: ... and at least this many faces
SMALL_FACE_COUNT = 50
#: most sun directions whose view size is computed for the tiling warning
TILE_SAMPLES = 2000


def input_files(config: RunConfig) -> list[tuple[str, Path]]:
    """(config key, path) of every input file the run reads (DSM, OBJ, tree positions + model, rasters, weather,
    ranking areas)."""
    items = [("dsm", config.dsm.path)]
    if config.irradiance.file is not None:
        items.append(("irradiance.file", config.irradiance.file))
    for i, c in enumerate(config.configurations):
        items += [(f"configurations[{i}].obj[{j}]", Path(p)) for j, p in enumerate(c.obj)]
        if c.cdsm is not None:
            items.append((f"configurations[{i}].cdsm", c.cdsm.path))
        if c.trees is not None:
            items += [(f"configurations[{i}].trees.positions", c.trees.positions.path),
                      (f"configurations[{i}].trees.model", c.trees.model)]
    items += [(f"ranking.areas.{name}", f.path) for name, f in config.ranking.areas.items()]
    return items


def check_input_files(config: RunConfig) -> None:
    """Every input file exists and is a file (the first one that is not is named with its key)."""
    for key, path in input_files(config):
        if not path.exists():
            raise InputFileError(f"{config.source}: {key}: file not found: {path}")
        if not path.is_file():
            raise InputFileError(f"{config.source}: {key}: {path} is a folder, not a file")
        if not os.access(path, os.R_OK):
            raise InputFileError(f"{config.source}: {key}: {path} is not readable (permissions)")


def result_names(config: RunConfig) -> list[str]:
    """The files a run writes into its results folder: ``<name>.nc`` per configuration, the rankings
    (``ranking.csv``, ``ranking_<area>.csv``), the run record and report (``run.json``, ``report.html``) and, with ``output.maps``, ``maps.png`` and ``ranking.png``
    (and ``heat_maps.png`` with the thermal effects)."""
    names = [f"{c.name}.nc" for c in config.configurations]
    names += ["ranking.csv", *(f"ranking_{a}.csv" for a in config.ranking.areas), "run.json", "report.html"]
    if not config.output.maps:
        return names
    heat = {"surface_temperature_mean", "surface_temperature_max"} <= set(
        resolve_effects(config.effects, config.output.variables).variables)
    return names + ["maps.png", "ranking.png"] + (["heat_maps.png"] if heat else [])


def check_output_dir(config: RunConfig) -> None:
    """The results folder is a folder (or can be made one) and is writable; no input file has the name
    of a result in it; no file there that uhi-sim did not write would be replaced
    (:func:`uhi_sim.runfolder.foreign_files`). Nothing is created."""
    out = Path(config.output_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{config.source}: output.dir: {out} exists and is not a folder")
    names = result_names(config)
    where = Path(os.path.realpath(out))
    inputs = input_files(config) + [("the configuration file", Path(config.source))]
    if config.render.capacity is not None:
        inputs.append(("render.capacity", config.render.capacity))
    for key, path in inputs:
        real = Path(os.path.realpath(path))
        if real.parent == where and real.name in names:
            raise ConfigError(f"{config.source}: output.dir: the result {out / real.name} would replace the input "
                              f"{key} ({path}); choose another output.dir or move the input")
    foreign = foreign_files(out, names)
    if foreign:
        raise ConfigError(f"{config.source}: output.dir: {out / foreign[0]} is a file uhi-sim did not write (not in "
                          f"the folder's manifest {MANIFEST_NAME}) and a result would replace it; move it or choose "
                          "another output.dir")
    parent = out
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{config.source}: output.dir: cannot create {out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{config.source}: output.dir: cannot write to {parent} (permissions); "
                          "choose another output.dir")


def period_notes(config: RunConfig, up: np.ndarray) -> list[str]:
    """Warnings about the sampled period: a partial last step, a sun that never rises."""
    notes = []
    p = config.period
    if p is not None:
        rest = (p.end - p.start) % p.step
        if rest:
            notes.append(f"period: {duration_text(p.end - p.start)} from start to end is not a whole number of "
                         f"{duration_text(p.step)} steps; the last step runs {duration_text(p.step - rest)} past "
                         "period.end (each step stands for a full step of sun)")
    if len(up) and not up.any():
        notes.append("the sun is below the horizon at every step (polar night?): every result will be 0")
    return notes


def _names(names: list[str], most: int = 3) -> str:
    shown = ", ".join(repr(n) for n in names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


def _suggest(area: np.ndarray, refine: int = 1) -> str:
    """A pixel size at which at most SMALL_FACE_SHARE of these faces are smaller than a pixel of the
    view that counts them (``pixel_size / refine``)."""
    a = float(np.quantile(area[area > 0], SMALL_FACE_SHARE)) if (area > 0).any() else 0.0
    if a <= 0:
        return "some faces have zero area (degenerate triangles)"
    p = math.sqrt(a) * max(int(refine), 1)
    digits = -int(math.floor(math.log10(p))) + 1
    p = math.floor(p * 10 ** digits) / 10 ** digits
    return (f"render.pixel_size: {p:g} would give {100 * (1 - SMALL_FACE_SHARE):.0f}% of them at least one pixel "
            "(more pixels per view, slower)")


def small_face_notes(terrain: TriangleMesh, trees: dict[str, TriangleMesh], keys: dict[str, str],
                     pixel_size: float, refine: int = 1) -> list[str]:
    """Warn where many faces are smaller than one pixel of the view that counts them.

    Faces under ``render.refine_below`` pixels are counted in a view with pixels ``refine`` times
    smaller (``pixel_size / refine``); a face smaller than one pixel of that view covers one pixel
    centre or none there, so its sunlit fraction rests on a pixel or two or on its probe points and
    its own value is coarse (cell means over many faces are still fair). Tree meshes with identical
    geometry (same ``keys`` value) are counted once. Pass ``trees`` only where their faces' values are
    written (``output.faces``): otherwise the trees only occlude, their faces are not counted, and a
    crown's shadow depends on the crown's size against a pixel, not on its faces'.
    """
    pixel = pixel_size / max(int(refine), 1)  # the view that counts the faces
    where = f"{pixel:g} m x {pixel:g} m" + (", render.pixel_size / render.refine" if refine > 1 else "")
    px = pixel ** 2
    notes = []
    small = terrain.area < px
    if small.sum() >= SMALL_FACE_COUNT and small.mean() >= SMALL_FACE_SHARE:
        notes.append(f"DSM: {100 * small.mean():.0f}% of its {terrain.n_faces:,} faces are smaller than one "
                     f"sun-view pixel ({where}); {_suggest(terrain.area, refine)}")
    seen: dict[str, list[str]] = {}
    for name, mesh in trees.items():
        if mesh.n_faces:
            seen.setdefault(keys.get(name, name), []).append(name)
    areas, names = [], []
    for group in seen.values():
        areas.append(trees[group[0]].area)
        names += group
    if areas:
        area = np.concatenate(areas)
        small = area < px
        if small.sum() >= SMALL_FACE_COUNT and small.mean() >= SMALL_FACE_SHARE:
            notes.append(f"trees: {100 * small.mean():.0f}% of the {len(area):,} tree faces (configurations "
                         f"{_names(names)}) are smaller than one sun-view pixel ({where}): "
                         f"each is decided from a pixel or two or its probe points; {_suggest(area, refine)}")
    return notes


def tile_notes(lo: np.ndarray, hi: np.ndarray, dirs: np.ndarray, pixel_size: float, max_tile: int) -> list[str]:
    """Warn when sun views are larger than ``render.max_tile`` and will be split into tiles.

    Parameters
    ----------
    lo, hi : (3,) float64
        [m] the scene's box (local frame).
    dirs : (n, 3) float64
        Unit vectors toward the sun, the sun up.
    """
    if not len(dirs):
        return []
    order = np.argsort(dirs[:, 2])
    pick = order[np.unique(np.linspace(0, len(order) - 1, min(len(order), TILE_SAMPLES)).round().astype(int))]
    tiled, worst, worst_tiles, el_max = 0, (0, 0), 0, -90.0
    for i in pick:
        w, h = image_size(lo, hi, dirs[i], pixel_size)
        n = math.ceil(w / max_tile) * math.ceil(h / max_tile)
        if n > 1:
            tiled += 1
            el_max = max(el_max, math.degrees(math.asin(min(1.0, dirs[i, 2]))))
            if n > worst_tiles:
                worst, worst_tiles = (w, h), n
    if not tiled:
        return []
    share = tiled / len(pick)
    return [f"render: {100 * share:.0f}% of the sun views (sun elevations up to {el_max:.1f} deg) are larger than "
            f"render.max_tile = {max_tile} px and are split into tiles (up to {worst_tiles}, {worst[0]} x {worst[1]} px "
            "in all); results are the same, rendering is slower"]
