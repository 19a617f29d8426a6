"""The elastic crank's modes (elastic.flex) against the full beam model, and in the engine.

Independent answers: the full FE model's free-free eigenvalues by scipy; the mean-axis
conditions and orthonormality as identities of the full mass matrix; the rotating-frame
kinetic energy as the quadratic form of the full FE velocity field; central differences.
The simulations (stiff limit, energy balance, nodding spectrum) are checked on
experiments/elastic_bodies.py's report in tests/test_experiments.py (slow).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import jaxengine as je
from jaxengine.physics.elastic import beam, flex


@pytest.fixture(scope="module")
def engine():
    return je.presets.ricardo_e6(elastic_crank=True)


def _layout(engine):
    return engine.geometry.crank_radius, engine.bearings.positions


@pytest.fixture(scope="module")
def modes(engine):
    return flex.crank_modes(engine.crankshaft, *_layout(engine))


@pytest.fixture(scope="module")
def fe(engine):
    return flex.crank_fe(engine.crankshaft, *_layout(engine))


def test_kept_modes_are_the_full_models_free_free_modes(engine, modes, fe):
    w = sla.eigh(np.asarray(fe.stiffness), np.asarray(fe.mass), eigvals_only=True)
    full_hz = np.sqrt(w[6 : 6 + modes.size]) / (2 * np.pi)
    assert np.all(np.sqrt(np.abs(w[:6])) / (2 * np.pi) < 0.1), "six rigid modes"
    np.testing.assert_allclose(np.asarray(modes.omega) / (2 * np.pi), full_hz, rtol=5e-3)
    assert 100.0 < full_hz[0] < 2000.0  # a crank with a 30 kg overhung flywheel


def test_modes_are_orthonormal_and_carry_no_rigid_motion(engine, fe):
    crank = engine.crankshaft
    lam, phi = flex.free_free_modes(
        fe.stiffness, fe.mass, fe.interface_dofs, fe.nodes, crank.modes, crank.fixed_interface_modes
    )
    phi, mass = np.asarray(phi), np.asarray(fe.mass)
    rigid = np.asarray(beam.rigid_body_modes(fe.nodes, jnp.zeros(3)))
    np.testing.assert_allclose(phi.T @ mass @ phi, np.eye(crank.modes), atol=1e-10)
    scale = np.sqrt(np.diag(rigid.T @ mass @ rigid))
    assert np.max(np.abs(phi.T @ mass @ rigid) / scale) < 1e-10, "mean axes"
    k = np.asarray(fe.stiffness)
    np.testing.assert_allclose(np.diag(phi.T @ k @ phi), np.asarray(lam), rtol=1e-9)


def test_rotating_frame_energy_is_the_fe_velocity_fields(engine, modes, fe):
    """T_el = (1/2) V^T M V - (1/2) w^2 R_z^T M R_z for V = w (R_z + A Phi xi) + Phi xi'."""
    crank = engine.crankshaft
    _, phi = flex.free_free_modes(
        fe.stiffness, fe.mass, fe.interface_dofs, fe.nodes, crank.modes, crank.fixed_interface_modes
    )
    rz = beam.rigid_body_modes(fe.nodes, jnp.zeros(3))[:, 5]
    rng = np.random.default_rng(0)
    xi, xi_d = rng.normal(size=(2, crank.modes)) * 1e-3
    w = 188.5
    n = fe.nodes.shape[0]
    u = (phi @ xi).reshape(n, 6)
    spin = jnp.zeros_like(u).at[:, 0].set(-u[:, 1]).at[:, 1].set(u[:, 0]).reshape(-1)
    v = w * (rz + spin) + phi @ xi_d
    full = 0.5 * v @ fe.mass @ v - 0.5 * w**2 * rz @ fe.mass @ rz
    model = 0.5 * xi_d @ xi_d + w * xi_d @ modes.coriolis @ xi
    model = model + w**2 * (modes.centrifugal @ xi + 0.5 * xi @ modes.softening @ xi)
    np.testing.assert_allclose(float(model), float(full), rtol=1e-9)


def test_stiffness_scale_scales_the_frequencies(engine, modes):
    stiff = eqx.tree_at(lambda c: c.stiffness_scale, engine.crankshaft, jnp.asarray(100.0))
    scaled = flex.crank_modes(stiff, *_layout(engine))
    np.testing.assert_allclose(scaled.omega, 10.0 * modes.omega, rtol=1e-9)


