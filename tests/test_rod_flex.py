"""The elastic connecting rod (elastic.flex.RodModes) against its full beam model and in the
mechanism.

Independent answers: the series axial stiffness of the stepped shank (closed form); the full
in-plane FE model's free-free eigenvalues by scipy; the FE velocity field's kinetic energy
from the rod's nodal positions differentiated by autodiff (no hand-derived coupling terms);
the rigid mechanism's mass matrix; central differences. The simulations (stiff limit,
energy balance) are checked on experiments/elastic_bodies.py's report in
tests/test_experiments.py (slow).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import jaxengine as je
from jaxengine.physics import forces, multibody
from jaxengine.physics.elastic import flex
from jaxengine.physics.multibody import Mechanism

COUPLED = dict(secondary_motion=True, journal_motion=True, conjunctions=True)


@pytest.fixture(scope="module")
def engine():
    return je.presets.ricardo_e6(calibrate=False, elastic_rod=True)


@pytest.fixture(scope="module")
def rod(engine):
    return flex.rod_modes(engine.connecting_rod, engine.geometry.conrod_length)


def test_stretch_stiffness_is_the_shanks_series_axial_stiffness(engine, rod):
    g = engine.connecting_rod.geometry
    n = g.n_elements
    s = (np.arange(n) + 0.5) / n  # each element takes its midpoint section
    depth = float(g.big_end_depth) + s * float(g.small_end_depth - g.big_end_depth)
    area = depth * float(g.width)
    length = float(engine.geometry.conrod_length)
    series = 1.0 / np.sum((length / n) / (float(g.material.young) * area))
    np.testing.assert_allclose(float(rod.stiffness[0]), series, rtol=1e-12)
    stiff = eqx.tree_at(lambda r: r.stiffness_scale, engine.connecting_rod, jnp.asarray(1e6))
    scaled = flex.rod_modes(stiff, engine.geometry.conrod_length)
    np.testing.assert_allclose(np.asarray(scaled.stiffness), 1e6 * np.asarray(rod.stiffness))
    np.testing.assert_allclose(np.asarray(scaled.omega), 1e3 * np.asarray(rod.omega), rtol=1e-9)


def test_chord_frame_model_has_the_full_models_free_free_frequencies(engine, rod):
    """The rigid chord frame (3 coordinates) plus the rod's coordinates, free in the plane:
    its two lowest elastic frequencies are the full FE model's to 0.5 %."""
    fe = flex.rod_fe(engine.connecting_rod, engine.geometry.conrod_length)
    k, m, stations = (np.asarray(a) for a in flex.in_plane(fe))
    full = sla.eigh(k, m, eigvals_only=True)
    assert np.all(np.abs(full[:3]) < 1e-3), "three in-plane rigid modes"
    frame = np.asarray(flex._chord_frame_fields(jnp.asarray(stations)))
    c2 = np.asarray(rod.frame_coupling)
    mass = np.block([[frame.T @ m @ frame, c2], [c2.T, np.asarray(rod.mass)]])
    stiffness = np.zeros_like(mass)
    stiffness[3:, 3:] = np.diag(np.asarray(rod.stiffness))
    reduced = sla.eigh(stiffness, mass, eigvals_only=True)
    full_hz, reduced_hz = (np.sqrt(np.abs(w[3:5])) / (2 * np.pi) for w in (full, reduced))
    np.testing.assert_allclose(reduced_hz, full_hz, rtol=5e-3)
    assert 300.0 < full_hz[0] < 3000.0


