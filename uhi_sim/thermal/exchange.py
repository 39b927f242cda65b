"""View operators: what share of a face's (or a sensor's) hemisphere each surface fills.

For a receiver with unit normal ``n`` the view factor to a surface S is

    F_S = 1/pi * integral over the sphere of V_S(d) * max(0, n.d) d(omega)

with ``V_S(d) = 1`` where the *first* surface along the ray from the receiver toward ``d`` is S
(:mod:`uhi_sim.thermal.raytrace`; not the surface an orthographic map from ``d`` shows). The
integral is a quadrature over the whole sphere: the sky quadrature of
:func:`uhi_sim.effects.sky.hemisphere_directions` (cells of about equal solid angle, each with its
exact moment ``integral of d d(omega)``) and its mirror below the horizon (``z -> -z``). A receiver
weights direction ``k`` by ``w_k = max(0, n.moment_k)``, normalised so that its weights sum to 1 over
the directions it faces: an open horizontal face sees the sky with exactly 1, an open wall the sky
and the ground with 1/2 each.

Each ray ends in one of four places, so each row of a :class:`ViewOperator` sums to 1:

* ``sky``: the sky (isotropic: its irradiance on the receiver is ``F_sky`` times the sky's
  irradiance on an open horizontal plane);
* ``canopy``: a tree crown (exchanges at air temperature, reflects with a leaf albedo);
* ``outside``: a downward ray that leaves the grid or meets a skirt (ground outside the data: the
  caller treats it as ground at air temperature);
* ``faces``: a DSM face (TOP or WALL), a column of a sparse matrix over the DSM mesh's faces.

The irradiance a receiver gets from its surroundings of exitances (radiosities) ``J`` [W m-2] is then
``faces @ J + sky * E_sky + canopy * J_canopy + outside * J_outside`` (:func:`irradiance`), for
reflected shortwave (``J = albedo * E``) and for longwave (``J = eps sigma T^4 + (1 - eps) E``) alike.

Ray origins: a face's centroid moved ``ORIGIN_OFFSET`` cells along its normal (off its own plane,
never into a neighbour); a sensor's point as given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from uhi_sim.effects.sky import hemisphere_directions
from uhi_sim.scene.mesh import TOP as TOP_KIND
from uhi_sim.scene.mesh import WALL as WALL_KIND
from uhi_sim.scene.mesh import TriangleMesh
from uhi_sim.thermal.raytrace import (
    CANOPY,
    DSM,
    NONE,
    OUTSIDE,
    SKIP_START,
    SKIRT_HIT,
    SKY,
    WHOLE_START,
    DsmFaceLookup,
    HeightField,
    Hits,
    RayTracer,
)

#: [cells] how far a face's ray origin lies off its centroid along its normal (1 mm at 1 m cells):
#: far above float32 rounding of recentred coordinates (~3e-5 m at 500 m), far below any feature
ORIGIN_OFFSET = 1e-3
#: the normal of a degenerate face (zero normal: area < 1 mm2) for its weights: it faces up
_UP = np.array([0.0, 0.0, 1.0])


def sphere_directions(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The sky quadrature and its mirror below the horizon.

    Returns
    -------
    directions : (2 n, 3) float64
        Unit vectors: the ``n`` of :func:`~uhi_sim.effects.sky.hemisphere_directions`, then the same
        with z negated.
    moments : (2 n, 3) float64
        [sr] their cells' moments ``integral of d d(omega)``, mirrored likewise.
    """
    d, m = hemisphere_directions(n)
    flip = np.array([1.0, 1.0, -1.0])
    return np.concatenate([d, d * flip]), np.concatenate([m, m * flip])


def direction_weights(normals: np.ndarray, moments: np.ndarray) -> np.ndarray:
    """(m, k) float64 [1]: ``max(0, n . moment_k)`` per receiver, normalised to sum 1 over k.

    ``normals`` (m, 3) unit (zero rows are taken as facing up), ``moments`` (k, 3) [sr].
    """
    n = np.where((np.abs(normals) > 0).any(axis=1, keepdims=True), normals, _UP)
    w = np.maximum(normals_dot(n, moments), 0.0)
    return w / w.sum(axis=1, keepdims=True)


