"""Dense LU solves that call LAPACK for one system and plain XLA loops for a batch.

One system is factored by LAPACK (`jax.lax.linalg.lu`, getrf) and solved by its
triangular solves (trsm), as before; so is a batch of right-hand sides with one set of
factors (a single design's Jacobian, whose jvps are vmapped over the tangent directions),
as the columns of one solve. Under `vmap` over the factors (a sweep) the factorisation and
solves run as `fori_loop`s of batched array operations instead
(`jax.custom_batching.custom_vmap`): jaxlib's batched LAPACK kernels split their batch
over XLA's intra-op thread pool and block their worker until the pieces are done, so two
vmapped programs at once (one per CPU device) deadlock on a pool of one worker per core
(docs/performance.md, "Sweeps on all cores of one process"); the loops use no custom call
at all. Both give P A = L U with partial pivoting (the first largest pivot, as getrf) and
agree to rounding.

Derivatives come from `jax.lax.custom_linear_solve`: the factors are computed from
stop_gradient(A) and the solve's JVP is x' = A^-1 (b' - A' x), its transpose the solve
with A^T, so neither the factorisation nor the loops are ever differentiated.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jax.custom_batching import custom_vmap


class LUFactors(NamedTuple):
    """P A = L U of a square matrix A, with A kept for the solves' derivatives."""

    matrix: jax.Array  # A, (n, n)
    lu: jax.Array  # L (unit diagonal, below it) and U (on and above it), (n, n)
    permutation: jax.Array  # int, (n,): A's row order in P A, (P A)[i] = A[permutation[i]]


def lu_factor(a: jax.Array) -> LUFactors:
    """LU factors of the square matrix a with partial pivoting."""
    lu, permutation = _getrf(jax.lax.stop_gradient(a))
    return LUFactors(a, lu, permutation)


def lu_solve(factors: LUFactors, b: jax.Array) -> jax.Array:
    """x with A x = b, b of shape (n,) or (n, k), from `lu_factor(A)`."""
    lu, permutation = factors.lu, factors.permutation
    return jax.lax.custom_linear_solve(
        lambda x: factors.matrix @ x,
        b,
        solve=lambda _, r: _getrs(lu, permutation, r),
        transpose_solve=lambda _, r: _getrs_transposed(lu, permutation, r),
    )


def solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b (as `jnp.linalg.solve`, b of shape (n,) or (n, k))."""
    return lu_solve(lu_factor(a), b)


# ------------------------------------------------------------------ one system: LAPACK


@custom_vmap
def _getrf(a):
    lu, _, permutation = jax.lax.linalg.lu(a)
    return lu, permutation


@custom_vmap
def _getrs(lu, permutation, b):
    y = jsl.solve_triangular(lu, b[permutation], lower=True, unit_diagonal=True)
    return jsl.solve_triangular(lu, y, lower=False)


@custom_vmap
def _getrs_transposed(lu, permutation, b):
    # A^T = U^T L^T P: U^T z = b, L^T w = z, x = P^T w
    z = jsl.solve_triangular(lu, b, lower=False, trans="T")
    w = jsl.solve_triangular(lu, z, lower=True, unit_diagonal=True, trans="T")
    return jnp.zeros_like(w).at[permutation].set(w)


# ------------------------------------------------------------------ a batch: XLA loops


def _batched(axis_size, in_batched, *args):
    """Every argument with the batch axis in front."""
    return [
        a if batched else jnp.broadcast_to(a, (axis_size, *a.shape))
        for a, batched in zip(args, in_batched, strict=True)
    ]


@_getrf.def_vmap
def _getrf_batched(axis_size, in_batched, a):
    (a,) = _batched(axis_size, in_batched, a)
    n = a.shape[-1]
    rows = jnp.arange(n, dtype=jnp.int32)  # the permutation's dtype, as getrf's

    def column(k, carry):
        a, permutation = carry
        candidates = jnp.where(rows >= k, jnp.abs(a[:, :, k]), -1.0)
        pivot_row = jnp.argmax(candidates, axis=-1).astype(jnp.int32)[:, None]  # first largest
        swap = jnp.where(rows == k, pivot_row, jnp.where(rows == pivot_row, k, rows))
        a = jnp.take_along_axis(a, swap[:, :, None], axis=1)
        permutation = jnp.take_along_axis(permutation, swap, axis=1)
        below = rows > k
        multipliers = jnp.where(below, a[:, :, k] / a[:, k, k][:, None], 0.0)  # (B, n)
        pivot_row_right = jnp.where(below, a[:, k, :], 0.0)  # (B, n), columns > k
        a = a - multipliers[:, :, None] * pivot_row_right[:, None, :]
        a = jnp.where(below[:, None] & (rows == k)[None, :], multipliers[:, :, None], a)
        return a, permutation

    permutation = jnp.broadcast_to(rows, (axis_size, n))
    lu, permutation = jax.lax.fori_loop(0, n, column, (a, permutation))
    return (lu, permutation), (True, True)


def _substitute(matrix, b, *, lower, unit_diagonal):
    """Batched triangular solve matrix x = b by a loop over the rows (matrix (B, n, n);
    b (B, n) or (B, n, k)), only the lower or upper triangle of matrix read."""
    n = matrix.shape[-1]
    cols = jnp.arange(n)
    order = (lambda i: i) if lower else (lambda i: n - 1 - i)

    def row(step, x):
        i = order(step)
        known = (cols < i) if lower else (cols > i)
        coefficients = jnp.where(known, matrix[:, i, :], 0.0)  # (B, n)
        residual = x[:, i] - jnp.einsum("bj,bj...->b...", coefficients, x)
        value = residual if unit_diagonal else residual / _expand(matrix[:, i, i], residual)
        return x.at[:, i].set(value)

    return jax.lax.fori_loop(0, n, row, b)


def _expand(diagonal, like):
    return diagonal.reshape(diagonal.shape + (1,) * (like.ndim - 1))


def _gather_rows(x, permutation):
    """x[permutation] per batch member (x (B, n) or (B, n, k))."""
    index = permutation.reshape(permutation.shape + (1,) * (x.ndim - 2))
    return jnp.take_along_axis(x, index, axis=1)


def _as_columns(unbatched_solve, lu, permutation, b):
    """One factorisation, a batch of right-hand sides (b (B, n) or (B, n, k)): the batch
    as extra columns of one solve (one trsm call, no batch to split). `unbatched_solve`
    is the custom_vmap function itself, so that an outer vmap over the factors (a sweep
    of Jacobians) still takes the loops."""
    columns = jnp.moveaxis(b, 0, -1)  # (n, B) or (n, k, B)
    x = unbatched_solve(lu, permutation, columns.reshape(b.shape[1], -1))
    return jnp.moveaxis(x.reshape(columns.shape), -1, 0)


@_getrs.def_vmap
def _getrs_batched(axis_size, in_batched, lu, permutation, b):
    if not (in_batched[0] or in_batched[1]):  # a Jacobian's tangents: one set of factors
        return _as_columns(_getrs, lu, permutation, b), True
    lu, permutation, b = _batched(axis_size, in_batched, lu, permutation, b)
    y = _substitute(lu, _gather_rows(b, permutation), lower=True, unit_diagonal=True)
    return _substitute(lu, y, lower=False, unit_diagonal=False), True


@_getrs_transposed.def_vmap
def _getrs_transposed_batched(axis_size, in_batched, lu, permutation, b):
    if not (in_batched[0] or in_batched[1]):
        return _as_columns(_getrs_transposed, lu, permutation, b), True
    lu, permutation, b = _batched(axis_size, in_batched, lu, permutation, b)
    lu_t = jnp.swapaxes(lu, -1, -2)  # U^T lower with U's diagonal, L^T upper unit
    z = _substitute(lu_t, b, lower=True, unit_diagonal=False)
    w = _substitute(lu_t, z, lower=False, unit_diagonal=True)
    inverse = jnp.argsort(permutation, axis=-1).astype(jnp.int32)  # x[permutation[i]] = w[i]
    return _gather_rows(w, inverse), True
