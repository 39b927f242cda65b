"""Layered 1-D heat conduction in a slab below each face, vectorised over faces.

Discretisation (finite volumes on nodes, backward Euler)
-------------------------------------------------------
A face's material is a column of ``n_layers`` layers of thicknesses ``dz[0..N-1]`` [m] (``N =
n_layers``), with ``N + 1`` nodes at the layer boundaries: node 0 is the surface, node ``N`` the inner
(or deep) end at ``sum(dz)``. Node ``i`` holds the heat of half of each adjacent layer, so its heat
capacity per unit area is ``C_i = c (dz[i-1] + dz[i]) / 2`` [J m-2 K-1] (one half-layer at either end)
and neighbours exchange ``G_i (T_i - T_{i+1})`` with conductance ``G_i = k / dz[i]`` [W m-2 K-1].
Backward Euler over a step ``dt`` [s] (implicit, unconditionally stable, exact discrete energy
budget)::

    C_0 (T_0' - T_0) / dt = F - G_0 (T_0' - T_1')                       surface: flux F into the slab
    C_i (T_i' - T_i) / dt = G_{i-1} (T_{i-1}' - T_i') - G_i (T_i' - T_{i+1}')
    C_N (T_N' - T_N) / dt = G_{N-1} (T_{N-1}' - T_N') - G_in (T_N' - T_in)    inner boundary

The inner boundary is a conductance ``G_in`` [W m-2 K-1] to a reservoir at ``T_in`` [K]: 0 for
ground (zero flux at a depth of several diurnal damping depths, see :mod:`.materials`), the inner
surface's film conductance for roofs and walls (indoor air at ``T_in``).

The tridiagonal system is solved by a Thomas elimination from the inner end upward, vectorised over
faces (loops over layers only): it leaves ``T_i' = alpha_i + beta_i T_{i-1}'`` for ``i >= 1`` and one
equation for the surface node, ``a_0 T_0' - r_0 = F``, which :mod:`.balance` solves together with
the (nonlinear) surface energy balance; the substitution downward then gives every node.

Node spacing grows with depth geometrically (:func:`layer_thicknesses`, ratio :data:`GROWTH`):
the diurnal wave is resolved near the surface, where gradients are steepest, and the few deep
layers only carry the slow multi-day signal.

Arrays are ``(n_nodes, n)`` or ``(n_layers, n)`` float64, faces of different materials side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: ratio of each layer's thickness to the one above it (documented default: with 10 layers over
#: 1 m the top layer is 1.4 cm thick, about a tenth of the diurnal damping depth of the ground classes)
GROWTH = 1.4


def layer_thicknesses(depth: float, n_layers: int, growth: float = GROWTH) -> np.ndarray:
    """Layer thicknesses growing geometrically with depth.

    Parameters
    ----------
    depth : float
        Total thickness of the column [m].
    n_layers : int
        Number of layers (>= 1).
    growth : float
        Ratio of a layer's thickness to the one above it [1] (1 gives equal layers).

    Returns
    -------
    (n_layers,) float64
        ``dz[i] = dz[0] growth**i`` with ``sum(dz) == depth`` [m].
    """
    if n_layers < 1 or depth <= 0 or growth <= 0:
        raise ValueError(f"layer_thicknesses needs depth > 0, n_layers >= 1, growth > 0 (got {depth}, "
                         f"{n_layers}, {growth})")
    w = growth ** np.arange(n_layers, dtype=np.float64)
    return depth * w / w.sum()


@dataclass(frozen=True)
class Column:
    """The static conduction coefficients of ``n`` faces' columns.

    Attributes
    ----------
    capacity : (n_nodes, n) float64
        Heat capacity of each node per unit face area [J m-2 K-1].
    conductance : (n_nodes - 1, n) float64
        Conductance between node ``i`` and ``i + 1`` [W m-2 K-1].
    inner_conductance : (n,) float64
        Conductance from the last node to the inner reservoir [W m-2 K-1]; 0: insulated (zero flux).
    inner_temperature : (n,) float64
        Temperature of the inner reservoir (indoor air) [K]; unused where ``inner_conductance`` is 0.
    """

    capacity: np.ndarray
    conductance: np.ndarray
    inner_conductance: np.ndarray
    inner_temperature: np.ndarray

    @property
    def n_nodes(self) -> int:
        return self.capacity.shape[0]

    @property
    def nbytes(self) -> int:
        """Bytes held by the coefficients."""
        return sum(a.nbytes for a in (self.capacity, self.conductance, self.inner_conductance,
                                      self.inner_temperature))


def make_column(dz, conductivity, heat_capacity, inner_conductance, inner_temperature) -> Column:
    """The coefficients of layered columns.

    Parameters
    ----------
    dz : (n_layers, n) float64
        Layer thicknesses of each face's column, top first [m].
    conductivity : (n,) float64
        Thermal conductivity [W m-1 K-1].
    heat_capacity : (n,) float64
        Volumetric heat capacity [J m-3 K-1].
    inner_conductance : (n,) float64
        Conductance to the inner reservoir [W m-2 K-1] (0: zero flux at the inner end).
    inner_temperature : (n,) float64
        Inner reservoir's temperature [K].
    """
    dz = np.ascontiguousarray(dz, dtype=np.float64)   # rows contiguous: the layer loops read rows
    if dz.ndim != 2 or np.any(~(dz > 0)):
        raise ValueError("make_column: dz must be (n_layers, n) with every thickness > 0")
    k = np.asarray(conductivity, dtype=np.float64)
    c = np.asarray(heat_capacity, dtype=np.float64)
    n = dz.shape[1]
    half = np.zeros((dz.shape[0] + 1, n))
    half[:-1] += dz / 2
    half[1:] += dz / 2
    return Column(capacity=c * half, conductance=k / dz,
                  inner_conductance=np.broadcast_to(np.asarray(inner_conductance, np.float64), (n,)).copy(),
                  inner_temperature=np.broadcast_to(np.asarray(inner_temperature, np.float64), (n,)).copy())


def eliminate(column: Column, temps: np.ndarray, dt: float):
    """Thomas elimination of the implicit step from the inner end up to the surface node.

    Parameters
    ----------
    column : Column
    temps : (n_nodes, n) float64
        Node temperatures at the start of the step [K].
    dt : float
        Step [s].

    Returns
    -------
    alpha, beta : (n_nodes, n) float64
        ``T_i' = alpha[i] + beta[i] T_{i-1}'`` for ``i >= 1`` (row 0 unused) [K], [1].
    a0 : (n,) float64
        The surface node's equation ``a0 T_0' - r0 = F`` [W m-2 K-1] ...
    r0 : (n,) float64
        ... [W m-2], with ``F`` the heat flux into the slab at its surface [W m-2].
    """
    inv_dt = 1.0 / dt
    cap_all, g, g_in = column.capacity, column.conductance, column.inner_conductance
    last = column.n_nodes - 1
    alpha = np.empty_like(temps)
    beta = np.empty_like(temps)
    # row buffers, written in place: a step over millions of faces allocates no (n,) temporary per layer
    cap, d, tmp = (np.empty(temps.shape[1]) for _ in range(3))
    np.multiply(cap_all[last], inv_dt, out=cap)
    np.add(cap, g[last - 1], out=d)
    d += g_in
    np.multiply(cap, temps[last], out=tmp)
    tmp += g_in * column.inner_temperature
    np.divide(tmp, d, out=alpha[last])
    np.divide(g[last - 1], d, out=beta[last])
    for i in range(last - 1, 0, -1):
        np.multiply(cap_all[i], inv_dt, out=cap)
        np.subtract(1.0, beta[i + 1], out=d)            # d = cap + g[i-1] + g[i] (1 - beta[i+1])
        d *= g[i]
        d += cap
        d += g[i - 1]
        np.multiply(cap, temps[i], out=tmp)             # alpha = (cap T_i + g[i] alpha[i+1]) / d
        np.multiply(g[i], alpha[i + 1], out=alpha[i])
        alpha[i] += tmp
        alpha[i] /= d
        np.divide(g[i - 1], d, out=beta[i])
    np.multiply(cap_all[0], inv_dt, out=cap)
    a0 = cap + g[0] * (1.0 - beta[1])
    r0 = cap * temps[0] + g[0] * alpha[1]
    return alpha, beta, a0, r0


def substitute(alpha: np.ndarray, beta: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """(n_nodes, n) float64: every node's new temperature [K] from the surface node's [K]."""
    out = np.empty_like(alpha)
    out[0] = surface
    for i in range(1, alpha.shape[0]):
        np.multiply(beta[i], out[i - 1], out=out[i])
        out[i] += alpha[i]
    return out


def conduct(column: Column, temps: np.ndarray, flux: np.ndarray, dt: float) -> np.ndarray:
    """One implicit step under a given surface heat flux.

    Parameters
    ----------
    column : Column
    temps : (n_nodes, n) float64
        Node temperatures [K].
    flux : (n,) float64
        Heat flux into the slab at its surface during the step [W m-2].
    dt : float
        Step [s].

    Returns
    -------
    (n_nodes, n) float64
        Node temperatures at the end of the step [K].
    """
    alpha, beta, a0, r0 = eliminate(column, temps, dt)
    return substitute(alpha, beta, (np.asarray(flux, np.float64) + r0) / a0)


def heat_content(column: Column, temps: np.ndarray) -> np.ndarray:
    """(n,) float64: ``sum_i C_i T_i``, the column's heat relative to 0 K [J m-2]."""
    return np.einsum("ij,ij->j", column.capacity, temps)


def inner_flux(column: Column, temps: np.ndarray) -> np.ndarray:
    """(n,) float64: heat flux leaving the column at its inner end [W m-2] (0 where insulated)."""
    return column.inner_conductance * (temps[-1] - column.inner_temperature)
