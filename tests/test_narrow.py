"""Tests of the narrow JVP (jaxengine/narrow.py): the same derivative as plain JAX, in every
mode, for a grid block of few inputs and for the coupled model's Jacobian."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.numerics import cycle
from jaxengine.numerics.solvers import rosenbrock as rodas
from jaxengine.physics import narrow
from jaxengine.physics.multibody import Mechanism

simulate = importlib.import_module("jaxengine.numerics.cycle")

GRID = jnp.linspace(0.0, 1.0, 65)


def block(a, b, pair):
    """A grid law of three scalars (a pytree among them): nonlinear, like a film law."""
    h = 1.0 + 0.3 * jnp.sin(3.0 * GRID * a) + b * GRID**2 + pair["c"] * GRID
    return {"load": jnp.sum(1.0 / h**3), "moment": jnp.sum(GRID * jnp.log(h)) * pair["d"]}


NARROW = narrow.narrow_jvp(block)
NARROW_1 = narrow.narrow_jvp(block, max_directions=1)  # always the plain fallback


def outer(x, law):
    """Uses the block on combinations of x (5 inputs), as the vector field uses the skirt."""
    pair = {"c": x[2] * x[3], "d": 2.0}  # "d" carries no tangent: a symbolic zero
    out = law(x[0] + x[4], x[1], pair)
    return jnp.stack([out["load"], out["moment"], x[4] ** 2])


X = jnp.array([0.7, 0.2, 0.3, -0.4, 0.1])
DIRECTIONS = jax.random.normal(jax.random.PRNGKey(0), (16, 5))


def _jvps(law):
    return jax.vmap(lambda d: jax.jvp(lambda x: outer(x, law), (X,), (d,)))(DIRECTIONS)


@pytest.mark.parametrize("law", [NARROW, NARROW_1], ids=["narrow", "fallback"])
def test_narrow_jvp_equals_plain_jvp(law):
    ref_value, ref_tangent = _jvps(block)
    with narrow.narrowed():
        value, tangent = _jvps(law)
    np.testing.assert_array_equal(value, ref_value)
    np.testing.assert_allclose(
        tangent, ref_tangent, rtol=1e-13, atol=1e-13 * np.abs(ref_tangent).max()
    )


def test_narrow_jvp_reverse_and_second_order_modes():
    """jacrev through the narrow rule, and the derivative of the narrow Jacobian itself (what
    Rodas4's gradients differentiate), against plain JAX, and against central differences."""
    with narrow.narrowed():
        rev = jax.jacrev(lambda x: outer(x, NARROW))(X)
        hess = jax.jacrev(jax.jacfwd(lambda x: outer(x, NARROW)))(X)
    np.testing.assert_allclose(rev, jax.jacrev(lambda x: outer(x, block))(X), rtol=1e-12)
    ref_hess = jax.jacrev(jax.jacfwd(lambda x: outer(x, block)))(X)
    np.testing.assert_allclose(hess, ref_hess, rtol=1e-11, atol=1e-12 * np.abs(ref_hess).max())
    step = 1e-6
    fd = [(outer(X + step * e, block) - outer(X - step * e, block)) / (2 * step) for e in np.eye(5)]
    np.testing.assert_allclose(rev, np.stack(fd, axis=-1), rtol=1e-7)


def test_outside_narrowed_the_block_is_the_plain_function():
    plain = jax.make_jaxpr(lambda x: outer(x, NARROW))(X).eqns
    assert all(e.primitive.name != "custom_jvp_call" for e in plain)
    with narrow.narrowed():
        eqns = jax.make_jaxpr(lambda x: outer(x, NARROW))(X).eqns
    assert any(e.primitive.name == "custom_jvp_call" for e in eqns)


def test_coupled_model_jacobian_equals_forward_mode():
    """The solvers' Jacobian of the coupled E6 field (the skirt law narrow) against plain
    jax.jacfwd of the same field."""
    engine = je.presets.ricardo_e6()
    mechanism = Mechanism(secondary_motion=True, journal_motion=True, conjunctions=True)
    mdl, layout = cycle.setup(engine, mechanism, "dynamometer")
    # the rest state moved off its symmetric zeros (scaled states: ~0.1 of each scale)
    kick = 0.1 * jax.random.normal(jax.random.PRNGKey(1), (layout.n_periodic,))
    y0 = cycle.initial_state(engine, layout).at[1 : 1 + layout.n_periodic].add(kick)
    args = (engine, mdl, layout)
    t0 = float(cycle.cycle_start(engine)) + 1.0

    def field(t, y):
        return cycle.vector_field(t, y, args)

    active = tuple(range(1 + layout.n_periodic))
    _, jac, f_t = jax.jit(lambda t, y: rodas.linearise(field, t, y, active))(t0, y0)
    ref = jax.jit(jax.jacfwd(field, argnums=(0, 1)))(t0, y0)
    scale = np.abs(ref[1]).max(axis=1, keepdims=True) + 1e-300
    np.testing.assert_allclose(jac[:, active] / scale, ref[1][:, active] / scale, atol=1e-13)
    np.testing.assert_allclose(f_t, ref[0], rtol=1e-12, atol=1e-13 * np.abs(ref[0]).max())


def broadcast_outer(x, fence=lambda out: out):
    """The block's outputs (through `fence`) broadcast into a larger array: the pattern
    `narrow.tangent_fence` is for."""
    out = fence(block(x[0] + x[4], x[1], {"c": x[2] * x[3], "d": 2.0}))
    return jnp.outer(jnp.stack([out["load"], out["moment"]]), jnp.arange(1.0, 8.0))


def fenced_outer(x):
    return broadcast_outer(x, narrow.tangent_fence)


plain_outer = broadcast_outer


def test_tangent_fence_is_the_identity_in_every_mode():
    """Value, forward (vmapped jvps), reverse and reverse-over-forward derivatives are those
    of the unfenced function (to rounding: the product with the identity is exact), and the
    fence survives XLA's simplification as a product in the compiled program."""

    def jacobian(f):
        return lambda x: jax.vmap(lambda d: jax.jvp(f, (x,), (d,))[1])(DIRECTIONS)

    np.testing.assert_array_equal(fenced_outer(X), plain_outer(X))
    np.testing.assert_allclose(jacobian(fenced_outer)(X), jacobian(plain_outer)(X), rtol=1e-14)
    for f in (fenced_outer, plain_outer):
        assert np.all(np.isfinite(jax.jacrev(f)(X)))
    np.testing.assert_allclose(
        jax.jacrev(fenced_outer)(X), jax.jacrev(plain_outer)(X), rtol=1e-14, atol=1e-300
    )
    second = [
        jax.grad(lambda x, f=f: jnp.sum(jacobian(f)(x) ** 2))(X)
        for f in (fenced_outer, plain_outer)
    ]
    np.testing.assert_allclose(second[0], second[1], rtol=1e-12)
    compiled = jax.jit(jacobian(fenced_outer)).lower(X).compile().as_text()
    plain = jax.jit(jacobian(plain_outer)).lower(X).compile().as_text()
    assert compiled.count(" dot(") > plain.count(" dot(")
