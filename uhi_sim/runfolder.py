"""The results folder of a run: its lock, its manifest, and the temporary files a killed run leaves behind.

Every write into the folder is atomic (:func:`uhi_sim.output.write_atomic`, :func:`write_text_atomic`:
a temporary file renamed over the result), and only one run writes into a folder at a time
(:func:`run_lock`; ``uhi-sim rank`` takes it too).

The manifest (:data:`MANIFEST_NAME`, JSON, written atomically) lists every file uhi-sim wrote into the
folder, with its size and sha256 once it is complete. A run claims the names it is about to write
before it writes them (:func:`claim`) and records them when done (:func:`record`); it removes only
files (and temporaries of files) the manifest lists, and it never replaces a file that is neither in
the manifest nor recognisably an earlier uhi-sim product (:func:`foreign_files`): such a file is an
error, and so is an input file that a result would replace (:func:`uhi_sim.checks.check_output_dir`).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from uhi_sim.errors import InputFileError, OutputError, WriteError

LOCK_NAME = ".uhi-sim.lock"
#: the list of what uhi-sim wrote into a results folder
MANIFEST_NAME = ".uhi-sim-manifest.json"


@contextlib.contextmanager
def run_lock(folder: Path, what: str = "choose another output.dir") -> Iterator[None]:
    """Hold an exclusive lock on a results folder (released even when the process is killed).

    The first thing a run creates: the folder and ``folder/.uhi-sim.lock`` (an ``fcntl.flock`` lock
    the kernel drops with the process). A second run on a locked folder gets an
    :class:`~uhi_sim.errors.OutputError` and changes nothing there.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / LOCK_NAME, "a+")
    except OSError as exc:
        raise OutputError(f"{folder}: cannot create the results folder or its lock file ({exc})") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            pid = fh.read().strip()
            who = f" (pid {pid})" if pid.isdigit() else ""
            raise OutputError(f"{folder}: another uhi-sim run{who} is writing to this folder (lock {LOCK_NAME}); "
                              f"wait for it to finish or {what}") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        yield
    finally:
        fh.close()


#: temporary files of :func:`~uhi_sim.output.write_atomic` / :func:`write_text_atomic`: ``.<name>.<random>.tmp``
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.[^.]+\.tmp$")