def normals_dot(normals: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(m, k) float64: ``normals[i] . vectors[k]``."""
    return np.asarray(normals, dtype=np.float64) @ np.asarray(vectors, dtype=np.float64).T


@dataclass
class ViewOperator:
    """View factors [1] of ``n`` receivers (DSM faces or sensors); each row sums to 1.

    Attributes
    ----------
    sky, canopy, outside : (n,) float64
        [1] to the sky, to tree crowns, to the ground outside the grid (module docstring).
    faces : scipy.sparse.csr_matrix (n, n_dsm_faces) float64
        [1] to each face of the DSM mesh (column = mesh face index; skirt columns are empty).
    rows : (n,) int64
        The DSM mesh face of each row (:func:`build_face_operator`); -1 for sensors.
    """

    sky: np.ndarray
    canopy: np.ndarray
    outside: np.ndarray
    faces: sp.csr_matrix
    rows: np.ndarray
    #: (n,) float64 [1]: the sky view weighted by the sky's relative longwave deficit toward each
    #: direction (:func:`sky_deficit`), normalised so that an open horizontal receiver has 1; a
    #: receiver's sky longwave is ``sky * sigma Ta^4 - sky_deficit * (sigma Ta^4 - L_sky)``
    sky_deficit: np.ndarray | None = None
    #: (n,) float64 [1]: the part of ``canopy`` seen by rays going down (crown tops, in the sun's light);
    #: the rest, seen by rays going up or level, is crowns' undersides and shaded sides
    canopy_above: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(len(self.sky))

    @property
    def nbytes(self) -> int:
        """[bytes] memory of the operator's arrays."""
        f = self.faces
        return int(self.sky.nbytes + self.canopy.nbytes + self.outside.nbytes + self.rows.nbytes
                   + f.data.nbytes + f.indices.nbytes + f.indptr.nbytes)

    def row_sums(self) -> np.ndarray:
        """(n,) float64 [1]: sky + canopy + outside + the row's face view factors (1 by construction)."""
        return self.sky + self.canopy + self.outside + np.asarray(self.faces.sum(axis=1)).ravel()


#: Martin & Berdahl (1984), Solar Energy 33:321-336: the clear sky's emissivity toward zenith angle
#: theta is ``1 - (1 - eps) exp(b (1.7 - 1/cos theta))``, eps the hemispherical emissivity; b = 0.308
#: (Angstrom 1915, as proposed by Nahon et al. 2019 and used by SOLWEIG's anisotropic sky)
MARTIN_BERDAHL_B = 0.308


def sky_deficit(directions: np.ndarray, moments: np.ndarray) -> np.ndarray:
    """(k,) float64 [1]: the relative longwave deficit of the sky toward each direction.

    ``g(theta) = exp(b (1.7 - 1/cos theta))`` (Martin & Berdahl 1984): the sky's emissivity toward
    ``theta`` is ``1 - (1 - eps) g(theta)``. ``g`` is normalised so that its cosine-weighted mean over
    the upper quadrature is 1 (an open horizontal plane then receives exactly the sky's horizontal
    longwave ``eps sigma Ta^4``); 0 below the horizon.
    """
    up = directions[:, 2] > 0
    cz = np.clip(directions[:, 2], 1e-6, 1.0)
    g = np.where(up, np.exp(MARTIN_BERDAHL_B * (1.7 - 1.0 / cz)), 0.0)
    w = np.where(up, np.maximum(moments[:, 2], 0.0), 0.0)
    return g / (np.sum(w * g) / np.sum(w))


def _operator(tracer: RayTracer, lookup: DsmFaceLookup, origins: np.ndarray, normals: np.ndarray | None,
              ceilings: np.ndarray | float, n_directions: int, n_columns: int, rows: np.ndarray,
              weights: np.ndarray | None = None) -> ViewOperator:
    """Trace every (receiver, direction) pair it faces and sum the weights per destination; with
    ``weights`` (2 n_directions,) [1] instead of ``normals``, every direction with that weight."""
    dirs, moments = sphere_directions(n_directions)
    k = len(dirs)
    m = len(origins)
    if weights is not None:
        n_use = None
    else:
        n_use = np.where((np.abs(normals) > 0).any(axis=1, keepdims=True), normals, _UP)
    # sky, canopy, outside, sky weighted by its longwave deficit, canopy seen from above (before normalising)
    sums = np.zeros((5, m))
    down = dirs[:, 2] < 0  # rays going down: a crown hit from above
    deficit = sky_deficit(dirs, moments)
    total = np.zeros(m)
    blocks = []
    for a, b, hits in tracer.trace_product(origins, dirs, ceilings, n_use, None if n_use is None else moments):
        nb = b - a
        if n_use is None:
            w = np.tile(np.asarray(weights, dtype=np.float64), nb)
        else:
            w = np.maximum(normals_dot(n_use[a:b], moments), 0.0).ravel()
        w[hits.kind == NONE] = 0.0
        row = np.repeat(np.arange(nb), k)
        total[a:b] = np.bincount(row, weights=w, minlength=nb)
        kind = hits.kind
        j = np.flatnonzero(kind == DSM)  # only these need their rays: the hit point picks the face
        face = np.full(len(kind), -1, np.int64)
        sub = Hits(kind[j], hits.cell[j], hits.side[j], hits.t[j])
        face[j] = lookup.faces(sub, origins[a + j // k], dirs[j % k])
        out = (kind == OUTSIDE) | (face == SKIRT_HIT)
        for i, sel in enumerate((kind == SKY, kind == CANOPY, out)):
            sums[i, a:b] = np.bincount(row[sel], weights=w[sel], minlength=nb)
        sky = kind == SKY
        sums[3, a:b] = np.bincount(row[sky], weights=(w * np.tile(deficit, nb))[sky], minlength=nb)
        top = (kind == CANOPY) & np.tile(down, nb)
        sums[4, a:b] = np.bincount(row[top], weights=w[top], minlength=nb)
        on = (kind == DSM) & (face >= 0) & (w > 0)
        blocks.append(sp.coo_matrix((w[on], (row[on], face[on])), shape=(nb, n_columns)).tocsr())
    scale = np.zeros(m)
    np.divide(1.0, total, out=scale, where=total > 0)
    faces = sp.vstack(blocks, format="csr") if blocks else sp.csr_matrix((m, n_columns))
    faces = sp.diags(scale) @ faces
    faces.sum_duplicates()
    faces.indices = faces.indices.astype(np.int32, copy=False)
    return ViewOperator(sums[0] * scale, sums[1] * scale, sums[2] * scale, faces.tocsr(), np.asarray(rows, np.int64),
                        sums[3] * scale, sums[4] * scale)


def face_origins(mesh: TriangleMesh, faces: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and start-cell ceilings of DSM faces (:mod:`uhi_sim.thermal.raytrace`).

    Returns
    -------
    origins : (m, 3) float64
        [m] centroid + ``ORIGIN_OFFSET * cell_size`` along the normal.
    ceilings : (m,) float64
        [m] TOP faces: never their own cell (SKIP_START); walls: their origin's height.
    """
    n = mesh.normals[faces]
    o = mesh.centroids[faces] + ORIGIN_OFFSET * cell_size * n
    ceil = np.where(mesh.kind[faces] == TOP_KIND, SKIP_START, o[:, 2])
    return o, ceil


def build_face_operator(tracer: RayTracer, mesh: TriangleMesh, heightfield: HeightField, n_directions: int,
                        faces: np.ndarray | None = None) -> ViewOperator:
    """View factors of DSM faces to the sky, the canopy, the outside and every DSM face.

    Parameters
    ----------
    tracer : RayTracer
        Over ``heightfield`` (:meth:`uhi_sim.render.engine.SunViewEngine.ray_tracer`).
    mesh : TriangleMesh
        The DSM mesh (:func:`uhi_sim.scene.mesh.dsm_to_mesh`) of ``heightfield``'s DSM.
    n_directions : int
        Sky quadrature size (``sky.directions``); twice as many directions cover the sphere.
    faces : (m,) int64, optional
        Mesh faces to build rows for; default every TOP and WALL face (skirts excluded), in mesh order.

    Returns
    -------
    ViewOperator
        ``rows`` = ``faces``; ``faces`` matrix (m, mesh.n_faces).
    """
    if faces is None:
        faces = np.flatnonzero((mesh.kind == TOP_KIND) | (mesh.kind == WALL_KIND))
    faces = np.asarray(faces, dtype=np.int64)
    origins, ceil = face_origins(mesh, faces, heightfield.cell_size)
    lookup = DsmFaceLookup(mesh, heightfield)
    return _operator(tracer, lookup, origins, mesh.normals[faces], ceil, n_directions, mesh.n_faces, faces)


def build_point_operator(tracer: RayTracer, mesh: TriangleMesh, heightfield: HeightField, points: np.ndarray,
                         n_directions: int, normal=(0.0, 0.0, 1.0)) -> ViewOperator:
    """View factors of flat sensors at ``points`` (p, 3) [m] facing ``normal`` (3,) unit: (0, 0, 1) a
    Kdown/Ldown radiometer's hemisphere, (0, 0, -1) a Kup/Lup one's, horizontal normals the lateral ones.

    A point's own cell is a surface like any other (it sees the ground under it); a point inside a
    canopy column sees the canopy at distance 0. ``rows`` is -1.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    nrm = np.tile(np.asarray(normal, dtype=np.float64), (len(p), 1))
    return _operator(tracer, DsmFaceLookup(mesh, heightfield), p, nrm, WHOLE_START, n_directions, mesh.n_faces,
                     np.full(len(p), -1, np.int64))


def combined_weights(normals: np.ndarray, factors: np.ndarray, n_directions: int) -> np.ndarray:
    """(2 n_directions,) float64 [1]: the weight of each sphere direction in ``sum_i factors_i F_i``, the
    weighted sum of the view operators of flat sensors facing ``normals`` (s, 3) unit (each sensor's
    direction weights normalised to 1, :func:`direction_weights`); sums to ``sum(factors)``."""
    _, moments = sphere_directions(n_directions)
    return np.asarray(factors, dtype=np.float64) @ direction_weights(np.asarray(normals, dtype=np.float64), moments)


def build_combined_operator(tracer: RayTracer, mesh: TriangleMesh, heightfield: HeightField, points: np.ndarray,
                            n_directions: int, normals: np.ndarray, factors: np.ndarray) -> ViewOperator:
    """The weighted sum ``sum_i factors_i F_i`` of the view operators of flat sensors at ``points`` (p, 3)
    [m] facing each of ``normals`` (s, 3), from one trace of each point's whole sphere: a person's six
    hemispheres (:mod:`uhi_sim.thermal.person`) in one operator. Equal to summing the
    :func:`build_point_operator` of each normal (the same rays, the same quadrature); rows sum to
    ``sum(factors)``. ``rows`` is -1."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    w = combined_weights(normals, factors, n_directions)
    op = _operator(tracer, DsmFaceLookup(mesh, heightfield), p, None, WHOLE_START, n_directions, mesh.n_faces,
                   np.full(len(p), -1, np.int64), weights=w / w.sum())
    total = float(w.sum())
    for name in ("sky", "canopy", "outside", "sky_deficit", "canopy_above"):
        setattr(op, name, getattr(op, name) * total)
    op.faces = op.faces * total
    return op


def build_sensor_operators(tracer: RayTracer, mesh: TriangleMesh, heightfield: HeightField, points: np.ndarray,
                           n_directions: int) -> tuple[ViewOperator, ViewOperator]:
    """(up, down): :func:`build_point_operator` of an upward- and a downward-facing horizontal sensor."""
    return tuple(build_point_operator(tracer, mesh, heightfield, points, n_directions, (0.0, 0.0, s))
                 for s in (1.0, -1.0))


@dataclass
class SunVisibility:
    """The sun seen from points.

    Attributes
    ----------
    open : (s, p) float64
        [1] 1 where no DSM surface lies between the point and the sun (the sun above the horizon), else 0.
    through_canopy : (s, p) bool
        Open, and a canopy column lies on the way: the beam arrives through the crown.
    """

    open: np.ndarray
    through_canopy: np.ndarray

    def fraction(self, tau) -> np.ndarray:
        """(s, p) float64 [1]: the share of the beam arriving, given the canopy's transmissivity ``tau``
        [1] (a float, or (s,) per sun position)."""
        t = np.asarray(tau, dtype=np.float64)
        t = t[:, None] if t.ndim == 1 else t
        return self.open * np.where(self.through_canopy, t, 1.0)


def sun_visibility(tracer: RayTracer, points: np.ndarray, sun_dirs: np.ndarray) -> SunVisibility:
    """The sun's visibility at points in the air (a crown or a wall above a point counts).

    Parameters
    ----------
    points : (p, 3) float64
        [m] scene coordinates.
    sun_dirs : (s, 3) float64
        Unit vectors toward the sun; one below the horizon is never open.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    s = np.asarray(sun_dirs, dtype=np.float64).reshape(-1, 3)
    kinds = []
    for canopy in (False, True):
        k = np.empty((len(p), len(s)), np.int8)
        for a, b, hits in tracer.trace_product(p, s, WHOLE_START, canopy=canopy):
            k[a:b] = hits.kind.reshape(b - a, len(s))
        kinds.append(k.T)
    up = (s[:, 2] > 0)[:, None]
    is_open = (kinds[0] == SKY) & up
    return SunVisibility(is_open.astype(np.float64), is_open & (kinds[1] == CANOPY))


def irradiance(op: ViewOperator, radiosity: np.ndarray, sky, canopy=0.0, outside=0.0) -> np.ndarray:
    """Irradiance [W m-2] each receiver gets from its surroundings.

    ``op.faces @ radiosity + op.sky * sky + op.canopy * canopy + op.outside * outside``

    Parameters
    ----------
    radiosity : (n_dsm_faces,) or (n_dsm_faces, t) float64
        [W m-2] exitance of each DSM mesh face (emitted + reflected; skirts unused).
    sky : float or (t,) float64
        [W m-2] the sky's irradiance on an open horizontal plane (isotropic).
    canopy, outside : float or (t,) float64
        [W m-2] exitance of the crowns and of the ground outside the grid.

    Returns
    -------
    (n,) or (n, t) float64
    """
    j = np.asarray(radiosity, dtype=np.float64)
    out = op.faces @ j
    col = (lambda v: v) if j.ndim == 1 else (lambda v: v[:, None])
    for f, v in ((op.sky, sky), (op.canopy, canopy), (op.outside, outside)):
        out = out + col(f) * np.asarray(v, dtype=np.float64)
    return out
