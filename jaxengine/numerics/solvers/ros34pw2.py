"""ROS34PW2: a Rosenbrock-W stiff solver for diffrax that reuses its Jacobian across steps.

A Rosenbrock method (`jaxengine.numerics.solvers.rosenbrock`) needs the exact Jacobian J = df/dy at the start of
every step: its order conditions assume it. A Rosenbrock-W method satisfies its order
conditions for any matrix W in place of J; W only has to be close enough to J for
stability. So the Jacobian, ~40 % of a Rodas4 step on the coupled E6
(docs/performance.md), can be kept over several steps, and a derivative taken with W held
constant is itself a W-method step of the variational equation (consistent to the same
order), with no second derivatives of the vector field.

The method is ROS34PW2 of Rang & Angermann (New Rosenbrock W-methods of order 3 for
partial differential algebraic equations of index 1, BIT 45, 2005): 4 stages, order 3 as
a W-method with an embedded order-2 solution, L-stable and stiffly accurate, with an
order-3 dense output. In its published form, for y' = f(t, y), step h:

    (I - h gamma W) k_i = h f(t0 + alpha_i h, y0 + sum_j A_ij k_j) + h W sum_{j<i} G_ij k_j
                          + gamma_i h^2 f_t,
    y1 = y0 + sum_i b_i k_i,  embedded y1^ = y0 + sum_i b^_i k_i,

with G the lower triangular Gamma table (diagonal gamma), alpha_i = sum_j A_ij and
gamma_i = sum_j G_ij. It is solved in the variables u = G k (Hairer & Wanner, Solving ODEs
II, Sec. IV.7, eq. 7.25), which removes the products W k:

    (I - h gamma W) u_i = h gamma (f(t0 + alpha_i h, y0 + sum_j a_ij u_j) + gamma_i h f_t)
                          + gamma sum_j c_ij u_j,
    a = A G^-1,  c = diag(1/gamma) - G^-1,  y1 = y0 + (b G^-1) u,

the same form as `jaxengine.numerics.solvers.rosenbrock` solves. W and f_t are the Jacobian and time derivative
at the start of the step on which they were last computed (`jacobian_age`).

Order, dense output and the reuse are checked against closed forms in tests/test_rosw.py.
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

GAMMA = 0.435866521508459
# The published tableau (Rang & Angermann 2005; also PETSc's TSROSWRA34PW2), k variables.
_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [0.87173304301691801, 0.0, 0.0, 0.0],
        [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]
)
_G = np.array(
    [
        [GAMMA, 0.0, 0.0, 0.0],
        [-0.87173304301691801, GAMMA, 0.0, 0.0],
        [-0.90338057013044082, 0.054180672388095326, GAMMA, 0.0],
        [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, GAMMA],
    ]
)
_B = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020, GAMMA])
_B_EMBEDDED = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.21793326075422950])
# Dense output: y(theta) = y0 + sum_i B_i(theta) k_i, B_i(theta) = sum_m _DENSE_K[i, m]
# theta^(m+1) (order 3; B(1) = b).
_DENSE_K = np.array(
    [
        [1.0564298455794094, -1.3864882699759573, 0.5721822314575016],
        [2.296429974281067, -8.262611700275677, 4.742931142090097],
        [-1.307599564525376, 7.250979895056055, -4.398120075195578],
        [-1.045260255335102, 2.398120075195581, -0.9169932983520199],
    ]
)

_G_INV = np.linalg.inv(_G)
STAGE_ARGUMENT = np.tril(_A @ _G_INV, -1)  # a: stage i's argument is y0 + a[i] @ u
COUPLING = np.tril(np.diag(np.full(4, 1.0 / GAMMA)) - _G_INV, -1)  # c
NODES = _A.sum(axis=1)  # alpha_i
D_FT = _G.sum(axis=1)  # gamma_i
SOLUTION = _B @ _G_INV  # m: y1 = y0 + m @ u
ERROR = (_B - _B_EMBEDDED) @ _G_INV  # y1 - y1^ = ERROR @ u
DENSE = _DENSE_K.T @ _G_INV  # (3, 4): y(theta) = y0 + sum_m theta^(m+1) DENSE[m] @ u


def stages(field, t0, y0, h, f0, jac, f_t, lu=None, leading=None):
    """ROS34PW2's stages u (4, n) of one step with the matrix W = jac
    (`rosenbrock.rosenbrock_stages` with this method's tables)."""
    return rosenbrock_stages(
        field,
        t0,
        y0,
        h,
        f0,
        jac,
        f_t,
        GAMMA,
        STAGE_ARGUMENT,
        COUPLING,
        NODES,
        D_FT,
        lu=lu,
        leading=leading,
    )


class RoswInterpolation(diffrax.AbstractLocalInterpolation):
    """ROS34PW2's order-3 dense output over one step [t0, t1]."""

    t0: jax.Array
    t1: jax.Array
    y0: jax.Array
    q: jax.Array  # (3, ...): DENSE @ u, the coefficients of theta, theta^2, theta^3

    def _at(self, t):
        span = self.t1 - self.t0
        theta = (t - self.t0) / jnp.where(span == 0, 1.0, span)
        return self.y0 + theta * (self.q[0] + theta * (self.q[1] + theta * self.q[2]))

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is None:
            return self._at(t0)
        return self._at(t1) - self._at(t0)


class Ros34PW2(diffrax.AbstractAdaptiveSolver):
    """ROS34PW2 (module docstring) for one `diffrax.ODETerm` whose state is a 1-D array.

    Attributes:
        active: static indices of the state components the vector field depends on
            (as `Rodas4.active`; None: all).
        jacobian_age: a Jacobian is used for this many accepted steps, then recomputed
            at the start of the next step (1: every step). A rejected step is retried
            with the Jacobian it was tried with (diffrax restores the solver state).
            Under `vmap` the choice becomes a select and the Jacobian is computed every
            step whatever this is, so it saves time only in unbatched solves.
        frozen_jacobian: take derivatives (jvp, grad) with W held constant
            (`jax.lax.stop_gradient`): no second derivatives of the vector field, and
            still an order-3 W-method for the variational equation.
    """

    active: tuple[int, ...] | None = eqx.field(static=True, default=None)
    jacobian_age: int = eqx.field(static=True, default=1)
    frozen_jacobian: bool = eqx.field(static=True, default=True)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., RoswInterpolation]] = RoswInterpolation

    def order(self, terms):
        return 3

    def error_order(self, terms):
        return 3  # the embedded solution is of order 2: local error O(h^3)

    def _linearise(self, terms, t0, y0, args):
        """(f(t0, y0), W, f_t): a fresh Jacobian and time derivative at (t0, y0)."""
        f0, jac, f_t = linearise(lambda t, y: terms.vf(t, y, args), t0, y0, self.active)
        if self.frozen_jacobian:
            jac, f_t = jax.lax.stop_gradient((jac, f_t))
        return f0, jac, f_t

    def init(self, terms, t0, t1, y0, args):
        if self.jacobian_age <= 1:
            return None
        _, jac, f_t = self._linearise(terms, t0, y0, args)
        # age = jacobian_age: the first step recomputes it (at its own start)
        return jac, f_t, jnp.asarray(self.jacobian_age, dtype=jnp.int32)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    @traced_once
    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del made_jump

        def field(t, y):
            return terms.vf(t, y, args)

        if self.jacobian_age <= 1:
            f0, jac, f_t = self._linearise(terms, t0, y0, args)
            new_state = None
        else:
            old_jac, old_f_t, age = solver_state
            refresh = age >= self.jacobian_age
            f0, jac, f_t = jax.lax.cond(
                refresh,
                lambda: self._linearise(terms, t0, y0, args),
                lambda: (field(t0, y0), old_jac, old_f_t),
            )
            new_state = (jac, f_t, jnp.where(refresh, 1, age + 1).astype(jnp.int32))

        us = stages(
            field, t0, y0, t1 - t0, f0, jac, f_t, leading=leading_size(self.active, y0.size)
        )
        y1 = y0 + jnp.asarray(SOLUTION) @ us
        y_error = jnp.asarray(ERROR) @ us
        dense_info = dict(y0=y0, q=jnp.asarray(DENSE) @ us)
        return y1, y_error, dense_info, new_state, diffrax.RESULTS.successful
