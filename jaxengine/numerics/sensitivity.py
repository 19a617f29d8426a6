"""Forward sensitivities of a solve by ROS34PW2, carried beside the state step by step.

`jax.jvp` or `jax.jacfwd` through `diffrax.diffeqsolve` (`diffrax.ForwardMode`) pushes
every tangent through all of the solver's machinery: the step-size controller, the
error norm, the dense output, the loop's bookkeeping. Only the stages need them. This
solver integrates the pair (y, S), S the (P, n) derivatives of the state along P
directions of the inputs (the start state and the vector field's arguments), and
differentiates only the stages of each step:

    (I - h gamma W) dU_i = h gamma df(t_i, z_i; args)[dZ_i, d args] + gamma sum_j c_ij dU_j,
    dZ_i = S + sum_j a_ij dU_j,   S1 = S + m @ dU,

the derivative of `rosw.Ros34PW2`'s step (module docstring there) with its Jacobian W,
f_t and the step h held constant, i.e. exactly what reverse or forward mode through
`Ros34PW2(frozen_jacobian=True)` differentiates (a W-method step of the variational
equation, consistent to order 3).

The step-size controller watches the error estimates of both, y and S (`pair_norm`), as
CVODES does with its sensitivities' error control: the tangents' W-method step is stable
only while W is close to the Jacobian along the step, and where the vector field's
Jacobian changes by orders of magnitude within a step (the ring film pinned on its
asperities at firing TDC, docs/validation.md) a step the state accepts can multiply the
tangents by a huge factor. Watching y alone (`tangent_weight=0`, what
`diffrax.PIDController` does under differentiation) takes exactly the steps of the
primal solve, and was measured to give periodic slopes of 1e57 J/m at 1200 rpm
(docs/performance.md, "Error control on the tangents").

The vector field's arguments get their tangents from `args = (field_args,
args_tangents)`: `args_tangents` is a tuple with one entry per leaf of field_args
(`jax.tree.leaves` order): that leaf's tangents with a leading axis of P, or None for a
leaf along which nothing moves (`live_outputs` finds them). The term's vector field takes
and returns pairs, vf(t, (y, S), (field_args, args_tangents)) = (f(t, y; field_args),
zeros like S) (`pair_field` builds it from f(t, y, field_args)); the solver calls it with
S and args_tangents None. Solving from t = 0 keeps the times free of the inputs: a start
time that moves with them (a cycle starts at its TDC, which moves with the design) is
one of the field's arguments, f(t, y; args) = g(t0(args) + t, y).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jax.extend import core as jcore

from ..physics.narrow import narrowed
from .diffrax_checks import diffeqsolve
from .solvers import ros34pw2 as rosw
from .solvers.rosenbrock import leading_size, linearise_along, traced_once


class SensitivityInterpolation(diffrax.AbstractLocalInterpolation):
    """ROS34PW2's order-3 dense output of the pair (y, S) over one step [t0, t1]."""

    t0: jax.Array
    t1: jax.Array
    y0: tuple  # (y, S) at t0
    q: tuple  # (DENSE @ u, DENSE @ dU): coefficients of theta, theta^2, theta^3

    def _at(self, t):
        span = self.t1 - self.t0
        theta = (t - self.t0) / jnp.where(span == 0, 1.0, span)
        return jax.tree.map(
            lambda y0, q: y0 + theta * (q[0] + theta * (q[1] + theta * q[2])), self.y0, self.q
        )

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is None:
            return self._at(t0)
        return jax.tree.map(lambda a, b: b - a, self._at(t0), self._at(t1))


