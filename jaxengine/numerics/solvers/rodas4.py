"""Rodas4: a linearly implicit (Rosenbrock) stiff solver for diffrax, on the shared core
(`rosenbrock`).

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

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .rosenbrock import leading_size, linearise, rosenbrock_stages, traced_once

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