def _fe_kinetic_beyond_rigid(engine, mech, rod, q, qd):
    """(1/2) w^T M w - (1/2) (R3 V)^T M (R3 V) of the in-plane FE field, w the nodal body-axis
    velocities from the nodes' global positions r_n(q) = big end + R(theta)(X_n + u_n)."""
    fe = flex.rod_fe(engine.connecting_rod, engine.geometry.conrod_length)
    _, mass, stations = flex.in_plane(fe)
    shapes = rod.shapes  # (n, 3, m)

    def placed(q):
        c = multibody.unpack(mech, q)
        big_end, theta = multibody.crankpin(engine, c), multibody.conrod_angle(engine, c)
        u = shapes @ c["rod"]
        local = jnp.stack([u[:, 0], stations + u[:, 1]], axis=1)
        turn = jnp.array([[jnp.cos(theta), -jnp.sin(theta)], [jnp.sin(theta), jnp.cos(theta)]])
        return big_end + local @ turn.T, theta + u[:, 2], big_end, theta

    (_, _, _, theta), (r_dot, angle_dot, big_dot, theta_dot) = jax.jvp(placed, (q,), (qd,))
    back = jnp.array([[jnp.cos(theta), jnp.sin(theta)], [-jnp.sin(theta), jnp.cos(theta)]])
    w = jnp.concatenate([r_dot @ back.T, angle_dot[:, None]], axis=1).reshape(-1)
    v = jnp.concatenate([back @ big_dot, jnp.atleast_1d(theta_dot)])
    rigid = flex._chord_frame_fields(stations) @ v
    return 0.5 * w @ mass @ w - 0.5 * rigid @ mass @ rigid


def _random_states(mech, seed):
    """(q, qd) at three crank angles: the coordinates at their typical sizes, 188 rad/s."""
    rng = np.random.default_rng(seed)
    scale = np.r_[1.0, 20e-6, 2e-4, 30e-6, 30e-6, 3e-4, 3e-4, 50e-6, 40e-6, 10e-6]
    for phi in (0.4, 2.5, 4.4):
        q = jnp.asarray(rng.normal(size=mech.size) * scale).at[0].set(phi)
        qd = jnp.asarray(rng.normal(size=mech.size) * scale * 188.0).at[0].set(188.0)
        yield q, qd


def test_rod_kinetic_energy_is_the_fe_velocity_fields(engine, rod):
    mech = Mechanism(**COUPLED, elastic_rod=True, rod_modes=rod.size - 1)
    for q, qd in _random_states(mech, seed=1):
        model = multibody._rod_kinetic(engine, mech, q, qd, None, rod)
        full = _fe_kinetic_beyond_rigid(engine, mech, rod, q, qd)
        np.testing.assert_allclose(float(model), float(full), rtol=1e-9)


def test_rod_frame_terms_are_the_lagrangian_of_its_kinetic_energy(rod):
    """The closed-form (K, b) of `_rod_frame_terms` against autodiff of
    `_rod_frame_kinetic` (d^2T/dp'^2, dT/dp - (d^2T/dp' dp) p'), at deflections and rates
    large enough that every term of the closed form shows."""
    rng = np.random.default_rng(7)
    n = rod.size
    scale = np.r_[0.05, 0.05, 1.0, 1e-3 * np.ones(n)]
    rate_scale = np.r_[10.0, 10.0, 300.0, 3.0 * np.ones(n)]

    def kinetic(p, pd):
        return multibody._rod_frame_kinetic(rod, p[:3], pd[:3], p[3:], pd[3:])

    for _ in range(4):
        p = jnp.asarray(rng.normal(size=3 + n) * scale)
        pd = jnp.asarray(rng.normal(size=3 + n) * rate_scale)
        mass_ref, b_ref = multibody._kinetic_terms(kinetic, p, pd)
        mass, b = multibody._rod_frame_terms(rod, p[:3], pd[:3], p[3:], pd[3:])
        np.testing.assert_allclose(mass, mass_ref, rtol=0, atol=1e-13 * np.abs(mass_ref).max())
        np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-13 * np.abs(b_ref).max())


