"""Result files: what a benchmark measured, on which machine, from which code, and when.

Every benchmark (``uhi-sim bench accuracy`` and the development benchmarks in the repository's
``benchmarks/`` folder) writes one JSON result file beside its CSV and PNG files through
:func:`write_result`::

    {"benchmark": "throughput",
     "commit": "1a2b3c4",            # git rev-parse --short HEAD of the code that ran; "unknown" outside a checkout
     "dirty": false,                 # uncommitted changes to tracked files (null outside a checkout)
     "date": "2026-12-21T17:30:00Z", # UTC, when the file was written
     "command": "python -m benchmarks.throughput --quick",
     "machine": {"cpu": ..., "cores": 2, "memory_gib": 23.5, "gl_renderer": ..., "python": "3.11.9",
                 "packages": {"numpy": "2.1.3", ...}},
     "parameters": {...},            # the sizes and options the numbers depend on
     "results": {...}}               # the numbers

The documentation's tables are generated from such files (``python -m benchmarks.report``), so a
number in the docs always comes with the machine and the code that produced it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

#: packages whose versions a result file records (those absent are left out)
PACKAGES = ("uhi-sim", "numpy", "scipy", "pandas", "moderngl", "glcontext", "pvlib", "embreex", "xarray", "netCDF4")


def git_commit(where: Path | None = None) -> tuple[str, bool | None]:
    """(short commit, dirty) of the git checkout holding ``where`` (default: this package's folder).

    ``("unknown", None)`` outside a checkout or without git (an installed wheel).
    """
    folder = Path(where) if where is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(folder), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown", None
        status = subprocess.run(["git", "-C", str(folder), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown", None
    return head.stdout.strip() or "unknown", bool(status.stdout.strip()) if status.returncode == 0 else None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _memory_gib() -> float | None:
    try:
        return round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30, 1)
    except (AttributeError, ValueError, OSError):
        return None


def _cores() -> int | None:
    try:
        return len(os.sched_getaffinity(0))  # the cores this process may use (a container's share)
    except AttributeError:
        return os.cpu_count()


def machine(gl_renderer: str | None = None) -> dict:
    """The machine a benchmark ran on: CPU model, cores, memory [GiB], GL renderer, Python, packages.

    Parameters
    ----------
    gl_renderer : str, optional
        The GL renderer string (:func:`uhi_sim.render.context.describe`); None for a benchmark
        without GL.
    """
    packages = {}
    for name in PACKAGES:
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return {"cpu": _cpu_model(), "cores": _cores(), "memory_gib": _memory_gib(), "gl_renderer": gl_renderer,
            "os": platform.platform(), "python": platform.python_version(), "packages": packages}


def _plain(value):
    """JSON for what ``json`` does not know: numpy scalars and arrays, paths, dataclasses, tuples."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist"):  # numpy scalar or array
        return value.tolist()
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_result(path: Path, benchmark: str, parameters: dict, results, gl_renderer: str | None = None,
                 code: Path | None = None, command: str | None = None) -> dict:
    """Write a benchmark's result file (see the module) and return what it holds.

    Parameters
    ----------
    path : Path
        The JSON file, beside the benchmark's CSV/PNG files (``outputs/bench/NAME/NAME.json``).
    benchmark : str
        Its name, as in ``benchmarks/results/NAME.json``.
    parameters : dict
        The sizes and options the numbers depend on.
    results : dict or list
        The numbers.
    gl_renderer : str, optional
        The GL renderer string, for the machine's description.
    code : Path, optional
        A file or folder of the code that ran, for its git commit (default: this package).
    command : str, optional
        The command line that ran it (default: this process's arguments).
    """
    commit, dirty = git_commit(code)
    doc = {"benchmark": benchmark, "commit": commit, "dirty": dirty,
           "date": datetime.now(timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z"),
           "command": command if command is not None else " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
           "machine": machine(gl_renderer), "parameters": parameters, "results": results}
    text = json.dumps(doc, indent=1, default=_plain, allow_nan=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n", encoding="utf-8")
    return json.loads(text)


def read_result(path: Path) -> dict:
    """A result file as written by :func:`write_result` (every key present)."""
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    missing = {"benchmark", "commit", "date", "machine", "parameters", "results"} - set(doc)
    if missing:
        raise ValueError(f"{path} is not a benchmark result file: no {', '.join(sorted(missing))}")
    return doc
