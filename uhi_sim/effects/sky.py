"""Effect ``sky``: the sky view factor and isotropic diffuse irradiation.

The sky view factor of a face is the share of the diffuse irradiance an unobstructed horizontal
surface gets from an isotropic sky that reaches the face:

    SVF = 1/pi * integral over the sky hemisphere (z > 0) of V(d) * max(0, n.d) d(omega)

(``V`` = 1 where the sky is visible from the face). An open horizontal plane has SVF = 1, an open
vertical wall 1/2, an open face tilted by beta (1 + cos beta) / 2 (pvlib's isotropic model).

The integral is a quadrature over ``sky.directions`` hemisphere directions, each rendered like a
sun position (:meth:`uhi_sim.render.engine.SunViewEngine.render` with the direction as the
"sun"): each render gives every face's visible fraction ``V`` toward that direction. The sky is cut
into cells of about equal solid angle in bands of equal elevation height (the layout of SOLWEIG's
Robinson & Stone sky patches: 145 directions make 8 bands of 11.25 deg); each direction is its
cell's centroid in the projected disk (Nusselt's analogue: zenith angle theta projects to radius
sin theta). A face weights each cell by the cell's exact ``integral of n.d d(omega)`` (for a
horizontal face the cell's projected solid angle), and the weights are normalised so that an open
face gets exactly ``(1 + n_z) / 2``.

``diffuse_irradiation = SVF * sum_t DHI[t] * hours[t]`` [Wh m-2] per m2 of the face (isotropic
sky, no ground-reflected light).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uhi_sim.exposure import FaceNormals

NAME = "sky"
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def band_counts(n: int) -> np.ndarray:
    """(bands,) int64: directions per elevation band, proportional to the band's solid angle (sum = n).

    Bands are of equal elevation height, about as tall as a cell of ``2 pi / n`` sr is wide.
    """
    bands = max(1, int(round((math.pi / 2) / math.sqrt(2 * math.pi / n))))
    edges = np.linspace(0.0, math.pi / 2, bands + 1)  # zenith angle
    share = n * (np.cos(edges[:-1]) - np.cos(edges[1:]))
    counts = np.maximum(np.floor(share).astype(np.int64), 1)
    while counts.sum() < n:  # largest remainder first
        counts[np.argmax(share - counts)] += 1
    while counts.sum() > n:
        counts[np.argmax(counts - share)] -= 1
    return counts


def hemisphere_directions(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Directions and solid-angle moments of the sky quadrature.

    Parameters
    ----------
    n : int
        Number of directions (config key ``sky.directions``).

    Returns
    -------
    directions : (n, 3) float64
        Unit vectors toward the sky (x east, y north, z up), z > 0: each cell's centroid in the
        projected disk (the midpoint rule for a horizontal face).
    moments : (n, 3) float64
        [sr] ``integral over the cell of d d(omega)``: ``n . moment`` is the cell's exact
        ``integral of n.d d(omega)`` for a face with normal ``n`` wholly facing it; the z components
        (the cells' projected solid angles) sum to pi.
    """
    counts = band_counts(n)
    edges = np.linspace(0.0, math.pi / 2, len(counts) + 1)
    dirs, moments = [], []
    for i, k in enumerate(counts):
        ta, tb = edges[i], edges[i + 1]
        ra, rb = math.sin(ta), math.sin(tb)
        s2 = (tb - ta) / 2 - (math.sin(2 * tb) - math.sin(2 * ta)) / 4  # integral of sin^2(theta)
        a0 = 2.0 * math.pi * ((np.arange(k) + (i * _GOLDEN) % 1.0) / k)  # azimuth clockwise from north
        half = math.pi / k
        moments.append(np.column_stack([s2 * (np.cos(a0) - np.cos(a0 + 2 * half)),
                                        s2 * (np.sin(a0 + 2 * half) - np.sin(a0)),
                                        np.full(k, 0.5 * (rb**2 - ra**2) * 2 * half)]))
        r = (2.0 / 3.0) * (rb**3 - ra**3) / (rb**2 - ra**2) * (math.sin(half) / half)
        mid = a0 + half
        dirs.append(np.column_stack([r * np.sin(mid), r * np.cos(mid), np.full(k, math.sqrt(1.0 - r * r))]))
    return np.concatenate(dirs), np.concatenate(moments)


@dataclass
class SkySums:
    """Running per-face sums of the sky quadrature.

    Attributes
    ----------
    seen, weight : (n,) float64
        ``sum_k V_k * w_k`` and ``sum_k w_k`` with ``w_k = max(0, n.d_k) * omega_k``.
    up : (n,) float64
        The faces' normal z components.
    """

    seen: np.ndarray
    weight: np.ndarray
    up: np.ndarray

    @classmethod
    def zeros(cls, normals) -> "SkySums":
        """Zero sums for faces with ``normals``: (n, 3) float64 or a :class:`~uhi_sim.exposure.FaceNormals`."""
        n = len(normals)
        return cls(np.zeros(n), np.zeros(n), FaceNormals.of(normals).component(2))

    def add(self, visible: np.ndarray, cos_incidence: np.ndarray, moment_cos: np.ndarray) -> None:
        """Add one direction.

        ``visible`` in [0, 1], ``cos_incidence`` = n.d and ``moment_cos`` = n.moment [sr], (n,) float64.
        Faces the direction itself does not face (n.d <= 0) get no weight from it, so an open face gets
        exactly ``(1 + n_z) / 2``.
        """
        np.maximum(moment_cos, 0.0, out=moment_cos)
        moment_cos[cos_incidence <= 0] = 0.0
        self.weight += moment_cos
        moment_cos *= visible
        self.seen += moment_cos

    def svf(self) -> np.ndarray:
        """(n,) float64 [1]: sky view factor per face (0 for faces that see no sky hemisphere)."""
        out = np.zeros_like(self.seen)
        np.divide(self.seen, self.weight, out=out, where=self.weight > 0)
        return out * 0.5 * (1.0 + np.clip(self.up, -1.0, 1.0))


def variables(svf: np.ndarray, diffuse_wh: float, svf_behind_canopy: np.ndarray | None = None,
              tau_diffuse_wh: float = 0.0) -> dict[str, np.ndarray]:
    """Per-face ``sky_view_factor`` [1] and ``diffuse_irradiation`` [Wh m-2].

    Parameters
    ----------
    svf : (n,) float64
        Sky view factor of the whole scene (canopy opaque).
    diffuse_wh : float
        [Wh m-2] ``sum_t DHI[t] * hours[t]``.
    svf_behind_canopy : (n,) float64, optional
        Sky the canopy hides (transmission: ``svf_opaque - svf``).
    tau_diffuse_wh : float
        [Wh m-2] ``sum_t tau[t] * DHI[t] * hours[t]``.
    """
    diffuse = svf * diffuse_wh
    if svf_behind_canopy is not None:
        diffuse = diffuse + svf_behind_canopy * tau_diffuse_wh
    return {"sky_view_factor": svf, "diffuse_irradiation": diffuse}
