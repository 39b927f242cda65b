"""Tree configurations (the dynamic data): OBJ files merged into one mesh, or one model instanced.

OBJ vertices are in the DSM's CRS, z up, metres. Polygons are triangulated (fan) by PyWavefront;
materials (``usemtl``) are kept per face so that leaves and trunks can be told apart.

PyWavefront reports malformed files poorly (an ``IndexError`` without a line) or not at all (a face
whose texture index is out of range shifts every later coordinate), so :func:`scan_obj` first reads
the text and reports ``file:line`` for every problem PyWavefront would trip over.

A configuration may also be given as tree positions (CSV or GeoJSON points) plus one OBJ model
(:class:`TreeInstances`): drawn with instancing, or expanded into a merged mesh, bit-identically.
"""

from __future__ import annotations

import gzip
import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from uhi_sim.errors import InputFileError, UhiSimWarning
from uhi_sim.scene.geojson import LONLAT, coordinates_crs, is_geojson, not_lonlat, parse_crs, read_features
from uhi_sim.scene.mesh import TREE, TriangleMesh, empty_mesh

log = logging.getLogger(__name__)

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


@dataclass(frozen=True)
class ConcavePolygon:
    """A non-convex OBJ polygon and the triangulation that replaces PyWavefront's fan of it.

    Attributes
    ----------
    line : int
        Its ``f`` line.
    material : str or None
        Its ``usemtl`` name (None: before any ``usemtl``).
    offset : int
        Triangles of that material before it, in file order (where its fan starts in PyWavefront's list).
    corners : (k, 3) float64
        Corner positions in file order.
    triangles : (k - 2, 3) int64
        Its triangles (:func:`triangulate_polygon`) as corner indices, each turning like the polygon.
    """

    line: int
    material: str | None
    offset: int
    corners: np.ndarray
    triangles: np.ndarray

    def fan(self) -> np.ndarray:
        """(k - 2, 3, 3) PyWavefront's triangles of the polygon: (p0 p1 p2), then (p_j p0 p_j-1)."""
        p, k = self.corners, len(self.corners)
        rest = [(j, 0, j - 1) for j in range(3, k)]
        return p[np.array([(0, 1, 2), *rest])]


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


def _newell(p: np.ndarray) -> np.ndarray:
    """(3,) Newell normal of the (k, 3) polygon ``p``: twice its area vector, along the way it turns.
    Computed about the corners' mean (CRS-sized coordinates would cancel away its digits)."""
    p = p - p.mean(axis=0)
    nxt = np.roll(p, -1, axis=0)
    return np.array([np.sum((p[:, 1] - nxt[:, 1]) * (p[:, 2] + nxt[:, 2])),
                     np.sum((p[:, 2] - nxt[:, 2]) * (p[:, 0] + nxt[:, 0])),
                     np.sum((p[:, 0] - nxt[:, 0]) * (p[:, 1] + nxt[:, 1]))])


def _convex(p: np.ndarray) -> bool:
    """Every fan triangle of the (k, 3) polygon turns the same way as the polygon (Newell normal).
    A polygon with area but no net area (a figure eight) is not convex."""
    normal = _newell(p)
    p = p - p.mean(axis=0)
    fan = np.cross(p[1:-1] - p[0], p[2:] - p[0])
    nn = float(normal @ normal)
    if nn <= 1e-24 * float((fan * fan).sum(axis=1).max()):
        return not fan.any()
    return bool((fan @ normal >= -1e-12 * nn).all())


OPTIMAL_CORNERS = 32  # polygons up to this many corners get the best-shaped triangulation (O(k^3))


