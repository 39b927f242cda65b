"""Wavefront OBJ files: checked line by line, read as TREE faces, merged per configuration.

OBJ vertices are in the DSM's CRS, z up, metres. Polygons are triangulated (fan) by PyWavefront,
non-convex ones again by :func:`~uhi_sim.scene.triangulate.triangulate_polygon`; materials
(``usemtl``) are kept per face so that leaves and trunks can be told apart.

PyWavefront reports malformed files poorly (an ``IndexError`` without a line) or not at all (a face
whose texture index is out of range shifts every later coordinate), so :func:`scan_obj` first reads
the text and reports ``file:line`` for every problem PyWavefront would trip over.
"""

from __future__ import annotations

import gzip
import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pywavefront

from uhi_sim.errors import InputFileError, UhiSimWarning
from uhi_sim.scene.mesh import TREE, TriangleMesh, empty_mesh
from uhi_sim.scene.triangulate import ConcavePolygon, is_convex, triangulate_polygon

#: OBJ statements that carry no triangle geometry and are ignored without a word
_QUIET = {"o", "g", "s", "usemtl", "usemat", "mtllib", "vp", "cstype", "deg", "bmat", "step", "parm", "trim",
          "hole", "scrv", "sp", "end", "con", "mg", "bevel", "c_interp", "d_interp", "lod", "shadow_obj",
          "trace_obj", "ctech", "stech", "maplib", "usemap", "call", "csh"}
#: geometry uhi-sim does not render (lines, points, free-form surfaces): ignored with a warning
_IGNORED = {"l": "polylines", "p": "points", "curv": "curves", "curv2": "curves", "surf": "free-form surfaces"}


def _warn_default(message: str) -> None:
    warnings.warn(message, UhiSimWarning, stacklevel=3)


@dataclass
class ObjScan:
    """What :func:`scan_obj` found in an OBJ file that PyWavefront can read.

    Attributes
    ----------
    n_vertices : int
        ``v`` lines.
    n_triangles : int
        Triangles after triangulation (a polygon of k corners gives k - 2).
    n_polygons : int
        Faces with more than three corners (triangulated, not rejected).
    material_libraries : list of Path
        ``mtllib`` files that exist.
    notes : list of str
        Warnings (missing material library, ignored statements, polygons that cannot be triangulated
        as they are), each naming file:line.
    concave : list of ConcavePolygon
        Non-convex polygons, whose fan would cover the wrong area, with their triangles
        (:func:`triangulate_polygon`).
    """

    n_vertices: int = 0
    n_triangles: int = 0
    n_polygons: int = 0
    material_libraries: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    concave: list[ConcavePolygon] = field(default_factory=list)