def test_first_frequency_gradient_wrt_web_thickness_matches_central_differences(engine):
    def first_hz(t):
        crank = eqx.tree_at(lambda c: c.geometry.web_thickness, engine.crankshaft, t)
        return flex.crank_modes(crank, *_layout(engine)).omega[0] / (2 * np.pi)

    t0 = float(engine.crankshaft.geometry.web_thickness)
    ad = float(jax.grad(first_hz)(jnp.asarray(t0)))
    h = 1e-3 * t0
    fd = (float(first_hz(jnp.asarray(t0 + h))) - float(first_hz(jnp.asarray(t0 - h)))) / (2 * h)
    assert abs(ad - fd) <= 1e-4 * abs(fd), (ad, fd)


@pytest.mark.slow
def test_friction_gradient_wrt_web_thickness_matches_central_differences(engine):
    """d(total friction)/d(web thickness) through a simulation with the elastic crank
    (one transient cycle at rtol 1e-8: 9217 steps, its total within 2e-11 J of rtol 1e-9's)."""

    def total(thickness):
        e = eqx.tree_at(lambda e: e.crankshaft.geometry.web_thickness, engine, thickness)
        return je.simulate(e, cycles=1, solver=je.Rodas4(rtol=1e-8, atol=1e-8)).losses["total"]

    t0 = float(engine.crankshaft.geometry.web_thickness)
    ad = float(jax.grad(total)(jnp.asarray(t0)))
    h = 1e-2 * t0
    fd = (float(total(jnp.asarray(t0 + h))) - float(total(jnp.asarray(t0 - h)))) / (2 * h)
    assert abs(ad - fd) <= 1e-3 * abs(fd), (ad, fd)


@pytest.mark.slow
def test_periodic_gradient_matches_central_differences(engine):
    """`jax.grad` of the periodic orbit's total friction with the elastic crank (default
    numerics: the implicit-function pass carries the 12 modal states' tangents too, at 3x
    the tolerance, `periodic.ELASTIC_SENSITIVITY_TOL_RATIO`) against central differences
    of periodic solves at rtol 1e-7 and newton_tol 1e-7, 1 % steps (bearing clearance;
    crank offset by 0.1 mm): measured 1.7e-4 and 1.4e-5 apart, with the pass at the
    primal tolerance (`tol_ratio=1`) 1.7e-4 and 1.4e-5, held to the same 1e-3.
    newton_tol 1e-8 would sit at the cycle map's noise at rtol 1e-7: the orbit search at
    +1 % bearing clearance met it or stalled at a residual of 1.5e-6 for 30 cycles
    depending on rounding (clearance x 1.01 met, x 1.0100001 and x 1.0099999 stalled),
    while 1e-7 converged in 6-7 cycles at all four. The rigid crank's bearing-clearance slope
    is 13 % smaller, so the modes' part is tested too."""
    names = ("bearing_clearance", "crank_offset")
    x0 = {n: float(je.get_param(engine, n)) for n in names}
    steps = {"bearing_clearance": 1e-2 * x0["bearing_clearance"], "crank_offset": 1e-4}

    def total(x, **numerics):
        return je.simulate(je.with_params(engine, **x), **numerics).losses["total"]

    at = {n: jnp.asarray(v) for n, v in x0.items()}
    primal_tolerance = je.Periodic(tangents=je.SensitivityTangents(tol_ratio=1.0))
    slopes = {
        "default": jax.grad(total)(at),
        "tol_ratio=1": jax.grad(lambda x: total(x, run=primal_tolerance))(at),
    }
    tight = dict(solver=je.Rodas4(rtol=1e-7, atol=1e-7), run=je.Periodic(newton_tol=1e-7))
    for n in names:
        up = float(total({**x0, n: x0[n] + steps[n]}, **tight))
        down = float(total({**x0, n: x0[n] - steps[n]}, **tight))
        fd = (up - down) / (2 * steps[n])
        for pass_, ad in slopes.items():
            assert abs(float(ad[n]) - fd) <= 1e-3 * abs(fd), (pass_, n, float(ad[n]), fd)
