"""Equations of motion of the crank train against answers written down independently.

No ODE solve through `simulate` here: the Kane-form terms of `multibody.lagrange_terms`
against a brute-force Lagrangian built from `multibody.energies`, the joint constraints,
energy conservation of the free mechanism (SciPy DOP853), and the pin kinematics
against the closed-form slider-crank of `kinematics`.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxengine as je
from jaxengine.physics import kinematics, multibody
from jaxengine.physics.multibody import Mechanism

MECHANISMS = {
    "foundation": Mechanism(),
    "secondary": Mechanism(secondary_motion=True),
    "secondary+journal": Mechanism(secondary_motion=True, journal_motion=True),
}

# Typical size of each coordinate [SI] at 1800 rpm: the crank angle over a cycle, the
# piston lateral motion within the 50 um skirt clearance, a tilt of that clearance over
# the 20 mm skirt, journal motion within the 30 um bearing clearance, axis tilts of that
# over ~0.1 m. Rates are these times the crank speed (188.5 rad/s).
SCALE = {
    "phi": 2 * np.pi,
    "lateral": 50e-6,
    "tilt": 2.5e-3,
    "jx": 30e-6,
    "jy": 30e-6,
    "ax": 3e-4,
    "ay": 3e-4,
}
OMEGA = 188.5


@pytest.fixture(scope="module")
def offset_engine():
    """The preset with both offsets non-zero, so no term vanishes by symmetry."""
    return je.with_params(
        je.presets.ricardo_e6(calibrate=False), crank_offset=6e-3, pin_offset=1e-3
    )


def random_states(mechanism, n, seed):
    rng = np.random.default_rng(seed)
    scale = np.array([SCALE[c] for c in mechanism.coordinates])
    q = rng.uniform(-1, 1, (n, mechanism.size)) * scale
    qd = rng.uniform(-1, 1, (n, mechanism.size)) * scale * OMEGA
    qd[:, 0] = OMEGA * rng.uniform(0.5, 1.5, n)  # the crank turns forward at about speed
    return jnp.asarray(q), jnp.asarray(qd)


def brute_force_terms(engine, mechanism, q, qd, crank=None, rod=None):
    """M = d2T/dqd2, h = dT/dq - (d2T/dqd dq) qd - dV/dq from T, V of `energies` only."""

    def kinetic(q, qd):
        return multibody.energies(engine, mechanism, q, qd, crank, rod)[0]

    def potential(q):
        return multibody.energies(engine, mechanism, q, jnp.zeros_like(q), crank, rod)[1]

    mass = jax.hessian(kinetic, argnums=1)(q, qd)
    mixed = jax.jacfwd(jax.grad(kinetic, argnums=1), argnums=0)(q, qd)  # [i, j] = d2T/dqd_i dq_j
    h = jax.grad(kinetic, argnums=0)(q, qd) - mixed @ qd - jax.grad(potential)(q)
    return mass, h


@pytest.mark.parametrize("name", list(MECHANISMS))
def test_kane_form_equals_brute_force_lagrangian(offset_engine, name):
    mech = MECHANISMS[name]
    kane = jax.jit(jax.vmap(lambda q, qd: multibody.lagrange_terms(offset_engine, mech, q, qd)))
    brute = jax.jit(jax.vmap(lambda q, qd: brute_force_terms(offset_engine, mech, q, qd)))
    q, qd = random_states(mech, 32, seed=1)
    (m1, h1), (m2, h2) = kane(q, qd), brute(q, qd)
    # Both are exact derivatives of the same T and V, evaluated by different chains of
    # float64 operations: they differ by roundoff only. Entries span many orders (the
    # flywheel's 0.8 kg m^2 next to a piston's 1e-3 kg m^2 tilt inertia, velocity products
    # up to ~1e4 N): 1e-10 relative to the largest entry of each state's matrix/vector is
    # ~1e5 ulps, far above roundoff and far below any missing or wrong term.
    m_ref = jnp.max(jnp.abs(m2), axis=(1, 2), keepdims=True)
    h_ref = jnp.max(jnp.abs(h2), axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(m1 - m2) / m_ref, 1e-10, err_msg=f"{name}: mass matrix")
    np.testing.assert_array_less(np.abs(h1 - h2) / h_ref, 1e-10, err_msg=f"{name}: rhs h")
    # The mass matrix must also be symmetric positive definite (a kinetic energy).
    assert np.all(np.linalg.eigvalsh(np.asarray(m1)) > 0), name


@pytest.mark.parametrize("name", list(MECHANISMS))
def test_constraints_hold_identically(offset_engine, name):
    mech = MECHANISMS[name]
    q, _ = random_states(mech, 64, seed=2)
    res = jax.vmap(lambda q: multibody.constraint_residuals(offset_engine, mech, q))(q)
    # The kinematic map solves the constraints in closed form; residuals are roundoff of
    # lengths ~0.24 m (one ulp 2.8e-17 m): 1e-12 m is ~1e4 ulps.
    np.testing.assert_array_less(np.abs(res), 1e-12, err_msg=name)


@pytest.mark.parametrize("name", ["foundation", "secondary"])
def test_free_mechanism_conserves_energy(offset_engine, name):
    """No applied force, gravity included: M q'' = h must keep T + V constant."""
    mech = MECHANISMS[name]
    q0, qd0 = random_states(mech, 1, seed=3)
    n = mech.size

    @jax.jit
    def rhs(y):
        q, qd = y[:n], y[n:]
        mass, h = multibody.lagrange_terms(offset_engine, mech, q, qd)
        return jnp.concatenate([qd, jnp.linalg.solve(mass, h)])

    energy = jax.jit(lambda y: sum(multibody.energies(offset_engine, mech, y[:n], y[n:])))
    y0 = np.concatenate([q0[0], qd0[0]])
    # 0.05 s is 1.5 crank revolutions at ~190 rad/s: every phase of the rod swing is seen.
    # The free piston drifts laterally in the secondary variant (no skirt), by
    # ~ qd * t ~ 0.5 mm at most: the kinematics stays valid.
    sol = solve_ivp(
        lambda t, y: np.asarray(rhs(jnp.asarray(y))),
        (0.0, 0.05),
        y0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12 * np.abs(y0).max(),
        dense_output=True,
    )
    assert sol.success, sol.message
    e = np.array([float(energy(jnp.asarray(y))) for y in sol.sol(np.linspace(0, 0.05, 101)).T])
    e0 = float(energy(jnp.asarray(y0)))
    assert sol.y[0, -1] - y0[0] > 2 * np.pi  # it really turned
    # DOP853 at rtol 1e-12 drifts by ~1e-11 over a few hundred steps; the dense output adds
    # ~1e-12. 1e-8 relative to T + V (~1.4e4 J) is that with a 1000x margin, and ~1e6 times
    # below the energy a wrong inertia coupling would exchange with the crank.
    np.testing.assert_allclose(e, e0, rtol=1e-8, err_msg=name)


@pytest.mark.parametrize("name", ["foundation", "secondary"])
def test_pin_kinematics_match_slider_crank(offset_engine, name):
    mech = MECHANISMS[name]
    geo = offset_engine.geometry
    q, qd = random_states(mech, 64, seed=4)
    qd = qd.at[:, 1:].set(0.0)  # kinematics' rate holds the lateral position fixed

    def pin(q):
        return multibody.gudgeon_pin(offset_engine, multibody.unpack(mech, q))

    y, v = jax.vmap(lambda q, qd: jax.jvp(pin, (q,), (qd,)))(q, qd)
    lateral = q[:, 1] if mech.secondary_motion else 0.0
    y_ref = kinematics.piston_position(q[:, 0], geo, lateral)
    v_ref = kinematics.piston_velocity(q[:, 0], qd[:, 0], geo, lateral)
    # Same closed form written twice (sqrt(l^2 - dx^2) vs l sqrt(1 - sin^2 beta)): roundoff
    # on ~0.3 m heights and ~20 m/s velocities. 1e-12 m; 1e-11 m/s (velocity ~100x larger).
    np.testing.assert_allclose(y[:, 1], y_ref, rtol=0, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(v[:, 1], v_ref, rtol=0, atol=1e-11, err_msg=name)
    # The pin sits at the pin offset plus the lateral displacement.
    np.testing.assert_allclose(y[:, 0], geo.pin_offset + lateral, rtol=0, atol=1e-15)
