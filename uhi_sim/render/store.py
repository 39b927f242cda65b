"""The DSM plus the current configuration on the GPU, by one of five buffer strategies.

The paper's split (its section 3.4): the DSM (static data) goes into buffers written once; each tree
configuration (dynamic data) reaches the GPU by a strategy, chosen by name (config key
``render.strategy``) from :data:`STRATEGIES`. Each strategy is a class behind one protocol
(:class:`BufferStrategy`); :class:`GeometryStore` holds the DSM's upload arrays and face tables and
delegates the buffers to its strategy.

Every strategy gives the same draws of the same float32 triangles in the same order, so the index
maps, and the results, are bit-identical (``tests/test_strategies.py``).

The store holds geometry only: the box a sun view is fitted to is an argument of each render
(:meth:`uhi_sim.render.engine.SunViewEngine.render`), never state of the store.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from uhi_sim.render.buffers import (
    PROBE_DTYPE,
    VERTEX_DTYPE,
    Draw,
    FaceTable,
    TreeBuffers,
    _Buffers,
    closed_draw,
    mesh_arrays,
    tree_arrays,
)
from uhi_sim.render.persistent import gl_functions
from uhi_sim.scene.mesh import TriangleMesh
from uhi_sim.scene.treeset import TreeSet


@dataclass
class BufferStats:
    """What a store's strategy did to the GL buffers so far.

    Attributes
    ----------
    bytes_uploaded : int
        [B] written to GL buffers.
    orphans : int
        Dynamic buffer orphanings.
    reallocations : int
        ``subdata``, ``persistent``: buffers grown past their capacity for a larger configuration.
    reloads : int
        ``reload``: full rebuilds of every buffer.
    """

    bytes_uploaded: int = 0
    orphans: int = 0
    reallocations: int = 0
    reloads: int = 0


class BufferStrategy(Protocol):
    """How a configuration's trees reach the GPU (one class per ``render.strategy``).

    A strategy is made by :class:`GeometryStore` with the store (its context, programs, origin and
    the DSM's upload arrays) and the capacity, and writes into ``store.stats``.
    """

    #: the ``render.strategy`` key
    name: ClassVar[str]
    #: takes a capacity (vertices, faces) of the largest configuration ``c_max`` (else None)
    needs_capacity: ClassVar[bool]
    #: configurations can stay resident in :class:`TreeBuffers` of this kind (``render.share_static``)
    keeps_resident: ClassVar[bool]

    def __init__(self, store: "GeometryStore", capacity: tuple[int, int] | None) -> None: ...

    @classmethod
    def check(cls) -> None:
        """Raise :class:`~uhi_sim.errors.GLUnavailableError` where the current driver lacks what this needs."""

    def load(self, trees: TreeSet) -> None:
        """Bring one configuration's trees to the GPU (ids after the DSM's)."""

    @property
    def static_draws(self) -> list[Draw]: ...

    @property
    def dynamic_draws(self) -> list[Draw]: ...

    @property
    def buffer_bytes(self) -> int:
        """[B] every GL buffer the strategy holds now."""

    def resident(self) -> TreeBuffers:
        """A new, empty set of tree buffers for one resident configuration (``keeps_resident`` only)."""

    def release(self) -> None: ...


#: ``render.strategy`` -> its class, filled by :func:`register`
STRATEGIES: dict[str, type[BufferStrategy]] = {}


def register(cls: type) -> type:
    """Class decorator: add a strategy to :data:`STRATEGIES` under its ``name``."""
    STRATEGIES[cls.name] = cls
    return cls


def strategy_class(name: str) -> type[BufferStrategy]:
    """The class of strategy ``name``; ValueError naming the choices for any other name."""
    try:
        return STRATEGIES[name]
    except KeyError:
        raise ValueError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGIES)}") from None


class _StaticDsm:
    """The DSM in static buffers written once; the trees in one :class:`TreeBuffers` (see the subclasses)."""

    needs_capacity: ClassVar[bool] = False
    keeps_resident: ClassVar[bool] = False
    instanced: ClassVar[bool] = False
    persistent: ClassVar[bool] = False

    def __init__(self, store: "GeometryStore", capacity: tuple[int, int] | None = None):
        self.store = store
        self._static: _Buffers | None = None
        self._static_draw: Draw | None = None
        self._upload_static()
        self.trees = self._tree_buffers(capacity)

    @classmethod
    def check(cls) -> None:
        return None

    def _tree_buffers(self, capacity: tuple[int, int] | None = None) -> TreeBuffers:
        s = self.store
        return TreeBuffers(s.ctx, s.programs, instanced=self.instanced, persistent=self.persistent,
                           capacity=capacity)

    def _upload_static(self) -> None:
        s = self.store
        self._static = _Buffers(s.ctx, s.programs, s.static_arrays)
        s.stats.bytes_uploaded += self._static.nbytes
        self._static_draw = self._static.draw(s.n_static, 1, cull=True, static=True) if s.n_static else None

    def _release_static(self) -> None:
        if self._static_draw is not None:
            self._static_draw.release()
            self._static_draw = None
        if self._static is not None:
            self._static.release()
            self._static = None

    def load(self, trees: TreeSet) -> None:
        s, tb = self.store, self.trees
        before = tb.orphans, tb.reallocations
        s.stats.bytes_uploaded += tb.load(trees, s.origin, 1 + s.n_static)
        s.stats.orphans += tb.orphans - before[0]
        s.stats.reallocations += tb.reallocations - before[1]

    @property
    def static_draws(self) -> list[Draw]:
        return [self._static_draw] if self._static_draw is not None else []

    @property
    def dynamic_draws(self) -> list[Draw]:
        return list(self.trees.draws)

    @property
    def buffer_bytes(self) -> int:
        total = self._static.nbytes if self._static is not None else 0
        return total + (self.trees.nbytes if self.trees is not None else 0)

    def resident(self) -> TreeBuffers:
        if not self.keeps_resident:
            raise ValueError(f"render.strategy {self.name}: configurations do not stay resident (share_static); "
                             f"use one of {', '.join(k for k, c in STRATEGIES.items() if c.keeps_resident)}")
        return self._tree_buffers()

    def release(self) -> None:
        self._release_static()
        if self.trees is not None:
            self.trees.release()
            self.trees = None


@register
class Orphan(_StaticDsm):
    """``orphan`` (default, the paper's section 4.1): static buffers for the DSM; a second set of
    buffers for the trees, orphaned (``Buffer.orphan``, i.e. ``glBufferData(NULL)``) and rewritten for
    every configuration, sized to it."""

    name = "orphan"
    keeps_resident = True


@register
class SubData:
    """``subdata`` (section 4.2): one buffer per component (vertices, indices, probe points) sized for
    the DSM plus the largest configuration ``c_max``; the DSM is written once at offset 0, each
    configuration with ``glBufferSubData`` at the static offset, its indices rebased by the DSM's
    vertex count. A configuration larger than the capacity forces a re-allocation (``reallocations``)."""

    name = "subdata"
    needs_capacity = True
    keeps_resident = False

    def __init__(self, store: "GeometryStore", capacity: tuple[int, int] | None = None):
        self.store = store
        self._bufs: _Buffers | None = None
        self._static_draw: Draw | None = None
        self._sub_draw: Draw | None = None
        self._capacity = (0, 0)
        cv, cf = capacity if capacity is not None else (0, 0)
        self._allocate(int(cv), int(cf))

    @classmethod
    def check(cls) -> None:
        return None

    def _release_draws(self) -> None:
        for d in (self._sub_draw, self._static_draw):
            if d is not None:
                d.release()
        self._sub_draw = self._static_draw = None

    def _allocate(self, cap_vertices: int, cap_faces: int) -> None:
        """(Re-)allocate the shared buffers for the DSM plus (cap_vertices, cap_faces) and write the DSM."""
        s = self.store
        a = s.static_arrays
        nv, nf = len(a["vertices"]), s.n_static
        # a configuration of V vertices and F faces lays out to at most V + F vertices (provoking_layout)
        sizes = ((nv + cap_vertices + cap_faces) * VERTEX_DTYPE.itemsize, (nf + cap_faces) * 12,
                 (nf + cap_faces) * PROBE_DTYPE.itemsize)
        old = self._bufs
        self._release_draws()
        self._bufs = _Buffers(s.ctx, s.programs, reserve=sizes, dynamic=True)
        for buf, key in zip(self._bufs.bufs, ("vertices", "indices", "probes")):
            data = np.ascontiguousarray(a[key])
            if data.nbytes:
                buf.write(data, offset=0)
                s.stats.bytes_uploaded += data.nbytes
        if old is not None:
            old.release()
        self._capacity = (cap_vertices, cap_faces)
        self._static_draw = self._bufs.draw(s.n_static, 1, cull=True, static=True) if s.n_static else None

    def load(self, trees: TreeSet) -> None:
        s = self.store
        arrays = tree_arrays(trees, s.origin, 1 + s.n_static)
        nv, nf = trees.n_vertices, len(arrays["probes"])  # the mesh's vertices: what capacities count
        if self._sub_draw is not None:
            self._sub_draw.release()
            self._sub_draw = None
        if nv > self._capacity[0] or nf > self._capacity[1]:
            if self._capacity != (0, 0):
                s.stats.reallocations += 1
            self._allocate(max(nv, self._capacity[0]), max(nf, self._capacity[1]))
        if nf == 0:
            return
        a = s.static_arrays
        offsets = (a["vertices"].nbytes, a["indices"].nbytes, a["probes"].nbytes)
        rebased = arrays["indices"] + np.uint32(len(a["vertices"]))  # indices after the DSM's vertices
        for buf, off, data in zip(self._bufs.bufs, offsets, (arrays["vertices"], rebased, arrays["probes"])):
            buf.write(np.ascontiguousarray(data), offset=off)
            s.stats.bytes_uploaded += data.nbytes
        self._sub_draw = self._bufs.draw(nf, 1 + s.n_static, first_face=s.n_static, cull=closed_draw(trees, True))

    @property
    def static_draws(self) -> list[Draw]:
        return [self._static_draw] if self._static_draw is not None else []

    @property
    def dynamic_draws(self) -> list[Draw]:
        return [self._sub_draw] if self._sub_draw is not None else []

    @property
    def buffer_bytes(self) -> int:
        return self._bufs.nbytes if self._bufs is not None else 0

    def resident(self) -> TreeBuffers:
        raise ValueError("render.strategy subdata: configurations do not stay resident (share_static); use one of "
                         + ", ".join(k for k, c in STRATEGIES.items() if c.keeps_resident))

    def release(self) -> None:
        self._release_draws()
        if self._bufs is not None:
            self._bufs.release()
            self._bufs = None


@register
class Reload(_StaticDsm):
    """``reload``: every buffer, static ones too, released and rebuilt for each configuration (the
    naive baseline)."""

    name = "reload"

    def load(self, trees: TreeSet) -> None:
        self.trees.release()
        self._release_static()
        self._upload_static()
        self.trees = self._tree_buffers()
        self.store.stats.reloads += 1
        super().load(trees)


@register
class Instanced(_StaticDsm):
    """``instanced``: trees given as positions + one model (:class:`~uhi_sim.scene.instances.TreeInstances`)
    are drawn with instancing: the model once on the GPU, one small per-tree record (translation,
    scale, rotation) orphaned per configuration. OBJ files of a configuration still go through
    orphaned buffers. Face ids stay unique per instance: ``id = base + instance * faces_per_instance
    + the face's index in the model``."""

    name = "instanced"
    keeps_resident = True
    instanced = True


@register
class Persistent(_StaticDsm):
    """``persistent`` (the paper's outlook: persistent mapped buffers, pinned memory): static buffers
    for the DSM; the trees go into immutable buffers mapped once, persistent and coherent
    (:class:`~uhi_sim.render.persistent.PersistentRing`), two regions each sized for ``c_max``: each
    configuration is written straight into the mapping, regions alternating, a fence guarding the
    region the GPU may still read. No orphaned allocation, no implicit wait."""

    name = "persistent"
    needs_capacity = True
    persistent = True

    @classmethod
    def check(cls) -> None:
        gl_functions()


class GeometryStore:
    """The DSM plus the current configuration on the GPU, by one of the strategies of :data:`STRATEGIES`.

    Parameters
    ----------
    ctx : moderngl.Context
    programs : dict
        From :func:`uhi_sim.render.programs.make_programs`.
    terrain : TriangleMesh
        The DSM mesh (static data).
    origin : (3,) float64
        [m] the scene centre subtracted before upload.
    strategy : str
        A key of :data:`STRATEGIES`: "orphan", "subdata", "reload", "instanced" or "persistent".
    capacity : (int, int), optional
        ``subdata``, ``persistent``: (vertices, faces) reserved for the largest configuration ``c_max``
        (from a metadata pass or a sidecar CSV). A larger configuration re-allocates (``reallocations``).

    Attributes
    ----------
    stats : BufferStats
        Bytes uploaded, orphanings, re-allocations, reloads so far.
    buffers : BufferStrategy
        The strategy's instance, which holds the GL buffers.
    """

    def __init__(self, ctx, programs: dict, terrain: TriangleMesh, origin: np.ndarray, strategy: str = "orphan",
                 capacity: tuple[int, int] | None = None):
        cls = strategy_class(strategy)
        self.ctx, self.programs, self.strategy = ctx, programs, strategy
        self.origin = np.asarray(origin, dtype=np.float64)
        self.terrain = terrain
        self.n_static = terrain.n_faces
        self.n_dynamic = 0
        self.stats = BufferStats()
        self.static_arrays = mesh_arrays(terrain, self.origin, 1)
        self._dyn_trees: TreeSet | None = None
        self._face_tables: dict[str, FaceTable] = {}
        self.buffers: BufferStrategy = cls(self, capacity)

    # -- the configuration ---------------------------------------------------------------------
    def load_configuration(self, trees: TreeSet) -> None:
        """Bring one configuration's trees to the GPU, the way the strategy says."""
        self.n_dynamic = trees.n_faces
        self._dyn_trees = trees if trees.n_faces else None
        self._face_tables.pop("all", None)
        self.buffers.load(trees)

    def resident(self) -> TreeBuffers:
        """New tree buffers for one configuration kept resident (``render.share_static``): the caller
        loads them (``TreeBuffers.load(trees, store.origin, 1 + store.n_static)``) and releases them."""
        return self.buffers.resident()

    # -- counters ----------------------------------------------------------------------------------
    bytes_uploaded = property(lambda self: self.stats.bytes_uploaded, doc="[B] written to GL buffers so far.")
    orphans = property(lambda self: self.stats.orphans, doc="Dynamic buffer orphanings so far.")
    reallocations = property(lambda self: self.stats.reallocations, doc="Buffers grown past their capacity.")
    reloads = property(lambda self: self.stats.reloads, doc="Full reloads (``reload``).")

    # -- what the renderer reads ---------------------------------------------------------------
    @property
    def n_ids(self) -> int:
        """Size of the id space: background 0, then static faces, then dynamic faces."""
        return 1 + self.n_static + self.n_dynamic

    @property
    def static_faces(self) -> FaceTable:
        """Geometry of the DSM's faces (ids 1 ..), built on first use."""
        if "static" not in self._face_tables:
            self._face_tables["static"] = FaceTable.of(self.terrain, self.origin)
        return self._face_tables["static"]

    def faces_with(self, trees: TreeSet | None) -> FaceTable:
        """Geometry of the DSM's faces followed by ``trees``' faces (ids after the DSM's)."""
        if trees is None or not trees.n_faces:
            return self.static_faces
        return FaceTable.join([self.static_faces, FaceTable.of_trees(trees, self.origin, self.n_static)])

    @property
    def faces(self) -> FaceTable:
        """Geometry of every face drawn, static then dynamic (built on first use, kept per configuration)."""
        if "all" not in self._face_tables:
            self._face_tables["all"] = self.faces_with(self._dyn_trees)
        return self._face_tables["all"]

    @property
    def static_draws(self) -> list[Draw]:
        return self.buffers.static_draws

    @property
    def dynamic_draws(self) -> list[Draw]:
        return self.buffers.dynamic_draws

    @property
    def draws(self) -> list[Draw]:
        return self.static_draws + self.dynamic_draws

    @property
    def static_bytes(self) -> int:
        """Bytes of GL buffers holding the DSM (for sub-data: the DSM's share of the shared buffers)."""
        a = self.static_arrays
        return sum(a[k].nbytes for k in ("vertices", "indices", "probes"))

    @property
    def buffer_bytes(self) -> int:
        """Bytes of every GL buffer the store holds now."""
        return self.buffers.buffer_bytes

    @property
    def dynamic_bytes(self) -> int:
        """Bytes of GL buffer memory the trees take (sub-data: the reserved c_max region)."""
        return self.buffer_bytes - self.static_bytes

    def release(self) -> None:
        self.buffers.release()
