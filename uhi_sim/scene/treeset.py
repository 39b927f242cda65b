"""A configuration's trees: its OBJ meshes merged, its instanced trees, or both (:class:`TreeSet`).

A run reads the trees' face count, areas and unit normals, and the box and DSM coverage of their
vertices. The merged mesh of 10,000 instanced trees (vertices, faces, kinds, cells, materials:
175 MiB for 3.9 M faces) is needed only for what those do not give: materials (transmission's leaf
and trunk faces) and centroids and kinds (per-face output). So a :class:`TreeSet` computes the first
from the merged form instance chunk by instance chunk and builds :attr:`TreeSet.mesh` only when
asked for it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from uhi_sim.scene.instances import TreeInstances
from uhi_sim.scene.mesh import TriangleMesh


@dataclass
class TreeSet:
    """One configuration's trees (the dynamic data): merged OBJ meshes, then optionally instanced trees.

    Faces are numbered the merged OBJ faces first, then the instances, instance by instance (as in
    :attr:`mesh`). :attr:`area`, :attr:`normals`, :meth:`vertex_bounds` and :meth:`vertices_inside`
    are those of :attr:`mesh`; without the merged mesh built, they are computed from its parts: the
    OBJ faces, then the instances :data:`CHUNK` at a time, expanded exactly as :attr:`mesh` expands
    them (the same operations face by face, so the same values).

    Attributes
    ----------
    merged : TriangleMesh
        The configuration's OBJ files (and canopy raster), merged [m, DSM CRS].
    instances : TreeInstances or None
        Its trees given as positions + one model.
    origin : (3,) float64
        [m] scene centre the instances are recentred on (their float32 positions depend on it).
    """

    #: instances per chunk (about 0.8 M faces of a 390-face model)
    CHUNK: ClassVar[int] = 2048

    merged: TriangleMesh
    instances: TreeInstances | None = None
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def _instanced(self) -> bool:
        return self.instances is not None and self.instances.n > 0

    @cached_property
    def mesh(self) -> TriangleMesh:
        """Every tree face as one mesh [m, DSM CRS]: the merged OBJ faces first, then the instances,
        instance by instance (built on first use, then kept)."""
        if not self._instanced:
            return self.merged
        inst = self.instances.mesh(self.origin)
        return inst if self.merged.n_faces == 0 else TriangleMesh.concatenate([self.merged, inst])

    @property
    def built(self) -> bool:
        """Whether the merged mesh exists (OBJ meshes alone are their own; instances, once asked for)."""
        return not self._instanced or "mesh" in self.__dict__

    @property
    def n_faces(self) -> int:
        return self.merged.n_faces + (self.instances.n_faces if self.instances is not None else 0)

    @property
    def n_vertices(self) -> int:
        """Vertices of the merged form (OBJ vertices + every instance's copy of the model's)."""
        inst = self.instances
        return len(self.merged.vertices) + (inst.n * len(inst.model.mesh.vertices) if inst is not None else 0)

    def _parts(self) -> Iterator[TriangleMesh]:
        """Meshes holding the faces in order: the merged mesh once built, else the OBJ part, then
        chunks of :data:`CHUNK` instances."""
        if self.built:
            yield self.mesh
            return
        if self.merged.n_faces:
            yield self.merged
        inst = self.instances
        for a in range(0, inst.n, self.CHUNK):
            b = a + self.CHUNK
            yield TreeInstances(inst.model, inst.xyz[a:b], inst.scale[a:b], inst.rotation[a:b]).mesh(self.origin)

    @cached_property
    def _area_normals(self) -> tuple[np.ndarray, np.ndarray]:
        parts = [(m.area, m.normals) for m in self._parts()]
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return np.zeros(0), np.zeros((0, 3))
        return np.concatenate([a for a, _ in parts]), np.concatenate([n for _, n in parts])

    @property
    def area(self) -> np.ndarray:
        """(n_faces,) float64 [m2]: each face's area, as :attr:`TriangleMesh.area` of :attr:`mesh`."""
        return self._area_normals[0]

    @property
    def normals(self) -> np.ndarray:
        """(n_faces, 3) float64: unit normals (zero for degenerate faces), as
        :attr:`TriangleMesh.normals` of :attr:`mesh`."""
        return self._area_normals[1]

    def vertex_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,) float64 [m, DSM CRS]: the box of every vertex of the merged form."""
        boxes = [m.vertex_bounds() for m in self._parts() if len(m.vertices)]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)

    def vertices_inside(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> tuple[int, int]:
        """(inside, all): vertices of the merged form with x, y [m] inside the given closed box."""
        inside = total = 0
        for m in self._parts():
            v = m.vertices
            inside += int(((v[:, 0] >= x_lo) & (v[:, 0] <= x_hi) & (v[:, 1] >= y_lo) & (v[:, 1] <= y_hi)).sum())
            total += len(v)
        return inside, total