class Ros34PW2Sensitivity(diffrax.AbstractAdaptiveSolver):
    """ROS34PW2 on the pair (y, S) (module docstring); y a 1-D array, S (P, y.size).

    Attributes:
        active: static indices of the state components the vector field depends on
            (as `rosw.Ros34PW2.active`; None: all).
        tangent_weight: the tangents' error estimate counts times this in the step's
            error (`pair_norm`): 1 holds them to the state's tolerance, less to a looser
            one (tolerance / weight), 0 leaves them out (the primal's steps).
    """

    active: tuple[int, ...] | None = eqx.field(static=True, default=None)
    tangent_weight: float = eqx.field(static=True, default=1.0)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., SensitivityInterpolation]] = SensitivityInterpolation

    def order(self, terms):
        return 3

    def error_order(self, terms):
        return 3

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        raise NotImplementedError("Ros34PW2Sensitivity chooses no initial step (give dt0)")

    @traced_once
    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        y, s = y0
        field_args, args_tangents = args
        h = t1 - t0

        def field(t, y, a):
            return terms.vf(t, (y, None), (a, None))[0]

        leaves, treedef = jax.tree.flatten(field_args)
        live = tuple(i for i, d in enumerate(args_tangents) if d is not None)

        def with_live(values):
            full = list(leaves)
            for i, v in zip(live, values, strict=True):
                full[i] = v
            return jax.tree.unflatten(treedef, full)

        live_values = tuple(leaves[i] for i in live)
        live_tangents = tuple(args_tangents[i] for i in live)
        # J, f_t and the first stage's tangents df(t0, y)[S, d args] from one vmapped
        # jvp; the stages' jvp below then takes f0's tangents as given
        f0, jac, f_t, df0 = linearise_along(
            lambda t, z, values: field(t, z, with_live(values)),
            t0,
            y,
            live_values,
            self.active,
            along=(s, live_tangents),
        )

        k = leading_size(self.active, y.size)

        def stages(y, live_values, f0):
            a = with_live(live_values)
            return rosw.stages(lambda t, z: field(t, z, a), t0, y, h, f0, jac, f_t, leading=k)

        def along(ds, da, df0):
            return jax.jvp(stages, (y, live_values, f0), (ds, da, df0))

        with narrowed():  # the skirt block takes the P tangents through its few inputs
            us, dus = jax.vmap(along, out_axes=(None, 0))(s, live_tangents, df0)
        solution, dense = jnp.asarray(rosw.SOLUTION), jnp.asarray(rosw.DENSE)
        y1 = y + solution @ us
        s1 = s + jnp.einsum("i,pin->pn", solution, dus)
        error = jnp.asarray(rosw.ERROR)
        s_error = self.tangent_weight * jnp.einsum("i,pin->pn", error, dus)
        y_error = (error @ us, s_error)
        q = (dense @ us, jnp.einsum("mi,pin->mpn", dense, dus))
        return (y1, s1), y_error, dict(y0=(y, s), q=q), None, diffrax.RESULTS.successful


def pair_field(f):
    """The term's vector field on pairs (module docstring) from f(t, y, field_args)."""

    def vf(t, pair, args):
        return f(t, pair[0], args[0]), jax.tree.map(jnp.zeros_like, pair[1])

    return vf


def pair_norm(error) -> jax.Array:
    """The larger of the RMS norms of the state's and the tangents' parts of a (y, S)
    error, each already scaled by atol + rtol |.| elementwise (diffrax's controller): a
    step must resolve both."""
    y_error, s_error = error
    if s_error.size == 0:
        return optx.rms_norm(y_error)
    return jnp.maximum(optx.rms_norm(y_error), optx.rms_norm(s_error))


def live_outputs(fn, *args) -> tuple[bool, ...]:
    """For each leaf of fn(*args), in `jax.tree.leaves` order, whether it is a float array
    that depends on the arguments: read off fn's jaxpr when traced (static), so that the
    arguments' tangents skip the leaves that cannot move (the engine's other data)."""
    closed = jax.make_jaxpr(fn)(*args)
    moving = set(closed.jaxpr.invars)
    for eqn in closed.jaxpr.eqns:
        if any(not isinstance(v, jcore.Literal) and v in moving for v in eqn.invars):
            moving.update(eqn.outvars)
    return tuple(
        not isinstance(v, jcore.Literal)
        and v in moving
        and jnp.issubdtype(v.aval.dtype, jnp.inexact)
        for v in closed.jaxpr.outvars
    )


def solve_with_sensitivities(
    field,
    build,
    inputs,
    directions,
    *,
    span,
    save_ts,
    controller,
    max_steps,
    active,
    dt0=1e-3,
    tangent_weight=1.0,
):
    """Integrate y' = field(t, y, field_args) over [0, span] from build(inputs) = (y0,
    field_args) with the derivatives of the solution along `directions` (a pytree like
    inputs with a leading axis of P directions).

    Returns (ys, dys, solution): ys (len(save_ts) + 1, n) the states at save_ts (None:
    none) and at span, dys (P, len(save_ts) + 1, n) their derivatives, and the diffrax
    Solution (for its result and step counts). `controller` is a
    `diffrax.PIDController`; its norm is replaced by `pair_norm`, in which the tangents'
    error counts times `tangent_weight` (`Ros34PW2Sensitivity`). Its atol applies to S
    as to y: give directions that move y by order-one amounts."""
    (y0, field_args), (dy0, d_args) = jax.vmap(
        lambda d: jax.jvp(build, (inputs,), (d,)), out_axes=(None, 0)
    )(directions)
    moving = live_outputs(lambda i: build(i)[1], inputs)
    args_tangents = tuple(
        d if m else None for d, m in zip(jax.tree.leaves(d_args), moving, strict=True)
    )
    sol = diffeqsolve(
        diffrax.ODETerm(pair_field(field)),
        Ros34PW2Sensitivity(active=active, tangent_weight=tangent_weight),
        t0=0.0,
        t1=span,
        dt0=dt0,
        y0=(y0, dy0),
        args=(field_args, args_tangents),
        saveat=diffrax.SaveAt(t1=True) if save_ts is None else diffrax.SaveAt(ts=save_ts, t1=True),
        stepsize_controller=eqx.tree_at(lambda c: c.norm, controller, pair_norm),
        max_steps=max_steps,
        adjoint=diffrax.ForwardMode(),
        throw=False,
    )
    ys, dys = sol.ys
    return ys, jnp.swapaxes(dys, 0, 1), sol