def file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_text_atomic(text: str, path: Path) -> Path:
    """Write a small text file atomically (temporary file, fsync, rename).

    Raises
    ------
    WriteError
        The folder cannot be written (disk full, permissions): one line naming the file and the reason.
    """
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except OSError as exc:
        raise WriteError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return path


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary file beside ``path`` (``.<name>.<random>.tmp``) for a writer that takes a path (GDAL):
    when the block ends it is fsynced, given the mode a new file gets and renamed over ``path``; when
    the block raises it is removed and an older ``path`` is left as it was."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_manifest(folder: Path) -> dict[str, dict]:
    """name -> {"size": bytes or None, "sha256": hex or None} of every file uhi-sim wrote (or is writing,
    None) into ``folder``; empty without a manifest (or with one that cannot be read)."""
    try:
        data = json.loads((Path(folder) / MANIFEST_NAME).read_text(encoding="utf-8"))
        files = data["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {str(k): v for k, v in files.items() if isinstance(v, dict)} if isinstance(files, dict) else {}


def _write_manifest(folder: Path, files: dict[str, dict]) -> None:
    doc = {"written_by": "uhi-sim", "files": dict(sorted(files.items()))}
    write_text_atomic(json.dumps(doc, indent=1) + "\n", Path(folder) / MANIFEST_NAME)


def claim(folder: Path, names: list[str]) -> None:
    """Record in the manifest, before writing them, the files a run (or ``rank``) is about to write:
    a killed run's half-written temporaries are then known to be its own. Hold the lock."""
    files = read_manifest(folder)
    new = {n: {"size": None, "sha256": None} for n in names if n not in files}
    if new:
        _write_manifest(folder, {**files, **new})


def sha256_file(path: Path) -> str:
    """The sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def record(folder: Path, names: list[str]) -> None:
    """Record the size and sha256 of the files ``names`` as they are now in ``folder`` (names of files
    that do not exist are dropped from the manifest). Hold the lock."""
    files = read_manifest(folder)
    for n in names:
        p = Path(folder) / n
        if p.is_file():
            files[n] = {"size": p.stat().st_size, "sha256": sha256_file(p)}
        else:
            files.pop(n, None)
    _write_manifest(folder, files)


def forget(folder: Path, names: list[str]) -> None:
    """Drop ``names`` from the manifest (files removed). Hold the lock."""
    files = read_manifest(folder)
    if any(n in files for n in names):
        _write_manifest(folder, {k: v for k, v in files.items() if k not in names})


def _earlier_product(path: Path) -> bool:
    """Whether ``path`` is recognisably a file an earlier uhi-sim (before manifests) wrote: a result
    NetCDF with uhi-sim's attributes, a ranking CSV with its header, a picture drawn by matplotlib."""
    if path.suffix == ".nc":
        try:
            with xr.open_dataset(path) as ds:
                return str(ds.attrs.get("software", "")).startswith("uhi-sim") and "input_hash" in ds.attrs
        except Exception:  # noqa: BLE001 - any file that cannot be read as a result is not one
            return False
    try:
        with open(path, "rb") as fh:
            start = fh.read(512)
    except OSError:
        return False
    if path.suffix == ".csv":
        return start.startswith(b"rank,name,mean_sun_hours_h")
    if path.suffix == ".png":
        return start.startswith(b"\x89PNG") and b"matplotlib" in start.lower()
    return False


def foreign_files(folder: Path, names: list[str]) -> list[str]:
    """Of the files ``names`` that a run would write into ``folder``, those that exist and that uhi-sim
    did not write: neither in the manifest nor an earlier uhi-sim product. A run must not replace them."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    files = read_manifest(folder)
    out = []
    for n in names:
        p = folder / n
        if (p.exists() or p.is_symlink()) and n not in files and not (p.is_file() and _earlier_product(p)):
            out.append(n)
    return out


def remove_temporaries(folder: Path) -> list[str]:
    """Delete the temporary files of writes a killed run left behind (of files the manifest lists, or
    of the manifest itself); returns their names.

    Only call with the folder's lock held: a running writer's temporary file looks the same.
    """
    files = set(read_manifest(folder)) | {MANIFEST_NAME}
    gone = []
    for tmp in sorted(folder.iterdir()) if folder.is_dir() else []:
        m = _TEMPORARY.match(tmp.name)
        if m and m["name"] in files and tmp.is_file():
            with contextlib.suppress(OSError):
                tmp.unlink()
                gone.append(tmp.name)
    return gone


#: the run products besides the results: they describe a complete run
PRODUCTS = ("ranking.csv", "maps.png", "ranking.png", "heat_maps.png", "run.json", "report.html")


def remove_run_products(folder: Path) -> list[str]:
    """Delete the ranking and maps of the folder that uhi-sim wrote (``ranking.csv``, ``ranking_<area>.csv``,
    ``maps.png``, ``ranking.png``, ``heat_maps.png``, ``run.json``, ``report.html``: those the manifest lists, or an earlier uhi-sim's): they describe a
    complete run, and a run that computes anything makes them anew. Returns the names removed."""
    folder = Path(folder)
    found = sorted(p.name for p in folder.iterdir() if p.name in PRODUCTS
                   or (p.name.startswith("ranking_") and p.name.endswith(".csv"))) if folder.is_dir() else []
    gone = [n for n in found if n not in foreign_files(folder, [n])]
    for name in gone:
        with contextlib.suppress(FileNotFoundError):
            (folder / name).unlink()
    forget(folder, gone)
    return gone


#: [B] the most of a variable :func:`data_checksum` reads at once
CHECKSUM_BLOCK = 64 << 20
#: the global attribute holding :func:`data_checksum`
CHECKSUM_ATTR = "data_checksum"


def data_checksum(nc: netCDF4.Dataset) -> str:
    """sha256 over every variable of an open NetCDF file as stored (name, dtype, shape and raw bytes, no
    CF decoding), variables by name: what a flipped byte in the data changes. The attributes are not
    covered (the checksum is one of them)."""
    h = hashlib.sha256()
    for name in sorted(nc.variables):
        var = nc.variables[name]
        var.set_auto_maskandscale(False)
        numeric = isinstance(var.dtype, np.dtype) and var.dtype.kind in "biuf"
        if var.ndim == 0 or not numeric or var.shape[0] == 0:
            values = np.ascontiguousarray(var[...])
            h.update(json.dumps([name, str(values.dtype), list(values.shape)]).encode())
            if values.dtype == object:  # variable-length strings (point names): their text, not object addresses
                h.update(json.dumps([str(v) for v in values.ravel()]).encode())
                continue
            h.update(values.tobytes())
            continue
        # by blocks of rows (the bytes of the whole array in C order, so the same digest): a city's
        # result is never read whole
        step = max(1, CHECKSUM_BLOCK // max(1, int(np.prod(var.shape[1:])) * var.dtype.itemsize))
        for i in range(0, var.shape[0], step):
            block = np.ascontiguousarray(var[i:i + step])
            if i == 0:
                h.update(json.dumps([name, str(block.dtype), list(var.shape)]).encode())
            h.update(block.tobytes())
    return h.hexdigest()


def add_checksum(path: Path) -> None:
    """Store :func:`data_checksum` of a written NetCDF file in its attribute :data:`CHECKSUM_ATTR`
    (the last thing written into it; the caller then renames it into place)."""
    with netCDF4.Dataset(path, "r+") as nc:
        nc.setncattr(CHECKSUM_ATTR, data_checksum(nc))


def refuse_damaged(files: list[Path]) -> None:
    """Raise :class:`~uhi_sim.errors.InputFileError` for the first result file that :func:`damage` finds
    damaged, naming it, what is wrong and the way out."""
    for p in files:
        bad = damage(p)
        if bad is not None:
            raise InputFileError(f"{p}: a damaged result ({bad}); recompute it with `uhi-sim run CONFIG "
                                 "--resume`, or move it out of the folder")


def damage(path: Path) -> str | None:
    """Why the result file ``path`` cannot be trusted (it cannot be read, or its data no longer match
    the checksum it records), or None: intact, or written before checksums (nothing to verify)."""
    try:
        with netCDF4.Dataset(path, "r") as nc:
            want = nc.__dict__.get(CHECKSUM_ATTR)  # every attribute read: a damaged one raises
            for var in nc.variables.values():
                var.__dict__  # noqa: B018 - reading the attributes is the check
            got = data_checksum(nc) if want is not None else None
    except Exception as exc:  # noqa: BLE001 - netCDF4/HDF5 raise OSError, RuntimeError, IndexError, ...
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"cannot be read: {first}"
    if want is not None and got != want:
        return "its data do not match the checksum it records (data_checksum)"
    return None


#: the folder of a tiled run's parts inside the results folder (:mod:`uhi_sim.tiles`)
TILE_PARTS = ".uhi-sim-tiles"


def remove_tile_parts(folder: Path, names: list[str] | None = None, temporaries_only: bool = False) -> int:
    """Delete the parts a tiled run wrote (``<folder>/.uhi-sim-tiles/<name>/``) of configurations
    ``names`` (default: all), or only their unfinished temporaries (a killed task's); returns the
    files removed. Only call with the folder's lock held."""
    root = Path(folder) / TILE_PARTS
    if not root.is_dir():
        return 0
    gone = 0
    for sub in sorted(root.iterdir()):
        if not sub.is_dir() or (names is not None and sub.name not in names):
            continue
        for f in sorted(sub.iterdir()):
            if f.is_file() and (not temporaries_only or _TEMPORARY.match(f.name)):
                with contextlib.suppress(OSError):
                    f.unlink()
                    gone += 1
        if not temporaries_only:
            with contextlib.suppress(OSError):
                sub.rmdir()
    with contextlib.suppress(OSError):
        root.rmdir()  # only when empty
    return gone
