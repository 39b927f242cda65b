"""GPU geometry: upload arrays, draws, face tables and the buffer sets the strategies are built from.

The static DSM goes into buffers written once (:class:`_Buffers`); a configuration's trees into
orphaned buffers, persistently mapped rings or instanced models (:class:`TreeBuffers`). Which of
them a run uses is its buffer strategy (:mod:`uhi_sim.render.store`, config key ``render.strategy``).

Vertex positions are recentred on the scene (``origin``) in float64 before the float32 upload: at a
northing of 5.8e6 m float32 resolves only 0.5 m, around the scene's centre it resolves micrometres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uhi_sim.render.persistent import PersistentRing
from uhi_sim.scene.instances import TreeInstances
from uhi_sim.scene.mesh import TREE, TriangleMesh
from uhi_sim.scene.treeset import TreeSet

#: one probe record per face: centroid [m] (recentred), unit normal, edges ``v1 - v0`` and ``v2 - v0``
#: [m] (the probe points spread over the face, see probe.comp), slot (face id + 1; or the model's face
#: index for instanced probes)
PROBE_DTYPE = np.dtype([("c", "f4", 3), ("n", "f4", 3), ("e1", "f4", 3), ("e2", "f4", 3), ("id", "u4")])
#: one vertex: position [m] (recentred) and, on a face's provoking (last) vertex, the face's index in
#: its draw (what ``gl_PrimitiveID`` would give; see :func:`provoking_layout`)
VERTEX_DTYPE = np.dtype([("p", "f4", 3), ("face", "u4")])
#: the vertices' attributes
VERTEX_FORMAT = ("3f u", "in_position", "in_face")


def provoking_layout(faces: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give every face a vertex of its own as its provoking (last) vertex, to carry the face's index.

    The fragment shaders take a face's id from a ``flat`` attribute, which GL reads from the
    provoking vertex (the last, by default). Reading ``gl_PrimitiveID`` instead costs llvmpipe's
    vertex front end about 1.7x (measured: 2.1 M DSM faces 0.25 s vs 0.15 s).

    Each face's corners are first rotated cyclically (the winding, so the facing, is kept) into a
    canonical order that depends on the corner positions only: the lexicographically smallest
    position first. A rasteriser's depth plane depends on the corner order, so two faces over the
    same three points (duplicates, the two sides of a leaf) get bit-identical depths and tie exactly
    (the first drawn wins), as they would with one shared order. The last corner then becomes the
    face's provoking vertex; where an earlier face already ends on that vertex, a copy of it is
    appended.

    Parameters
    ----------
    faces : (n_faces, 3) int
        Vertex indices.
    positions : (n_vertices, 3) float
        The positions as uploaded (float32), for the canonical order.

    Returns
    -------
    source : (m,) int64
        For each laid-out vertex, the input vertex it copies (``m <= n_vertices + n_faces``).
    laid_out : (n_faces, 3) int64
        Faces over the laid-out vertices; ``laid_out[:, 2]`` are distinct.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = len(faces)
    nv = len(positions)
    if n == 0:
        return np.arange(nv), faces
    _, rank = np.unique(np.asarray(positions), axis=0, return_inverse=True)
    k = np.argmin(rank.reshape(-1)[faces], axis=1)  # smallest corner first
    out = np.stack([faces[np.arange(n), (k + j) % 3] for j in range(3)], axis=1)
    last = out[:, 2].copy()
    _, first = np.unique(last, return_index=True)  # the first face ending on a vertex keeps it
    copy = np.ones(n, dtype=bool)
    copy[first] = False
    rest = np.flatnonzero(copy)
    out[rest, 2] = nv + np.arange(len(rest))
    source = np.concatenate([np.arange(nv), last[rest]])
    return source, out


def laid_out_vertices(positions: np.ndarray, faces: np.ndarray, face_base: int = 0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(m,) VERTEX_DTYPE vertices and (3 n_faces,) uint32 indices of :func:`provoking_layout`.

    ``positions`` (n_vertices, 3) float32-castable [m]; the provoking vertex of face ``i`` carries
    ``face_base + i``.
    """
    source, laid = provoking_layout(faces, positions)
    verts = np.zeros(len(source), dtype=VERTEX_DTYPE)
    verts["p"] = np.asarray(positions)[source]
    verts["face"][laid[:, 2]] = face_base + np.arange(len(laid), dtype=np.uint32)
    return verts, laid.astype(np.uint32).ravel()


