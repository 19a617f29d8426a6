"""Periodic steady state by single shooting on one cycle, differentiated implicitly.

With the crank angle as independent variable the period is exactly 4 pi, so the orbit
is a root of F(z) = Phi(z) - z, Phi the one-cycle map of the periodic part of the state
(coordinates and rates, scaled to order one). Newton's Jacobian dPhi/dz comes from
forward-mode autodiff through the solve (diffrax.ForwardMode, one tangent per state).

The derivative of the orbit z*(p) with respect to the engine parameters p follows from
the implicit function theorem, dz*/dp = -(dF/dz)^-1 dF/dp. It is written as a
`custom_vjp` so `jax.grad` of any cycle quantity is the gradient of the *periodic*
state (not of a truncated transient): the backward pass solves (dF/dz)^T w = zbar with
the Jacobian kept from the forward pass and pulls -w back through one cycle in reverse
mode (diffrax.RecursiveCheckpointAdjoint).
"""

from __future__ import annotations

import functools

import diffrax
import jax
import jax.numpy as jnp

from .simulate import initial_state, integrate_cycle, reset_energies, setup


def _cycle_residual(z, engine, mechanism, drive, numerics, adjoint):
    """F(z) = Phi(z) - z on the scaled periodic part of the state."""
    model, layout = setup(engine, mechanism, drive)
    y0 = layout.with_periodic_part(initial_state(engine, layout), z)
    sol = integrate_cycle(
        engine,
        model,
        layout,
        numerics,
        y0,
        save_grid=False,
        adjoint=adjoint,
    )
    return layout.periodic_part(sol.ys[-1]) - z


def _warm_start(engine, mechanism, drive, numerics):
    """Periodic part after `warmup_cycles` transient cycles from the initial state."""
    model, layout = setup(engine, mechanism, drive)
    y = initial_state(engine, layout)
    for _ in range(numerics.warmup_cycles):
        sol = integrate_cycle(
            engine,
            model,
            layout,
            numerics,
            y,
            save_grid=False,
            adjoint=diffrax.RecursiveCheckpointAdjoint(),
        )
        y = reset_energies(layout, sol.ys[-1])
    return layout.periodic_part(y)


def _residual_and_jacobian(z, engine, mechanism, drive, numerics):
    def f(z):
        return _cycle_residual(z, engine, mechanism, drive, numerics, diffrax.ForwardMode())

    basis = jnp.eye(z.shape[0], dtype=z.dtype)
    value, columns = jax.vmap(lambda v: jax.jvp(f, (z,), (v,)), out_axes=(None, 0))(basis)
    return value, columns.T


def _rms(x):
    return jnp.sqrt(jnp.mean(x**2))


def _newton(engine, mechanism, drive, numerics):
    """Newton iterations on F(z) = 0. Returns (z, Jacobian at z, RMS residual at z)."""
    engine = jax.lax.stop_gradient(engine)
    z0 = _warm_start(engine, mechanism, drive, numerics)
    f0, j0 = _residual_and_jacobian(z0, engine, mechanism, drive, numerics)

    def cond(carry):
        _, f, _, k = carry
        return (_rms(f) > numerics.newton_tol) & (k < numerics.max_newton)

    def body(carry):
        z, f, jac, k = carry
        z = z - jnp.linalg.solve(jac, f)
        f, jac = _residual_and_jacobian(z, engine, mechanism, drive, numerics)
        return z, f, jac, k + 1

    z, f, jac, _ = jax.lax.while_loop(cond, body, (z0, f0, j0, 0))
    return z, jac, _rms(f)


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3))
def periodic_state(engine, mechanism, drive, numerics):
    """Scaled periodic part z* of the state at the cycle start, and the RMS residual."""
    z, _, residual = _newton(engine, mechanism, drive, numerics)
    return z, residual


def _periodic_fwd(engine, mechanism, drive, numerics):
    z, jac, residual = _newton(engine, mechanism, drive, numerics)
    return (z, residual), (z, jac, engine)


def _periodic_bwd(mechanism, drive, numerics, saved, cotangents):
    z, jac, engine = saved
    z_bar, _ = cotangents
    w = jnp.linalg.solve(jac.T, z_bar)

    def f(e):
        return _cycle_residual(
            z, e, mechanism, drive, numerics, diffrax.RecursiveCheckpointAdjoint()
        )

    _, pullback = jax.vjp(f, engine)
    return (pullback(-w)[0],)


periodic_state.defvjp(_periodic_fwd, _periodic_bwd)
