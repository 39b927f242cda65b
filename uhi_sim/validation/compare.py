"""The GL sun-view path against the Embree reference, face by face and sun position by sun position.

:func:`gl_lit` renders sun positions through the production path
(:class:`~uhi_sim.render.engine.SunViewEngine` + :func:`~uhi_sim.exposure.lit_fraction`);
:func:`embree_lit` ray-casts the same triangles with
:func:`~uhi_sim.validation.reference.embree_sunlit_fraction`; :class:`LitComparison` holds both and
reports the agreement, overall, by face kind and by projected face size in pixels.

Metrics (over the (face, sun position) pairs where the face faces the sun, n.s > 0):

* ``mae``: mean |GL - reference| of the instantaneous sunlit fraction [-];
* ``mae_daily``: mean over faces of |GL - reference| of the face's sunlit fraction over the whole
  period (sun hours / hours the face faces the sun) [-];
* ``direct_rel``: relative difference of the total direct irradiation sum(area * DNI * n.s * lit * h) [-];
* ``bias``: mean GL - reference [-].
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from uhi_sim.config import Render
from uhi_sim.exposure import lit_fraction
from uhi_sim.render.engine import RenderSettings, SunViewEngine
from uhi_sim.scene.treeset import TreeSet
from uhi_sim.scene.mesh import KIND_NAMES, TriangleMesh
from uhi_sim.validation.reference import embree_sunlit_fraction

__all__ = ["LitComparison", "gl_lit", "embree_lit", "compare", "SIZE_BINS"]

#: [px] bins of the projected face size (area * n.s / pixel area) for the size breakdown
SIZE_BINS = ((0.0, 0.25), (0.25, 1.0), (1.0, 4.0), (4.0, 16.0), (16.0, np.inf))


def gl_lit(terrain: TriangleMesh, trees: TriangleMesh, origin: np.ndarray, sun_dirs: np.ndarray,
           render: Render = Render(), faces: np.ndarray | None = None, ctx=None,
           all_faces: bool = True) -> tuple[np.ndarray, dict]:
    """Sunlit fraction of every face by the GL sun-view path.

    Parameters
    ----------
    terrain, trees : TriangleMesh
        Static and dynamic geometry (faces in this order in the result).
    origin : (3,) float64
        [m] recentring origin.
    sun_dirs : (k, 3) float64
        Unit vectors toward the sun.
    render : Render
        The renderer settings (config key ``render``; default: the defaults).
    faces : (m,) int, optional
        Return only these faces (default: all).
    ctx : moderngl.Context, optional
        An existing context to borrow (default: a new one for this call).
    all_faces : bool
        Refine and count every kind of face (the validation), or refine only top faces and count only
        the DSM's (a run without ``output.faces``; ``faces`` then must be DSM faces).

    Returns
    -------
    lit : (k, n) or (k, m) float64
    times : dict
        The renderer's phase times (``PhaseTimes.as_dict``) plus ``wall_s`` for the frames.
    """
    sun_dirs = np.atleast_2d(np.asarray(sun_dirs, dtype=np.float64))
    # without all_faces the trees only occlude: the renderer counts the DSM's faces alone
    normals = np.concatenate([terrain.normals, trees.normals]) if trees.n_faces and all_faces else terrain.normals
    lit = np.zeros(len(normals))
    sel = np.arange(len(normals)) if faces is None else np.asarray(faces)
    if sel.size and sel.max() >= len(normals):
        raise ValueError("faces: tree faces are counted only with all_faces=True")
    out = np.zeros((len(sun_dirs), len(sel)))
    with SunViewEngine(terrain, origin, RenderSettings.from_render(render, all_faces), ctx=ctx) as gl:
        ts = TreeSet(trees)
        gl.load(ts)
        box = gl.geometry_box(ts)
        t0 = time.perf_counter()
        for i, d in enumerate(sun_dirs):
            counts = gl.render(d, box)
            lit_fraction(counts.visible[1:], counts.total[1:], counts.probe[1:], normals @ d, out=lit)
            out[i] = lit[sel]
        wall = time.perf_counter() - t0
        times = gl.times.as_dict()
    return out, {**times, "wall_s": wall}


def embree_lit(mesh: TriangleMesh, sun_dirs: np.ndarray, samples: int = 64,
               faces: np.ndarray | None = None) -> np.ndarray:
    """(k, n) or (k, m) float64: the Embree reference for every face of ``mesh`` or for ``faces``
    (every face still occludes); 0 where n.s <= 0 by the mesh's normals (its degenerate-face rule)."""
    dirs = np.atleast_2d(sun_dirs)
    lit = embree_sunlit_fraction(mesh.triangles, dirs, faces=faces, samples=samples)
    normals = mesh.normals if faces is None else mesh.normals[faces]
    lit[(dirs @ normals.T) <= 0] = 0.0
    return lit