@dataclass
class Draw:
    """One draw call of triangles (and its probe points).

    Attributes
    ----------
    vao : moderngl.VertexArray
    probes : moderngl.Buffer
        The draw's probe records (PROBE_DTYPE; for instances: the model's), read as a storage buffer
        by the probe pass.
    n_indices : int
        Indices drawn (3 per face, per instance).
    n_faces : int
        Faces drawn (per instance).
    id_base : int
        Id (+1) of the draw's first face; faces are ``id_base + index within the draw``.
    first, probe_first : int
        First index / probe point in the buffers (sub-data draws share one buffer).
    instances : int
        0 for a plain draw; else the instance count (faces ``id_base + i * n_faces + k``).
    placements : moderngl.Buffer or None
        Instanced draws: the per-tree records (x, y, z, scale, cos, sin; float32).
    cull : bool
        Back faces culled: the DSM (a height field seen from above) and trees whose meshes are closed
        (:attr:`~uhi_sim.scene.mesh.TriangleMesh.closed_outward`): their back faces are always
        hidden behind their own front faces (and get no sun: n.s <= 0).
    static : bool
        The DSM's draw (ids ``1 ..``); the others draw a configuration's trees.
    """

    vao: object
    probes: object
    n_indices: int
    n_faces: int
    id_base: int
    first: int = 0
    probe_first: int = 0
    instances: int = 0
    placements: object = None
    cull: bool = False
    static: bool = False

    @property
    def n_ids(self) -> int:
        """Face ids this draw covers."""
        return self.n_faces * max(self.instances, 1)

    def release(self) -> None:
        self.vao.release()


_GEOMETRY = ("centroids", "normals", "area", "edges", "kind")


def _duplicate_rows(mesh: TriangleMesh) -> np.ndarray:
    """(2, d) int64: rows (``face``, ``first``) of the faces that repeat an earlier face
    (:attr:`TriangleMesh.duplicate_of`)."""
    d = mesh.duplicate_of
    dup = np.flatnonzero(d != np.arange(len(d)))
    return np.stack([dup, d[dup]])


class FaceTable:
    """CPU-side geometry of the faces in a store, in id order (row ``i`` is face id ``i + 1``).

    ``duplicates`` is known at once; the geometry arrays are built on first access and then kept:
    a frame reads only ``duplicates`` unless it refines small faces, so a run without refinement
    never builds them (a joined 6 M-face table is about 490 MB, once per resident configuration).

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

    def __init__(self, duplicates: np.ndarray, build, parts: list["FaceTable"] | None = None):
        """``build()`` returns the geometry arrays, a dict keyed like the attributes; ``parts``: the
        tables joined (:meth:`join`)."""
        self.duplicates = duplicates
        self._build = build
        self._arrays: dict | None = None
        self._parts = parts

    @property
    def parts(self) -> list["FaceTable"]:
        """The tables joined into this one, in order (itself when it joins none)."""
        return self._parts or [self]  # not stored: a table holding itself would wait for the cycle collector

    def _geometry(self, name: str) -> np.ndarray:
        if self._arrays is None:
            self._arrays = self._build()
            self._build = None
        return self._arrays[name]

    centroids = property(lambda self: self._geometry("centroids"))
    normals = property(lambda self: self._geometry("normals"))
    area = property(lambda self: self._geometry("area"))
    edges = property(lambda self: self._geometry("edges"))
    kind = property(lambda self: self._geometry("kind"))

    @property
    def built(self) -> bool:
        """Whether the geometry arrays exist yet."""
        return self._arrays is not None

    @classmethod
    def of(cls, mesh: TriangleMesh, origin: np.ndarray, offset: int = 0) -> "FaceTable":
        return cls(_duplicate_rows(mesh) + offset,
                   lambda: dict(centroids=mesh.centroids - origin, normals=mesh.normals, area=mesh.area,
                                edges=mesh_edges(mesh).astype(np.float32), kind=mesh.kind))

    @classmethod
    def of_instances(cls, inst: TreeInstances, origin: np.ndarray, offset: int = 0) -> "FaceTable":
        """The table of instanced trees, from the model and the placements (no merged mesh is built).

        Centroids and edges are the float32 ones of the probe records; duplicates are the model's, in
        every instance.
        """
        m = inst.model.mesh
        base = (np.arange(inst.n) * m.n_faces)[None, :, None]
        dups = (_duplicate_rows(m)[:, None, :] + base).reshape(2, -1) + offset

        def build() -> dict:
            cent, _, edges = inst.local_probes(origin)
            area = (m.area[None, :] * (inst.scale ** 2)[:, None]).ravel()
            return dict(centroids=cent.astype(np.float64), normals=inst.normals(), area=area, edges=edges,
                        kind=np.full(len(area), TREE, dtype=np.uint8))

        return cls(dups, build)

    @classmethod
    def of_trees(cls, trees: TreeSet, origin: np.ndarray, offset: int = 0) -> "FaceTable":
        """A configuration's table: its merged OBJ faces, then its instances (see :meth:`of_instances`)."""
        inst = trees.instances
        instanced = inst is not None and inst.n > 0
        parts = [cls.of(trees.merged, origin, offset)] if trees.merged.n_faces or not instanced else []
        if instanced:
            parts.append(cls.of_instances(inst, origin, offset + trees.merged.n_faces))
        return cls.join(parts)

    @classmethod
    def join(cls, parts: list["FaceTable"]) -> "FaceTable":
        """The parts one after the other (their geometry concatenated on first access, not before)."""
        if len(parts) == 1:
            return parts[0]
        return cls(np.concatenate([p.duplicates for p in parts], axis=1),
                   lambda: {k: np.concatenate([getattr(p, k) for p in parts]) for k in _GEOMETRY}, parts)