def triangulate_polygon(p: np.ndarray, optimal_up_to: int = OPTIMAL_CORNERS) -> np.ndarray | None:
    """Triangulate a simple, possibly non-convex polygon, in the plane of its Newell normal.

    Polygons of up to :data:`OPTIMAL_CORNERS` corners get, among all their triangulations, one whose
    worst triangle is best shaped (dynamic programming over the diagonals inside the polygon); larger
    ones are ear-clipped, the best-shaped ear first. Slivers matter here: a sun view resolves a thin
    face's share of sun worst.

    Parameters
    ----------
    p : (k, 3) float64
        Corners [any length unit] in order; planar or nearly so (a non-planar polygon is triangulated
        as its projection on that plane).
    optimal_up_to : int
        Most corners for the best-shaped triangulation; more are ear-clipped.

    Returns
    -------
    (k - 2, 3) int64 or None
        Corner indices of triangles that tile the polygon, each turning the way the polygon turns
        (so the faces' normals keep the file's winding); None when the polygon is not simple (its
        edges cross, or it has no area), where no triangulation covers it.
    """
    k = len(p)
    p = p - p.mean(axis=0)
    normal = _newell(p)
    size = float(np.linalg.norm(normal))  # twice the polygon's area
    if size == 0.0 or not np.isfinite(size):
        return None
    n = normal / size
    e1 = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)  # e1 x e2 = n: the polygon turns counter-clockwise in (e1, e2)
    q = p @ np.column_stack([e1, e2])  # an orthonormal frame of its plane: shapes kept
    tol = 1e-12 * float(np.ptp(q, axis=0).max()) ** 2
    tris = _optimal_triangles(q, tol) if k <= optimal_up_to else None
    if tris is None:
        tris = _ear_triangles(q, tol)
    if tris is None:
        return None
    area = np.array([_turn(q, *t) for t in tris])
    # a simple polygon's triangles tile it: none turns back, and they add up to its (projected) area
    if (area < -tol).any() or not math.isclose(float(area.sum()), size, rel_tol=1e-9, abs_tol=tol):
        return None
    return np.array(tris, dtype=np.int64)


def _turn(q: np.ndarray, a, b, c):
    """Twice the signed area of the 2-D triangle (a b c) of corners ``q`` (``c`` may be an index array);
    > 0 counter-clockwise."""
    return (q[b, 0] - q[a, 0]) * (q[c, 1] - q[a, 1]) - (q[b, 1] - q[a, 1]) * (q[c, 0] - q[a, 0])


def _shape(q: np.ndarray, a: int, b: int, c: int) -> float:
    """1 for an equilateral triangle, 0 for a sliver, < 0 turned over."""
    d2 = sum(float(((q[x] - q[y]) ** 2).sum()) for x, y in ((a, b), (b, c), (c, a)))
    return 2.0 * math.sqrt(3.0) * _turn(q, a, b, c) / d2 if d2 > 0 else 0.0


def _inside_diagonals(q: np.ndarray, tol: float) -> np.ndarray:
    """(k, k) bool: which corner pairs the polygon's edges or a diagonal inside it join. A diagonal
    crosses no edge, passes through no other corner, and its midpoint is inside (even-odd rule)."""
    k = len(q)
    ok = np.zeros((k, k), bool)
    e0 = np.arange(k)
    e1 = (e0 + 1) % k
    ok[e0, e1] = ok[e1, e0] = True
    ii, jj = np.triu_indices(k, 2)
    keep = ~((ii == 0) & (jj == k - 1))  # that pair is an edge
    ii, jj = ii[keep], jj[keep]
    if not len(ii):
        return ok
    a, b = q[ii], q[jj]  # (P, 2)
    d = b - a

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    c0 = q[e0][None] - a[:, None]  # (P, k): corners relative to each diagonal's start
    s0 = cross(d[:, None], c0)  # which side of the diagonal each corner lies on
    s1 = s0[:, e1]
    edge = (q[e1] - q[e0])[None]
    t0 = cross(edge, a[:, None] - q[e0][None])  # which side of each edge the diagonal's ends lie on
    t1 = cross(edge, b[:, None] - q[e0][None])
    apart = (e0[None] != ii[:, None]) & (e0[None] != jj[:, None])
    others = apart & (e1[None] != ii[:, None]) & (e1[None] != jj[:, None])
    crosses = (others & (s0 * s1 < 0) & (t0 * t1 < 0)).any(axis=1)
    dd = (d * d).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        along = (c0 * d[:, None]).sum(axis=2) / dd[:, None]
    through = (apart & (np.abs(s0) <= tol) & (along > 0) & (along < 1)).any(axis=1)
    mid = 0.5 * (a + b)
    y0, y1 = q[e0, 1][None], q[e1, 1][None]
    span = (y0 > mid[:, 1:2]) != (y1 > mid[:, 1:2])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = q[e0, 0][None] + (mid[:, 1:2] - y0) * (q[e1, 0] - q[e0, 0])[None] / (y1 - y0)
    inside = np.count_nonzero(span & (mid[:, 0:1] < x_at), axis=1) % 2 == 1
    good = ~crosses & ~through & inside & (dd > 0)
    ok[ii, jj] = ok[jj, ii] = good
    return ok


