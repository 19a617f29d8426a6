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
*periodic* state, not of a truncated transient. F_z, G_z, F_p and G_p all come from one
forward pass through the kept cycle that carries tangents: one per component of z and
one per scalar of each engine parameter being differentiated (the custom_vjp's
`symbolic_zeros` tells which), so a gradient with respect to k parameters costs n_z + k
tangents and no reverse pass through the solver. By default (`Numerics.tangent_pass`
"sensitivity", whatever solver found the orbit) that pass is
`sensitivity.solve_with_sensitivities`: ROS34PW2 steps that differentiate only their
stages, with the tangents' error estimate in the step control. "forward_mode" is
`jax.jvp` through the primal solver (`diffrax.ForwardMode`). Measured in
docs/performance.md ("Forward sensitivities", "Error control on the tangents").

Why the tangents' error must be controlled: near firing TDC at low speed the ring film
rides on its asperities, where the film-rate law is extremely stiff and curved (its second
directional derivative along the 1200 rpm / 20 N m orbit peaks at 4.6e12x its cycle
median), and the Jacobian changes by orders of magnitude within a step. A step the state
accepts can then wreck the tangents: Rodas4's carry a term in that curvature times the
step; ROS34PW2's, which hold the step's Jacobian constant, are a W-method step of the
variational equation, stable only while that Jacobian is close to the one along the step.
With the step control on the state alone the offset study's slope d(friction)/d(crank
offset) at 1200 rpm came out -3316 J/m at 40.001 N m and 2.9e57 J/m at 40 N m (ROS34PW2's
tangents from Rodas4's orbit at 1 and 0.1x the tolerance), -21.49 J/m at their
neighbours; with the control on the tangents too, -21.489 J/m at all of them. The
"sensitivity" pass runs at the primal tolerance (`TANGENT_TOL_RATIO`; 3x with an elastic
body, `ELASTIC_SENSITIVITY_TOL_RATIO`), the tangents held
to it divided by `TANGENT_WEIGHT` (100x looser: they feed a gradient, and the bad steps
miss by orders of magnitude); "forward_mode" has no control on its tangents and runs
100x tighter than the primal cycle, with more steps allowed, which makes a bad step rarer
but does not exclude one (docs/validation.md, "Wrong gradients at 1200
rpm": the slope at 1200 / 20 N m was 5.7e5 J/m with Rodas4's tangents at rtol 1e-6, -21.71
J/m at 1e-8).

Why forward mode for the p-terms, not a reverse pass (`diffrax.RecursiveCheckpointAdjoint`)
as before: a reverse pass has no tolerance of its own to tighten, and its result depends
on how many checkpoints it keeps, which the exact adjoint of the discrete solve would not
(one cycle from the 1200 / 20 orbit: -22.7995 J/m with the default checkpoints, -22.8022
with every step stored; from the orbit perturbed by 1e-7, 8.9e12 and -22.62 J/m, against
-22.80 by forward mode and by central differences); docs/validation.md, "Wrong
gradients at 1200 rpm".
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jax.custom_derivatives import (
    CustomVJPPrimal,
    SymbolicZero,
    custom_vjp_primal_tree_values,
)

from ..design.params import Engine
from ..physics.narrow import narrowed
from . import linalg
from .cycle import (
    CYCLE,
    Numerics,
    cycle_start,
    initial_state,
    integrate_cycle,
    save_offsets,
    setup,
    step_controller,
    tangent_pass_of,
    vector_field_from_start,
)
from .sensitivity import solve_with_sensitivities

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


def _cycle(z, engine, prepared, layout, numerics, adjoint):
    """One cycle from the periodic part z: (saved states ys, F(z) = Phi(z) - z, solution).

    `prepared, layout = setup(engine, ...)`, built by the caller once per orbit search: the
    elastic bodies' modal reduction (0.3 s for crank + rod) need not be redone per cycle."""
    y0 = layout.with_periodic_part(initial_state(engine, layout), z)
    sol = integrate_cycle(engine, prepared, layout, numerics, y0, save_grid=True, adjoint=adjoint)
    return sol.ys, layout.periodic_part(sol.ys[-1]) - z, sol


def _rms(x):
    return jnp.sqrt(jnp.mean(x**2))


def find_orbit(engine, mechanism, drive, numerics, start=None) -> Orbit:
    """The periodic orbit and its kept cycle by Broyden iterations on F(z) = 0 from the
    transient start (see the module docstring), or from the periodic part `start` (the
    orbit z of a nearby design: no warm-up, the first cycle evaluates F(start); from rest
    when any entry of it is not finite, so one program serves both); not differentiated
    (on stop_gradient(engine)); `implicit_orbit` gives it its derivative.

    B restarts from -I with a start: the previous search's B, tried as well, took more
    cycles (docs/performance.md, "Orbit searches from a nearby design")."""
    engine, start = jax.lax.stop_gradient((engine, start))
    prepared, layout = setup(engine, mechanism, drive)
    adjoint = diffrax.RecursiveCheckpointAdjoint()

    def run(z):
        ys, f, sol = _cycle(z, engine, prepared, layout, numerics, adjoint)
        ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(f))
        stats = sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"]
        return ys, jnp.where(ok, f, jnp.inf), sol.result, stats

    z0 = layout.periodic_part(initial_state(engine, layout))
    b0 = -jnp.eye(z0.shape[0], dtype=z0.dtype)
    warmup_cycles = numerics.warmup_cycles
    if start is not None:  # a non-finite start (a failed run's) searches from rest
        use = jnp.all(jnp.isfinite(start))
        z0 = jnp.where(use, start, z0)
        warmup_cycles = jnp.where(use, 0, warmup_cycles)

    def cond(carry):
        k, _, f, *_ = carry
        iterate = (_rms(f) > numerics.newton_tol) & jnp.all(jnp.isfinite(f))
        return (k == 0) | (iterate & (k < numerics.max_newton))

    def body(carry):
        # k = 0 is the warm-up cycle from rest: f = 0 there, so the step is zero. Running it
        # inside the loop keeps a single traced copy of the cycle (compile time).
        k, z, f, b, *_ = carry
        step = -linalg.solve(b, f)
        # a Newton step is f / (1 - mu) along a mode of multiplier mu: more than ten
        # fixed-point steps means B is nearly singular there, so cap it
        cap = _MAX_STEP_RATIO * _rms(f) / jnp.maximum(_rms(step), 1e-300)
        step = step * jnp.minimum(1.0, cap)
        z_new = z + step
        ys, f_new, result, (n_acc, n_rej) = run(z_new)
        update = jnp.outer(f_new - f - b @ step, step) / jnp.maximum(jnp.dot(step, step), 1e-300)
        learn = (k > warmup_cycles) & jnp.all(jnp.isfinite(update))
        b = jnp.where(learn, b + update, b)
        return k + 1, z_new, f_new, b, ys, result, n_acc, n_rej

    ys_shape, _, _, steps_shape = jax.eval_shape(run, z0)
    zeros = lambda s: jnp.zeros(s.shape, s.dtype)  # noqa: E731
    carry = (0, z0, jnp.zeros_like(z0), b0, zeros(ys_shape), diffrax.RESULTS.successful)
    carry += tuple(zeros(s) for s in steps_shape)
    k, z, f, _, ys, result, n_acc, n_rej = jax.lax.while_loop(cond, body, carry)
    return Orbit(z, ys, _rms(f), result, n_acc, n_rej, k)