def probe_records(centroids: np.ndarray, normals: np.ndarray, edges: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """(n,) PROBE_DTYPE records from float32-castable centroids (n, 3), normals (n, 3), edges (n, 2, 3), slots (n,)."""
    probe = np.empty(len(slots), dtype=PROBE_DTYPE)
    probe["c"] = centroids
    probe["n"] = normals
    probe["e1"] = edges[:, 0]
    probe["e2"] = edges[:, 1]
    probe["id"] = slots
    return probe


def mesh_edges(mesh: TriangleMesh) -> np.ndarray:
    """(n_faces, 2, 3) float64 [m]: ``v1 - v0`` and ``v2 - v0`` of every face."""
    t = mesh.triangles
    return np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]], axis=1)


def mesh_arrays(mesh: TriangleMesh, origin: np.ndarray, id_base: int) -> dict[str, np.ndarray]:
    """Float32 / uint32 upload arrays of a mesh, recentred on ``origin`` (float64 subtraction first).

    Returns
    -------
    dict
        ``vertices`` (m,) VERTEX_DTYPE (:func:`laid_out_vertices`), ``indices`` (3 n_faces,) uint32,
        ``probes`` (n_faces,) PROBE_DTYPE with slots ``id_base ..``.
    """
    local = (mesh.vertices - origin).astype(np.float32)
    cent = (mesh.centroids - origin).astype(np.float32)
    slots = np.arange(id_base, id_base + mesh.n_faces, dtype=np.uint32)
    verts, indices = laid_out_vertices(local, mesh.faces)
    return {"vertices": verts, "indices": indices,
            "probes": probe_records(cent, mesh.normals.astype(np.float32), mesh_edges(mesh), slots)}


def instance_arrays(inst: TreeInstances, origin: np.ndarray, id_base: int) -> dict[str, np.ndarray]:
    """Instances expanded to merged upload arrays, float32 exactly as the instanced shaders compute them."""
    m = inst.model.mesh
    cent, nrm, edges = inst.local_probes(origin)
    source, laid = provoking_layout(m.faces, m.vertices.astype(np.float32))  # the instanced draw's layout
    nv, fpi = len(m.vertices), m.n_faces
    pos = inst.local_vertices(origin).reshape(inst.n, nv, 3)[:, source]
    verts = np.zeros(inst.n * len(source), dtype=VERTEX_DTYPE)
    verts["p"] = pos.reshape(-1, 3)
    face = np.zeros((inst.n, len(source)), dtype=np.uint32)
    face[:, laid[:, 2]] = (np.arange(inst.n, dtype=np.uint32) * np.uint32(fpi))[:, None] + np.arange(fpi, dtype=np.uint32)
    verts["face"] = face.ravel()
    faces = laid[None] + (np.arange(inst.n) * len(source))[:, None, None]
    slots = np.arange(id_base, id_base + inst.n_faces, dtype=np.uint32)
    return {"vertices": verts, "indices": faces.astype(np.uint32).ravel(),
            "probes": probe_records(cent, nrm, edges, slots)}