def _obj_text(path: Path) -> str:
    """The OBJ file's text (``.gz`` unpacked), lines split like Python's universal newlines."""
    try:
        data = path.read_bytes()
        if path.suffix == ".gz":
            data = gzip.decompress(data)
    except (OSError, EOFError) as exc:
        raise InputFileError(f"{path}: cannot read OBJ file ({exc})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputFileError(f"{path}:{line}: not UTF-8 text (byte {exc.start}); is it an OBJ file?") from None


def count_objects(path: str | Path) -> int:
    """The number of objects (``o`` lines) an OBJ file names; 1 for a file without any (its faces are
    one object). The demo's and most exported tree plans hold one object per tree."""
    text = _obj_text(Path(path))
    n = sum(1 for line in text.splitlines() if line.split(maxsplit=1)[:1] == ["o"])
    return max(n, 1)


def material_libraries(path: str | Path) -> list[Path]:
    """The ``mtllib`` files an OBJ names that exist next to it (PyWavefront's reading: the rest of
    the line is one file name). For hashing; no other check."""
    path = Path(path)
    try:
        text = _obj_text(path)
    except InputFileError:
        return []
    libs = []
    for line in text.replace("\r\n", "\n").replace("\r", "\n").split("\n"):
        values = line.split()
        if len(values) > 1 and values[0] == "mtllib":
            lib = path.parent / " ".join(values[1:])
            if lib.is_file() and lib not in libs:
                libs.append(lib)
    return libs


def _numbers(values: list[str], path: Path, n: int, what: str, counts: tuple[int, ...]) -> list[float]:
    try:
        nums = [float(v) for v in values[1:]]
    except ValueError:
        nums = None
    if nums is None or len(nums) not in counts or not all(math.isfinite(x) for x in nums):
        raise InputFileError(f"{path}:{n}: malformed '{values[0]}' line {' '.join(values)[:60]!r}: need {what}")
    return nums


def _index(token: str, count: int, kind: str, path: Path, n: int, line: str) -> int:
    """0-based index of a 1-based (or negative, relative) OBJ index, checked against ``count``."""
    try:
        k = int(token)
    except ValueError:
        raise InputFileError(f"{path}:{n}: malformed face {line[:60]!r}: {token!r} is not a {kind} index "
                             "(corners are v, v/vt, v//vn or v/vt/vn with whole numbers)") from None
    if k == 0:
        raise InputFileError(f"{path}:{n}: face {line[:60]!r} has {kind} index 0; OBJ indices start at 1 "
                             f"(or count back from -1); valid here: 1..{count} or -1..-{count}")
    i = k - 1 if k > 0 else count + k
    if not 0 <= i < count:
        valid = f"1..{count} or -1..-{count}" if count else f"none: no {kind} is defined before this line"
        raise InputFileError(f"{path}:{n}: face {line[:60]!r} refers to {kind} {k}, but {count} are defined "
                             f"before it (valid: {valid})")
    return i



def scan_obj(path: str | Path) -> ObjScan:
    """Check an OBJ file's text before PyWavefront parses it.

    Reports ``file:line`` for malformed ``v``/``vt``/``vn``/``f`` lines, face indices that are 0 or
    out of range (negative relative indices are valid OBJ), faces with fewer than three corners,
    mixed corner formats within a material and mixed vertex formats (with and without colours);
    collects warnings for a missing material library, ignored statements and polygons whose edges
    cross; triangulates non-convex polygons (:attr:`ObjScan.concave`).

    Raises
    ------
    InputFileError
        The first problem, as ``file:line: what is wrong; what would be valid``.
    """
    path = Path(path)
    text = _obj_text(path)
    scan = ObjScan()
    verts: list[tuple[float, ...]] = []
    n_vt = n_vn = 0
    coloured: tuple[bool, int] | None = None  # (vertices have colours, line of the first vertex)
    formats: dict[str | None, tuple[tuple[bool, bool], int]] = {}
    material: str | None = None
    ignored: dict[str, list[int]] = {}
    not_simple: list[int] = []
    per_material: dict[str | None, int] = {}  # triangles so far, per usemtl name
    for n, line in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1):
        values = line.split()
        if not values or line[0] == "#" or values[0].startswith("#"):
            continue
        key = values[0]
        if key == "v":
            nums = _numbers(values, path, n, "'v x y z' (optional w, or r g b) with finite numbers", (3, 4, 6, 7))
            has_colour = len(nums) == 6  # PyWavefront reads exactly six numbers as x y z r g b
            if coloured is None:
                coloured = (has_colour, n)
            elif coloured[0] != has_colour:
                raise InputFileError(f"{path}:{n}: this vertex {'has' if has_colour else 'has no'} colours (x y z r g b) "
                                     f"but the one at line {coloured[1]} {'has' if coloured[0] else 'has none'}; "
                                     "use one vertex format in a file")
            verts.append(tuple(nums))
        elif key == "vt":
            _numbers(values, path, n, "'vt u v' (optional w) with finite numbers", (2, 3))
            n_vt += 1
        elif key == "vn":
            _numbers(values, path, n, "'vn x y z' with finite numbers", (3,))
            n_vn += 1
        elif key == "f":
            corners = values[1:]
            if len(corners) < 3:
                raise InputFileError(f"{path}:{n}: face {line.strip()[:60]!r} has {len(corners)} corners; a face needs "
                                     "at least 3 ('f 1 2 3')")
            fmt = None
            points = []
            for c in corners:
                parts = c.split("/")
                if len(parts) > 3 or parts[0] == "" or (len(parts) == 2 and parts[1] == "") or \
                        (len(parts) == 3 and parts[2] == ""):
                    raise InputFileError(f"{path}:{n}: malformed face corner {c!r} in {line.strip()[:60]!r}: "
                                         "corners are v, v/vt, v//vn or v/vt/vn")
                has_vt = len(parts) >= 2 and parts[1] != ""
                has_vn = len(parts) == 3
                points.append(verts[_index(parts[0], len(verts), "vertex", path, n, line.strip())])
                if has_vt:
                    _index(parts[1], n_vt, "texture coordinate (vt)", path, n, line.strip())
                if has_vn:
                    _index(parts[2], n_vn, "normal (vn)", path, n, line.strip())
                if fmt is None:
                    fmt = (has_vt, has_vn)
                elif fmt != (has_vt, has_vn):
                    raise InputFileError(f"{path}:{n}: face {line.strip()[:60]!r} mixes corner formats; "
                                         "use one of v, v/vt, v//vn, v/vt/vn for all its corners")
            earlier = formats.setdefault(material, (fmt, n))
            if earlier[0] != fmt:
                names = {(False, False): "v", (True, False): "v/vt", (False, True): "v//vn", (True, True): "v/vt/vn"}
                raise InputFileError(
                    f"{path}:{n}: face corners {names[fmt]} differ from {names[earlier[0]]} of the earlier faces of "
                    f"material {material or '(none)'!r} (line {earlier[1]}); use one corner format per material")
            scan.n_triangles += len(corners) - 2
            offset = per_material.get(material, 0)
            per_material[material] = offset + len(corners) - 2
            if len(corners) > 3:
                scan.n_polygons += 1
                p = np.array([q[:3] for q in points], dtype=np.float64)
                if not is_convex(p):
                    tris = triangulate_polygon(p)
                    if tris is None:
                        not_simple.append(n)
                    else:
                        scan.concave.append(ConcavePolygon(n, material, offset, p, tris))
        elif key in ("usemtl", "usemat"):
            if len(values) > 1:
                material = " ".join(values[1:])
        elif key == "mtllib":
            if len(values) > 1:
                lib = path.parent / " ".join(values[1:])
                if lib.is_file():
                    scan.material_libraries.append(lib)
                else:
                    scan.notes.append(f"{path}:{n}: material library {' '.join(values[1:])!r} not found next to "
                                      "the OBJ; faces keep their usemtl names, without colours")
        elif key in _IGNORED:
            ignored.setdefault(_IGNORED[key], []).append(n)
        elif key not in _QUIET:
            ignored.setdefault(f"unknown statements '{key}'", []).append(n)
    scan.n_vertices = len(verts)
    for what, lines in ignored.items():
        more = f" and {len(lines) - 1} more" if len(lines) > 1 else ""
        scan.notes.append(f"{path}:{lines[0]}: {what} ignored (line {lines[0]}{more}); only faces (f) are rendered")
    if not_simple:
        more = f" and {len(not_simple) - 1} more" if len(not_simple) > 1 else ""
        scan.notes.append(f"{path}:{not_simple[0]}: a polygon whose edges cross (line {not_simple[0]}{more}); no "
                          "triangulation covers it, its fan is used: fix or triangulate it in the modelling tool")
    if scan.n_triangles == 0:
        raise InputFileError(f"{path}: the OBJ file has no faces ({len(verts)} vertices, no 'f' lines); "
                             "a tree needs faces like 'f 1 2 3'")
    return scan


