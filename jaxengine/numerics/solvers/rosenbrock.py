"""The shared core of the Rosenbrock(-W) solvers: linearisation, iteration matrix, stages.

A Rosenbrock method solves each stage of a step as a linear system with one Jacobian and
one LU factorisation per step (Hairer & Wanner, Solving ODEs II, 2nd ed., 1996, Sec.
IV.7). For y' = f(t, y), step h, the stages in the transformed variables k (eq. 7.25) are

    (I - h gamma J) k_i = h gamma (f(t0 + c_i h, y0 + sum_j a_ij k_j) + d_i h f_t)
                          + gamma sum_j C_ij k_j,

multiplied through by h gamma so that no term divides by h. `linearise` gives f, J and
f_t by forward mode, `iteration_matrix_lu` factors I - h gamma J (only its leading block:
the energy accumulators' columns are zero), `rosenbrock_stages` solves the stages of any
tableau. `rodas4.Rodas4` and `ros34pw2.Ros34PW2` are the methods on this core.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from ...physics import narrow
from .. import linalg


def linearise(field, t0, y0, active=None):
    """f(t0, y0), J = df/dy and f_t = df/dt of field(t, y), by forward mode (one vmapped
    jvp per column) over the columns `active` (static indices; None: all). The other
    columns of J are zero."""
    f0, jac, f_t, _ = linearise_along(lambda t, y, _: field(t, y), t0, y0, (), active)
    return f0, jac, f_t


def linearise_along(field, t0, y0, args, active=None, along=None):
    """`linearise` of field(t, y, args) (args a tuple of arrays), and with `along` =
    (dy (P, n), dargs: a tuple like args, each entry's tangents with a leading axis P)
    also the P directional derivatives df(t0, y0, args)[0, dy_p, dargs_p] (P, n) (None
    without `along`), all from one vmapped jvp: the P directions are P more lanes of
    the columns' batch."""
    n = y0.size
    columns = tuple(range(n)) if active is None else active
    index = jnp.asarray(columns)
    k = len(columns) + 1  # the active columns and d/dt
    extra_y, extra_args = along or (
        jnp.zeros((0, n), y0.dtype),
        tuple(jnp.zeros((0,) + jnp.shape(a), y0.dtype) for a in args),
    )
    basis_y = jnp.zeros((k, n), y0.dtype).at[jnp.arange(k - 1), index].set(1.0)
    basis_t = jnp.zeros((k + extra_y.shape[0],), y0.dtype).at[k - 1].set(1.0)
    dy = jnp.concatenate([basis_y, extra_y])
    dargs = tuple(
        jnp.concatenate([jnp.zeros((k,) + jnp.shape(a), d.dtype), d])
        for a, d in zip(args, extra_args, strict=True)
    )

    def directional(dt, dy, dargs):
        return jax.jvp(field, (t0, y0, args), (dt, dy, dargs))

    with narrow.narrowed():  # blocks of few inputs carry the tangents as J_block @ d inputs
        f0, tangents = jax.vmap(directional, out_axes=(None, 0))(basis_t, dy, dargs)
    jac = jnp.zeros((n, n), y0.dtype).at[:, index].set(tangents[: k - 1].T)
    return f0, jac, tangents[k - 1], None if along is None else tangents[k:]


def traced_once(step):
    """Decorator for a diffrax solver's `step` method: the step runs as one jitted function.

    diffrax traces a solver's step twice (the first time only for its output's structure)
    and each program that integrates traces it again; through one jitted function every
    trace after the first with the same static parts (solver, term, `narrowed()`) is found
    in jit's cache: a third less tracing for a first simulation (docs/performance.md,
    "Compile time")."""

    @functools.wraps(step)
    def wrapper(solver, terms, t0, t1, y0, args, solver_state, made_jump):
        return _jitted_step(
            step, solver, narrow.is_active(), terms, t0, t1, y0, args, solver_state, made_jump
        )

    return wrapper


@eqx.filter_jit
def _jitted_step(step, solver, narrowed_when_traced, *step_args):
    del narrowed_when_traced  # only a part of the cache key: it selects how J is traced
    return step(solver, *step_args)


class IterationFactors(NamedTuple):
    """I - hg J for a Jacobian J whose columns past the leading k are zero (the energy
    accumulators': nothing depends on them): the matrix is block lower triangular,
    [[I - hg J_aa, 0], [-hg J_ea, I]], so only its leading k x k block is factored."""

    leading: linalg.LUFactors  # of I - hg J[:k, :k]
    coupling: jax.Array  # hg J[k:, :k], (n - k, k)


def leading_size(active: tuple[int, ...] | None, n: int) -> int:
    """k where a Jacobian's computed columns `active` are 0..k-1 (`linearise`), else n."""
    if active is None or tuple(active) != tuple(range(len(active))):
        return n
    return len(active)


def iteration_matrix_lu(hg, jac, leading: int | None = None) -> IterationFactors:
    """Factors of I - hg J with partial pivoting (`linalg.lu_factor`: LAPACK for one
    system, XLA loops under vmap) of its leading `leading` x `leading` block (static;
    None: all of it); J's columns past it must be zero (`leading_size`)."""
    k = jac.shape[0] if leading is None else leading
    block = jnp.eye(k, dtype=jac.dtype) - hg * jac[:k, :k]
    return IterationFactors(linalg.lu_factor(block), hg * jac[k:, :k])


def lu_solve(factors: IterationFactors, b):
    """x with A x = b (b: (n,) or (n, m)) from `iteration_matrix_lu`'s factors of A:
    x_a = (I - hg J_aa)^-1 b_a, x_e = b_e + hg J_ea x_a.

    Not `jax.scipy.linalg.lu_solve`: that turns the pivots into the permutation at every
    call (a loop of n steps, which a vmapped sweep runs at each of a step's solves); the
    permutation here comes once with the factorisation (`linalg.lu_solve`)."""
    k = factors.coupling.shape[1]
    x_leading = linalg.lu_solve(factors.leading, b[:k])
    return jnp.concatenate([x_leading, b[k:] + factors.coupling @ x_leading])


def rosenbrock_stages(
    field, t0, y0, h, f0, jac, f_t, gamma, argument, coupling, nodes, d_ft, lu=None, leading=None
):
    """The stages of one Rosenbrock(-W) step in Hairer & Wanner's transformed variables
    (Solving ODEs II, Sec. IV.7, eq. 7.25), for i = 1..s:

        (I - h gamma J) k_i = h gamma (f(t0 + nodes_i h, y0 + argument_i @ k) + d_i h f_t)
                              + gamma coupling_i @ k,

    with J the Jacobian used (exact for a Rosenbrock method, any for a W-method), f0 =
    f(t0, y0) for the first stage and the tables as NumPy arrays (s stages = len(nodes)).
    Returns k, (s, n). The equations are multiplied through by h gamma so that nothing
    divides by h: a zero-length step (what a finished member of a vmapped batch takes)
    gives k = 0, y1 = y0 and finite derivatives, not inf/NaN that would leak into the
    batch's cotangents. lu: `iteration_matrix_lu(h gamma, jac, leading)` where the caller
    has it; leading: `leading_size` of the Jacobian's columns."""
    hg = h * gamma
    lu = iteration_matrix_lu(hg, jac, leading) if lu is None else lu
    argument, coupling = jnp.asarray(argument), jnp.asarray(coupling)
    nodes, d = jnp.asarray(nodes), jnp.asarray(d_ft)

    def stage(i, ks):
        """Stage i >= 1 (0-based) from the earlier stages' k (later rows still zero)."""
        f_i = field(t0 + nodes[i] * h, y0 + argument[i] @ ks)
        rhs = hg * (f_i + (d[i] * h) * f_t) + gamma * (coupling[i] @ ks)
        return ks.at[i].set(lu_solve(lu, rhs))

    k0 = lu_solve(lu, hg * (f0 + (d[0] * h) * f_t))
    ks = jnp.zeros((len(nodes), y0.size), y0.dtype).at[0].set(k0)
    # one traced vector field for all later stages (compile time), not one each
    return jax.lax.fori_loop(1, len(nodes), stage, ks)
