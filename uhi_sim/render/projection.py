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
        [m] pixel size along the two image axes, in their ground-scaled coordinates.
    width, height : int
        [px] full image size.
    tiles : list of Tile
    u0, w0 : float
        [m] image coordinates (along ``axes``) of the lower-left corner of pixel (0, 0).
    s_near, s_far : float
        [m] depth range along ``s`` (depth 0 at ``s_near``, 1 at ``s_far``).
    axes : (2, 3) float64
        The :func:`pixel_axes`: a point's image coordinates are ``axes @ p``.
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
    axes: np.ndarray | None = None

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def image_axes(self) -> np.ndarray:
        """(2, 3) float64: ``axes``, or (u, w) for a view built without them."""
        return self.axes if self.axes is not None else np.stack([self.basis.u, self.basis.w])

    @property
    def pixel_area(self) -> float:
        """[m2] area of one pixel in the plane normal to the sun (what a face's ``area * n.s`` covers)."""
        a = self.image_axes
        return self.pixel_u * self.pixel_w / math.sqrt(np.linalg.det(a @ a.T))

    def plane_axes(self) -> np.ndarray:
        """(2, 3) float64: the dual of :attr:`image_axes` in the plane normal to ``s``: the world
        displacement (perpendicular to the sun) that moves a point by 1 m along one image axis and
        not at all along the other."""
        a = self.image_axes
        gram = a @ a.T
        return np.linalg.solve(gram, a)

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
        rot[:2, :3] = self.image_axes
        rot[2, :3] = self.basis.s
        return Tile(int(width), int(height), ortho @ rot)

    @property
    def tiled(self) -> bool:
        return len(self.tiles) > 1


#: [deg] rotation of the pixel grid against the image's (u, w) axes: atan of the golden ratio's
#: conjugate, so no family of straight edges in the scene (DSM cell edges, the vertical edges of
#: walls, which all project onto w) runs along pixel rows or columns and rasterisation errors along
#: an edge average out instead of adding up (an aligned 1.37 m shadow at 0.5 m pixels is 2 or 3
#: columns wide: -27% or +10%).
GRID_ANGLE = math.degrees(math.atan((math.sqrt(5.0) - 1.0) / 2.0))


def pixel_axes(basis: ViewBasis, angle: float = GRID_ANGLE) -> np.ndarray:
    """(2, 3) float64: image axes whose dot product with a point gives its ground-scaled image
    coordinates [m]: ``(P.u, P.w / sin(el))`` rotated by ``angle`` (a ground step of 1 m is 1 m)."""
    sin_el = max(float(basis.s[2]), 1e-6)
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    return np.stack([c * basis.u - s * basis.w / sin_el, s * basis.u + c * basis.w / sin_el])


