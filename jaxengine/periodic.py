"""Periodic steady state by single shooting on one cycle, differentiated implicitly.

With the crank angle as independent variable the period is exactly 4 pi, so the orbit
is a root of F(z) = Phi(z) - z, Phi the one-cycle map of the periodic part of the state
(coordinates, rates and first-order film states, scaled to order one).

The root is found by Broyden's ("good") method started from B = -I, i.e. from the
fixed-point iteration z <- Phi(z): the first `warmup_cycles` steps are plain transient
cycles from rest, after which rank-one updates of B learn the few slowly decaying
directions of the map. On the E6 model one Floquet multiplier is ~0.5 (the crank speed
under the governor) and all the others are below 1e-3, so Broyden needs a handful of
cycles and no Jacobian: the primal cost is one solve per iteration, and the cycle run
from the converged z is itself the kept cycle (no extra solve).

The derivative follows from the implicit function theorem. With z* the orbit and
ys = G(z*, p) the saved states of the kept cycle, a cotangent (zbar, ysbar) pulls back to

    pbar = G_p^T ysbar + F_p^T lam,   F_z^T lam = -(zbar + G_z^T ysbar),

written as a `custom_vjp`, so `jax.grad` of any cycle quantity is the gradient of the
*periodic* state, not of a truncated transient. F_z and G_z come from one forward-mode
pass through the kept cycle (a tangent per component of z, `diffrax.ForwardMode`); the
p-terms from one reverse-mode pass (`diffrax.RecursiveCheckpointAdjoint`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import diffrax
import jax
import jax.numpy as jnp

from .simulate import initial_state, integrate_cycle, setup

_MAX_STEP_RATIO = 10.0  # largest Broyden step, in fixed-point steps (RMS)


class Orbit(NamedTuple):
    """The periodic orbit and the kept cycle run from it."""

    z: jax.Array  # scaled periodic part of the state at the cycle start
    ys: jax.Array  # saved states of the cycle from z: the n_save grid, then the final one
    residual: jax.Array  # RMS of F(z) on the scaled state
    result: diffrax.RESULTS  # solver outcome of that cycle
    accepted_steps: jax.Array
    rejected_steps: jax.Array
    iterations: jax.Array  # cycles integrated to find the orbit (incl. the warm-up)


def _cycle(z, engine, mechanism, drive, numerics, adjoint):
    """One cycle from the periodic part z: (saved states ys, F(z) = Phi(z) - z, solution)."""
    model, layout = setup(engine, mechanism, drive)
    y0 = layout.with_periodic_part(initial_state(engine, layout), z)
    sol = integrate_cycle(engine, model, layout, numerics, y0, save_grid=True, adjoint=adjoint)
    return sol.ys, layout.periodic_part(sol.ys[-1]) - z, sol


def _rms(x):
    return jnp.sqrt(jnp.mean(x**2))


def _broyden(engine, mechanism, drive, numerics) -> Orbit:
    """Broyden iterations on F(z) = 0 from the transient start (see the module docstring)."""
    engine = jax.lax.stop_gradient(engine)
    _, layout = setup(engine, mechanism, drive)
    adjoint = diffrax.RecursiveCheckpointAdjoint()

    def run(z):
        ys, f, sol = _cycle(z, engine, mechanism, drive, numerics, adjoint)
        ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(f))
        stats = sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"]
        return ys, jnp.where(ok, f, jnp.inf), sol.result, stats

    z0 = layout.periodic_part(initial_state(engine, layout))
    b0 = -jnp.eye(z0.shape[0], dtype=z0.dtype)

    def cond(carry):
        k, _, f, *_ = carry
        iterate = (_rms(f) > numerics.newton_tol) & jnp.all(jnp.isfinite(f))
        return (k == 0) | (iterate & (k < numerics.max_newton))

    def body(carry):
        # k = 0 is the warm-up cycle from rest: f = 0 there, so the step is zero. Running it
        # inside the loop keeps a single traced copy of the cycle (compile time).
        k, z, f, b, *_ = carry
        step = -jnp.linalg.solve(b, f)
        # a Newton step is f / (1 - mu) along a mode of multiplier mu: more than ten
        # fixed-point steps means B is nearly singular there, so cap it
        cap = _MAX_STEP_RATIO * _rms(f) / jnp.maximum(_rms(step), 1e-300)
        step = step * jnp.minimum(1.0, cap)
        z_new = z + step
        ys, f_new, result, (n_acc, n_rej) = run(z_new)
        update = jnp.outer(f_new - f - b @ step, step) / jnp.maximum(jnp.dot(step, step), 1e-300)
        learn = (k > numerics.warmup_cycles) & jnp.all(jnp.isfinite(update))
        b = jnp.where(learn, b + update, b)
        return k + 1, z_new, f_new, b, ys, result, n_acc, n_rej

    ys_shape, _, _, steps_shape = jax.eval_shape(run, z0)
    zeros = lambda s: jnp.zeros(s.shape, s.dtype)  # noqa: E731
    carry = (0, z0, jnp.zeros_like(z0), b0, zeros(ys_shape), diffrax.RESULTS.successful)
    carry += tuple(zeros(s) for s in steps_shape)
    k, z, f, _, ys, result, n_acc, n_rej = jax.lax.while_loop(cond, body, carry)
    return Orbit(z, ys, _rms(f), result, n_acc, n_rej, k)


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3))
def periodic_orbit(engine, mechanism, drive, numerics) -> Orbit:
    """The periodic orbit of the engine and its kept cycle (implicitly differentiable)."""
    return _broyden(engine, mechanism, drive, numerics)


def _orbit_fwd(engine, mechanism, drive, numerics):
    orbit = _broyden(engine, mechanism, drive, numerics)

    def saved_and_residual(z):
        ys, f, _ = _cycle(z, engine, mechanism, drive, numerics, diffrax.ForwardMode())
        return ys, f

    basis = jnp.eye(orbit.z.shape[0], dtype=orbit.z.dtype)
    ys_dz, f_dz = jax.vmap(lambda v: jax.jvp(saved_and_residual, (orbit.z,), (v,))[1])(basis)
    return orbit, (orbit.z, ys_dz, f_dz, engine)


def _orbit_bwd(mechanism, drive, numerics, saved, cotangent):
    z, ys_dz, f_dz, engine = saved
    z_bar, ys_bar = cotangent.z, cotangent.ys
    jacobian = f_dz.T  # dF_i/dz_j: row j of f_dz is the tangent of F along e_j
    z_total = z_bar + jnp.tensordot(ys_dz, ys_bar, axes=ys_bar.ndim)  # zbar + G_z^T ysbar
    lam = jnp.linalg.solve(jacobian.T, -z_total)

    def saved_and_residual(e):
        ys, f, _ = _cycle(z, e, mechanism, drive, numerics, diffrax.RecursiveCheckpointAdjoint())
        return ys, f

    _, pullback = jax.vjp(saved_and_residual, engine)
    return (pullback((ys_bar, lam))[0],)


periodic_orbit.defvjp(_orbit_fwd, _orbit_bwd)
