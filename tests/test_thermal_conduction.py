"""Layered conduction (uhi_sim.thermal.conduction): the implicit step equals the assembled linear
system, a semi-infinite slab under a sinusoidal surface flux follows the analytic damped wave, and an
insulated slab conserves its heat budget."""

from __future__ import annotations

import numpy as np
import pytest

from uhi_sim.thermal.conduction import conduct, heat_content, inner_flux, layer_thicknesses, make_column

DAY = 86400.0
OMEGA = 2 * np.pi / DAY


def _columns(dz, k, c, g_in=0.0, t_in=293.15):
    n = len(k)
    return make_column(np.repeat(dz[:, None], n, axis=1), np.asarray(k, float), np.asarray(c, float),
                       np.full(n, g_in), np.full(n, t_in))


def test_layer_thicknesses_grow_geometrically_and_sum_to_the_depth():
    dz = layer_thicknesses(1.0, 10, 1.4)
    assert dz.sum() == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(dz[1:] / dz[:-1], 1.4, rtol=1e-12)
    np.testing.assert_allclose(layer_thicknesses(0.3, 3, 1.0), [0.1, 0.1, 0.1], rtol=1e-14)
    with pytest.raises(ValueError, match="n_layers >= 1"):
        layer_thicknesses(1.0, 0)


def test_implicit_step_solves_the_assembled_backward_euler_system():
    """Three faces of different materials and inner boundaries against a dense solve of the matrix."""
    rng = np.random.default_rng(1)
    n_layers, dt = 6, 900.0
    dz = np.stack([layer_thicknesses(d, n_layers) for d in (1.0, 0.2, 0.03)], axis=1)
    k, c = np.array([2.0, 1.0, 0.17]), np.array([2.11e6, 1.25e6, 1.316e6])
    g_in, t_in = np.array([0.0, 7.7, 7.7]), np.array([0.0, 293.15, 290.0])
    col = make_column(dz, k, c, g_in, t_in)
    temps = 280 + 20 * rng.random((n_layers + 1, 3))
    flux = np.array([150.0, -40.0, 600.0])
    new = conduct(col, temps, flux, dt)
    for j in range(3):
        m = n_layers + 1
        a = np.diag(col.capacity[:, j] / dt)
        b = col.capacity[:, j] / dt * temps[:, j]
        for i in range(n_layers):
            g = col.conductance[i, j]
            a[i, i] += g
            a[i + 1, i + 1] += g
            a[i, i + 1] -= g
            a[i + 1, i] -= g
        a[m - 1, m - 1] += g_in[j]
        b[m - 1] += g_in[j] * t_in[j]
        b[0] += flux[j]
        np.testing.assert_allclose(new[:, j], np.linalg.solve(a, b), rtol=0, atol=1e-9)


def test_semi_infinite_slab_under_a_sinusoidal_flux_follows_the_damped_wave():
    """G = G0 cos(wt) into a half-space: T(z) = G0 d / (k sqrt 2) exp(-z/d) cos(wt - pi/4 - z/d).

    Amplitude exp(-z/d) and phase lag z/d (relative to the surface) within 2 % after 7 days of
    spin-up, for three materials in one array; the column is 12 damping depths deep."""
    k = np.array([0.83, 2.0, 1.5])
    c = np.array([1.94e6, 2.11e6, 1.35e6])
    d = np.sqrt(2 * k / c / OMEGA)
    n_layers, dt, g0 = 60, 120.0, 100.0
    dz = np.stack([layer_thicknesses(12 * dj, n_layers, 1.06) for dj in d], axis=1)
    col = make_column(dz, k, c, 0.0, 0.0)
    z = np.vstack([np.zeros(3), np.cumsum(dz, axis=0)])
    temps = np.zeros((n_layers + 1, 3))
    steps_per_day = int(DAY / dt)
    last = []
    for s in range(8 * steps_per_day):
        t_mid = (s + 0.5) * dt
        # the step's mean flux (exact integral of G0 cos over the step)
        flux = g0 * (np.sin(OMEGA * (s + 1) * dt) - np.sin(OMEGA * s * dt)) / (OMEGA * dt)
        temps = conduct(col, temps, np.full(3, flux), dt)
        if s >= 7 * steps_per_day:
            last.append((t_mid + dt / 2, temps.copy()))
    t = np.array([x[0] for x in last])
    series = np.stack([x[1] for x in last])                              # (time, node, face)
    basis = np.column_stack([np.ones_like(t), np.cos(OMEGA * t), np.sin(OMEGA * t)])
    coef, *_ = np.linalg.lstsq(basis, series.reshape(len(t), -1), rcond=None)
    a, b = coef[1].reshape(n_layers + 1, 3), coef[2].reshape(n_layers + 1, 3)
    amp, phase = np.hypot(a, b), np.arctan2(b, a)                        # T = amp cos(wt - phase)
    np.testing.assert_allclose(amp[0], g0 * d / (k * np.sqrt(2)), rtol=0.02)
    np.testing.assert_allclose(phase[0], np.pi / 4, rtol=0.02)
    for j in range(3):
        for depth in (0.5, 1.0, 2.0, 3.0):
            i = int(np.argmin(np.abs(z[:, j] - depth * d[j])))
            zr = z[i, j] / d[j]
            assert amp[i, j] / amp[0, j] == pytest.approx(np.exp(-zr), rel=0.02), (j, depth)
            lag = np.unwrap([phase[0, j], phase[i, j]])[1] - phase[0, j]
            assert lag == pytest.approx(zr, rel=0.02), (j, depth)


def test_insulated_slab_conserves_its_heat_budget():
    """Random surface fluxes for a month of 30-min steps: the heat gained equals the flux integral
    to 1e-6 of the budget (the sum of |flux| dt); an indoor slab loses the rest at its inner face."""
    rng = np.random.default_rng(7)
    dt, n_steps = 1800.0, 1440
    dz = layer_thicknesses(1.0, 10)
    col = _columns(dz, [0.83, 2.0, 1.5], [1.94e6, 2.11e6, 1.35e6])
    slab = _columns(layer_thicknesses(0.2, 8), [1.0, 1.7], [1.25e6, 1.848e6], g_in=7.69)
    temps = np.full((11, 3), 290.0)
    stemps = np.full((9, 2), 290.0)
    e0, se0 = heat_content(col, temps), heat_content(slab, stemps)
    gained = np.zeros(3)
    budget = np.zeros(3)
    lost = np.zeros(2)
    sgained = np.zeros(2)
    for _ in range(n_steps):
        flux = rng.normal(0, 300, 3)
        temps = conduct(col, temps, flux, dt)
        gained += flux * dt
        budget += np.abs(flux) * dt
        stemps = conduct(slab, stemps, flux[:2], dt)
        sgained += flux[:2] * dt
        lost += inner_flux(slab, stemps) * dt
    assert np.all(np.abs(heat_content(col, temps) - e0 - gained) <= 1e-6 * budget)
    assert np.all(np.abs(heat_content(slab, stemps) - se0 - (sgained - lost)) <= 1e-6 * budget[:2])
    assert np.all(np.abs(lost) > 1e-3 * budget[:2])  # the inner face does exchange