def tree_arrays(trees: TreeSet, origin: np.ndarray, id_base: int,
                with_instances: bool = True) -> dict[str, np.ndarray]:
    """Merged upload arrays for a configuration (OBJ part, then its instances when ``with_instances``).

    Kept on the :class:`TreeSet` (like the paper's NumPy arrays, built once per configuration), so a
    configuration loaded again (time-major order) pays only for the buffer writes.
    """
    key = (tuple(np.asarray(origin, np.float64)), int(id_base), bool(with_instances))
    cache = trees.__dict__.setdefault("_upload_cache", {})
    if key not in cache:
        cache.clear()
        cache[key] = _tree_arrays(trees, origin, id_base, with_instances)
    return cache[key]


def _tree_arrays(trees: TreeSet, origin: np.ndarray, id_base: int, with_instances: bool) -> dict[str, np.ndarray]:
    parts = [mesh_arrays(trees.merged, origin, id_base)] if trees.merged.n_faces else []
    if with_instances and trees.instances is not None and trees.instances.n:
        parts.append(instance_arrays(trees.instances, origin, id_base + trees.merged.n_faces))
    if not parts:
        return {"vertices": np.zeros(0, VERTEX_DTYPE), "indices": np.zeros(0, np.uint32),
                "probes": np.zeros(0, PROBE_DTYPE)}
    if len(parts) == 1:
        return parts[0]
    nv = len(parts[0]["vertices"])
    second = parts[1]["vertices"].copy()  # one draw: the instances' face indices follow the OBJ faces'
    second["face"] += np.uint32(len(parts[0]["probes"]))
    parts[1] = {**parts[1], "vertices": second}
    return {"vertices": np.concatenate([p["vertices"] for p in parts]),
            "indices": np.concatenate([parts[0]["indices"], parts[1]["indices"] + np.uint32(nv)]),
            "probes": np.concatenate([p["probes"] for p in parts])}


def closed_draw(trees: TreeSet, with_instances: bool) -> bool:
    """Whether the one draw of ``trees``' merged faces (and its instances, ``with_instances``) may cull
    back faces: every part's mesh is :attr:`~uhi_sim.scene.mesh.TriangleMesh.closed_outward`."""
    parts = [trees.merged] if trees.merged.n_faces else []
    if with_instances and trees.instances is not None and trees.instances.n:
        parts.append(trees.instances.model.mesh)
    return bool(parts) and all(m.closed_outward for m in parts)


def _draw_over(ctx, programs: dict, bufs: list, n_faces: int, id_base: int, first_face: int = 0,
               cull: bool = False, static: bool = False) -> Draw:
    """A draw of ``n_faces`` faces from face ``first_face`` of three buffers (vertices, indices, probes)."""
    vbo, ibo, pbo = bufs
    vao = ctx.vertex_array(programs["sunview"], [(vbo, *VERTEX_FORMAT)], index_buffer=ibo, index_element_size=4)
    return Draw(vao, pbo, 3 * n_faces, n_faces, id_base, first=3 * first_face, probe_first=first_face, cull=cull,
                static=static)


class _Buffers:
    """Three GL buffers (vertices, indices, probes) and the VAOs that read them."""

    def __init__(self, ctx, programs: dict, arrays: dict | None = None, reserve: tuple[int, int, int] | None = None,
                 dynamic: bool = False):
        self.ctx, self.programs = ctx, programs
        if arrays is not None:
            # numpy arrays go in through the buffer protocol: no bytes copy of the scene
            self.bufs = [ctx.buffer(np.ascontiguousarray(arrays[k]), dynamic=dynamic)
                         for k in ("vertices", "indices", "probes")]
        else:
            self.bufs = [ctx.buffer(reserve=max(int(r), 16), dynamic=dynamic) for r in reserve]

    @property
    def nbytes(self) -> int:
        return sum(b.size for b in self.bufs)

    def draw(self, n_faces: int, id_base: int, first_face: int = 0, cull: bool = False,
             static: bool = False) -> Draw:
        return _draw_over(self.ctx, self.programs, self.bufs, n_faces, id_base, first_face, cull, static)

    def release(self) -> None:
        for b in self.bufs:
            b.release()
        self.bufs = []