def _optimal_triangles(q: np.ndarray, tol: float) -> list[tuple[int, int, int]] | None:
    """The triangulation whose worst-shaped triangle is best (None if the diagonals allow none)."""
    k = len(q)
    ok = _inside_diagonals(q, tol)
    # every triangle (i, m, j): twice its signed area and its shape
    u = q[None, :, None] - q[:, None, None]  # m - i
    v = q[None, None, :] - q[:, None, None]  # j - i
    turn = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    d2 = (u ** 2).sum(-1) + (v ** 2).sum(-1) + ((v - u) ** 2).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        shape = np.where(d2 > 0, 2.0 * math.sqrt(3.0) * turn / d2, 0.0)
    best = np.full((k, k), -np.inf)
    pick = np.full((k, k), -1)
    best[np.arange(k - 1), np.arange(1, k)] = np.inf
    for span in range(2, k):
        for i in range(k - span):
            j = i + span
            if not ok[i, j]:
                continue
            m = np.arange(i + 1, j)
            usable = ok[i, m] & ok[m, j] & (turn[i, m, j] >= -tol)
            if not usable.any():
                continue
            score = np.where(usable, np.minimum(np.minimum(best[i, m], best[m, j]), shape[i, m, j]), -np.inf)
            at = int(np.argmax(score))
            if score[at] > -np.inf:
                best[i, j], pick[i, j] = score[at], m[at]
    if pick[0, k - 1] < 0:
        return None
    tris, todo = [], [(0, k - 1)]
    while todo:
        i, j = todo.pop()
        if j - i < 2:
            continue
        m = int(pick[i, j])
        tris.append((i, m, j))
        todo += [(i, m), (m, j)]
    return tris


def _ear_triangles(q: np.ndarray, tol: float) -> list[tuple[int, int, int]] | None:
    """Ear clipping, the best-shaped ear first; None when no ear can be cut (edges cross)."""

    def holds_another(a, b, c, idx):  # a corner other than a, b, c (and not on one of them) in or on (a b c)
        o = np.asarray(idx)
        o = o[~((q[o] == q[a]).all(axis=1) | (q[o] == q[b]).all(axis=1) | (q[o] == q[c]).all(axis=1))]
        return bool(((_turn(q, a, b, o) >= -tol) & (_turn(q, b, c, o) >= -tol) & (_turn(q, c, a, o) >= -tol)).any())

    idx = list(range(len(q)))
    tris = []
    while len(idx) > 3:
        m = len(idx)
        ears = [j for j in range(m) if _turn(q, idx[j - 1], idx[j], idx[(j + 1) % m]) > tol
                and not holds_another(idx[j - 1], idx[j], idx[(j + 1) % m], idx)]
        ear = max(ears, key=lambda j: _shape(q, idx[j - 1], idx[j], idx[(j + 1) % m]), default=None)
        if ear is None:  # only straight corners left to cut (collinear runs): a zero-area triangle
            ear = next((j for j in range(m) if abs(_turn(q, idx[j - 1], idx[j], idx[(j + 1) % m])) <= tol), None)
        if ear is None:
            return None
        tris.append((idx[ear - 1], idx[ear], idx[(ear + 1) % m]))
        del idx[ear]
    tris.append(tuple(idx))
    return tris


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
                if not _convex(p):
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
    import pywavefront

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