TANGENT_STEP_FACTOR = 4  # steps of Rodas4 grow as tol^(-1/4): 100x tighter, ~3.2x steps


# The tangent pass's tolerance over the primal one (module docstring): "forward_mode"
# watches the state alone and needs the margin; "sensitivity" controls its tangents' error.
TANGENT_TOL_RATIO = {"forward_mode": 1e-2, "sensitivity": 1.0}
# The "sensitivity" pass's ratio with an elastic crank or rod: its modal states' tangents
# make the pass 3.1-3.7x the periodic solve at 1 and 2.3-2.5x at 3, the slopes as
# accurate (docs/performance.md, "The tangent pass's tolerance"; 1200 rpm scan clean at 3).
ELASTIC_SENSITIVITY_TOL_RATIO = 3.0
# The sensitivity pass's `solve_with_sensitivities(tangent_weight=)`: the tangents held to
# 100x the state's tolerance (docs/performance.md, "Error control on the tangents").
TANGENT_WEIGHT = 1e-2


def default_tangent_tol_ratio(numerics: Numerics, mechanism) -> float:
    """The tangent pass's tolerance over the primal one when `Numerics.tangent_tol_ratio`
    is None: `TANGENT_TOL_RATIO` of the pass (`cycle.tangent_pass_of`), and
    `ELASTIC_SENSITIVITY_TOL_RATIO` for the "sensitivity" pass of a mechanism with an
    elastic crank or rod."""
    tangent_pass = tangent_pass_of(numerics)
    elastic = mechanism.crank_modes > 0 or mechanism.elastic_rod
    if elastic and tangent_pass == "sensitivity":
        return ELASTIC_SENSITIVITY_TOL_RATIO
    return TANGENT_TOL_RATIO[tangent_pass]


