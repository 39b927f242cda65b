"""Surface energy balance (uhi_sim.thermal.balance): every face's balance closes each step, the
equilibrium under constant forcing is the analytic steady state, the step length (5 min to 2 h)
changes daily means by less than 0.5 K and never makes the march oscillate, and night, polar night,
a 3 deg sun and a snow-white albedo stay finite and ordered."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from uhi_sim.thermal.balance import (
    DEFAULT_WIND,
    KELVIN,
    SIGMA,
    air_following,
    convection_coefficient,
    initial_state,
    step,
    surfaces,
)
from uhi_sim.thermal.conduction import eliminate
from uhi_sim.thermal.materials import DEFAULT_MATERIALS, face_materials, override_materials

DAY = 86400.0
#: one face of every default material: ground classes, roofs, walls, water
CODES = np.array(sorted(DEFAULT_MATERIALS))


def _faces(codes=CODES):
    index, materials = face_materials(codes, DEFAULT_MATERIALS)
    return surfaces(materials, index)


def _forcing(t):
    """A clear mid-latitude summer day: global shortwave [W m-2], L_in [W m-2], Ta [degC], wind [m s-1]."""
    hour = (t % DAY) / 3600.0
    k = 850.0 * np.clip(np.sin(np.pi * (hour - 5.0) / 14.0), 0.0, None)
    ta = 18.0 + 6.0 * np.sin(2 * np.pi * (hour - 9.0) / 24.0)
    l_in = 0.80 * SIGMA * (ta + KELVIN) ** 4
    return k, l_in, ta, 2.0 + np.sin(2 * np.pi * hour / 24.0)


def _mean_forcing(t0, dt, sub=60.0):
    """The forcing averaged over the step [t0, t0 + dt) (as a met file's row is an interval mean)."""
    t = t0 + (np.arange(int(dt / sub)) + 0.5) * sub
    return [np.mean(x) for x in _forcing(t)]


def _march(faces, dt, days, start_c=18.0):
    """Daily mean and max surface temperature of the last day [degC], every step's fluxes."""
    state = initial_state(faces, start_c)
    n = int(days * DAY / dt)
    ts, residuals = [], []
    for s in range(n):
        k, l_in, ta, u = _mean_forcing(s * dt, dt)
        state, f = step(state, faces, (1 - faces.albedo) * k, l_in, ta, u, dt)
        ts.append(f.surface_temperature)
        residuals.append(np.abs(f.residual).max())
        assert np.allclose(f.conductive, f.storage + f.inner, rtol=0, atol=1e-6)
    last = np.array(ts[-int(DAY / dt):])
    return last.mean(axis=0), last.max(axis=0), np.array(residuals)


def _steady_ts(k_abs, l_in, ta_c, h, eps, g_total=0.0, t_inner_c=20.0):
    """The root of K + eps L + h Ta + g Ti = eps sigma T^4 + (h + g) T [K], from the quartic's roots."""
    roots = np.roots([eps * SIGMA, 0, 0, h + g_total,
                      -(k_abs + eps * l_in + h * (ta_c + KELVIN) + g_total * (t_inner_c + KELVIN))])
    real = roots[(np.abs(roots.imag) < 1e-9) & (roots.real > 0)].real
    assert len(real) == 1
    return real[0]


def test_convection_coefficient_and_its_default_wind():
    np.testing.assert_allclose(convection_coefficient([0.0, 1.0, 4.0, -1.0]), [2.8, 5.8, 14.8, 2.8])
    assert convection_coefficient(np.nan) == pytest.approx(2.8 + 3.0 * DEFAULT_WIND)


def test_every_face_balance_closes_each_step_over_a_diurnal_march():
    faces = _faces()
    _, _, residuals = _march(faces, 600.0, 2)
    assert residuals.max() <= 1e-6


def test_daily_means_agree_for_10_min_1_h_and_2_h_steps():
    """After 5 days of spin-up, the 6th day's mean surface temperature of every material differs by
    less than 0.5 K between steps of 10 min, 1 h and 2 h (the maxima are reported, not asserted)."""
    faces = _faces()
    means = {dt: _march(faces, dt, 6)[0] for dt in (600.0, 3600.0, 7200.0)}
    for dt in (3600.0, 7200.0):
        assert np.abs(means[dt] - means[600.0]).max() < 0.5, (dt, means[dt] - means[600.0])
    assert np.all(means[600.0] > 15.0) and np.all(means[600.0] < 60.0)


@pytest.mark.parametrize("dt", [300.0, 600.0, 1800.0, 3600.0, 7200.0])
def test_any_step_from_5_min_to_2_h_relaxes_without_oscillation(dt):
    """From 45 degC under constant night forcing, every face's surface cools monotonically onto its
    equilibrium and never undershoots it (backward Euler is monotone; no oscillation)."""
    faces = _faces()
    land = ~faces.water
    state = initial_state(faces, 45.0)
    prev = np.full(faces.n, 45.0)
    for _ in range(int(10 * DAY / dt)):
        state, f = step(state, faces, 0.0, 250.0, 5.0, 1.0, dt)
        ts = f.surface_temperature
        assert np.all(np.isfinite(ts))
        assert np.all(ts[land] <= prev[land] + 1e-9)
        prev = ts
    # the lowest equilibrium: insulated ground (slabs get heat from indoors)
    floor = min(_steady_ts(0.0, 250.0, 5.0, 5.8, e) for e in faces.emissivity) - KELVIN
    assert np.all(ts[land] >= floor - 1e-6)


def _equilibrium(k_global, l_in, ta_c, wind, albedo=None, days=2000.0):
    """Surface temperature [degC] after 200 steps of 10 days (backward Euler reaches the steady state)."""
    faces = _faces()
    alb = faces.albedo if albedo is None else np.full(faces.n, albedo)
    state = initial_state(faces, 10.0)
    dt = days * DAY / 200
    for _ in range(200):
        state, f = step(state, faces, (1 - alb) * k_global, l_in, ta_c, wind, dt)
    return faces, f


@pytest.mark.parametrize("case", [
    dict(k_global=0.0, l_in=280.0, ta_c=5.0, wind=1.0),                       # night
    dict(k_global=0.0, l_in=170.0, ta_c=-25.0, wind=0.5),                     # polar night
    dict(k_global=900.0, l_in=350.0, ta_c=30.0, wind=0.0),                    # noon, calm
    dict(k_global=900.0, l_in=350.0, ta_c=30.0, wind=0.0, albedo=0.9),        # snow-white
    dict(k_global=800.0 * np.sin(np.radians(3.0)), l_in=300.0, ta_c=10.0, wind=3.0),   # a 3 deg sun
])
def test_equilibrium_under_constant_forcing_is_the_steady_balance(case):
    """Ground reaches K + eps L = eps sigma Ts^4 + h (Ts - Ta) (no flux at its insulated foot); a roof
    or wall slab adds the steady flux to indoor air through k / L and its inner resistance; water
    sits at the air temperature. To 1e-6 K."""
    faces, f = _equilibrium(**case)
    albedo = case.get("albedo")
    h = float(convection_coefficient(case["wind"]))
    for j, code in enumerate(CODES):
        m = DEFAULT_MATERIALS[code]
        alb = m.albedo if albedo is None else albedo
        k_abs = (1 - alb) * case["k_global"]
        if m.inner == "water":
            assert f.surface_temperature[j] == case["ta_c"]
            continue
        g = 1.0 / (m.depth / m.conductivity + m.inner_resistance) if m.inner == "indoor" else 0.0
        expect = _steady_ts(k_abs, case["l_in"], case["ta_c"], h, m.emissivity, g, m.inner_temperature or 0.0)
        assert f.surface_temperature[j] + KELVIN == pytest.approx(expect, abs=1e-6), m.name
    assert np.abs(f.residual).max() <= 1e-6


def test_equilibria_are_physically_ordered():
    """Under the same sun a white surface is cooler than a dark one; under a clear night sky
    (L_in < sigma Ta^4) insulated ground falls below the air; polar night is the coldest."""
    faces, noon = _equilibrium(900.0, 350.0, 30.0, 0.0)
    _, white = _equilibrium(900.0, 350.0, 30.0, 0.0, albedo=0.9)
    _, night = _equilibrium(0.0, 280.0, 5.0, 1.0)
    _, polar = _equilibrium(0.0, 170.0, -25.0, 0.5)
    land = ~faces.water
    assert np.all(white.surface_temperature[land] < noon.surface_temperature[land])
    ground = np.array([DEFAULT_MATERIALS[c].inner == "deep" for c in CODES])
    assert np.all(night.surface_temperature[ground] < 5.0)
    assert np.all(polar.surface_temperature[ground] < -25.0)
    assert np.all(polar.surface_temperature < night.surface_temperature)
    assert np.all(night.surface_temperature[land] < white.surface_temperature[land])
    assert np.all(np.isfinite(polar.surface_temperature))


def test_weeks_of_polar_night_stay_finite_and_cool_monotonically():
    faces = _faces()
    state = initial_state(faces, 0.0)
    prev = np.zeros(faces.n)
    for _ in range(6 * 7 * 24):
        state, f = step(state, faces, 0.0, 170.0, -25.0, np.nan, 3600.0)
        assert np.abs(f.residual).max() <= 1e-6
        land = ~faces.water
        assert np.all(f.surface_temperature[land] <= prev[land] + 1e-9)
        prev = f.surface_temperature
    assert np.all(np.isfinite(state)) and np.all(state > 200.0)


def test_water_follows_the_air_or_its_fixed_temperature():
    table = dict(DEFAULT_MATERIALS)
    table[8] = replace(table[7], name="Pond", inner_temperature=12.0)
    index, materials = face_materials(np.array([7, 8]), table)
    faces = surfaces(materials, index)
    state = initial_state(faces, 0.0)
    state, f = step(state, faces, 500.0, 320.0, 24.0, 2.0, 3600.0)
    np.testing.assert_allclose(f.surface_temperature, [24.0, 12.0])
    np.testing.assert_allclose(state[:, 1], 12.0 + KELVIN)
    assert np.all(f.residual == 0.0)
    eps = 0.98
    np.testing.assert_allclose(f.longwave_out, eps * SIGMA * (np.array([24.0, 12.0]) + KELVIN) ** 4
                               + (1 - eps) * 320.0)


def test_canopy_faces_exchange_at_air_temperature():
    ts, l_out = air_following(np.array([10.0, 30.0]), np.array([300.0, 400.0]), 0.98)
    np.testing.assert_array_equal(ts, [10.0, 30.0])
    np.testing.assert_allclose(l_out, 0.98 * SIGMA * (ts + KELVIN) ** 4 + 0.02 * np.array([300.0, 400.0]))


def test_memory_per_face_is_as_documented():
    """The module docstring's figures: 88 B of state and 209 B of static properties per face."""
    faces = _faces(np.zeros(1000, int))
    assert initial_state(faces, 0.0).nbytes == 88 * 1000
    assert faces.nbytes == 209 * 1000


def test_materials_with_fewer_layers_share_the_column_with_their_depth_and_heat():
    """A 3-layer soil beside 10-layer asphalt: its deepest layer is split into 8 equal ones."""
    table = override_materials(DEFAULT_MATERIALS, {"Bare_soil": {"layers": [0.05, 0.15, 0.8]}})
    index, materials = face_materials(np.array([1, 6]), table)
    faces = surfaces(materials, index)
    col = faces.column
    assert col.n_nodes == 11
    soil = table[6]
    np.testing.assert_allclose(col.conductance[:, 1], soil.conductivity / np.array([0.05, 0.15] + [0.1] * 8))
    np.testing.assert_allclose(col.capacity.sum(axis=0), [table[1].heat_capacity * 1.0, soil.heat_capacity * 1.0])


def test_a_shared_elimination_gives_the_step_bit_for_bit():
    """The march solves a step twice (predictor, corrector) over one elimination of the conduction:
    reusing it changes no bit of the new state or the fluxes, also after the first call."""
    faces = _faces()
    state = initial_state(faces, 15.0) + np.linspace(0.0, 4.0, faces.column.n_nodes)[:, None]
    k, l_in, ta, u = _mean_forcing(12 * 3600.0, 3600.0)
    e = eliminate(faces.column, state, 3600.0)
    for l_pass in (l_in, l_in + 25.0):  # two passes, different incoming longwave
        a, fa = step(state, faces, (1 - faces.albedo) * k, l_pass, ta, u, 3600.0)
        b, fb = step(state, faces, (1 - faces.albedo) * k, l_pass, ta, u, 3600.0, elimination=e)
        assert np.array_equal(a, b)
        for name in fa.__dataclass_fields__:
            assert np.array_equal(getattr(fa, name), getattr(fb, name))
    assert not np.array_equal(a, state)  # the step did move the state

