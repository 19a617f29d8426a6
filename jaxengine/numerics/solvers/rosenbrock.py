"""Rodas4: a linearly implicit (Rosenbrock) stiff solver for diffrax.

Why not diffrax's implicit Runge–Kutta solvers: Kvaerno5 with Newton recomputes the
Jacobian at every Newton iteration of every stage (~18 Jacobians a step on the coupled
E6, docs/performance.md), and with the chord method (one Jacobian a step) the iteration
diverges whenever a film's stiffness (~1/h^3) changes within a step, so the step is
rejected and cut fivefold. A Rosenbrock method solves the stages as linear systems with
one Jacobian and one LU factorisation per step: a fixed amount of work per step, no
convergence failures, and under `vmap` no member waits for another's Newton iterations.

The method is RODAS4 of Hairer & Wanner (Solving ODEs II, 2nd ed., 1996, Sec. IV.7;
coefficients of their code rodas.f, METH=1): 6 stages, order 4 with an embedded order-3
solution, L-stable and stiffly accurate, with a stiffly accurate order-3 dense output.
For y' = f(t, y), step h, E = I/(h gamma) - J with J = df/dy and f_t = df/dt at (t0, y0):

    E k_i = f(t0 + c_i h, y0 + sum_j a_ij k_j) + d_i h f_t + sum_j (C_ij / h) k_j,
    y6 = y5 + k5,   y1 = y6 + k6,   error estimate k6,

solved multiplied through by h gamma, (I - h gamma J) k_i = h gamma (...), so that no
term divides by h.

Order and dense output are checked against closed forms in tests/test_rodas.py.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ClassVar, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ...physics import narrow
from .. import linalg

GAMMA = 0.25
# Stage abscissae c_i and the f_t coefficients d_i (stages 5 and 6 sit at t0 + h, d = 0).
C_NODES = (0.0, 0.386, 0.21, 0.63, 1.0, 1.0)
D_FT = (0.25, -0.1043, 0.1035, -0.0362000000000000023, 0.0, 0.0)
# a_ij: stage i's argument y0 + sum_j a_ij k_j (i = 2..5; stage 6 is y5's argument + k5).
A = (
    (),
    (1.544,),
    (0.9466785280815826, 0.2557011698983284),
    (3.314825187068521, 2.896124015972201, 0.9986419139977817),
    (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950),
)
# C_ij: coupling of earlier stages into stage i's right-hand side (i = 2..6).
C = (
    (),
    (-5.6688,),
    (-2.430093356833875, -0.2063599157091915),
    (-0.1073529058151375, -9.594562251023355, -20.47028614809616),
    (7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160),
    (
        8.083246795921522,
        -7.981132988064893,
        -31.52159432874371,
        16.31930543123136,
        -6.058818238834054,
    ),
)
# Dense output: y(theta) = (1 - theta) y0 + theta (y1 + (1 - theta)(q1 + theta q2)),
# q_m = sum_j H[m][j] k_j (j = 1..5).
H = (
    (
        10.12623508344586,
        -7.487995877610167,
        -34.80091861555747,
        -7.992771707568823,
        1.025137723295662,
    ),
    (
        -0.6762803392801253,
        6.087714651680015,
        16.43084320892478,
        24.76722511418386,
        -6.594389125716872,
    ),
)


def _lower_triangular(rows, shape):
    out = np.zeros(shape)
    for i, row in enumerate(rows):
        out[i, : len(row)] = row
    return out


# Stage i's argument is y0 + _STAGE_ARGUMENT[i] @ k; stage 6's is stage 5's plus k5.
_STAGE_ARGUMENT = _lower_triangular(A + (A[4] + (1.0,),), (6, 6))
_COUPLING = _lower_triangular(C, (6, 6))
_DENSE = _lower_triangular(H, (2, 6))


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
    "Compile time (session 19)")."""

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


class RodasInterpolation(diffrax.AbstractLocalInterpolation):
    """Rodas4's stiffly accurate order-3 dense output over one step [t0, t1]."""

    t0: jax.Array
    t1: jax.Array
    y0: jax.Array
    y1: jax.Array
    q: jax.Array  # (2, ...) the dense-output combinations q1, q2 of the stages

    def _at(self, t):
        # a zero-length step (a finished member of a vmapped batch) must stay finite:
        # its NaN would reach the batch's cotangents through the masked branch
        span = self.t1 - self.t0
        theta = (t - self.t0) / jnp.where(span == 0, 1.0, span)
        return (1 - theta) * self.y0 + theta * (
            self.y1 + (1 - theta) * (self.q[0] + theta * self.q[1])
        )

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is None:
            return self._at(t0)
        return self._at(t1) - self._at(t0)


class Rodas4(diffrax.AbstractAdaptiveSolver):
    """RODAS4 (module docstring) for one `diffrax.ODETerm` whose state is a 1-D array.

    Attributes:
        active: static indices of the state components the vector field depends on;
            the Jacobian columns of all others are zero and are not computed (None: all).
            jaxengine's energy accumulators are such components.
    """

    active: tuple[int, ...] | None = eqx.field(static=True, default=None)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., RodasInterpolation]] = RodasInterpolation

    def order(self, terms):
        return 4

    def error_order(self, terms):
        return 4  # the embedded solution is of order 3: local error O(h^4)

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    @traced_once
    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump

        def field(t, y):
            return terms.vf(t, y, args)

        f0, jac, f_t = linearise(field, t0, y0, self.active)
        ks = rosenbrock_stages(
            field,
            t0,
            y0,
            t1 - t0,
            f0,
            jac,
            f_t,
            GAMMA,
            _STAGE_ARGUMENT,
            _COUPLING,
            C_NODES,
            D_FT,
            leading=leading_size(self.active, y0.size),
        )
        y1 = y0 + _STAGE_ARGUMENT[5] @ ks + ks[5]
        q = _DENSE @ ks
        dense_info = dict(y0=y0, y1=y1, q=q)
        return y1, ks[5], dense_info, None, diffrax.RESULTS.successful