def tangent_numerics(numerics: Numerics, mechanism) -> Numerics:
    """The solver settings of the tangent pass: tolerances times `tangent_tol_ratio`
    (None: `default_tangent_tol_ratio`)."""
    ratio = numerics.tangent_tol_ratio
    if ratio is None:
        ratio = default_tangent_tol_ratio(numerics, mechanism)
    return dataclasses.replace(
        numerics,
        rtol=max(numerics.rtol * ratio, 1e-12),
        atol=max(numerics.atol * ratio, 1e-12),
        max_steps=numerics.max_steps * TANGENT_STEP_FACTOR,
    )


class _Tangents(eqx.Module):
    """Residuals of `implicit_orbit`'s forward rule: the tangents of the kept cycle."""

    z: jax.Array  # the orbit
    ys_dz: jax.Array  # (n_z, *ys.shape): d ys / d z_j
    f_dz: jax.Array  # (n_z, n_z): d F / d z_j
    ys_dp: jax.Array  # (n_p, *ys.shape): d ys / d p_k over the differentiated scalars
    f_dp: jax.Array  # (n_p, n_z)
    zero_engine: Engine  # zeros shaped like the engine: the cotangent of the others
    active: tuple[int, ...] = eqx.field(static=True)  # leaves being differentiated


def _spliced(leaves, treedef, active, flat):
    """The pytree of `leaves` with leaves `active` (indices) taken in turn from the flat
    vector `flat` (each reshaped to its leaf's shape)."""
    new, offset = list(leaves), 0
    for i in active:
        size = jnp.size(leaves[i])
        new[i] = flat[offset : offset + size].reshape(jnp.shape(leaves[i]))
        offset += size
    return jax.tree.unflatten(treedef, new)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def implicit_orbit(engine, orbit: Orbit, mechanism, drive, numerics) -> Orbit:
    """`orbit` (`find_orbit` of this engine), differentiable with respect to the engine by
    the implicit function theorem (module docstring): the identity on the orbit, whose
    forward rule runs only the tangent pass through the kept cycle. The search is not in
    the differentiated program, so a gradient's program does not compile it again (the
    forward run's program is reused)."""
    return orbit


