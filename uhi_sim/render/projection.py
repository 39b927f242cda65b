"""Sun-view geometry: an orthographic projection along the sun direction, fitted to the scene.

The image plane has two axes: ``u``, horizontal and perpendicular to the sun's azimuth, and ``w``,
in the vertical plane through the sun. A horizontal ground step ``d`` toward the sun shows up as
``d * sin(elevation)`` along ``w``, so pixels are ``pixel_size`` [m] along ``u`` and
``pixel_size * sin(elevation)`` along ``w`` (an anisotropic orthographic scale): every ground cell
keeps the same number of pixels whatever the sun's elevation, and a flat plane under a 3 deg sun is
resolved as well as under a noon sun. The image grows like ``relief / (pixel_size * tan(elevation))``
along ``w``; views larger than ``max_tile`` pixels are split into tiles.

All maths in float64; only the final matrices are cast to float32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewBasis:
    """Orthonormal sun-view basis in the scene's local frame.

    Attributes
    ----------
    u : (3,) float64
        Image x axis (horizontal).
    w : (3,) float64
        Image y axis (vertical plane through the sun).
    s : (3,) float64
        Toward the sun; larger ``s`` is nearer the sun (smaller depth).
    """

    u: np.ndarray
    w: np.ndarray
    s: np.ndarray

    @classmethod
    def from_sun(cls, sun: np.ndarray) -> "ViewBasis":
        s = np.asarray(sun, dtype=np.float64)
        s = s / np.linalg.norm(s)
        horiz = math.hypot(s[0], s[1])
        if horiz < 1e-12:  # sun at the zenith: any horizontal u will do
            u = np.array([1.0, 0.0, 0.0])
        else:
            u = np.array([s[1] / horiz, -s[0] / horiz, 0.0])  # (cos az, -sin az, 0)
        w = np.cross(s, u)
        return cls(u, w / np.linalg.norm(w), s)


@dataclass(frozen=True)
class Tile:
    """One render of a sun view: its pixel size and the matrix mapping the scene into it."""

    width: int
    height: int
    matrix: np.ndarray  # (4, 4) float64, row-major (apply to column vectors)

    @property
    def pixels(self) -> int:
        return self.width * self.height


@dataclass(frozen=True)
class SunView:
    """A sun view fitted to a scene, split into tiles.

    Attributes
    ----------
    basis : ViewBasis
    pixel_u, pixel_w : float
        [m] pixel size along the image axes (``pixel_w = pixel_size * sin(elevation)``).
    width, height : int
        [px] full image size.
    tiles : list of Tile
    u0, w0 : float
        [m] image-plane coordinates of the lower-left corner of pixel (0, 0).
    s_near, s_far : float
        [m] depth range along ``s`` (depth 0 at ``s_near``, 1 at ``s_far``).
    """

    basis: ViewBasis
    pixel_u: float
    pixel_w: float
    width: int
    height: int
    tiles: list[Tile]
    u0: float = 0.0
    w0: float = 0.0
    s_near: float = 1.0
    s_far: float = -1.0

    @property
    def pixels(self) -> int:
        return self.width * self.height

    def tile(self, x: int, y: int, width: int, height: int) -> Tile:
        """The sub-rectangle of pixels ``[x, x + width) x [y, y + height)`` as a render :class:`Tile`."""
        ua, ub = self.u0 + x * self.pixel_u, self.u0 + (x + width) * self.pixel_u
        wa, wb = self.w0 + y * self.pixel_w, self.w0 + (y + height) * self.pixel_w
        sn, sf = self.s_near, self.s_far
        ortho = np.array([
            [2 / (ub - ua), 0, 0, -(ub + ua) / (ub - ua)],
            [0, 2 / (wb - wa), 0, -(wb + wa) / (wb - wa)],
            # nearer the sun (larger s) -> smaller depth
            [0, 0, -2 / (sn - sf), (sn + sf) / (sn - sf)],
            [0, 0, 0, 1],
        ])
        rot = np.eye(4)
        rot[0, :3], rot[1, :3], rot[2, :3] = self.basis.u, self.basis.w, self.basis.s
        return Tile(int(width), int(height), ortho @ rot)

    @property
    def tiled(self) -> bool:
        return len(self.tiles) > 1


def view_extent(bounds_min: np.ndarray, bounds_max: np.ndarray, sun: np.ndarray,
                pixel_size: float) -> tuple[ViewBasis, float, float, np.ndarray]:
    """Basis, pixel sizes and the ranges (3, 2) of the scene's box along (u, w, s)."""
    basis = ViewBasis.from_sun(sun)
    lo, hi = np.asarray(bounds_min, np.float64), np.asarray(bounds_max, np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    axes = np.stack([basis.u, basis.w, basis.s])
    proj = corners @ axes.T
    ranges = np.stack([proj.min(axis=0), proj.max(axis=0)], axis=1)
    sin_el = max(float(basis.s[2]), 1e-6)
    return basis, pixel_size, pixel_size * sin_el, ranges


def image_size(bounds_min, bounds_max, sun, pixel_size: float) -> tuple[int, int]:
    """[px] (width, height) of the whole sun view, before tiling."""
    _, pu, pw, r = view_extent(bounds_min, bounds_max, sun, pixel_size)
    return int(math.ceil((r[0, 1] - r[0, 0]) / pu)) + 2, int(math.ceil((r[1, 1] - r[1, 0]) / pw)) + 2


def fit_view(bounds_min: np.ndarray, bounds_max: np.ndarray, sun: np.ndarray, pixel_size: float,
             max_tile: int) -> SunView:
    """Fit an anisotropic orthographic sun view to the box ``[bounds_min, bounds_max]``.

    Parameters
    ----------
    bounds_min, bounds_max : (3,) float64
        Scene box [m] in the local (recentred) frame.
    sun : (3,) float64
        Unit vector toward the sun, local frame.
    pixel_size : float
        [m] ground size of a pixel.
    max_tile : int
        [px] largest tile side.
    """
    basis, pu, pw, r = view_extent(bounds_min, bounds_max, sun, pixel_size)
    width = int(math.ceil((r[0, 1] - r[0, 0]) / pu)) + 2
    height = int(math.ceil((r[1, 1] - r[1, 0]) / pw)) + 2
    u0 = r[0, 0] - pu  # one pixel margin on each side
    w0 = r[1, 0] - pw
    depth_pad = 1e-3 * max(r[2, 1] - r[2, 0], 1.0) + 1.0
    s_near, s_far = r[2, 1] + depth_pad, r[2, 0] - depth_pad
    view = SunView(basis, pu, pw, width, height, [], u0, w0, s_near, s_far)
    tiles = [view.tile(tx, ty, min(max_tile, width - tx), min(max_tile, height - ty))
             for ty in range(0, height, max_tile) for tx in range(0, width, max_tile)]
    return SunView(basis, pu, pw, width, height, tiles, u0, w0, s_near, s_far)


def refine_view(view: SunView, factor: int) -> SunView:
    """The same view (basis, origin, depth range) with pixels ``factor`` times smaller along both axes.

    It has no tiles: the refine pass renders only sub-rectangles of it (:meth:`SunView.tile`).
    """
    k = int(factor)
    return SunView(view.basis, view.pixel_u / k, view.pixel_w / k, view.width * k, view.height * k, [],
                   view.u0, view.w0, view.s_near, view.s_far)


def gl_matrix(m: np.ndarray) -> bytes:
    """Column-major float32 bytes of a (4, 4) float64 matrix, for a GLSL ``mat4`` uniform."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T, dtype=np.float32).tobytes()
