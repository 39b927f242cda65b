"""GPU geometry: the static DSM buffers and the dynamic tree-configuration buffers.

The paper's split: the DSM (static data) is uploaded once into ``GL_STATIC_DRAW``-style buffers that
are never written again; each tree configuration (dynamic data) streams through its own buffers,
orphaned (``Buffer.orphan``) before each write so the driver never stalls on a buffer still in use.

Vertex positions are recentred on the scene (``origin``) in float64 before the float32 upload: at a
northing of 5.8e6 m float32 resolves only 0.5 m, around the scene's centre it resolves micrometres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uhi_sim.scene.mesh import TriangleMesh


@dataclass
class Draw:
    """One draw call: a vertex array object, its index count and the id of its first face (+1)."""

    vao: object
    probe_vao: object
    n_indices: int
    n_faces: int
    id_base: int
    #: cull back faces: the DSM is a closed surface seen from above, its back faces are always
    #: hidden and would only win depth ties at edges (a far skirt against the plane it hangs from)
    cull: bool = False


@dataclass
class FaceTable:
    """CPU-side geometry of the faces in a store, in id order (row ``i`` is face id ``i + 1``).

    Attributes
    ----------
    centroids : (n, 3) float64
        [m] face centroids in the local (recentred) frame.
    normals : (n, 3) float64
        Unit normals (zero for degenerate faces).
    area : (n,) float64
        [m2]
    edges : (n, 2, 3) float32
        [m] ``v1 - v0`` and ``v2 - v0`` (the corners are ``centroid - (e1 + e2) / 3 + (0, e1, e2)``).
    duplicates : (2, d) int64
        Rows (``face``, ``first``): faces that exactly repeat an earlier face
        (:attr:`TriangleMesh.duplicate_of`), as table rows.
    kind : (n,) uint8
        TOP, WALL, SKIRT or TREE.
    """

    centroids: np.ndarray
    normals: np.ndarray
    area: np.ndarray
    edges: np.ndarray
    duplicates: np.ndarray
    kind: np.ndarray

    @classmethod
    def of(cls, mesh: TriangleMesh, origin: np.ndarray, offset: int = 0) -> "FaceTable":
        t = mesh.triangles
        edges = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]], axis=1).astype(np.float32)
        d = mesh.duplicate_of
        dup = np.flatnonzero(d != np.arange(len(d)))
        return cls(mesh.centroids - origin, mesh.normals, mesh.area, edges, np.stack([dup, d[dup]]) + offset,
                   mesh.kind)

    @classmethod
    def join(cls, parts: list["FaceTable"]) -> "FaceTable":
        cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ("centroids", "normals", "area", "edges",
                                                                            "kind")}
        return cls(cat["centroids"], cat["normals"], cat["area"], cat["edges"],
                   np.concatenate([p.duplicates for p in parts], axis=1), cat["kind"])


def _upload_arrays(mesh: TriangleMesh, origin: np.ndarray, id_base: int) -> dict[str, np.ndarray]:
    """Float32 / uint32 arrays for a mesh, recentred on ``origin`` (float64 subtraction first)."""
    local = (mesh.vertices - origin).astype(np.float32)
    cent = (mesh.centroids - origin).astype(np.float32)
    probe = np.empty(mesh.n_faces, dtype=[("c", "f4", 3), ("n", "f4", 3), ("e1", "f4", 3), ("e2", "f4", 3),
                                          ("id", "u4")])
    probe["c"] = cent
    probe["n"] = mesh.normals.astype(np.float32)
    t = mesh.triangles
    probe["e1"] = t[:, 1] - t[:, 0]
    probe["e2"] = t[:, 2] - t[:, 0]
    probe["id"] = np.arange(id_base, id_base + mesh.n_faces, dtype=np.uint32)
    return {"vertices": np.ascontiguousarray(local), "indices": mesh.faces.astype(np.uint32).ravel(),
            "probes": probe}


class GeometryStore:
    """Static DSM buffers plus orphaned dynamic buffers for the current configuration.

    Parameters
    ----------
    ctx : moderngl.Context
    programs : dict
        ``{"sunview": Program, "probe": Program}``.
    terrain : TriangleMesh
        The DSM mesh (static data).
    origin : (3,) float64
        [m] the scene centre subtracted before upload.
    """

    def __init__(self, ctx, programs: dict, terrain: TriangleMesh, origin: np.ndarray):
        self.ctx = ctx
        self.programs = programs
        self.origin = np.asarray(origin, dtype=np.float64)
        self.n_static = terrain.n_faces
        self._static_mesh = terrain
        self._dyn_mesh: TriangleMesh | None = None
        self._face_tables: dict[str, FaceTable] = {}
        self.bytes_uploaded = 0
        arr = _upload_arrays(terrain, self.origin, 1)
        # static data: written exactly once
        self._static = [ctx.buffer(arr["vertices"].tobytes()), ctx.buffer(arr["indices"].tobytes()),
                        ctx.buffer(arr["probes"].tobytes())]
        self.bytes_uploaded += sum(b.size for b in self._static)
        self.static_bytes = sum(b.size for b in self._static)
        self._static_draw = self._make_draw(*self._static, cull=True, n_indices=len(arr["indices"]),
                                            n_faces=terrain.n_faces, id_base=1)
        self._static_bounds = (terrain.vertices.min(axis=0) - self.origin,
                               terrain.vertices.max(axis=0) - self.origin) if terrain.n_faces else None
        # dynamic data: one set of buffers, orphaned for every configuration
        self._dyn = [ctx.buffer(reserve=16, dynamic=True) for _ in range(3)]
        self._dyn_draw: Draw | None = None
        self._dyn_bounds = None
        self.n_dynamic = 0
        self.dynamic_bytes = 0
        self.orphans = 0

    def _make_draw(self, vbo, ibo, pbo, n_indices: int, n_faces: int, id_base: int, cull: bool = False) -> Draw:
        vao = self.ctx.vertex_array(self.programs["sunview"], [(vbo, "3f", "in_position")],
                                    index_buffer=ibo, index_element_size=4)
        pvao = self.ctx.vertex_array(self.programs["probe"],
                                     [(pbo, "3f 3f 3f 3f u", "in_centroid", "in_normal", "in_e1", "in_e2",
                                       "in_slot")])
        return Draw(vao, pvao, n_indices, n_faces, id_base, cull)

    def load_configuration(self, trees: TriangleMesh) -> None:
        """Stream one configuration's merged tree mesh into the dynamic buffers (orphan, then write)."""
        if self._dyn_draw is not None:
            self._dyn_draw.vao.release()
            self._dyn_draw.probe_vao.release()
            self._dyn_draw = None
        self.n_dynamic = trees.n_faces
        self.dynamic_bytes = 0
        self._dyn_mesh = trees
        self._face_tables.pop("all", None)
        if trees.n_faces == 0:
            self._dyn_bounds = None
            return
        arr = _upload_arrays(trees, self.origin, 1 + self.n_static)
        for buf, key in zip(self._dyn, ("vertices", "indices", "probes")):
            data = arr[key].tobytes()
            buf.orphan(len(data))
            buf.write(data)
            self.bytes_uploaded += len(data)
            self.dynamic_bytes += len(data)
        self.orphans += 1
        self._dyn_draw = self._make_draw(*self._dyn, n_indices=len(arr["indices"]), n_faces=trees.n_faces,
                                         id_base=1 + self.n_static)
        self._dyn_bounds = (trees.vertices.min(axis=0) - self.origin, trees.vertices.max(axis=0) - self.origin)

    @property
    def n_ids(self) -> int:
        """Size of the id space: background 0, then static faces, then dynamic faces."""
        return 1 + self.n_static + self.n_dynamic

    @property
    def faces(self) -> FaceTable:
        """Geometry of every face drawn, static then dynamic (built on first use, kept per configuration)."""
        if "all" not in self._face_tables:
            if "static" not in self._face_tables:
                self._face_tables["static"] = FaceTable.of(self._static_mesh, self.origin)
            parts = [self._face_tables["static"]]
            if self._dyn_mesh is not None and self._dyn_mesh.n_faces:
                parts.append(FaceTable.of(self._dyn_mesh, self.origin, self.n_static))
            self._face_tables["all"] = FaceTable.join(parts)
        return self._face_tables["all"]

    @property
    def draws(self) -> list[Draw]:
        out = [self._static_draw] if self.n_static else []
        if self._dyn_draw is not None:
            out.append(self._dyn_draw)
        return out

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) (3,) float64 [m] of everything drawn, local frame."""
        boxes = [b for b in (self._static_bounds, self._dyn_bounds) if b is not None]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)

    def release(self) -> None:
        for d in self.draws:
            d.vao.release()
            d.probe_vao.release()
        for b in self._static + self._dyn:
            b.release()
