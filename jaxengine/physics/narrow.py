"""Narrow JVPs: push many tangents through a block that depends on few inputs.

The solvers' Jacobian (`numerics.solvers.rosenbrock.linearise`) pushes one tangent per
state column (16 for the coupled E6) through the whole vector field. A block such as the
two-sided skirt law does its work on a grid (2 x 65 points, `forces.SKIRT_GRID`) but
depends on five state scalars: carrying 16 tangents across the grid costs ~2x what its
Jacobian with respect to those five inputs costs. `narrow_jvp` wraps such a block so
that, while `narrowed()` is active, its JVP is

    d out = J_live @ d x_live,

J_live the block's Jacobian with respect to the inputs whose tangent is not a symbolic
zero (one jvp per live scalar, computed once for all the outer tangents, which are
batched) and d x_live those tangents. The value is the block's; the derivative is the
same linear map evaluated in another order (equal to rounding). With more than
`max_directions` live scalars, or outside `narrowed()`, the block is differentiated as
usual: reverse mode (the adjoints' stages) must not pay for J_live in its forward pass.
Forward-mode passes enter `narrowed()`: the solvers' Jacobian (`linearise`, above) and the
periodic orbit's tangent pass (`numerics.periodic._orbit_fwd`, n_z + n_p tangents in every
stage).

`narrowed()` is read when a function is traced, not when it runs: it only selects how a
derivative is computed, never what it is, so a program traced either way is correct.

`tangent_fence` is the other half of carrying many tangents cheaply: the identity, whose
tangents pass through a product with the identity matrix, so that XLA stores a law's
output tangents once instead of recomputing them inside each consumer that broadcasts
them (always on; no effect on values or derivatives).
"""

from __future__ import annotations

import contextlib
import functools
import math

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

_ACTIVE = [False]


@contextlib.contextmanager
def narrowed():
    """While active (at trace time), JVPs of `narrow_jvp` blocks go through J_live."""
    previous = _ACTIVE[0]
    _ACTIVE[0] = True
    try:
        yield
    finally:
        _ACTIVE[0] = previous


def is_active() -> bool:
    """Whether `narrowed()` is active (at trace time)."""
    return _ACTIVE[0]


def narrow_jvp(f, max_directions: int = 8):
    """f(*args) -> pytree of float arrays, with the narrow JVP above under `narrowed()`."""

    @jax.custom_jvp
    def block(*args):
        return f(*args)

    def rule(primals, tangents):
        leaves, treedef = jax.tree_util.tree_flatten(primals)
        tangent_leaves = treedef.flatten_up_to(tangents)
        live = [i for i, t in enumerate(tangent_leaves) if not isinstance(t, SymbolicZero)]
        xs = [jnp.asarray(leaves[i]) for i in live]
        dxs = [tangent_leaves[i] for i in live]

        def of_live(*values):
            full = list(leaves)
            for i, v in zip(live, values, strict=True):
                full[i] = v
            return f(*treedef.unflatten(full))

        if not live:
            out = f(*primals)
            return out, jax.tree_util.tree_map(jnp.zeros_like, out)
        sizes = [math.prod(x.shape) for x in xs]
        if sum(sizes) > max_directions:
            return jax.jvp(of_live, tuple(xs), tuple(dxs))
        flat = jnp.concatenate([jnp.ravel(x) for x in xs]).astype(jnp.float64)

        def of_flat(v):
            return of_live(*_split_like(v, xs))

        basis = jnp.eye(flat.size, dtype=flat.dtype)
        out, columns = jax.vmap(lambda e: jax.jvp(of_flat, (flat,), (e,)), out_axes=(None, 0))(
            basis
        )
        d_flat = jnp.concatenate([jnp.ravel(jnp.asarray(d, flat.dtype)) for d in dxs])
        d_out = jax.tree_util.tree_map(lambda c: jnp.tensordot(d_flat, c, axes=1), columns)
        return out, d_out

    block.defjvp(rule, symbolic_zeros=True)

    @functools.wraps(f)
    def wrapped(*args):
        return block(*args) if _ACTIVE[0] else f(*args)

    return wrapped


def _split_like(flat, arrays):
    """flat (the arrays' ravelled concatenation) cut back into arrays of their shapes and
    dtypes."""
    parts, start = [], 0
    for x in arrays:
        size = math.prod(jnp.shape(x))
        parts.append(flat[start : start + size].reshape(jnp.shape(x)).astype(x.dtype))
        start += size
    return parts


@jax.custom_jvp
def tangent_fence(tree):
    """The identity, whose JVP carries the tangents through a product with the identity
    matrix: a kernel boundary that XLA's CPU fusion does not cross.

    XLA fuses cheap elementwise producers into every consumer that reads them, also where
    the consumer broadcasts them: in the solvers' Jacobian the ring's and bearings' output
    tangents (per lane and column) were recomputed inside the (7 x 16) right-hand side of
    the mass solve for each coordinate, in one loop fusion of ~1600 instructions (~10 % of
    a vmapped sweep's time; `jax.lax.optimization_barrier` does not help: the CPU compiler
    removes it before fusing). Through the product they are computed once and stored. The
    values are unchanged (x 1 plus exact zeros); a NaN tangent spreads to the block's
    other tangents, as it would spread through the solve. Float leaves only."""
    return tree


@tangent_fence.defjvp
def _tangent_fence_jvp(primals, tangents):
    (tree,), (dtree,) = primals, tangents
    leaves, treedef = jax.tree_util.tree_flatten(dtree)
    flat = jnp.concatenate([jnp.ravel(leaf) for leaf in leaves])
    through = flat @ jnp.eye(flat.size, dtype=flat.dtype)
    return tree, jax.tree_util.tree_unflatten(treedef, _split_like(through, leaves))
