"""Instanced trees: one OBJ tree model placed at many positions (CSV, or points in a vector file).

A configuration may give its trees as positions plus one model (:class:`TreeInstances`): drawn with
instancing, or expanded into a merged mesh, bit-identically.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from pyproj.exceptions import CRSError, ProjError

from uhi_sim.errors import InputFileError
from uhi_sim.scene.dsm import HEIGHT_RANGE, TREE_HEIGHT_MAX
from uhi_sim.scene.mesh import TriangleMesh
from uhi_sim.scene.obj import read_obj
from uhi_sim.scene.vector import LONLAT, coordinates_crs, not_lonlat, parse_crs, point_xyz, read_layer, transformer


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


#: file name endings of tree position files read as CSV; any other file is a vector file (GDAL)
CSV_SUFFIXES = (".csv", ".txt")
#: the columns a tree positions file may give besides x, y
TREE_COLUMNS = ("z", "height", "scale", "rotation")


def read_positions(path: str | Path, crs: str | None = None, warn: Callable[[str], None] | None = None,
                   layer: str | None = None, key: str = "trees.positions"
                   ) -> tuple[dict[str, np.ndarray], str | None]:
    """Tree positions from a CSV (columns x, y, optional z, height or scale, rotation) or the points of
    a vector file.

    Parameters
    ----------
    path : str or Path
        CSV (``.csv``, ``.txt``) with columns ``x, y`` (or ``lon, lat`` / ``longitude, latitude`` [deg],
        WGS84), optional ``z`` [m], ``height`` [m] or ``scale``, ``rotation`` [deg]; or any vector file
        GDAL reads (GeoJSON, GeoPackage, Shapefile, FlatGeobuf) of Point features, ``x, y(, z)``
        coordinates, ``height``/``scale``/``rotation``/``z`` attributes (a ``z`` attribute over the
        point's own z).
    crs : str, optional
        The CRS of the positions (config key ``trees.crs``), over what the file says.
    warn : callable, optional
        Called with a one-line note (a GeoJSON read in the DSM's CRS against RFC 7946, GDAL's warnings).
    layer : str, optional
        The layer of a vector file with several.
    key : str
        The config key of the file, for messages.

    Returns
    -------
    cols : dict
        ``x``, ``y`` (n,) float64 [m or deg]; ``z``, ``height``, ``scale``, ``rotation`` (n,) float64
        or absent.
    crs : str or None
        The CRS of ``x``, ``y`` (:func:`positions_in_dsm_crs` moves them to the DSM's); None: already
        the DSM's. Without ``crs``: CSV ``x, y`` are in the DSM's CRS, ``lon, lat`` are :data:`LONLAT`;
        a vector file's own CRS (:func:`uhi_sim.scene.vector.coordinates_crs`: a GeoJSON without a
        ``crs`` member is RFC 7946's :data:`LONLAT`, except that coordinates which cannot be
        longitude/latitude are read in the DSM's CRS, with a note).

    Raises
    ------
    InputFileError
        Missing or malformed file, a feature that is not a point, missing x/y, non-finite values.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: tree positions file not found")
    is_csv = path.suffix.lower() in CSV_SUFFIXES
    if is_csv:
        if layer is not None:
            raise InputFileError(f"{path}: {key}: a CSV file has no layers; leave 'layer' out")
        frame, file_crs = _csv_positions(path)
        empty = "a header and no rows"
    else:
        vec = read_layer(path, layer, ("Point",), "the tree positions", key, warn)
        xyz = point_xyz(vec.geometries)
        frame = pd.DataFrame({"x": xyz[:, 0], "y": xyz[:, 1],
                              **{c: vec.attributes[c] for c in TREE_COLUMNS if c in vec.attributes}})
        if "z" in frame.columns:  # a z attribute where given, else the point's own z
            null = pd.isna(frame["z"]).to_numpy()
            frame["z"] = frame["z"].astype(object)
            frame.loc[null, "z"] = xyz[null, 2]
        else:
            frame["z"] = xyz[:, 2]
        empty = f"no Point features in layer {vec.name!r}"
    if not len(frame):
        raise InputFileError(f"{path}: no trees in the tree positions file ({empty}); "
                             "add trees, or drop the configuration's 'trees' key for a configuration without them")
    missing = [c for c in ("x", "y") if c not in frame.columns]
    if missing:
        raise InputFileError(f"{path}: tree positions need columns x and y (missing {', '.join(missing)}) "
                             "or lon and lat; optional: z, height or scale, rotation")
    cols: dict[str, np.ndarray] = {}
    for c in ("x", "y", *TREE_COLUMNS):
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
    if not is_csv:
        return cols, coordinates_crs(vec, cols["x"], cols["y"], warn, hint="trees.crs or a 'crs' member")
    return cols, file_crs


def _csv_positions(path: Path) -> tuple[pd.DataFrame, str | None]:
    """The CSV's columns (names lower-cased; ``lon, lat`` renamed ``x, y``) and the CRS the columns say
    (:data:`LONLAT` for ``lon, lat``, else None)."""
    try:
        frame = pd.read_csv(path)
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputFileError(f"{path}: cannot read tree positions ({exc})") from None
    frame.columns = [str(c).strip().lower() for c in frame.columns]
    both = [pair for pair in (("lon", "lat"), ("longitude", "latitude")) if set(pair) <= set(frame.columns)]
    if {"x", "y"} <= set(frame.columns) and both:
        raise InputFileError(f"{path}: the tree positions have both x, y and {', '.join(both[0])} columns; keep one "
                             "pair (x, y in the DSM's CRS or trees.crs; lon, lat in WGS84)")
    if not {"x", "y"} <= set(frame.columns) and both:
        lon, lat = both[0]
        frame = frame.drop(columns=[c for c in ("x", "y") if c in frame.columns])
        return frame.rename(columns={lon: "x", lat: "y"}), LONLAT
    return frame, None


def positions_in_dsm_crs(cols: dict[str, np.ndarray], crs: str | None, dsm_crs_wkt: str | None,
                         source: Path) -> dict[str, np.ndarray]:
    """``cols`` with ``x``, ``y`` moved from ``crs`` into the DSM's CRS [m] (None: already there), with pyproj.

    Heights (``z``, ``height``) and rotations are kept as given.

    Raises
    ------
    InputFileError
        ``crs`` unknown, or given while the DSM has no CRS.
    """
    if crs is None:
        return cols
    try:
        src = parse_crs(crs)
    except CRSError as exc:
        raise InputFileError(f"{source}: unknown CRS {crs!r} of the tree positions ({exc})") from None
    if dsm_crs_wkt is None:
        raise InputFileError(f"{source}: the tree positions are in {crs}, but the DSM has no CRS to move them "
                             "into; give x, y in the DSM's grid")
    if not len(cols["x"]):
        return cols
    if src.is_geographic:
        bad = np.flatnonzero(not_lonlat(cols["x"], cols["y"]))
        if len(bad):
            b = int(bad[0])
            raise InputFileError(f"{source}: {len(bad)} tree position(s) are not longitude/latitude in {crs} "
                                 f"(first: tree {b + 1} at x={cols['x'][b]:.2f}, y={cols['y'][b]:.2f}); check their "
                                 "CRS (key trees.crs, or the file's own CRS)")
    try:
        move = transformer(crs, dsm_crs_wkt)
        if move is None:
            return cols
        x, y = move.transform(cols["x"], cols["y"])
    except (CRSError, ProjError) as exc:
        raise InputFileError(f"{source}: the tree positions cannot be moved from {crs} into the DSM's CRS "
                             f"({exc}); check their CRS (key trees.crs)") from None
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        bad = int(np.flatnonzero(~(np.isfinite(x) & np.isfinite(y)))[0])
        raise InputFileError(f"{source}: tree {bad + 1} (x={cols['x'][bad]}, y={cols['y'][bad]}) cannot be moved "
                             f"from {crs} into the DSM's CRS")
    return {**cols, "x": x, "y": y}


def check_tree_heights(model: TreeModel, cols: dict[str, np.ndarray], source: Path) -> None:
    """Each tree's height (``height``, else ``scale`` x the model's height) is at most
    :data:`~uhi_sim.scene.dsm.TREE_HEIGHT_MAX`, and a given ``z`` is within
    :data:`~uhi_sim.scene.dsm.HEIGHT_RANGE`.

    Raises
    ------
    InputFileError
        Naming the file, the first tree and its value.
    """
    heights = cols["height"] if "height" in cols else cols.get("scale", np.ones(len(cols["x"]))) * model.height
    tall = np.flatnonzero(heights > TREE_HEIGHT_MAX)
    if len(tall):
        i = int(tall[0])
        what = "height" if "height" in cols else f"scale x the model's height {model.height:g}"
        raise InputFileError(f"{source}: {len(tall)} tree(s) taller than {TREE_HEIGHT_MAX:g} m (first: tree {i + 1}, "
                             f"{what} = {heights[i]:g} m); a tree's height is in metres (column height, or scale "
                             "times the model's height)")
    if "z" in cols:
        lo, hi = HEIGHT_RANGE
        odd = np.flatnonzero((cols["z"] < lo) | (cols["z"] > hi))
        if len(odd):
            i = int(odd[0])
            raise InputFileError(f"{source}: {len(odd)} tree(s) with z outside {lo:g}..{hi:g} m (first: tree {i + 1}, "
                                 f"z = {cols['z'][i]:g}); z is the height [m] of the trunk's foot in the DSM's frame")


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