def test_lagrange_terms_equal_the_brute_force_lagrangian(engine, rod):
    """`lagrange_terms` writes the rod's elastic kinetic energy in its chord-frame
    coordinates and projects their Lagrange terms; the brute force differentiates the
    total T(q, q') and V(q) of `energies` (the rod's energy through the frame's rates)."""
    from test_dynamics import brute_force_terms

    mech = Mechanism(**COUPLED, elastic_rod=True, rod_modes=rod.size - 1)
    for q, qd in _random_states(mech, seed=3):
        mass, h = multibody.lagrange_terms(engine, mech, q, qd, None, rod)
        mass_ref, h_ref = brute_force_terms(engine, mech, q, qd, rod=rod)
        # roundoff only: 1e-10 of the largest entry (test_dynamics: why this bound)
        np.testing.assert_array_less(np.abs(mass - mass_ref), 1e-10 * np.abs(mass_ref).max())
        np.testing.assert_array_less(np.abs(h - h_ref), 1e-10 * np.abs(h_ref).max())


def test_rigid_block_of_the_equations_is_the_rigid_rods_at_zero_deflection(engine, rod):
    rigid = Mechanism(**COUPLED)
    mech = Mechanism(**COUPLED, elastic_rod=True, rod_modes=rod.size - 1)
    rng = np.random.default_rng(2)
    q = jnp.zeros(mech.size).at[: rigid.size].set(rng.normal(size=rigid.size) * 1e-5)
    q = q.at[0].set(1.1)
    qd = jnp.zeros(mech.size).at[0].set(190.0)
    mass, h = multibody.lagrange_terms(engine, mech, q, qd, None, rod)
    mass_rigid, h_rigid = multibody.lagrange_terms(engine, rigid, q[: rigid.size], qd[: rigid.size])
    np.testing.assert_allclose(mass[:7, :7], mass_rigid, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(h[:7], h_rigid, rtol=1e-12, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(np.asarray(mass)) > 0)


def test_first_bending_frequency_gradient_wrt_rod_width_matches_central_differences(engine):
    def hz(width):
        r = eqx.tree_at(lambda r: r.geometry.width, engine.connecting_rod, width)
        return flex.rod_modes(r, engine.geometry.conrod_length).omega[1] / (2 * np.pi)

    w0, h = 13e-3, 1e-6
    ad = float(jax.grad(hz)(jnp.asarray(w0)))
    fd = (float(hz(jnp.asarray(w0 + h))) - float(hz(jnp.asarray(w0 - h)))) / (2 * h)
    np.testing.assert_allclose(ad, fd, rtol=1e-6)
    assert ad > 0.0  # a wider shank carries more of the lumped end inertia


def test_model_requires_the_engines_rod(engine):
    mech = Mechanism(**COUPLED, elastic_rod=True, rod_modes=5)
    with pytest.raises(ValueError, match="rod_modes"):
        forces.prepare(engine, mech)


@pytest.mark.slow
def test_gradient_of_the_rods_response_wrt_shank_width_matches_central_differences():
    """d/d(rod_width) of the mean squared chord stretch over one transient cycle (ring-only
    mechanism with the elastic rod), by `jax.grad` through the simulation and by central
    differences (Richardson-extrapolated from 1 % and 2 % steps)."""
    engine = je.presets.ricardo_e6(elastic_rod=True)
    options = dict(
        model=je.Model(secondary_motion=False, journal_motion=False, conjunctions=True),
        solver=je.Rodas4(rtol=1e-8, atol=1e-8),
        cycles=1,
        throw=False,
    )

    def response(width):
        result = je.simulate(je.with_params(engine, rod_width=width), **options)
        return jnp.mean(result.channels["rod_stretch"] ** 2) * 1e12  # um^2

    value = jax.jit(response)
    w0 = float(je.get_param(engine, "rod_width"))

    def central(rel):
        h = rel * w0
        return (float(value(w0 + h)) - float(value(w0 - h))) / (2 * h)

    fd = (4 * central(1e-2) - central(2e-2)) / 3
    ad = float(jax.jit(jax.grad(response))(jnp.asarray(w0)))
    assert fd < 0  # a wider shank stretches less
    np.testing.assert_allclose(ad, fd, rtol=1e-3)