# ----------------------------------------------------------------------------------------------
# instanced trees: one model + per-tree transforms


@dataclass(frozen=True)
class TreeModel:
    """One tree model in its own frame: z up, trunk base centre at the origin.

    Attributes
    ----------
    mesh : TriangleMesh
        TREE faces in model units.
    height : float
        Model height (max z - min z) in model units.
    """

    mesh: TriangleMesh
    height: float


def read_tree_model(path: str | Path, up: str = "y") -> TreeModel:
    """Read an OBJ tree model and move it into the model frame (z up, trunk base at the origin).

    Parameters
    ----------
    path : path-like
        Wavefront OBJ.
    up : {"y", "z"}
        The model's up axis. Y-up models (most exporters) are turned by ``(x, y, z) -> (x, -z, y)``,
        a proper rotation (det +1) that keeps the winding.

    Notes
    -----
    The pivot is the centre of the bounding box of the model's lowest vertices (within 0.5% of its
    height of the lowest point): the trunk base for a tree standing on its trunk.
    """
    m = read_obj(path)
    v = m.vertices.copy()
    if up == "y":
        v = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    elif up != "z":
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    zmin, zmax = float(v[:, 2].min()), float(v[:, 2].max())
    height = zmax - zmin
    if not height > 0:
        raise InputFileError(f"{path}: the tree model is flat (height 0)")
    low = v[v[:, 2] <= zmin + 0.005 * height]
    pivot = np.array([0.5 * (low[:, 0].min() + low[:, 0].max()), 0.5 * (low[:, 1].min() + low[:, 1].max()), zmin])
    mesh = TriangleMesh(v - pivot, m.faces, m.kind, m.cell, m.material, list(m.material_names))
    return TreeModel(mesh, height)


