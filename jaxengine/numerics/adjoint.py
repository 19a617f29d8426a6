"""Reverse mode of a ROS34PW2 solve by its discrete adjoint, the stages recomputed in batches.

diffrax's `RecursiveCheckpointAdjoint` differentiates a solve by re-running its loop
backwards: every step is recomputed from a stored solver state and differentiated by
`jax.vjp` of the whole step, the step-size controller, error norm and loop bookkeeping
included, one step after the other. On the coupled E6 that costs ~1.8 ms a step against
the forward step's 0.46 (docs/performance.md, "Forward sensitivities and where the
transient gradient's time goes").

This module stores the accepted steps' times and states (`diffrax.SaveAt(steps=True)`)
and differentiates `rosw.Ros34PW2`'s step map with its Jacobian W, f_t and the step h
held constant, the derivative reverse mode takes through `Ros34PW2(frozen_jacobian=True)`
and the transpose of `jaxengine.numerics.sensitivity`'s tangent step. In the variables u of
`rosw` (stage i's argument z_i = y0 + a_i @ u at t_i = t0 + alpha_i h, M = I - h gamma W):

    M u_i = h gamma (f(t_i, z_i; p) + gamma_i h f_t) + gamma c_i @ u,   y1 = y0 + m @ u,

so, given the cotangent y1_bar of y1 and u_bar_i = m_i y1_bar (plus what the dense
output at save points inside the step adds), for i = s..1:

    r_i = M^-T u_bar_i,  f_bar_i = h gamma r_i,  z_bar_i = J(t_i, z_i)^T f_bar_i,
    u_bar_j += gamma c_ij r_i + a_ij z_bar_i  (j < i),
    y0_bar = y1_bar + sum_i z_bar_i,   p_bar += sum_i (df/dp)(t_i, z_i)^T f_bar_i.

Nothing in a step's recomputation depends on the cotangents, so the steps are taken in
chunks of `CHUNK`, last chunk first: a chunk's Jacobians W, stages, stage points and
the field's Jacobians J there are recomputed for all its steps at once (vmapped, forward
mode as `rodas.linearise`), the recursion above runs through the chunk from its last step
to its first as small dense matrix products, and the parameters' cotangent is one
vmapped VJP over all the chunk's stage points. Sequentially, one field VJP w.r.t. the
state costs ~6 field evaluations on the coupled E6; vmapped over a chunk the Jacobians
cost less per stage (docs/performance.md, "The discrete adjoint"). Memory: the steps'
states (max_steps, n), and per chunk CHUNK s (n, n) Jacobians.

`jax.jvp` through `solve_with_adjoint` is not defined (a custom VJP); `vmap` of it and of
its gradient is.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .diffrax_checks import diffeqsolve
from .solvers import ros34pw2 as rosw
from .solvers.rosenbrock import iteration_matrix_lu, leading_size, linearise, lu_solve

CHUNK = 128


def _step(field, args, active, t0, y0, h):
    """One ROS34PW2 step's stage points z (s, n), their times (s,), M^-1 and the field's
    Jacobians df/dy at the stage points (s, n, n)."""
    f0, jac, f_t = linearise(lambda t, y: field(t, y, args), t0, y0, active)
    lu = iteration_matrix_lu(h * rosw.GAMMA, jac, leading_size(active, y0.size))
    us = rosw.stages(lambda t, y: field(t, y, args), t0, y0, h, f0, jac, f_t, lu=lu)
    zs = y0 + jnp.asarray(rosw.STAGE_ARGUMENT) @ us
    ts = t0 + jnp.asarray(rosw.NODES) * h
    # one factorisation a step: two batched LAPACK getrf calls that XLA may run at once
    # inside the chunk loop were seen to deadlock jaxlib's batch thread pool
    m_inv = lu_solve(lu, jnp.eye(y0.size, dtype=y0.dtype))
    # the field's Jacobians at the later stage points (stage 1's point is (t0, y0))
    later = jax.vmap(lambda t, z: linearise(lambda t_, y: field(t_, y, args), t, z, active)[1])
    jacs = jnp.concatenate([jac[None], later(ts[1:], zs[1:])])
    return zs, ts, m_inv, jacs


def _solve(field, y0, args, span, save_ts, controller, max_steps, active):
    return diffeqsolve(
        diffrax.ODETerm(field),
        rosw.Ros34PW2(active=active, jacobian_age=1, frozen_jacobian=True),
        t0=0.0,
        t1=span,
        dt0=1e-3,
        y0=y0,
        args=args,
        saveat=diffrax.SaveAt(
            subs=[
                diffrax.SubSaveAt(t1=True),
                diffrax.SubSaveAt(steps=True),
                *([diffrax.SubSaveAt(ts=save_ts)] if len(save_ts) else []),
            ]
        ),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )


@eqx.filter_custom_vjp
def solve_with_adjoint(inputs, field, span, save_ts, controller, max_steps, active):
    """Solve y' = field(t, y, args) over [0, span] from y0 by ROS34PW2, (y0, args) =
    inputs, with reverse mode by the discrete adjoint (module docstring).

    Returns (ys at save_ts (len, n), y(span), accepted steps, rejected steps, result).
    save_ts is a NumPy array in [0, span); the times never move with the inputs (a start
    that does is one of args, as in `cycle.vector_field_from_start`)."""
    sol = _solve(field, *inputs, span, save_ts, controller, max_steps, active)
    return _outputs(sol)


def _outputs(sol):
    stats = sol.stats
    y1 = sol.ys[0][0]
    return (
        sol.ys[2] if len(sol.ys) > 2 else jnp.zeros((0, y1.size), y1.dtype),
        y1,
        stats["num_accepted_steps"],
        stats["num_rejected_steps"],
        sol.result,
    )


def _fwd(perturbed, inputs, field, span, save_ts, controller, max_steps, active):
    del perturbed
    sol = _solve(field, *inputs, span, save_ts, controller, max_steps, active)
    y0 = inputs[0]
    step_ts = jnp.concatenate([jnp.zeros((1,), y0.dtype), sol.ts[1]])
    step_ys = jnp.concatenate([y0[None], sol.ys[1]])
    return _outputs(sol), (step_ts, step_ys, sol.stats["num_accepted_steps"])


def _dense_cotangents(save_ts, step_ts, n_steps, ys_bar, length):
    """Cotangents of each step's start state (length, n) and stages (length, s, n)
    from those of the states interpolated at save_ts: y(theta) = y0 + sum_m theta^(m+1)
    DENSE[m] @ u over the step holding the save time."""
    ends = jnp.where(jnp.arange(step_ts.size) <= n_steps, step_ts, jnp.inf)
    k = jnp.clip(jnp.searchsorted(ends, save_ts, side="right") - 1, 0, n_steps - 1)
    h = ends[k + 1] - ends[k]
    theta = (save_ts - ends[k]) / jnp.where(h == 0, 1.0, h)
    weights = jnp.stack([theta, theta**2, theta**3], axis=-1) @ jnp.asarray(rosw.DENSE)
    y_bar = jax.ops.segment_sum(ys_bar, k, num_segments=length)
    u_bar = jax.ops.segment_sum(weights[:, :, None] * ys_bar[:, None, :], k, length)
    return y_bar, u_bar


def _bwd(
    residuals, cotangents, perturbed, inputs, field, span, save_ts, controller, max_steps, active
):
    del controller, span
    step_ts, step_ys, n_steps = residuals
    y0, args = inputs
    ys_bar, y1_bar = cotangents[0], cotangents[1]
    n = y0.size
    ys_bar = jnp.zeros((len(save_ts), n), y0.dtype) if ys_bar is None else ys_bar
    y1_bar = jnp.zeros((n,), y0.dtype) if y1_bar is None else y1_bar
    # padded to whole chunks; a step past the last is a zero step from the last one's start
    length = -(-max_steps // CHUNK) * CHUNK
    dense_y_bar, dense_u_bar = _dense_cotangents(
        jnp.asarray(save_ts), step_ts, n_steps, ys_bar, length
    )
    j = jnp.arange(length)
    last = jnp.minimum(j, n_steps - 1)
    hs = jnp.where(j < n_steps, step_ts[last + 1] - step_ts[last], 0.0)
    starts, states = step_ts[last], step_ys[last]
    a = jnp.asarray(rosw.STAGE_ARGUMENT)
    c = jnp.asarray(rosw.COUPLING)
    m = jnp.asarray(rosw.SOLUTION)
    gamma = rosw.GAMMA
    stages = len(rosw.NODES)

    def one_step(lam, step):
        """The recursion of the module docstring through one step, back to front."""
        jacs, m_inv, h, y_bar, u_dense = step

        def stage(k, carry):
            u_bar, lam_new, f_bars = carry
            i = stages - 1 - k
            r = m_inv.T @ u_bar[i]
            f_bar = (h * gamma) * r
            z_bar = jacs[i].T @ f_bar
            u_bar = u_bar + (gamma * c[i])[:, None] * r[None] + a[i][:, None] * z_bar[None]
            return u_bar, lam_new + z_bar, f_bars.at[i].set(f_bar)

        u_bar = m[:, None] * lam[None] + u_dense
        _, lam_new, f_bars = jax.lax.fori_loop(
            0, stages, stage, (u_bar, lam + y_bar, jnp.zeros_like(u_dense))
        )
        return lam_new, f_bars

    # only the arguments being differentiated get a cotangent
    args_live, args_fixed = eqx.partition(args, perturbed[1])

    def parameter_cotangent(z, t, f_bar):
        def weighted(live):
            a_ = eqx.combine(live, args_fixed)
            fs = jax.vmap(jax.vmap(lambda ti, zi: field(ti, zi, a_)))(t, z)
            return jnp.sum(fs * f_bar)

        return jax.grad(weighted)(args_live)

    def chunk(carry):
        index, lam, args_bar = carry
        first = index * CHUNK
        take = lambda x: jax.lax.dynamic_slice_in_dim(x, first, CHUNK)  # noqa: E731
        h = take(hs)
        z, t, m_inv, jacs = jax.vmap(lambda t0, y, h_: _step(field, args, active, t0, y, h_))(
            take(starts), take(states), h
        )
        lam, f_bar = jax.lax.scan(
            one_step, lam, (jacs, m_inv, h, take(dense_y_bar), take(dense_u_bar)), reverse=True
        )
        args_bar = jax.tree.map(jnp.add, args_bar, parameter_cotangent(z, t, f_bar))
        return index - 1, lam, args_bar

    n_chunks = (n_steps + CHUNK - 1) // CHUNK
    args_zero = jax.tree.map(jnp.zeros_like, args_live)
    _, lam, args_bar = jax.lax.while_loop(
        lambda carry: carry[0] >= 0, chunk, (n_chunks - 1, y1_bar, args_zero)
    )
    return lam, args_bar


solve_with_adjoint.def_fwd(_fwd)
solve_with_adjoint.def_bwd(_bwd)