class _PersistentTrees:
    """Merged tree faces in three persistently mapped rings (vertices, indices, probes).

    Each region holds ``capacity`` = (vertices, faces) of one configuration; configurations alternate
    between the two regions. A larger configuration re-allocates the rings (``reallocations``).
    """

    def __init__(self, ctx, programs: dict, capacity: tuple[int, int] = (0, 0)):
        self.ctx, self.programs = ctx, programs
        self.rings: list = []
        self.capacity = (0, 0)
        self.reallocations = 0
        self._next = 0  # the region the next configuration goes to
        self._current: int | None = None  # the region of the configuration loaded last
        if capacity[1]:
            self._allocate(*capacity)

    def _allocate(self, cap_vertices: int, cap_faces: int) -> None:
        self.release()
        cap_vertices, cap_faces = int(cap_vertices), max(int(cap_faces), 1)
        # a configuration of V vertices and F faces lays out to at most V + F vertices (provoking_layout)
        self.rings = [PersistentRing(self.ctx, n) for n in ((cap_vertices + cap_faces) * VERTEX_DTYPE.itemsize,
                                                            cap_faces * 12, cap_faces * PROBE_DTYPE.itemsize)]
        self.capacity = (cap_vertices, cap_faces)
        self._next, self._current = 0, None

    @property
    def bufs(self) -> list:
        """The three moderngl buffers (vertices, indices, probes) the draws read."""
        return [r.buffer for r in self.rings]

    @property
    def nbytes(self) -> int:
        return sum(r.nbytes for r in self.rings)

    def load(self, arrays: dict, n_vertices: int, id_base: int, cull: bool) -> tuple[Draw, int]:
        """Write one configuration's merged arrays into the next region; its draw and the bytes written."""
        verts, indices, probes = (np.ascontiguousarray(arrays[k]) for k in ("vertices", "indices", "probes"))
        nf = len(probes)
        cv, cf = self.capacity
        if len(verts) > cv + cf or nf > cf:
            if self.capacity != (0, 0):
                self.reallocations += 1
            self._allocate(max(n_vertices, len(verts) - nf, cv), max(nf, cf))
            cv, cf = self.capacity
        if self._current is not None:  # the configuration before: all its draws are issued
            for r in self.rings:
                r.retire(self._current)
        k = self._next
        rv, ri, rp = (r.claim(k) for r in self.rings)
        rv[:verts.nbytes] = verts.view(np.uint8)
        # region k's faces index region k's vertices, which start at vertex k (cv + cf)
        np.add(indices, np.uint32(k * (cv + cf)), out=ri[:indices.nbytes].view(np.uint32))
        rp[:probes.nbytes] = probes.view(np.uint8)
        self._current, self._next = k, 1 - k
        # region k's indices and probe records both start at face k cf (Draw.first, probe_first)
        draw = _draw_over(self.ctx, self.programs, self.bufs, nf, id_base, first_face=k * cf, cull=cull)
        return draw, verts.nbytes + indices.nbytes + probes.nbytes

    def release(self) -> None:
        for r in self.rings:
            r.release()
        self.rings = []
        self.capacity = (0, 0)


class _InstancedModel:
    """One tree model on the GPU (written once) plus an orphaned per-instance buffer."""

    def __init__(self, ctx, programs: dict, inst: TreeInstances):
        m = inst.model.mesh
        self.model = inst.model
        zero = np.zeros(3)
        arrays = mesh_arrays(m, zero, 0)  # model frame: no recentring, slots = the model's face index
        self.model_bufs = _Buffers(ctx, programs, arrays)
        self.instance_buf = ctx.buffer(reserve=16, dynamic=True)
        self.ctx, self.programs = ctx, programs

    @property
    def nbytes(self) -> int:
        return self.model_bufs.nbytes + self.instance_buf.size

    def load(self, inst: TreeInstances, origin: np.ndarray, id_base: int) -> tuple[Draw, int]:
        """Orphan and write the per-instance records; returns the draw and the bytes written."""
        data = inst.instance_array(origin)[:, :6].tobytes()  # translation, scale, cos, sin
        self.instance_buf.orphan(len(data))
        self.instance_buf.write(data)
        vbo, ibo, pbo = self.model_bufs.bufs
        fmt = [(self.instance_buf, "4f 2f/i", "in_place", "in_rot")]
        vao = self.ctx.vertex_array(self.programs["sunview_instanced"], [(vbo, *VERTEX_FORMAT)] + fmt,
                                    index_buffer=ibo, index_element_size=4)
        fpi = inst.faces_per_instance
        return Draw(vao, pbo, 3 * fpi, fpi, id_base, instances=inst.n, placements=self.instance_buf,
                    cull=self.model.mesh.closed_outward), len(data)

    def release(self) -> None:
        self.model_bufs.release()
        self.instance_buf.release()


