"""ROS34PW2 (jaxengine/rosw.py) against closed-form solutions: third order with the exact
Jacobian and with a stale one (the W-method property), dense output, stiff decay,
Jacobian reuse under adaptive steps, and derivatives with the Jacobian frozen against
finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_rodas import (
    Y0,
    _prothero_robinson,
    _riccati,
    _riccati_exact,
    _solve,
    assert_derivative_matches_finite_differences,
    assert_vmapped_gradient_equals_single_gradients,
)

from jaxengine.numerics.solvers.ros34pw2 import Ros34PW2

jax.config.update("jax_enable_x64", True)


def _orders(errors):
    return np.log2(np.array(errors[:-1]) / np.array(errors[1:]))


# jacobian_age 10**6: the Jacobian of t = 0 for the whole solve
@pytest.mark.parametrize("age", [1, 3, 10**6])
def test_third_order_whatever_the_jacobian_age(age):
    errors = []
    for n in (20, 40, 80, 160):
        y1 = _solve(_riccati, Y0, 2.0, dt=2.0 / n, solver=Ros34PW2(jacobian_age=age)).ys[-1]
        errors.append(np.max(np.abs(np.asarray(y1) - _riccati_exact(2.0))))
    assert np.all(_orders(errors) > 2.9), _orders(errors)
    assert errors[-1] < 1e-6


def test_a_stale_jacobian_changes_the_solution():
    """The reuse is real: with the Jacobian of t = 0 kept, the result differs."""
    fresh = _solve(_riccati, Y0, 2.0, dt=0.1, solver=Ros34PW2()).ys[-1]
    stale = _solve(_riccati, Y0, 2.0, dt=0.1, solver=Ros34PW2(jacobian_age=10**6)).ys[-1]
    assert float(jnp.max(jnp.abs(fresh - stale))) > 1e-6


def test_dense_output_is_third_order_between_steps():
    ts = jnp.linspace(0.0, 2.0, 161)[1:-1]
    errors = []
    for n in (10, 20, 40, 80):
        ys = _solve(_riccati, Y0, 2.0, dt=2.0 / n, ts=ts, solver=Ros34PW2()).ys
        exact = np.stack([_riccati_exact(float(t)) for t in ts])
        errors.append(np.max(np.abs(np.asarray(ys) - exact)))
    assert np.all(_orders(errors) > 2.9), _orders(errors)


def test_stiff_decay_with_steps_far_beyond_the_stiff_time_scale():
    y1 = _solve(_prothero_robinson, jnp.array([1.0]), 2.0, dt=0.1, args=-1e6, solver=Ros34PW2()).ys[
        -1
    ]
    assert abs(float(y1[0]) - np.sin(2.0)) < 1e-6


@pytest.mark.parametrize("age", [1, 4])
@pytest.mark.parametrize("lam", [-1.0, -1e4])
def test_adaptive_steps_meet_the_tolerance(lam, age):
    solver = Ros34PW2(jacobian_age=age)
    sol = _solve(_prothero_robinson, jnp.array([0.0]), 10.0, rtol=1e-8, args=lam, solver=solver)
    assert abs(float(sol.ys[-1][0]) - np.sin(10.0)) < 1e-8


def test_active_columns_give_the_full_jacobian_result():
    full = _solve(_riccati, Y0, 2.0, dt=0.1, solver=Ros34PW2()).ys[-1]
    active = _solve(_riccati, Y0, 2.0, dt=0.1, solver=Ros34PW2(active=(0, 1))).ys[-1]
    np.testing.assert_allclose(np.asarray(active), np.asarray(full), rtol=0, atol=1e-15)


@pytest.mark.parametrize("mode", ["reverse", "forward"])
@pytest.mark.parametrize("frozen", [False, True])
def test_derivative_through_adaptive_solve_matches_finite_differences(mode, frozen):
    """Frozen: the derivative is a W-method solution of the variational equation, not the
    solve's exact derivative, but consistent to the tolerance."""
    solver = Ros34PW2(frozen_jacobian=frozen, jacobian_age=3)
    assert_derivative_matches_finite_differences(solver, mode)


def test_vmapped_gradient_with_members_of_different_step_counts_is_finite():
    assert_vmapped_gradient_equals_single_gradients(Ros34PW2(jacobian_age=3))