def _positions(vertex_format: str, data: list[float]) -> np.ndarray:
    """(n_corners, 3) float64: the V3F part of PyWavefront's interleaved vertex records."""
    parts = vertex_format.split("_")
    width = sum(int(p[1]) for p in parts)
    offset = 0
    for p in parts:
        if p.startswith("V"):
            break
        offset += int(p[1])
    arr = np.asarray(data, dtype=np.float64).reshape(-1, width)
    return arr[:, offset:offset + 3]


def read_obj(path: str | Path, warn: Callable[[str], None] | None = None) -> TriangleMesh:
    """Read one Wavefront OBJ file as TREE faces.

    Parameters
    ----------
    path : path-like
        OBJ file; vertices in the DSM's CRS [m], z up. Convex polygons are fan-triangulated (as
        PyWavefront reads them), non-convex ones triangulated (:func:`triangulate_polygon`), in file order.
    warn : callable, optional
        Receives each warning (missing material library, ignored statements, ...); default:
        :class:`~uhi_sim.errors.UhiSimWarning` through :mod:`warnings`.

    Returns
    -------
    TriangleMesh
        Indexed triangles with per-face material indices (material names from ``usemtl``).

    Raises
    ------
    InputFileError
        Missing, unreadable or malformed file (``file:line``), or a file without faces.
    """
    warn = warn or _warn_default
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: {'is a folder, not an OBJ file' if path.is_dir() else 'OBJ file not found'}")
    scan = scan_obj(path)
    for note in scan.notes:
        warn(note)
    logging.getLogger("pywavefront").setLevel(logging.ERROR)
    try:
        scene = pywavefront.Wavefront(str(path), collect_faces=False, create_materials=True, parse=True,
                                      encoding="utf-8-sig")
    except Exception as exc:  # PyWavefront raises bare Exceptions, IndexError, ValueError ...
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        libs = ", ".join(p.name for p in scan.material_libraries)
        where = f" or its material library ({libs})" if libs else ""
        raise InputFileError(f"{path}: cannot read OBJ{where} ({msg})") from None
    tris: list[np.ndarray] = []
    mats: list[np.ndarray] = []
    names: list[str] = []
    by_name: dict[str, np.ndarray] = {}
    for key, mat in scene.materials.items():
        if not mat.vertices:
            continue
        try:
            pos = _positions(mat.vertex_format, mat.vertices)
        except (ValueError, TypeError, IndexError):
            pos = np.zeros((1, 3))  # reported as incomplete below
        if len(pos) % 3:
            raise InputFileError(f"{path}: material {mat.name!r} has an incomplete triangle")
        name = mat.name or "default"
        if name not in names:
            names.append(name)
        tris.append(pos.reshape(-1, 3, 3))
        by_name[key] = tris[-1]
        mats.append(np.full(len(pos) // 3, names.index(name), dtype=np.int16))
    _replace_fans(scan, by_name, path, warn)
    if not tris:
        raise InputFileError(f"{path}: the OBJ file has no faces")
    triangles = np.concatenate(tris)
    if len(triangles) != scan.n_triangles:
        raise InputFileError(f"{path}: PyWavefront read {len(triangles)} triangles where the file has "
                             f"{scan.n_triangles}; the file is not plain OBJ")
    if not np.isfinite(triangles).all():
        raise InputFileError(f"{path}: the OBJ file has non-finite vertex coordinates")
    return mesh_from_triangles(triangles, np.concatenate(mats), names)


def _replace_fans(scan: ObjScan, by_name: dict[str, np.ndarray], path: Path, warn: Callable[[str], None]) -> None:
    """Put each concave polygon's triangles where PyWavefront put its fan (in place).

    ``by_name`` maps PyWavefront's material keys to their (n, 3, 3) triangles in file order. A polygon
    is replaced only where its fan is found exactly there (faces before any ``usemtl`` sit under a
    PyWavefront default material, found the same way); otherwise the fan stays, with a warning."""
    kept = []
    for poly in scan.concave:
        fan = poly.fan()
        if poly.material in by_name:
            homes = [by_name[poly.material]]
        else:  # before any usemtl: PyWavefront's default material, whatever its name
            homes = list(by_name.values()) if poly.material is None else []
        for t in homes:
            part = t[poly.offset:poly.offset + len(fan)]
            if part.shape == fan.shape and np.array_equal(part, fan):
                part[:] = poly.corners[poly.triangles]
                break
        else:
            kept.append(poly.line)
    if kept:
        more = f" and {len(kept) - 1} more" if len(kept) > 1 else ""
        warn(f"{path}:{kept[0]}: a polygon that is not convex (line {kept[0]}{more}), whose triangles PyWavefront "
             "did not list where expected; its fan triangulation covers the wrong area: triangulate it in the "
             "modelling tool")


def mesh_from_triangles(triangles: np.ndarray, material: np.ndarray | None = None,
                        material_names: list[str] | None = None) -> TriangleMesh:
    """Index a triangle soup (shared corners merged) as TREE faces.

    Parameters
    ----------
    triangles : (n, 3, 3) float64
        Corner positions [m].
    material : (n,) int16, optional
        Index into ``material_names`` per face.
    """
    triangles = np.asarray(triangles, dtype=np.float64)
    flat = triangles.reshape(-1, 3)
    verts, inverse = np.unique(flat, axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3).astype(np.int64)
    n = len(faces)
    mat = np.full(n, -1, np.int16) if material is None else np.asarray(material, np.int16)
    return TriangleMesh(verts, faces, np.full(n, TREE, np.uint8), np.full(n, -1, np.int64), mat,
                        list(material_names or []))


def load_configuration(paths: list[Path], warn: Callable[[str], None] | None = None) -> TriangleMesh:
    """All OBJ files of one configuration merged into one mesh (one draw call). No files: no faces."""
    if not paths:
        return empty_mesh()
    return TriangleMesh.concatenate([read_obj(p, warn) for p in paths])
