"""Independent CPU shadow references used to validate the OpenGL sun-view path.

Nothing here shares code with :mod:`uhi_sim.render`; the two functions are deliberately
written from scratch so that agreement between them and the GL path means something.

* :func:`embree_sunlit_fraction` ray-casts the triangle scene with Embree (``embreex``):
  per face, the share of a fixed set of interior sample points that see the sun.
* :func:`raymarch_lit` marches rays over a height raster (a DSM) toward the sun:
  per cell, whether the cell centre sees the sun.

Conventions (same as the package): x east, y north, z up [m]; azimuth [deg] clockwise
from north; elevation [deg] above the horizon; raster row 0 is the north edge.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["embree_sunlit_fraction", "raymarch_lit", "sample_barycentrics"]


# ----------------------------------------------------------------------------------------
# sample pattern
# ----------------------------------------------------------------------------------------
def _radical_inverse_base2(i: np.ndarray) -> np.ndarray:
    """Van der Corput radical inverse in base 2 of non-negative integers, in [0, 1)."""
    i = np.asarray(i, dtype=np.uint64).copy()
    out = np.zeros(i.shape, dtype=np.float64)
    f = 0.5
    while np.any(i):
        out += f * (i & np.uint64(1)).astype(np.float64)
        i >>= np.uint64(1)
        f *= 0.5
    return out


def sample_barycentrics(samples: int = 16, seed: int = 0) -> np.ndarray:
    """Deterministic stratified barycentric sample pattern, strictly inside the triangle.

    A pattern of points in the open unit square is mapped area-uniformly onto the triangle
    (``w0 = 1 - sqrt(r1)``, ``w1 = sqrt(r1) (1 - r2)``, ``w2 = sqrt(r1) r2``), so equal-area
    strata of the square become equal-area strata of the triangle.

    * ``samples`` a perfect square ``n*n``: the centres of an ``n x n`` grid (fully stratified).
    * otherwise: a centred Hammersley set, ``r1 = (i + 0.5)/N``, ``r2 = vdc2(i) + 0.5/N``.

    Parameters
    ----------
    samples : int
        Number of points ``S`` (>= 1).
    seed : int
        ``0`` (default) gives the canonical pattern above. Any other value applies a
        Cranley-Patterson rotation (a toroidal shift of the unit-square pattern drawn from
        ``numpy.random.default_rng(seed)``), which keeps the stratification.

    Returns
    -------
    numpy.ndarray
        (S, 3) float64 barycentric weights, each row sums to 1, every weight > 0.
    """
    samples = int(samples)
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    n = math.isqrt(samples)
    if n * n == samples:
        a = (np.arange(n, dtype=np.float64) + 0.5) / n
        r1, r2 = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
    else:
        i = np.arange(samples)
        r1 = (i + 0.5) / samples
        r2 = _radical_inverse_base2(i) + 0.5 / samples  # < 1 for every i < samples
    if seed:
        shift = np.random.default_rng(seed).random(2)
        r1 = (r1 + shift[0]) % 1.0
        r2 = (r2 + shift[1]) % 1.0
    tiny = 1e-9
    r1 = np.clip(r1, tiny, 1.0 - tiny)
    r2 = np.clip(r2, tiny, 1.0 - tiny)
    sq = np.sqrt(r1)
    w = np.stack([1.0 - sq, sq * (1.0 - r2), sq * r2], axis=1)
    return w


# ----------------------------------------------------------------------------------------
# Embree reference
# ----------------------------------------------------------------------------------------
def _as_unit_dirs(sun_dirs) -> tuple[np.ndarray, bool]:
    s = np.asarray(sun_dirs, dtype=np.float64)
    single = s.ndim == 1
    s = np.atleast_2d(s)
    if s.ndim != 2 or s.shape[1] != 3:
        raise ValueError(f"sun_dirs must have shape (3,) or (k, 3), got {np.shape(sun_dirs)}")
    if not np.all(np.isfinite(s)):
        raise ValueError("sun_dirs contains non-finite values")
    norm = np.linalg.norm(s, axis=1)
    if np.any(norm == 0.0):
        raise ValueError("sun_dirs contains a zero vector")
    return s / norm[:, None], single


def embree_sunlit_fraction(
    triangles,
    sun_dirs,
    faces=None,
    samples: int = 16,
    seed: int = 0,
    *,
    eps: float | None = None,
    chunk_rays: int = 1 << 20,
    n_threads: int | None = None,
) -> np.ndarray:
    """Sunlit fraction of triangle faces by Embree ray casting (CPU reference).

    For every evaluated face, ``samples`` points strictly inside the triangle (the same
    barycentric pattern for every face, see :func:`sample_barycentrics`) each shoot one
    shadow ray toward the sun; the face's sunlit fraction is the share of rays that hit no
    triangle of the scene. Embree does not cull back faces here, so every triangle occludes
    from both sides.

    Parameters
    ----------
    triangles : array_like
        (n, 3, 3) float64 [m] vertex coordinates of the whole scene (terrain, buildings,
        trees), ``triangles[f, v]`` = (x east, y north, z up) of vertex ``v`` of face ``f``.
        Any CRS-sized offsets are fine: the scene is recentred on its bounding-box centre in
        float64 before the float32 upload to Embree.
    sun_dirs : array_like
        (3,) or (k, 3) float64 [-] vectors pointing FROM the scene TOWARD the sun (they are
        normalised here).
    faces : array_like of int, optional
        (m,) indices of the faces to evaluate; default all ``n`` faces. Occluders are always
        the whole scene.
    samples : int
        Sample points (rays) per face ``S``; fractions are multiples of ``1/S``.
    seed : int
        ``0``: canonical stratified pattern; other values rotate the pattern
        (Cranley-Patterson shift), still identical for every face.
    eps : float, optional
        [m] offset of each ray origin from its sample point along the face's unit normal
        (toward the sun side), to avoid self-intersection. Default
        ``max(1e-6 * scene_diagonal, 64 * ulp_float32(max |recentred coordinate|))``
        (about 4 mm for a 2 km scene).
    chunk_rays : int
        Rays per Embree batch (memory is about 100 bytes per ray in flight per thread).
    n_threads : int, optional
        Worker threads (Embree releases the GIL); default ``os.cpu_count()``.

    Returns
    -------
    numpy.ndarray
        (k, m) float64 [-] sunlit fraction in [0, 1], or (m,) when ``sun_dirs`` has shape
        (3,). A face whose geometric normal ``n = (v1 - v0) x (v2 - v0)`` has ``n . s <= 0``
        (sun behind or in its plane) gets 0, and so does a degenerate (zero-area) face.
    """
    from embreex import rtcore_scene as rtcs  # optional (extras test, bench): the reference ray caster
    from embreex.mesh_construction import TriangleMesh  # (the same)

    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape (n, 3, 3), got {tri.shape}")
    if not np.all(np.isfinite(tri)):
        raise ValueError("triangles contains non-finite coordinates")
    n_tri = tri.shape[0]
    s, single = _as_unit_dirs(sun_dirs)
    k = s.shape[0]

    if faces is None:
        face_idx = np.arange(n_tri)
    else:
        face_idx = np.asarray(faces)
        if face_idx.ndim != 1 or not np.issubdtype(face_idx.dtype, np.integer):
            raise ValueError("faces must be a 1-D integer index array")
        if face_idx.size and (face_idx.min() < -n_tri or face_idx.max() >= n_tri):
            raise IndexError("faces contains an out-of-range index")
        face_idx = np.where(face_idx < 0, face_idx + n_tri, face_idx)
    m = face_idx.size
    out = np.zeros((k, m), dtype=np.float64)
    if n_tri == 0 or m == 0:
        return out[0] if single else out

    # --- recentre in float64, then float32 for Embree ---------------------------------
    flat = tri.reshape(-1, 3)
    lo = flat.min(axis=0)
    hi = flat.max(axis=0)
    centre = 0.5 * (lo + hi)
    local = tri - centre
    diag = float(np.linalg.norm(hi - lo))
    rmax = float(np.abs(local).max())
    if eps is None:
        eps = max(1e-6 * diag, 64.0 * float(np.spacing(np.float32(max(rmax, 1.0)))))
    eps = float(eps)

    v32 = np.ascontiguousarray(local, dtype=np.float32)
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, v32)
    # first run() commits the scene; do it once here, not concurrently in the workers
    scene.run(np.zeros((1, 3), np.float32), np.ascontiguousarray(s[:1], dtype=np.float32),
              query="OCCLUDED")

    # --- per-face geometry (float64, recentred) ------------------------------------------
    sel = local if faces is None else local[face_idx]  # (m, 3, 3)
    normal = np.cross(sel[:, 1] - sel[:, 0], sel[:, 2] - sel[:, 0])
    nlen = np.linalg.norm(normal, axis=1)
    tiny_area2 = (np.finfo(np.float64).eps * max(diag, 1.0)) ** 2
    ok = nlen > tiny_area2
    nhat = np.zeros_like(normal)
    nhat[ok] = normal[ok] / nlen[ok, None]
    facing = (nhat @ s.T) > 0.0  # (m, k); False for degenerate faces (nhat = 0)

    bary = sample_barycentrics(samples, seed)  # (S, 3)
    n_s = bary.shape[0]
    s32 = s.astype(np.float32)
    faces_per_chunk = max(1, int(chunk_rays) // n_s)

    def work(task):
        d, idx = task
        p = np.matmul(bary[None], sel[idx])  # (c, S, 3) sample points [m], recentred
        p += (eps * nhat[idx])[:, None, :]
        org = p.reshape(-1, 3).astype(np.float32)
        dirs = np.empty_like(org)
        dirs[:] = s32[d]
        res = scene.run(org, dirs, query="OCCLUDED")  # -1 where the ray hits nothing
        lit = (np.asarray(res) == -1).reshape(idx.size, n_s)
        return d, idx, lit.sum(axis=1) / n_s

    tasks = []
    for d in range(k):
        idx_d = np.flatnonzero(facing[:, d])
        for a in range(0, idx_d.size, faces_per_chunk):
            tasks.append((d, idx_d[a:a + faces_per_chunk]))

    n_threads = int(n_threads or os.cpu_count() or 1)
    if n_threads <= 1 or len(tasks) <= 1:
        results = map(work, tasks)
        for d, idx, frac in results:
            out[d, idx] = frac
    else:
        with ThreadPoolExecutor(max_workers=n_threads) as ex:
            for d, idx, frac in ex.map(work, tasks):
                out[d, idx] = frac
    return out[0] if single else out


# ----------------------------------------------------------------------------------------
# raster ray-march reference
# ----------------------------------------------------------------------------------------
def raymarch_lit(heights, cell_size, azimuth, elevation, step=0.25, eps=0.01,
                 sample: str = "centre") -> np.ndarray:
    """Which raster cells see the sun, by marching a ray from each cell centre (CPU reference).

    From each cell centre at its own height plus ``eps``, the ray climbs toward the sun at
    ``tan(elevation)`` while moving horizontally toward the sun's azimuth in steps of
    ``step * cell_size``. At each step the height of the cell that contains the sample point
    (nearest cell, no interpolation) is compared with the ray height; the cell is shadowed as
    soon as a cell's height exceeds it. Samples that fall in the starting cell itself are
    skipped. A ray stops (lit) when it leaves the raster or rises above the raster's maximum
    height. Vectorised over cells; the loop is over steps.

    ``sample`` says where the ray's height is taken for that comparison:

    * ``"centre"`` (default): at the ray's closest approach to the hit cell's centre. A cell
      height stands for the surface at the cell's centre, so a plane sloping up toward the sun
      at angle ``theta`` is lit exactly when ``elevation > theta``; a flat-topped block's shadow
      comes out at most half a cell short.
    * ``"nearest"``: at the sample point (each cell a flat-topped block: exact for blocks, but a
      smooth slope becomes stairs that shade themselves up to ``atan(1.33 tan(theta))``).

    Parameters
    ----------
    heights : array_like
        (rows, cols) float64 [m] surface heights; row 0 is the north edge, columns grow
        east. NaN = nodata: never an obstacle, and its own result is False.
    cell_size : float
        [m] cell edge length (square cells).
    azimuth : float
        [deg] sun azimuth, clockwise from north (90 = east).
    elevation : float
        [deg] sun elevation above the horizon. ``<= 0`` gives all False; ``>= 90`` gives
        True for every non-NaN cell.
    step : float
        [cells] horizontal march step as a fraction of ``cell_size``.
    eps : float
        [m] height added to the ray origin above the cell's own height.

    Returns
    -------
    numpy.ndarray
        (rows, cols) bool, True where the cell centre is sunlit.
    """
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"heights must be 2-D, got shape {h.shape}")
    if sample not in ("centre", "nearest"):
        raise ValueError(f"sample must be 'centre' or 'nearest', got {sample!r}")
    cell_size = float(cell_size)
    step = float(step)
    if not cell_size > 0 or not step > 0:
        raise ValueError("cell_size and step must be > 0")
    rows, cols = h.shape
    valid = np.isfinite(h)
    lit = np.zeros(h.shape, dtype=bool)
    elevation = float(elevation)
    if not valid.any() or elevation <= 0.0:
        return lit
    if elevation >= 90.0:
        return valid.copy()

    hmax = float(h[valid].max())
    rise = step * cell_size * math.tan(math.radians(elevation))  # [m] per step
    az = math.radians(float(azimuth))
    dcol = step * math.sin(az)  # [cells] per step, east = +col
    drow = -step * math.cos(az)  # [cells] per step, north = -row

    i0, j0 = np.nonzero(valid)
    z0 = h[i0, j0] + float(eps)
    shadow = np.zeros(i0.size, dtype=bool)
    active = np.flatnonzero(z0 <= hmax)  # rays already above everything are lit
    r_start = i0 + 0.5
    c_start = j0 + 0.5

    kstep = 0
    while active.size:
        kstep += 1
        rf = r_start[active] + kstep * drow
        cf = c_start[active] + kstep * dcol
        z = z0[active] + kstep * rise
        ri = np.floor(rf).astype(np.int64)
        ci = np.floor(cf).astype(np.int64)
        keep = (ri >= 0) & (ri < rows) & (ci >= 0) & (ci < cols) & (z <= hmax)
        active, ri, ci, z = active[keep], ri[keep], ci[keep], z[keep]
        if not active.size:
            break
        other = (ri != i0[active]) | (ci != j0[active])
        if sample == "centre":
            # distance along the ray [steps] of the hit cell centre's projection onto it
            t = ((ci + 0.5 - c_start[active]) * dcol + (ri + 0.5 - r_start[active]) * drow) / (step * step)
            z = z0[active] + np.maximum(t, 0.0) * rise
        hit = other & (h[ri, ci] > z)  # NaN > z is False: nodata never occludes
        shadow[active[hit]] = True
        active = active[~hit]

    lit[i0, j0] = ~shadow
    return lit
