"""The elastic crank's modes (elastic.flex) against the full beam model, and in the engine.

Independent answers: the full FE model's free-free eigenvalues by scipy; the mean-axis
conditions and orthonormality as identities of the full mass matrix; the rotating-frame
kinetic energy as the quadratic form of the full FE velocity field; central differences.
The simulations (slow): the stiff limit against the rigid crank, the energy balance with
strain energy and modal damping, the nodding spectrum.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import jaxengine as je
from jaxengine.elastic import beam, flex
from jaxengine.results import energy_balance_residual, engine_order_spectrum
from optim.objectives import CONJUNCTIONS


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
        fe.stiffness, fe.mass, fe.interface_dofs, fe.nodes, crank.modes, 16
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
        fe.stiffness, fe.mass, fe.interface_dofs, fe.nodes, crank.modes, 16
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


# ---------------------------------------------------------------- in the engine (slow)


def _losses(result):
    return {k: float(v) for k, v in result.losses.items()}


@pytest.fixture(scope="module")
def transient(engine):
    """Two transient cycles of the coupled model: rigid, elastic, and 1e6 x stiffer."""
    stiff = eqx.tree_at(lambda e: e.crankshaft.stiffness_scale, engine, jnp.asarray(1e6))
    runs = {}
    for name, e, elastic in (
        ("rigid", engine, False),
        ("elastic", engine, True),
        ("stiff", stiff, True),
    ):
        runs[name] = je.simulate(e, cycles=2, elastic=elastic)
    return runs


@pytest.mark.slow
def test_infinitely_stiff_crank_is_the_rigid_crank(transient):
    rigid, stiff = _losses(transient["rigid"]), _losses(transient["stiff"])
    for k in ("total",) + CONJUNCTIONS:
        assert abs(stiff[k] - rigid[k]) <= 1e-3 * abs(rigid[k]), (k, stiff[k], rigid[k])


@pytest.mark.slow
def test_energy_balance_closes_with_strain_energy_and_modal_damping(transient):
    losses = transient["elastic"].losses
    assert float(losses["elastic_damping_work"]) > 0.0
    assert abs(float(energy_balance_residual(losses))) <= 2e-3 * float(losses["gas_work"])


@pytest.mark.slow
def test_elastic_crank_changes_the_nodding_spectrum_above_the_third_order(transient):
    def spectrum(r):
        return np.asarray(engine_order_spectrum(r.channels["flywheel_nodding_velocity"])[1])

    rigid, elastic = spectrum(transient["rigid"]), spectrum(transient["elastic"])
    orders = np.asarray(
        engine_order_spectrum(transient["rigid"].channels["flywheel_nodding_velocity"])[0]
    )
    low, high = orders <= 3.0, (orders > 3.0) & (orders <= 30.0)
    change = lambda band: np.linalg.norm(elastic[band] - rigid[band]) / np.linalg.norm(rigid[band])  # noqa: E731
    assert change(high) > 0.1, change(high)
    assert change(high) > 2 * change(low), (change(low), change(high))