def view_extent(bounds_min: np.ndarray, bounds_max: np.ndarray, sun: np.ndarray,
                pixel_size: float, grid_angle: float = GRID_ANGLE) -> tuple[ViewBasis, float, float, np.ndarray]:
    """Basis, pixel sizes and the ranges (3, 2) of the scene's box along (a, b, s).

    ``a`` and ``b`` are the :func:`pixel_axes` (ground-scaled, rotated by :data:`GRID_ANGLE`), so
    pixels are ``pixel_size`` along both.
    """
    basis = ViewBasis.from_sun(sun)
    lo, hi = np.asarray(bounds_min, np.float64), np.asarray(bounds_max, np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    axes = np.concatenate([pixel_axes(basis, grid_angle), basis.s[None, :]])
    proj = corners @ axes.T
    ranges = np.stack([proj.min(axis=0), proj.max(axis=0)], axis=1)
    return basis, pixel_size, pixel_size, ranges


def image_size(bounds_min, bounds_max, sun, pixel_size: float, grid_angle: float = GRID_ANGLE) -> tuple[int, int]:
    """[px] (width, height) of the whole sun view, before tiling."""
    _, pu, pw, r = view_extent(bounds_min, bounds_max, sun, pixel_size, grid_angle)
    return int(math.ceil((r[0, 1] - r[0, 0]) / pu)) + 2, int(math.ceil((r[1, 1] - r[1, 0]) / pw)) + 2


def fit_view(bounds_min: np.ndarray, bounds_max: np.ndarray, sun: np.ndarray, pixel_size: float,
             max_tile: int, grid_angle: float = GRID_ANGLE) -> SunView:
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
    grid_angle : float
        [deg] rotation of the pixel grid (:data:`GRID_ANGLE`; 0 aligns pixel columns with ``w``).
    """
    basis, pu, pw, r = view_extent(bounds_min, bounds_max, sun, pixel_size, grid_angle)
    width = int(math.ceil((r[0, 1] - r[0, 0]) / pu)) + 2
    height = int(math.ceil((r[1, 1] - r[1, 0]) / pw)) + 2
    u0 = r[0, 0] - pu  # one pixel margin on each side
    w0 = r[1, 0] - pw
    depth_pad = 1e-3 * max(r[2, 1] - r[2, 0], 1.0) + 1.0
    s_near, s_far = r[2, 1] + depth_pad, r[2, 0] - depth_pad
    axes = pixel_axes(basis, grid_angle)
    view = SunView(basis, pu, pw, width, height, [], u0, w0, s_near, s_far, axes)
    tiles = [view.tile(tx, ty, min(max_tile, width - tx), min(max_tile, height - ty))
             for ty in range(0, height, max_tile) for tx in range(0, width, max_tile)]
    return SunView(basis, pu, pw, width, height, tiles, u0, w0, s_near, s_far, axes)


def refine_view(view: SunView, factor: int) -> SunView:
    """The same view (axes, origin, depth range) with pixels ``factor`` times smaller along both axes.

    It has no tiles: the refine pass renders only sub-rectangles of it (:meth:`SunView.tile`).
    """
    k = int(factor)
    return SunView(view.basis, view.pixel_u / k, view.pixel_w / k, view.width * k, view.height * k, [],
                   view.u0, view.w0, view.s_near, view.s_far, view.axes)


def gl_matrix(m: np.ndarray) -> bytes:
    """Column-major float32 bytes of a (4, 4) float64 matrix, for a GLSL ``mat4`` uniform."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T, dtype=np.float32).tobytes()


def fit_view_on(lattice: tuple[np.ndarray, np.ndarray], box: tuple[np.ndarray, np.ndarray], sun: np.ndarray,
                pixel_size: float, max_tile: int, grid_angle: float = GRID_ANGLE) -> SunView:
    """The part of the sun view fitted to ``lattice`` that covers ``box``: the same axes, pixel
    lattice and depth range as :func:`fit_view` of ``lattice``, cut to the pixels over ``box``
    (plus a margin of one pixel) and split into tiles.

    A spatial tile of a city (:mod:`uhi_sim.tiles`) renders its own cells this way: every pixel of its
    view is a pixel of the whole scene's view, at the same place and depth scale, so a face is
    rasterised as it would be in one view of the whole city.

    Parameters
    ----------
    lattice : ((3,), (3,)) float64
        [m] the whole scene's box (local frame): it fixes the pixel lattice and the depth range.
    box : ((3,), (3,)) float64
        [m] the part to render, inside ``lattice``.
    sun, pixel_size, max_tile, grid_angle
        As :func:`fit_view`.
    """
    basis, pu, pw, r = view_extent(lattice[0], lattice[1], sun, pixel_size, grid_angle)
    u0_all, w0_all = r[0, 0] - pu, r[1, 0] - pw  # fit_view's origin of pixel (0, 0)
    depth_pad = 1e-3 * max(r[2, 1] - r[2, 0], 1.0) + 1.0
    s_near, s_far = r[2, 1] + depth_pad, r[2, 0] - depth_pad
    _, _, _, b = view_extent(box[0], box[1], sun, pixel_size, grid_angle)
    x0 = int(math.floor((b[0, 0] - u0_all) / pu)) - 1
    y0 = int(math.floor((b[1, 0] - w0_all) / pw)) - 1
    x1 = int(math.ceil((b[0, 1] - u0_all) / pu)) + 1
    y1 = int(math.ceil((b[1, 1] - w0_all) / pw)) + 1
    width, height = x1 - x0, y1 - y0
    u0, w0 = u0_all + x0 * pu, w0_all + y0 * pw
    axes = pixel_axes(basis, grid_angle)
    view = SunView(basis, pu, pw, width, height, [], u0, w0, s_near, s_far, axes)
    tiles = [view.tile(tx, ty, min(max_tile, width - tx), min(max_tile, height - ty))
             for ty in range(0, height, max_tile) for tx in range(0, width, max_tile)]
    return SunView(basis, pu, pw, width, height, tiles, u0, w0, s_near, s_far, axes)