@dataclass(frozen=True)
class TreeInstances:
    """Copies of one tree model: per-tree position, scale and rotation.

    Attributes
    ----------
    model : TreeModel
    xyz : (n, 3) float64
        [m] trunk base centre in the DSM's CRS.
    scale : (n,) float64
        Uniform scale (model units -> m).
    rotation : (n,) float64
        [deg] counter-clockwise about +z, seen from above.

    Notes
    -----
    Faces are numbered instance by instance: face ``k`` of instance ``i`` is face
    ``i * faces_per_instance + k`` of the configuration's tree faces. Positions are transformed in
    float32 with exactly the operations of ``sunview_instanced.vert`` (``precise``, no fused
    multiply-add), so an instanced draw and a merged draw rasterise bit-identical triangles.
    """

    model: TreeModel
    xyz: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray

    @property
    def n(self) -> int:
        return int(len(self.xyz))

    @property
    def faces_per_instance(self) -> int:
        return self.model.mesh.n_faces

    @property
    def n_faces(self) -> int:
        return self.n * self.faces_per_instance

    def instance_array(self, origin: np.ndarray) -> np.ndarray:
        """(n, 8) float32 per-instance attributes: translation (recentred on ``origin``), scale, cos, sin, 0, 0."""
        out = np.zeros((self.n, 8), dtype=np.float32)
        out[:, :3] = self.xyz - np.asarray(origin, np.float64)  # float64 subtraction first
        out[:, 3] = self.scale
        a = np.radians(self.rotation)
        out[:, 4] = np.cos(a)
        out[:, 5] = np.sin(a)
        return out

    @staticmethod
    def transform32(inst: np.ndarray, points: np.ndarray, translate: bool = True) -> np.ndarray:
        """(n, m, 3) float32: model points (m, 3) placed by each instance, float32 as in the shader.

        ``p = (c*x - s*y, s*x + c*y, z) * scale + t``; without ``translate`` only the rotation (normals).
        """
        p = np.asarray(points, dtype=np.float32)
        c, s = inst[:, 4:5], inst[:, 5:6]
        x, y, z = p[None, :, 0], p[None, :, 1], p[None, :, 2]
        rx = c * x - s * y
        ry = s * x + c * y
        rz = np.broadcast_to(z, rx.shape)
        out = np.stack([rx, ry, rz], axis=-1)
        if translate:
            out = out * inst[:, None, 3:4] + inst[:, None, 0:3]
        return out.astype(np.float32, copy=False)

    def local_vertices(self, origin: np.ndarray) -> np.ndarray:
        """(n * n_model_vertices, 3) float32: every instance's vertices, recentred on ``origin``."""
        return self.transform32(self.instance_array(origin), self.model.mesh.vertices).reshape(-1, 3)

    def local_probes(self, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Probe records' geometry, float32 and transformed exactly as in ``probe.comp``.

        Returns
        -------
        centroids (n_faces, 3) (recentred), normals (n_faces, 3), edges (n_faces, 2, 3) [m]
            (``v1 - v0``, ``v2 - v0``: rotated, then scaled).
        """
        inst = self.instance_array(origin)
        m = self.model.mesh
        cent = self.transform32(inst, m.centroids).reshape(-1, 3)
        nrm = self.transform32(inst, m.normals, translate=False).reshape(-1, 3)
        t = m.triangles
        edges = []
        for e in (t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]):
            r = self.transform32(inst, e, translate=False) * inst[:, None, 3:4]
            edges.append(r.astype(np.float32, copy=False).reshape(-1, 3))
        return cent, nrm, np.stack(edges, axis=1)

    def normals(self) -> np.ndarray:
        """(n_faces, 3) float64 unit normals of every instance's faces (the model's, rotated about z)."""
        a = np.radians(self.rotation)[:, None]
        n = self.model.mesh.normals[None]
        c, s = np.cos(a), np.sin(a)
        return np.stack([c * n[..., 0] - s * n[..., 1], s * n[..., 0] + c * n[..., 1],
                         np.broadcast_to(n[..., 2], c.shape[:1] + n.shape[1:2])], axis=-1).reshape(-1, 3)

    def mesh(self, origin: np.ndarray) -> TriangleMesh:
        """All instances as one TREE mesh in the DSM's CRS (float64 of the float32 positions + ``origin``)."""
        m = self.model.mesh
        verts = self.local_vertices(origin).astype(np.float64) + np.asarray(origin, np.float64)
        nv = len(m.vertices)
        faces = (m.faces[None, :, :] + (np.arange(self.n) * nv)[:, None, None]).reshape(-1, 3)
        return TriangleMesh(verts, faces, np.tile(m.kind, self.n), np.tile(m.cell, self.n),
                            np.tile(m.material, self.n), list(m.material_names))