def _orbit_fwd(engine, orbit, mechanism, drive, numerics):
    is_record = lambda x: isinstance(x, CustomVJPPrimal)  # noqa: E731
    records = jax.tree.leaves(engine, is_leaf=is_record)
    engine = custom_vjp_primal_tree_values(engine)
    orbit = custom_vjp_primal_tree_values(orbit)
    leaves, treedef = jax.tree.flatten(engine)
    active = tuple(i for i, r in enumerate(records) if r.perturbed)

    tight = tangent_numerics(numerics, mechanism)
    p = jnp.concatenate([jnp.ravel(leaves[i]) for i in active] + [jnp.zeros(0)])
    n_z = orbit.z.shape[0]
    basis = jnp.eye(n_z + p.shape[0], dtype=orbit.z.dtype)
    if tangent_pass_of(numerics) == "sensitivity":
        ys_d, f_d = _sensitivities(
            leaves, treedef, active, mechanism, drive, tight, orbit.z, p, basis
        )
    else:

        def saved_and_residual(z, p):
            e = _spliced(leaves, treedef, active, p)  # the differentiated leaves from p
            prepared, layout = setup(e, mechanism, drive)
            ys, f, _ = _cycle(z, e, prepared, layout, tight, diffrax.ForwardMode())
            return ys, f

        # Forward mode only: the narrow blocks (the skirt law) take their n_z + n_p tangents
        # through their few live inputs' Jacobian (narrow.py), in every stage.
        with narrowed():
            ys_d, f_d = jax.vmap(
                lambda v: jax.jvp(saved_and_residual, (orbit.z, p), (v[:n_z], v[n_z:]))[1]
            )(basis)
    zero_engine = jax.tree.map(jnp.zeros_like, engine)
    saved = _Tangents(orbit.z, ys_d[:n_z], f_d[:n_z], ys_d[n_z:], f_d[n_z:], zero_engine, active)
    return orbit, saved


def _sensitivities(leaves, treedef, active, mechanism, drive, numerics, z, p, basis):
    """(d ys / d v, d F / d v) along v, the rows of basis over (z, p) (z first), by
    `sensitivity.solve_with_sensitivities`: ROS34PW2 steps carrying the tangents, their
    error controlled with the state's, the cycle's crank angle counted from its start
    (which moves with the TDC). The solve takes the parameter directions scaled by |p|
    (1 where p = 0), so that the tangents' tolerance is relative whatever the unit. NaN
    where the pass fails (a gradient must not come out finite and wrong)."""
    n_z = z.shape[0]
    scale = jnp.concatenate([jnp.ones(n_z, p.dtype), jnp.where(p == 0, 1.0, jnp.abs(p))])
    scaled = basis * scale[:, None]  # the rows along z unchanged

    def build(inputs):
        z, p = inputs
        e = _spliced(leaves, treedef, active, p)
        prepared, layout = setup(e, mechanism, drive)
        y0 = layout.with_periodic_part(initial_state(e, layout), z)
        return y0, (e, prepared, layout, cycle_start(e))

    layout = jax.eval_shape(
        lambda: setup(_spliced(leaves, treedef, active, p), mechanism, drive)[1]
    )
    _, dys, sol = solve_with_sensitivities(
        vector_field_from_start,
        build,
        (z, p),
        (scaled[:, :n_z], scaled[:, n_z:]),
        span=CYCLE,
        save_ts=save_offsets(numerics),
        controller=step_controller(numerics),
        max_steps=numerics.max_steps,
        active=tuple(range(1 + layout.n_periodic)),
        tangent_weight=TANGENT_WEIGHT,
    )
    d_f = jax.vmap(layout.periodic_part)(dys[:, -1]) - scaled[:, :n_z]
    dys, d_f = dys / scale[:, None, None], d_f / scale[:, None]
    ok = sol.result == diffrax.RESULTS.successful
    return jnp.where(ok, dys, jnp.nan), jnp.where(ok, d_f, jnp.nan)


def _dense(cotangent, like):
    return jnp.zeros_like(like) if isinstance(cotangent, SymbolicZero) else cotangent


def _orbit_bwd(mechanism, drive, numerics, saved, cotangent):
    z_bar = _dense(cotangent.z, saved.z)
    ys_bar = _dense(cotangent.ys, saved.ys_dz[0])
    jacobian = saved.f_dz.T  # dF_i/dz_j: row j of f_dz is the tangent of F along e_j
    z_total = z_bar + jnp.tensordot(saved.ys_dz, ys_bar, axes=ys_bar.ndim)  # zbar + G_z^T ysbar
    lam = linalg.solve(jacobian.T, -z_total)
    p_bar = jnp.tensordot(saved.ys_dp, ys_bar, axes=ys_bar.ndim) + saved.f_dp @ lam
    leaves, treedef = jax.tree.flatten(saved.zero_engine)
    return _spliced(leaves, treedef, saved.active, p_bar), None  # orbit: no cotangent


implicit_orbit.defvjp(_orbit_fwd, _orbit_bwd, symbolic_zeros=True)
