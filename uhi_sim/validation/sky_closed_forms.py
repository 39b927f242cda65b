"""Closed-form sky view factors (isotropic sky, horizontal receivers) for validating the sky effect.

* street canyon of height H and width W, infinitely long: at distance ``x`` from one wall
  ``(x / sqrt(x^2 + H^2) + (W - x) / sqrt((W - x)^2 + H^2)) / 2`` (two 2-D view factors to the
  openings' edges), on the centre line ``1 / sqrt(1 + (2 H / W)^2)``, and averaged over the floor
  ``sqrt(1 + (H / W)^2) - H / W`` (Johnson & Watson 1984; Oke 1987);
* a point under the corner of a parallel ``a x b`` rectangle at distance ``c`` (Howell's catalogue
  of configuration factors, C-11); sums of four give any point under a rectangular opening;
* inside a sphere every point sees any part of it in proportion to its area, so every point of a
  hemispherical bowl sees the sky with SVF = 1/2.
"""

from __future__ import annotations

import math

import numpy as np


def canyon_floor(x, height: float, width: float) -> np.ndarray:
    """SVF [1] on the floor of an infinitely long canyon at distance ``x`` [m] from one wall."""
    x = np.asarray(x, dtype=np.float64)
    return (x / np.hypot(x, height) + (width - x) / np.hypot(width - x, height)) / 2


def canyon_floor_mean(height: float, width: float) -> float:
    """SVF [1] of an infinitely long canyon's floor, averaged over its width."""
    r = height / width
    return math.sqrt(1 + r * r) - r


def rectangle_corner(a: float, b: float, c: float) -> float:
    """View factor [1] from a point to a parallel ``a x b`` rectangle [m] whose corner is ``c`` [m] above it."""
    A, B = a / c, b / c
    return (A / math.sqrt(1 + A * A) * math.atan(B / math.sqrt(1 + A * A))
            + B / math.sqrt(1 + B * B) * math.atan(A / math.sqrt(1 + B * B))) / (2 * math.pi)


def pit_floor(x: float, y: float, half_width: float, depth: float) -> float:
    """SVF [1] at ``(x, y)`` [m] from the centre of the floor of a square pit (side ``2 half_width``)."""
    a = half_width
    return sum(rectangle_corner(a + sx * x, a + sy * y, depth) for sx in (-1, 1) for sy in (-1, 1))
