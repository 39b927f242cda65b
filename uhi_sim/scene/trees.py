"""Tree configurations (the dynamic data): OBJ files merged into one mesh, or one model instanced.

OBJ vertices are in the DSM's CRS, z up, metres. Polygons are triangulated (fan) by PyWavefront;
materials (``usemtl``) are kept per face so that leaves and trunks can be told apart.

A configuration may also be given as tree positions (CSV or GeoJSON points) plus one OBJ model
(:class:`TreeInstances`): drawn with instancing, or expanded into a merged mesh, bit-identically.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from functools import cached_property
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

    def local_probes(self, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n_faces, 3) float32 centroids (recentred) and normals, transformed as in ``probe_instanced.vert``."""
        inst = self.instance_array(origin)
        m = self.model.mesh
        cent = self.transform32(inst, m.centroids).reshape(-1, 3)
        nrm = self.transform32(inst, m.normals, translate=False).reshape(-1, 3)
        return cent, nrm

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


def read_positions(path: str | Path) -> dict[str, np.ndarray]:
    """Tree positions from a CSV (columns x, y, optional z, height or scale, rotation) or GeoJSON points.

    Returns
    -------
    dict
        ``x``, ``y`` (n,) float64 [m]; ``z``, ``height``, ``scale``, ``rotation`` (n,) float64 or absent.
        GeoJSON: Point features, ``[x, y(, z)]`` coordinates, ``height``/``scale``/``rotation``/``z`` properties.

    Raises
    ------
    InputFileError
        Missing or malformed file, missing x/y, non-finite values.
    """
    import json

    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: tree positions file not found")
    cols: dict[str, np.ndarray] = {}
    try:
        if path.suffix.lower() in (".geojson", ".json"):
            doc = json.loads(path.read_text(encoding="utf-8"))
            feats = doc.get("features", []) if isinstance(doc, dict) else []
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
    missing = [c for c in ("x", "y") if c not in frame.columns]
    if missing:
        raise InputFileError(f"{path}: tree positions need columns x and y (missing {', '.join(missing)}); "
                             "optional: z, height or scale, rotation")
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
    return cols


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
