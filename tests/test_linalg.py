"""`jaxengine.numerics.linalg`: LAPACK for one system, XLA loops under vmap, against NumPy's solves.

Independent references: `numpy.linalg.solve` (LAPACK gesv in float64) for values, the
closed-form derivatives of x = A^-1 b (dx = A^-1 (db - dA x)) and central differences for
gradients, and the lowered program's text for which kernels a batch calls.
"""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxengine.numerics import linalg


def _systems(batch, n, k=None, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(batch, n, n)) + 0.5 * np.eye(n)  # pivoting needed: random signs
    b = rng.normal(size=(batch, n) if k is None else (batch, n, k))
    return a, b


@pytest.mark.parametrize("k", [None, 3])
def test_single_and_batched_solves_match_numpy(k):
    a, b = _systems(6, 9, k)
    expected = np.linalg.solve(a, b if k is not None else b[..., None])
    expected = expected if k is not None else expected[..., 0]
    single = np.stack([linalg.solve(a[i], b[i]) for i in range(len(a))])
    batched = jax.vmap(linalg.solve)(a, b)
    np.testing.assert_allclose(single, expected, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(batched, expected, rtol=1e-11, atol=1e-12)


def test_batched_factors_match_lapack():
    a, _ = _systems(5, 8)
    single = [linalg.lu_factor(jnp.asarray(m)) for m in a]
    batched = jax.vmap(linalg.lu_factor)(jnp.asarray(a))
    for i, f in enumerate(single):
        assert batched.permutation.dtype == f.permutation.dtype
        np.testing.assert_array_equal(batched.permutation[i], f.permutation)
        np.testing.assert_allclose(batched.lu[i], f.lu, rtol=1e-12, atol=1e-13)


def test_one_factorisation_shared_by_a_batch_of_right_hand_sides():
    a, b = _systems(1, 7, seed=3)
    factors = linalg.lu_factor(jnp.asarray(a[0]))
    rhs = np.random.default_rng(4).normal(size=(5, 7))
    x = jax.vmap(lambda r: linalg.lu_solve(factors, r))(rhs)
    np.testing.assert_allclose(x, np.linalg.solve(a[0], rhs.T).T, rtol=1e-11, atol=1e-12)


def test_a_batch_calls_no_lapack_kernel():
    a, b = _systems(4, 6)
    batched = jax.jit(jax.vmap(linalg.solve)).lower(a, b).as_text()
    single = jax.jit(linalg.solve).lower(a[0], b[0]).as_text()
    assert "lapack" in single  # one system: getrf and trsm
    assert not re.findall(r"custom_call @\w+", batched)


def _closed_form_jvp(a, b, da, db):
    x = np.linalg.solve(a, b)
    return np.linalg.solve(a, db - da @ x)


@pytest.mark.parametrize("batched", [False, True])
def test_derivatives_forward_and_reverse(batched):
    a, b = _systems(3, 6, seed=5)
    da, db = _systems(3, 6, seed=6)
    solve = jax.vmap(linalg.solve) if batched else linalg.solve
    args = (a, b, da, db) if batched else (a[0], b[0], da[0], db[0])
    _, tangent = jax.jvp(solve, args[:2], args[2:])
    expected = (
        np.stack([_closed_form_jvp(*(x[i] for x in args)) for i in range(3)])
        if batched
        else _closed_form_jvp(*args)
    )
    np.testing.assert_allclose(tangent, expected, rtol=1e-10, atol=1e-11)

    # reverse mode: the transposed solve, against central differences in float64
    weights = np.random.default_rng(7).normal(size=np.shape(args[1]))

    def loss(m, r):
        return jnp.sum(weights * solve(m, r))

    grad_a, grad_b = jax.grad(loss, argnums=(0, 1))(*args[:2])
    step = 1e-6
    fd_a = (loss(args[0] + step * args[2], args[1]) - loss(args[0] - step * args[2], args[1])) / (
        2 * step
    )
    fd_b = (loss(args[0], args[1] + step * args[3]) - loss(args[0], args[1] - step * args[3])) / (
        2 * step
    )
    np.testing.assert_allclose(np.sum(grad_a * args[2]), fd_a, rtol=1e-7)
    np.testing.assert_allclose(np.sum(grad_b * args[3]), fd_b, rtol=1e-7)


def test_vmap_of_grad_equals_grad_per_member():
    a, b = _systems(4, 5, seed=8)

    def loss(m, r):
        return jnp.sum(linalg.solve(m, r) ** 2)

    batched = jax.vmap(jax.grad(loss))(a, b)
    single = np.stack([jax.grad(loss)(a[i], b[i]) for i in range(4)])
    np.testing.assert_allclose(batched, single, rtol=1e-10, atol=1e-12)


def test_nested_vmap():
    a, b = _systems(6, 5, seed=9)
    a, b = a.reshape(2, 3, 5, 5), b.reshape(2, 3, 5)
    x = jax.vmap(jax.vmap(linalg.solve))(a, b)
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-11)


def test_a_batch_of_right_hand_sides_with_one_factorisation_is_one_solve():
    # a Jacobian's tangents: the factors shared, (B, n) or (B, n, k) right-hand sides as
    # columns of one LAPACK solve; under an outer vmap over the factors (a sweep of
    # Jacobians) the loops again, and no custom call
    a, _ = _systems(3, 6, seed=10)
    rhs = np.random.default_rng(11).normal(size=(3, 4, 6, 2))

    def per_design(m, r):
        factors = linalg.lu_factor(m)
        return jax.vmap(lambda x: linalg.lu_solve(factors, x))(r)

    expected = np.stack([np.linalg.solve(a[i][None], rhs[i]) for i in range(3)])
    np.testing.assert_allclose(per_design(a[0], rhs[0]), expected[0], rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(jax.vmap(per_design)(a, rhs), expected, rtol=1e-11, atol=1e-12)
    one = jax.jit(per_design).lower(a[0], rhs[0]).as_text()
    sweep = jax.jit(jax.vmap(per_design)).lower(a, rhs).as_text()
    assert re.findall(r"custom_call @(\w+)", one).count("lapack_dtrsm_ffi") == 2
    assert not re.findall(r"custom_call @\w+", sweep)
