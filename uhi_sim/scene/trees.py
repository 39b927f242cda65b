"""Tree configurations (the dynamic data): Wavefront OBJ files -> one merged triangle mesh.

OBJ vertices are in the DSM's CRS, z up, metres. Polygons are triangulated (fan) by PyWavefront;
materials (``usemtl``) are kept per face so that leaves and trunks can be told apart.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from uhi_sim.errors import InputFileError
from uhi_sim.scene.mesh import TREE, TriangleMesh, empty_mesh

log = logging.getLogger(__name__)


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


def read_obj(path: str | Path) -> TriangleMesh:
    """Read one Wavefront OBJ file as TREE faces.

    Parameters
    ----------
    path : path-like
        OBJ file; vertices in the DSM's CRS [m], z up.

    Returns
    -------
    TriangleMesh
        Indexed triangles with per-face material indices (material names from ``usemtl``).

    Raises
    ------
    InputFileError
        Missing, unreadable or malformed file, or a file without faces.
    """
    import pywavefront

    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: OBJ file not found")
    logging.getLogger("pywavefront").setLevel(logging.ERROR)
    try:
        scene = pywavefront.Wavefront(str(path), collect_faces=False, create_materials=True, parse=True)
    except Exception as exc:  # PyWavefront raises bare Exceptions, IndexError, ValueError ...
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputFileError(f"{path}: cannot read OBJ ({msg})") from None
    tris: list[np.ndarray] = []
    mats: list[np.ndarray] = []
    names: list[str] = []
    for mat in scene.materials.values():
        if not mat.vertices:
            continue
        pos = _positions(mat.vertex_format, mat.vertices)
        if len(pos) % 3:
            raise InputFileError(f"{path}: material {mat.name!r} has an incomplete triangle")
        name = mat.name or "default"
        if name not in names:
            names.append(name)
        tris.append(pos.reshape(-1, 3, 3))
        mats.append(np.full(len(pos) // 3, names.index(name), dtype=np.int16))
    if not tris:
        raise InputFileError(f"{path}: the OBJ file has no faces")
    triangles = np.concatenate(tris)
    if not np.isfinite(triangles).all():
        raise InputFileError(f"{path}: the OBJ file has non-finite vertex coordinates")
    return mesh_from_triangles(triangles, np.concatenate(mats), names)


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


def load_configuration(paths: list[Path]) -> TriangleMesh:
    """All OBJ files of one configuration merged into one mesh (one draw call). No files: no faces."""
    if not paths:
        return empty_mesh()
    return TriangleMesh.concatenate([read_obj(p) for p in paths])