class TreeBuffers:
    """One configuration's trees on the GPU: merged faces in orphaned buffers, instances instanced.

    Used by the ``orphan`` and ``instanced`` strategies (one, reloaded per configuration), by
    ``persistent`` (merged faces written into persistently mapped rings instead, sized for
    ``capacity`` = (vertices, faces), grown when a configuration is larger) and by
    ``render.share_static`` (one per configuration, all resident).
    """

    def __init__(self, ctx, programs: dict, instanced: bool, persistent: bool = False,
                 capacity: tuple[int, int] | None = None):
        self.ctx, self.programs, self.instanced = ctx, programs, instanced
        self._persistent = _PersistentTrees(ctx, programs, capacity or (0, 0)) if persistent else None
        self._merged = None if persistent else _Buffers(ctx, programs, reserve=(16, 16, 16), dynamic=True)
        self._models: dict[int, _InstancedModel] = {}
        self.draws: list[Draw] = []
        self.n_faces = 0
        self.orphans = 0
        #: the configuration loaded last, and its face table (set by the renderer when it needs one)
        self.trees: TreeSet | None = None
        self.faces: FaceTable | None = None

    @property
    def merged_bufs(self) -> list:
        """The (vertices, indices, probes) buffers the merged faces' draw reads."""
        return self._persistent.bufs if self._persistent is not None else self._merged.bufs

    @property
    def reallocations(self) -> int:
        """``persistent``: rings re-allocated for a configuration larger than their capacity."""
        return self._persistent.reallocations if self._persistent is not None else 0

    @property
    def nbytes(self) -> int:
        own = self._persistent if self._persistent is not None else self._merged
        return own.nbytes + sum(m.nbytes for m in self._models.values())

    def _clear_draws(self) -> None:
        for d in self.draws:
            d.release()
        self.draws = []

    def load(self, trees: TreeSet, origin: np.ndarray, id_base: int) -> int:
        """Stream a configuration in (orphan then write, or write into the next mapped region); returns
        the bytes written."""
        self._clear_draws()
        inst = trees.instances if self.instanced and trees.instances is not None and trees.instances.n else None
        arrays = tree_arrays(trees, origin, id_base, with_instances=inst is None)
        n_merged = len(arrays["probes"])
        written = 0
        cull = closed_draw(trees, inst is None)
        if n_merged and self._persistent is not None:
            draw, nbytes = self._persistent.load(arrays, trees.n_vertices, id_base, cull)
            self.draws.append(draw)
            written += nbytes
        elif n_merged:
            for buf, key in zip(self._merged.bufs, ("vertices", "indices", "probes")):
                data = np.ascontiguousarray(arrays[key])
                buf.orphan(data.nbytes)
                buf.write(data)
                written += data.nbytes
            self.orphans += 1
            self.draws.append(self._merged.draw(n_merged, id_base, cull=cull))
        if inst is not None:
            key = id(inst.model)
            if key not in self._models:
                self._models[key] = _InstancedModel(self.ctx, self.programs, inst)
                written += self._models[key].model_bufs.nbytes
            draw, nbytes = self._models[key].load(inst, origin, id_base + n_merged)
            self.draws.append(draw)
            written += nbytes
        self.n_faces = trees.n_faces
        self.trees, self.faces = trees, None
        return written

    def release(self) -> None:
        self._clear_draws()
        for own in (self._merged, self._persistent):
            if own is not None:
                own.release()
        for m in self._models.values():
            m.release()
        self._models = {}


def geometry_box(terrain: TriangleMesh, origin: np.ndarray, trees: TreeSet | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The box of the DSM and ``trees`` in the local frame, for a view fitted to this geometry alone.

    Parameters
    ----------
    terrain : TriangleMesh
    origin : (3,) float64
        [m] the scene centre subtracted before upload.
    trees : TreeSet, optional

    Returns
    -------
    lo, hi : (3,) float64
        [m] (min, max) corners, local frame; the trees' box is found chunk by chunk (no merged mesh).
    """
    origin = np.asarray(origin, dtype=np.float64)
    boxes = []
    if terrain.n_faces:
        boxes.append((terrain.vertices.min(axis=0) - origin, terrain.vertices.max(axis=0) - origin))
    if trees is not None and trees.n_faces:
        lo, hi = trees.vertex_bounds()
        boxes.append((lo - origin, hi - origin))
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
