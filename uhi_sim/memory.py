"""The peak memory of a run, estimated before anything large is allocated, against the memory the
machine has available.

:func:`uhi_sim.prepare.prepare` calls :func:`check_memory` once the DSM's valid cells and every
configuration's tree faces are counted and before the DSM's mesh is built, so ``validate``, ``plan``
and ``run`` refuse a scene that would not fit in one line (exit status 2) instead of being killed by
the kernel's out-of-memory killer without a word.

The estimate is linear in what drives it (:func:`estimate_peak`). Its constants were measured as the
peak resident set size (``ru_maxrss``) of ``uhi-sim run`` on synthetic scenes (flat ground with a
building on about 1 cell in 25, 2 sun steps, 1 m cells, Mesa llvmpipe on a 2-core machine, 2026-12-21):

====================================  =========================================  ============
what                                  measured                                   constant
====================================  =========================================  ============
the process (Python, libraries, GL)   100 x 100 cells, no trees: 359 MiB         400 MiB
a valid DSM cell                      250,000 -> 1,000,000 cells: 1.3-1.9 kB     2,000 B
a tree face drawn merged              20,000 trees of 560 faces: 175 B/face      180 B
  (strategies orphan, subdata, reload, persistent; OBJ and canopy-raster faces always)
a tree face drawn instanced           20,000 / 100,000 trees: 13 / 17.5 B/face   18 B
a pixel of the largest render target  1 -> 4 M px on 500 x 500 cells: ~30 B/px   32 B
====================================  =========================================  ============

``validate`` and ``plan`` need less (a 1,000,000-cell DSM: 1.1 GB against the run's 2.1 GB), but
they refuse what the run would not survive.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

#: [B] the process itself: Python, numpy, rasterio, xarray, the GL context (measured, see above)
BASE_BYTES = 400 * 2**20
#: [B] per valid DSM cell: its mesh (faces, walls), per-face sums, the per-cell results
CELL_BYTES = 2000
#: [B] per tree face held as a merged mesh (every strategy but ``instanced``)
MERGED_FACE_BYTES = 180
#: [B] per tree face drawn by ``render.strategy: instanced`` (the per-face sums; the model is drawn once)
INSTANCED_FACE_BYTES = 18
#: [B] per pixel of the largest render target (index map, depth, read-back copies)
PIXEL_BYTES = 32

#: [B] per valid DSM cell, with a thermal effect: its ~2.4 balance faces (TOP and WALL; Kronenhuset:
#: 127,419 faces on 52,182 cells) x (view factors 327 B at 145 directions plus the march's column
#: indices ~100 B, coefficients 209 B, state 88 B, the march's peak of temporaries 736 B; measured by
#: ``python -m benchmarks.thermal``, docs/performance.md) = ~3.5 kB, rounded up
THERMAL_CELL_BYTES = 4000
#: [B] per valid DSM cell and sun render kept for the thermal march (1 byte per face and bin)
THERMAL_BIN_CELL_BYTES = 2.4

#: [B] per person of effect ``tmrt`` (one per ground cell; counted as every valid cell): its combined
#: operator holds ~110 face weights at 145 sky directions (measured: 3.86 M on 34,480 persons of a
#: 200 x 200 m block), 8 B each kept (float32 weight + int32 column) and 12 B each while it is built
#: (the float64 matrix before the float32 copy): ~2.2 kB at the peak, rounded up
PERSON_CELL_BYTES = 2500
#: [B] per person and sun render: its sun code
PERSON_BIN_BYTES = 1

#: environment variable: the most memory a run may plan for, in bytes or with a unit (``16G``, ``800M``)
LIMIT_ENV = "UHI_SIM_MEMORY_LIMIT"

_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


@dataclass
class MemoryEstimate:
    """A run's estimated peak memory and what it is made of.

    Attributes
    ----------
    parts : dict of str -> int
        [B] per driver, as a user reads it ("DSM: 40,000 valid cells" -> bytes).
    trees_merged : int
        Tree faces held merged because the strategy is not ``instanced`` although they are given as
        positions (what ``render.strategy: instanced`` would save).
    """

    parts: dict[str, int] = field(default_factory=dict)
    trees_merged: int = 0

    @property
    def total(self) -> int:
        """[B] the estimated peak."""
        return BASE_BYTES + sum(self.parts.values())


def estimate_peak(valid_cells: int, merged_faces: int, instanced_faces: int, view_pixels: float,
                  instanced: bool, thermal_bins: int | None = None, persons: int = 0) -> MemoryEstimate:
    """Estimate a run's peak memory from what drives it (see the module docstring for the constants).

    Parameters
    ----------
    valid_cells : int
        Valid DSM cells (the mesh follows them, not the raster's extent).
    merged_faces : int
        Tree faces from OBJ files and canopy rasters, summed over the configurations.
    instanced_faces : int
        Tree faces given as positions + a model (instances x model faces), summed over the
        configurations.
    view_pixels : float
        Pixels of the largest render target (at most ``render.max_tile`` squared: larger views are tiled).
    instanced : bool
        ``render.strategy: instanced`` (tree positions drawn as instances, never merged).
    thermal_bins : int, optional
        With a thermal effect: the sun renders whose lit fractions the march keeps (at most the steps
        with the sun up).
    persons : int
        Effect ``tmrt``: the people of the grid (at most the valid cells).
    """
    est = MemoryEstimate()
    est.parts[f"DSM: {valid_cells:,} valid cells"] = valid_cells * CELL_BYTES
    if merged_faces:
        est.parts[f"trees: {merged_faces:,} faces of OBJ files and canopy rasters"] = merged_faces * MERGED_FACE_BYTES
    if instanced_faces:
        per = INSTANCED_FACE_BYTES if instanced else MERGED_FACE_BYTES
        how = "drawn instanced" if instanced else "merged into one mesh (render.strategy is not instanced)"
        est.parts[f"trees: {instanced_faces:,} faces of tree positions, {how}"] = instanced_faces * per
        if not instanced:
            est.trees_merged = instanced_faces
    est.parts[f"views: {view_pixels:,.0f} px per render target"] = int(view_pixels * PIXEL_BYTES)
    if thermal_bins is not None:
        est.parts[f"thermal march: {valid_cells:,} cells, {thermal_bins:,} sun renders kept"] = int(
            valid_cells * (THERMAL_CELL_BYTES + THERMAL_BIN_CELL_BYTES * thermal_bins))
    if persons:
        est.parts[f"tmrt: {persons:,} persons"] = int(persons * (PERSON_CELL_BYTES
                                                                 + PERSON_BIN_BYTES * (thermal_bins or 0)))
    return est


def parse_size(text: str) -> int:
    """Bytes from ``'16G'``, ``'800M'``, ``'1.5G'`` or a plain number of bytes (binary units).

    Raises
    ------
    ValueError
        Not a size.
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([KMGT]?)i?B?\s*", text, flags=re.IGNORECASE)
    if not m:
        raise ValueError(f"{text!r} is not a size (bytes, or a number with K, M, G or T)")
    return int(float(m[1]) * _UNITS[m[2].upper()])


def _meminfo_available(path: Path = Path("/proc/meminfo")) -> int | None:
    """[B] ``MemAvailable`` of the Linux kernel (what can be allocated without swapping), or None."""
    try:
        for line in path.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_available(root: Path = Path("/sys/fs/cgroup")) -> int | None:
    """[B] what this process's cgroup (v2) may still allocate (``memory.max - memory.current``), or
    None without a limit: in a container MemAvailable is the host's."""
    try:
        limit = (root / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(int(limit) - int((root / "memory.current").read_text().strip()), 0)
    except (OSError, ValueError):
        return None


def available_memory() -> tuple[int | None, str]:
    """([B] memory a run may use, where the figure comes from): the least of the kernel's
    MemAvailable, the cgroup's remaining limit and :data:`LIMIT_ENV`; (None, ...) when none is known
    (not Linux, no limit set): then nothing is refused.

    Raises
    ------
    ValueError
        :data:`LIMIT_ENV` is not a size.
    """
    found = []
    env = os.environ.get(LIMIT_ENV)
    if env:
        found.append((parse_size(env), LIMIT_ENV))
    for value, where in ((_meminfo_available(), "MemAvailable in /proc/meminfo"),
                         (_cgroup_available(), "the cgroup's memory.max")):
        if value is not None:
            found.append((value, where))
    if not found:
        return None, "unknown"
    return min(found)


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


def refusal(est: MemoryEstimate, available: int, where: str, source: str) -> str | None:
    """The one-line refusal when ``est`` exceeds ``available`` [B], naming the estimate, what drives it
    and the way out; None when it fits."""
    if est.total <= available:
        return None
    drivers = sorted({**est.parts, "uhi-sim itself": BASE_BYTES}.items(), key=lambda kv: -kv[1])
    shown = "; ".join(f"{k}: {_gib(v)}" for k, v in drivers if v >= 0.01 * est.total)
    ways = []
    if est.trees_merged:
        saved = est.trees_merged * (MERGED_FACE_BYTES - INSTANCED_FACE_BYTES)
        ways.append(f"render.strategy: instanced (draws each tree model once: about {_gib(est.total - saved)})")
    ways.append("a window of the DSM (gdal_translate -projwin), fewer trees or configurations per run")
    return (f"{source}: the run would need about {_gib(est.total)} of memory at its peak, more than the "
            f"{_gib(available)} available ({where}); what drives it: {shown}; "
            f"the way out: {' or '.join(ways)}")