@dataclass
class LitComparison:
    """GL and reference sunlit fractions of the same faces at the same sun positions.

    Attributes
    ----------
    gl, ref : (k, n) float64
        Sunlit fractions [-].
    cos : (k, n) float64
        n.s per pair.
    pixels : (k, n) float64
        [px] projected face size in the GL view, area * n.s / (pixel_size**2 * sin(elevation)).
    area : (n,) float64
        [m2]
    kind : (n,) uint8
    dni, hours : (k,) float64
        [W m-2], [h] per sun position.
    """

    gl: np.ndarray
    ref: np.ndarray
    cos: np.ndarray
    pixels: np.ndarray
    area: np.ndarray
    kind: np.ndarray
    dni: np.ndarray
    hours: np.ndarray
    times: dict = field(default_factory=dict)

    @property
    def facing(self) -> np.ndarray:
        """(k, n) bool: pairs where the face faces the sun."""
        return self.cos > 0

    def metrics(self, select: np.ndarray | None = None) -> dict:
        """Agreement over the facing pairs, restricted to ``select`` ((k, n) or (n,) bool) if given."""
        m = self.facing
        if select is not None:
            m = m & (select if np.ndim(select) == 2 else np.broadcast_to(select, m.shape))
        d = self.gl - self.ref
        h = self.hours[:, None]
        face_hours = (m * h).sum(axis=0)
        faces = face_hours > 0
        daily = (np.where(m, d, 0.0) * h).sum(axis=0)[faces] / face_hours[faces]
        w = self.area[None, :] * self.cos * (self.dni * self.hours)[:, None]
        e_ref = float((w * self.ref)[m].sum())
        e_gl = float((w * self.gl)[m].sum())
        n = int(m.sum())
        return {
            "pairs": n,
            "faces": int(faces.sum()),
            "mae": float(np.abs(d[m]).mean()) if n else 0.0,
            "bias": float(d[m].mean()) if n else 0.0,
            "mae_daily": float(np.abs(daily).mean()) if faces.any() else 0.0,
            "direct_rel": e_gl / e_ref - 1.0 if e_ref > 0 else 0.0,
            "off_by_0.5": float((np.abs(d[m]) > 0.5).mean()) if n else 0.0,
        }

    def table(self) -> list[dict]:
        """Rows: everything, each face kind present, sub-pixel faces, and each size bin."""
        rows = [{"subset": "all faces", **self.metrics()}]
        for k, name in KIND_NAMES.items():
            if (self.kind == k).any():
                rows.append({"subset": f"kind {name}", **self.metrics(self.kind == k)})
        rows.append({"subset": "faces < 1 px", **self.metrics(self.pixels < 1.0)})
        for lo, hi in SIZE_BINS:
            sel = (self.pixels >= lo) & (self.pixels < hi)
            if (sel & self.facing).any():
                rows.append({"subset": f"{lo:g}-{hi:g} px", **self.metrics(sel)})
        return rows


def format_rows(rows: list[dict]) -> str:
    """A fixed-width text table of :meth:`LitComparison.table` rows."""
    head = f"{'subset':<16} {'pairs':>8} {'faces':>7} {'MAE':>7} {'MAE day':>7} {'bias':>8} {'direct':>8} {'>0.5':>6}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['subset']:<16} {r['pairs']:>8d} {r['faces']:>7d} {r['mae']:>7.4f} {r['mae_daily']:>7.4f} "
                     f"{r['bias']:>+8.4f} {100 * r['direct_rel']:>+7.2f}% {100 * r['off_by_0.5']:>5.1f}%")
    return "\n".join(lines)


def compare(terrain: TriangleMesh, trees: TriangleMesh, origin: np.ndarray, sun_dirs: np.ndarray,
            dni: np.ndarray | None = None, hours: np.ndarray | None = None, render: Render = Render(),
            samples: int = 64, ref: np.ndarray | None = None, ctx=None) -> LitComparison:
    """Render ``sun_dirs`` with the GL path and the Embree reference and pair the results.

    ``ref`` (k, n) may be passed in to reuse a reference computed before (it does not depend on
    the GL settings).
    """
    sun_dirs = np.atleast_2d(np.asarray(sun_dirs, dtype=np.float64))
    k = len(sun_dirs)
    mesh = TriangleMesh.concatenate([terrain, trees]) if trees.n_faces else terrain
    gl, times = gl_lit(terrain, trees, origin, sun_dirs, render, ctx=ctx)
    if ref is None:
        ref = embree_lit(mesh, sun_dirs, samples)
    cos = sun_dirs @ mesh.normals.T
    sin_el = np.maximum(sun_dirs[:, 2], 1e-6)[:, None]
    pixels = mesh.area[None, :] * np.maximum(cos, 0.0) / (render.pixel_size**2 * sin_el)
    dni = np.full(k, 1000.0) if dni is None else np.asarray(dni, np.float64)
    hours = np.ones(k) if hours is None else np.asarray(hours, np.float64)
    return LitComparison(gl, ref, cos, pixels, mesh.area, mesh.kind, dni, hours, times)