def read_positions(path: str | Path, crs: str | None = None,
                   warn: Callable[[str], None] | None = None) -> tuple[dict[str, np.ndarray], str | None]:
    """Tree positions from a CSV (columns x, y, optional z, height or scale, rotation) or GeoJSON points.

    Parameters
    ----------
    path : str or Path
        CSV with columns ``x, y`` (or ``lon, lat`` / ``longitude, latitude`` [deg], WGS84), optional
        ``z`` [m], ``height`` [m] or ``scale``, ``rotation`` [deg]; or GeoJSON Point features,
        ``[x, y(, z)]`` coordinates, ``height``/``scale``/``rotation``/``z`` properties.
    crs : str, optional
        The CRS of the positions (config key ``trees.crs``), over what the file says.
    warn : callable, optional
        Called with a one-line note (a GeoJSON read in the DSM's CRS against RFC 7946).

    Returns
    -------
    cols : dict
        ``x``, ``y`` (n,) float64 [m or deg]; ``z``, ``height``, ``scale``, ``rotation`` (n,) float64
        or absent.
    crs : str or None
        The CRS of ``x``, ``y`` (:func:`positions_in_dsm_crs` moves them to the DSM's); None: already
        the DSM's. Without ``crs``: CSV ``x, y`` are in the DSM's CRS, ``lon, lat`` are :data:`LONLAT`;
        GeoJSON follows its ``crs`` member, else RFC 7946 (:data:`LONLAT`), except that coordinates
        which cannot be longitude/latitude are read in the DSM's CRS, with a note.

    Raises
    ------
    InputFileError
        Missing or malformed file, missing x/y, non-finite values.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: tree positions file not found")
    cols: dict[str, np.ndarray] = {}
    geojson = is_geojson(path)
    file_crs = None
    try:
        if geojson:
            feats, file_crs = read_features(path)
            rows = []
            for f in feats:
                g = f.get("geometry") or {}
                if g.get("type") != "Point":
                    raise ValueError(f"feature geometry {g.get('type')!r} is not a Point")
                xyz = list(g["coordinates"]) + [np.nan]
                props = f.get("properties") or {}
                rows.append({"x": xyz[0], "y": xyz[1], "z": props.get("z", xyz[2]),
                             **{k: props[k] for k in ("height", "scale", "rotation") if k in props}})
            frame = pd.DataFrame(rows)
        else:
            frame = pd.read_csv(path)
    except (ValueError, KeyError, TypeError, IndexError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputFileError(f"{path}: cannot read tree positions ({exc})") from None
    frame.columns = [str(c).strip().lower() for c in frame.columns]
    if not geojson and not {"x", "y"} <= set(frame.columns):
        for lon, lat in (("lon", "lat"), ("longitude", "latitude")):
            if {lon, lat} <= set(frame.columns):
                frame = frame.drop(columns=[c for c in ("x", "y") if c in frame.columns])
                frame = frame.rename(columns={lon: "x", lat: "y"})
                file_crs = LONLAT
                break
    missing = [c for c in ("x", "y") if c not in frame.columns]
    if missing:
        raise InputFileError(f"{path}: tree positions need columns x and y (missing {', '.join(missing)}) "
                             "or lon and lat; optional: z, height or scale, rotation")
    for c in ("x", "y", "z", "height", "scale", "rotation"):
        if c in frame.columns:
            try:
                vals = frame[c].to_numpy(dtype=np.float64)
            except (ValueError, TypeError):
                raise InputFileError(f"{path}: column {c!r} is not numeric") from None
            if c == "z" and np.isnan(vals).all():
                continue
            if c == "rotation":
                vals = np.nan_to_num(vals, nan=0.0)  # a missing rotation is 0
            if not np.isfinite(vals).all():
                raise InputFileError(f"{path}: column {c!r} has empty or non-finite values")
            cols[c] = vals
    for c in ("height", "scale"):
        if c in cols and (cols[c] <= 0).any():
            raise InputFileError(f"{path}: column {c!r} must be > 0")
    if crs is not None:
        return cols, crs
    if geojson:
        return cols, coordinates_crs(file_crs, cols["x"], cols["y"], path, warn, hint="trees.crs or a 'crs' member")
    return cols, file_crs


def positions_in_dsm_crs(cols: dict[str, np.ndarray], crs: str | None, dsm_crs_wkt: str | None,
                         source: Path) -> dict[str, np.ndarray]:
    """``cols`` with ``x``, ``y`` moved from ``crs`` into the DSM's CRS [m] (None: already there).

    Heights (``z``, ``height``) and rotations are kept as given.

    Raises
    ------
    InputFileError
        ``crs`` unknown, or given while the DSM has no CRS.
    """
    if crs is None:
        return cols
    import rasterio
    from rasterio.crs import CRS
    from rasterio.errors import CRSError
    from rasterio.warp import transform

    try:
        src = parse_crs(crs)
    except (CRSError, ValueError) as exc:
        raise InputFileError(f"{source}: unknown CRS {crs!r} of the tree positions ({exc})") from None
    if dsm_crs_wkt is None:
        raise InputFileError(f"{source}: the tree positions are in {crs}, but the DSM has no CRS to move them "
                             "into; give x, y in the DSM's grid")
    dst = CRS.from_wkt(dsm_crs_wkt)
    if src == dst or not len(cols["x"]):
        return cols
    if src.is_geographic:
        bad = np.flatnonzero(not_lonlat(cols["x"], cols["y"]))
        if len(bad):
            b = int(bad[0])
            raise InputFileError(f"{source}: {len(bad)} tree position(s) are not longitude/latitude in {crs} "
                                 f"(first: tree {b + 1} at x={cols['x'][b]:.2f}, y={cols['y'][b]:.2f}); check their "
                                 "CRS (key trees.crs, or the GeoJSON's 'crs' member)")
    try:
        with rasterio.Env():
            x, y = transform(src, dst, cols["x"].tolist(), cols["y"].tolist())
    except Exception as exc:  # PROJ's errors (rasterio._err.CPLE_*) have no public class
        raise InputFileError(f"{source}: the tree positions cannot be moved from {crs} into the DSM's CRS "
                             f"({exc}); check their CRS (key trees.crs)") from None
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        bad = int(np.flatnonzero(~(np.isfinite(x) & np.isfinite(y)))[0])
        raise InputFileError(f"{source}: tree {bad + 1} (x={cols['x'][bad]}, y={cols['y'][bad]}) cannot be moved "
                             f"from {crs} into the DSM's CRS")
    return {**cols, "x": x, "y": y}


def place_instances(model: TreeModel, cols: dict[str, np.ndarray], ground=None) -> TreeInstances:
    """Instances from position columns (see :func:`read_positions`).

    ``scale`` = ``height / model.height`` when a height is given, else the ``scale`` column, else 1;
    ``z`` defaults to ``ground(x, y)`` [m] (the DSM under the trunk).
    """
    x, y = cols["x"], cols["y"]
    if "z" in cols:
        z = cols["z"]
    elif ground is not None:
        z = np.asarray(ground(x, y), dtype=np.float64)
    else:
        z = np.zeros_like(x)
    if "height" in cols:
        scale = cols["height"] / model.height
    else:
        scale = cols.get("scale", np.ones_like(x))
    rot = cols.get("rotation", np.zeros_like(x))
    return TreeInstances(model, np.column_stack([x, y, z]), np.asarray(scale, np.float64), np.asarray(rot, np.float64))


@dataclass
class TreeSet:
    """One configuration's dynamic geometry: merged OBJ meshes, then optionally instanced trees.

    Attributes
    ----------
    merged : TriangleMesh
        The configuration's OBJ files, merged (DSM CRS).
    instances : TreeInstances or None
    origin : (3,) float64
        [m] scene centre the instances are recentred on (their float32 positions depend on it).
    """

    merged: TriangleMesh
    instances: TreeInstances | None = None
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @cached_property
    def mesh(self) -> TriangleMesh:
        """Every tree face: the merged OBJ faces first, then the instances, instance by instance."""
        if self.instances is None or self.instances.n == 0:
            return self.merged
        inst = self.instances.mesh(self.origin)
        return inst if self.merged.n_faces == 0 else TriangleMesh.concatenate([self.merged, inst])

    @property
    def n_faces(self) -> int:
        return self.merged.n_faces + (self.instances.n_faces if self.instances is not None else 0)

    @property
    def n_vertices(self) -> int:
        """Vertices of the merged form (OBJ vertices + every instance's copy of the model's)."""
        inst = self.instances
        return len(self.merged.vertices) + (inst.n * len(inst.model.mesh.vertices) if inst is not None else 0)


class TreeFaces:
    """A configuration's tree faces as a run reads them, without the merged mesh of its instances.

    A run needs the trees' face count, unit normals and areas, and the box and DSM coverage of their
    vertices; the merged mesh of 10,000 instanced trees (vertices, faces, kinds, cells, materials:
    175 MiB for 3.9 M faces) is needed only by transmission (leaf vs trunk materials) and per-face
    output. Here normals and areas are computed from the merged form instance chunk by instance chunk
    (the same operations face by face, so the same values as :attr:`TreeSet.mesh`'s) and vertex
    bounds and counts chunk by chunk; any other attribute is the merged mesh's, built on first use.

    Parameters
    ----------
    trees : TreeSet
        With instances (for OBJ meshes alone, the merged mesh is the data: use ``trees.merged``).
    """

    #: instances per chunk (about 0.8 M faces of a 390-face model)
    CHUNK = 2048

    def __init__(self, trees: TreeSet):
        self.tree_set = trees

    @property
    def n_faces(self) -> int:
        return self.tree_set.n_faces

    @property
    def built(self) -> bool:
        """Whether the merged mesh exists (something needed more than this class gives)."""
        return "mesh" in self.tree_set.__dict__

    def _parts(self):
        """Meshes holding the configuration's faces in order: the OBJ part, then chunks of instances."""
        ts = self.tree_set
        if self.built:
            yield ts.mesh
            return
        if ts.merged.n_faces:
            yield ts.merged
        inst = ts.instances
        for a in range(0, inst.n if inst is not None else 0, self.CHUNK):
            b = a + self.CHUNK
            yield TreeInstances(inst.model, inst.xyz[a:b], inst.scale[a:b], inst.rotation[a:b]).mesh(ts.origin)

    @cached_property
    def _area_normals(self) -> tuple[np.ndarray, np.ndarray]:
        parts = [(m.area, m.normals) for m in self._parts()]
        return (np.concatenate([a for a, _ in parts]), np.concatenate([n for _, n in parts])) if parts else \
            (np.zeros(0), np.zeros((0, 3)))

    @property
    def area(self) -> np.ndarray:
        """(n_faces,) float64 [m2], as :attr:`TriangleMesh.area` of the merged mesh."""
        return self._area_normals[0]

    @property
    def normals(self) -> np.ndarray:
        """(n_faces, 3) float64 unit normals, as :attr:`TriangleMesh.normals` of the merged mesh."""
        return self._area_normals[1]

    def vertex_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,) float64 [m, DSM CRS]: the box of every vertex of the merged form."""
        boxes = [vertex_bounds(m) for m in self._parts() if len(m.vertices)]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)

    def vertices_inside(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> tuple[int, int]:
        """(inside, all): vertices of the merged form with x, y [m] inside the given closed box."""
        counts = [vertices_inside(m, x_lo, x_hi, y_lo, y_hi) for m in self._parts()]
        return sum(c[0] for c in counts), sum(c[1] for c in counts)

    def __getattr__(self, name: str):
        # only attributes this class lacks get here: the merged mesh's (built once, kept on the TreeSet)
        if name.startswith("_") or name == "tree_set":
            raise AttributeError(name)
        return getattr(self.tree_set.mesh, name)


def as_tree_set(trees: "TreeSet | TreeFaces | TriangleMesh") -> TreeSet:
    """The :class:`TreeSet` behind ``trees`` (a bare mesh: a set of its merged faces alone)."""
    if isinstance(trees, TreeFaces):
        return trees.tree_set
    return TreeSet(trees) if isinstance(trees, TriangleMesh) else trees


def vertices_inside(mesh: "TriangleMesh | TreeFaces", x_lo: float, x_hi: float, y_lo: float,
                    y_hi: float) -> tuple[int, int]:
    """(inside, all): a mesh's vertices with x, y [m] inside the given closed box (of a
    :class:`TreeFaces`, chunk by chunk)."""
    if isinstance(mesh, TreeFaces):
        return mesh.vertices_inside(x_lo, x_hi, y_lo, y_hi)
    v = mesh.vertices
    return int(((v[:, 0] >= x_lo) & (v[:, 0] <= x_hi) & (v[:, 1] >= y_lo) & (v[:, 1] <= y_hi)).sum()), len(v)


def vertex_bounds(mesh: "TriangleMesh | TreeFaces") -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) float64 [m]: the box of a mesh's vertices (of a :class:`TreeFaces`, chunk by chunk)."""
    if isinstance(mesh, TreeFaces):
        return mesh.vertex_bounds()
    return mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
