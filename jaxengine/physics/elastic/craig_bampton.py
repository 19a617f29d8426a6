"""Craig–Bampton reduction of a finite-element component, and its rigid/elastic split.

A component with stiffness K and mass M (dense, n x n) has boundary (interface) DOFs ``b``
kept as physical coordinates and interior DOFs ``i`` represented by static constraint modes
and a few fixed-interface normal modes (Craig & Bampton, AIAA J. 6(7), 1968; Craig &
Kurdila, *Fundamentals of Structural Dynamics*, 2nd ed., 2006, §17.4)::

    u_i = Psi u_b + Phi eta,   Psi = -K_ii^-1 K_ib,   K_ii Phi = M_ii Phi Lambda,
    u = T q,   q = (u_b, eta),   K_r = T^T K T,   M_r = T^T M T.

**Reduced coordinate order.** ``q = (u_b[0], ..., u_b[nb-1], eta_0, ..., eta_{nm-1})``: the
boundary DOFs first, in the order the caller listed them (each a global DOF of the FE mesh,
see ``beam.DOFS_PER_NODE``), then the modal coordinates in ascending fixed-interface
frequency. Phi is mass-normalised (Phi^T M_ii Phi = I), so the modal block of M_r is the
identity and that of K_r is diag(omega_k^2); the boundary-modal block of K_r vanishes.

**Rigid-body motion.** For a free-free component whose boundary DOFs include one whole node
(six DOFs), the constraint modes reproduce rigid motion exactly: K R = 0 gives
R_i = -K_ii^-1 K_ib R_b = Psi R_b, so q = (R_b, 0) maps to u = R. Rigid motion therefore
lives in the boundary coordinates with eta = 0, carries the exact rigid mass and inertia of
the FE model, and costs no strain energy; the reduced model has six zero frequencies.
:func:`rigid_elastic_split` changes coordinates to six rigid coordinates (the motion of a
chosen reference node) plus elastic coordinates, optionally mean-axis (M-orthogonal to
rigid motion), by a constant linear map: no SVD or eigen-solve, hence gradient-safe.

**Gradients.** The eigen-solves go through :func:`symmetric_eigh`, jnp.linalg.eigh with a
custom JVP that drops the 1/(w_j - w_i) coupling between (numerically) equal eigenvalues.
Plain eigh gives NaN gradients as soon as *any* two eigenvalues coincide (rigid-body zeros,
symmetric sections), even for quantities that do not depend on the degenerate vectors. With
the guard the derivative is exact for non-degenerate eigenpairs and for every quantity
invariant under rotations within a degenerate eigenspace (frequencies, condensed
stiffnesses); eigenvectors of a degenerate pair themselves have no derivative.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

# Eigenvalues closer than this fraction of the largest |eigenvalue| count as degenerate in
# the derivative of eigh: eigh's own rounding is ~1e-15 of it (so exact pairs split by
# rounding are caught), while distinct physical modes differ by far more.
_DEGENERACY_RTOL = 1e-11
# Relative gap below which mode_count_below treats fixed-interface modes as one cluster.
_CLUSTER_RTOL = 1e-8


@jax.custom_jvp
def symmetric_eigh(a):
    """Eigenvalues (ascending) and orthonormal eigenvectors of a symmetric matrix.

    Same values as ``jnp.linalg.eigh``; the JVP is the standard one (dw = diag(V^T dA V),
    dV = V (F o V^T dA V), F_ij = 1/(w_j - w_i)) with F_ij = 0 for degenerate pairs.
    """
    w, v = jnp.linalg.eigh(a)
    return w, v


@symmetric_eigh.defjvp
def _symmetric_eigh_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    w, v = symmetric_eigh(a)
    vt_da_v = v.T @ (0.5 * (da + da.T)) @ v
    gap = w[None, :] - w[:, None]
    degenerate = jnp.abs(gap) <= _DEGENERACY_RTOL * jnp.max(jnp.abs(w))
    f = jnp.where(degenerate, 0.0, 1.0 / jnp.where(degenerate, 1.0, gap))
    return (w, v), (jnp.diagonal(vt_da_v), v @ (f * vt_da_v))


def generalized_eigh(stiffness, mass):
    """Solve K x = lambda M x for symmetric K and symmetric positive-definite M.

    Cholesky transform: M = L L^T, A = L^-1 K L^-T (symmetric), A y = lambda y, x = L^-T y,
    so the eigenvectors come out mass-normalised, X^T M X = I (Bathe, *Finite Element
    Procedures*, 1996, §10.2.5).

    Args:
        stiffness: K, shape (n, n).
        mass: M, shape (n, n), positive definite.

    Returns:
        (lambda, X): eigenvalues omega^2 [rad^2/s^2] ascending, shape (n,), and X (n, n).
    """
    chol = jnp.linalg.cholesky(mass)
    half = jsl.solve_triangular(chol, stiffness, lower=True)  # L^-1 K
    a = jsl.solve_triangular(chol, half.T, lower=True)  # L^-1 K L^-T (K symmetric)
    w, y = symmetric_eigh(0.5 * (a + a.T))
    return w, jsl.solve_triangular(chol.T, y, lower=False)


def frequencies_hz(eigenvalues):
    """f = sqrt(lambda) / (2 pi) [Hz]; non-positive lambda (rigid modes) give 0, grad-safe."""
    positive = eigenvalues > 0.0
    root = jnp.sqrt(jnp.where(positive, eigenvalues, 1.0))
    return jnp.where(positive, root, 0.0) / (2.0 * jnp.pi)


def interior_dofs(n_dof: int, boundary_dofs) -> np.ndarray:
    """The DOFs not in ``boundary_dofs``, ascending, static numpy."""
    keep = np.ones(n_dof, dtype=bool)
    keep[np.asarray(boundary_dofs)] = False
    return np.flatnonzero(keep)


def _check_boundary(n_dof: int, boundary_dofs) -> np.ndarray:
    b = np.asarray(boundary_dofs, dtype=int)
    if b.ndim != 1 or len(np.unique(b)) != len(b) or b.min() < 0 or b.max() >= n_dof:
        raise ValueError(f"boundary_dofs must be distinct DOF indices in [0, {n_dof})")
    return b


def mode_count_below(stiffness, mass, boundary_dofs, cutoff_hz: float) -> int:
    """Number of fixed-interface modes below ``cutoff_hz`` [Hz], on concrete arrays.

    Mode counts are structure (static), so pick the count once from concrete matrices
    (e.g. at the default geometry) and pass it to :func:`craig_bampton`. A cluster of
    repeated eigenvalues (axisymmetric shaft segments give exact pairs) is never split:
    the count is raised to include the whole cluster, so the kept modal subspace, and
    hence the reduced model's physics, does not depend on eigh's arbitrary basis of it.
    """
    k, m = np.asarray(stiffness), np.asarray(mass)
    i = interior_dofs(k.shape[0], _check_boundary(k.shape[0], boundary_dofs))
    chol = np.linalg.cholesky(m[np.ix_(i, i)])
    a = np.linalg.solve(chol, np.linalg.solve(chol, k[np.ix_(i, i)]).T)
    w = np.linalg.eigvalsh(0.5 * (a + a.T))
    count = int(np.sum(w < (2.0 * np.pi * cutoff_hz) ** 2))
    while 0 < count < len(w) and w[count] - w[count - 1] <= _CLUSTER_RTOL * abs(w[count]):
        count += 1
    return count


def guyan_stiffness(stiffness, boundary_dofs):
    """Static condensation onto the boundary: K_bb - K_bi K_ii^-1 K_ib [N/m, N, N m]."""
    b = _check_boundary(stiffness.shape[0], boundary_dofs)
    i = interior_dofs(stiffness.shape[0], b)
    k_ii, k_ib = stiffness[np.ix_(i, i)], stiffness[np.ix_(i, b)]
    return stiffness[np.ix_(b, b)] - k_ib.T @ jsl.cho_solve(jsl.cho_factor(k_ii), k_ib)


class CraigBampton(eqx.Module):
    """A Craig–Bampton reduced component (all arrays float64, SI).

    Attributes:
        transformation: T, shape (n_dof, nb + nm); u = T q.
        stiffness: K_r = T^T K T, shape (nb + nm, nb + nm).
        mass: M_r = T^T M T, same shape.
        constraint_modes: Psi, shape (n_interior, nb).
        normal_modes: Phi, mass-normalised on M_ii, shape (n_interior, nm).
        modal_eigenvalues: omega_k^2 of the fixed-interface modes [rad^2/s^2], shape (nm,).
        boundary_dofs: static global DOF indices of u_b, in reduced-coordinate order.
        interior_dofs: static global DOF indices of the interior, ascending.
    """

    transformation: jax.Array
    stiffness: jax.Array
    mass: jax.Array
    constraint_modes: jax.Array
    normal_modes: jax.Array
    modal_eigenvalues: jax.Array
    boundary_dofs: tuple[int, ...] = eqx.field(static=True)
    interior_dofs: tuple[int, ...] = eqx.field(static=True)

    @property
    def n_boundary(self) -> int:
        return len(self.boundary_dofs)

    @property
    def n_modes(self) -> int:
        return self.normal_modes.shape[1]


def craig_bampton(stiffness, mass, boundary_dofs, n_modes: int) -> CraigBampton:
    """Reduce (K, M) keeping ``boundary_dofs`` and the lowest ``n_modes`` interior modes.

    Args:
        stiffness: K, shape (n, n), symmetric; K_ii must be positive definite (the boundary
            DOFs restrain all rigid motion, e.g. one whole node of a free-free component).
        mass: M, shape (n, n), symmetric positive definite.
        boundary_dofs: static sequence of global DOF indices (the interface).
        n_modes: static number of fixed-interface normal modes (see
            :func:`mode_count_below` to get it from a cut-off frequency).

    Returns:
        :class:`CraigBampton`, coordinates q = (u_b in the given order, eta ascending).
    """
    n = stiffness.shape[0]
    b = _check_boundary(n, boundary_dofs)
    i = interior_dofs(n, b)
    if not 0 <= n_modes <= len(i):
        raise ValueError(f"n_modes must be in [0, {len(i)}], got {n_modes}")
    nb = len(b)
    k_ii, k_ib = stiffness[np.ix_(i, i)], stiffness[np.ix_(i, b)]
    psi = -jsl.cho_solve(jsl.cho_factor(k_ii), k_ib)
    lam, phi = generalized_eigh(k_ii, mass[np.ix_(i, i)])
    lam, phi = lam[:n_modes], phi[:, :n_modes]
    t = jnp.zeros((n, nb + n_modes))
    t = t.at[b, np.arange(nb)].set(1.0)
    t = t.at[np.ix_(i, np.arange(nb))].set(psi)
    t = t.at[np.ix_(i, nb + np.arange(n_modes))].set(phi)
    k_r = t.T @ stiffness @ t
    m_r = t.T @ mass @ t
    return CraigBampton(
        transformation=t,
        stiffness=0.5 * (k_r + k_r.T),
        mass=0.5 * (m_r + m_r.T),
        constraint_modes=psi,
        normal_modes=phi,
        modal_eigenvalues=lam,
        boundary_dofs=tuple(int(x) for x in b),
        interior_dofs=tuple(int(x) for x in i),
    )


def modal_damping(reduced: CraigBampton, damping_ratio):
    """Reduced damping matrix with a viscous ratio per fixed-interface mode.

    C_r = blockdiag(0_bb, diag(2 zeta_k omega_k)) [N s/m and kin]: each modal coordinate
    (unit modal mass) gets c_k = 2 zeta_k omega_k; boundary coordinates get no structural
    damping here (their motion is damped by the joints and films they connect to).

    Args:
        reduced: the reduced component.
        damping_ratio: zeta, scalar or shape (n_modes,) [-].

    Returns:
        C_r, shape (nb + nm, nb + nm).
    """
    omega = jnp.sqrt(jnp.maximum(reduced.modal_eigenvalues, 0.0))
    c = 2.0 * jnp.broadcast_to(damping_ratio, omega.shape) * omega
    nb = reduced.n_boundary
    return jnp.zeros_like(reduced.stiffness).at[nb:, nb:].set(jnp.diag(c))


def reduced_eigenvalues(reduced: CraigBampton):
    """Eigen-pairs of the reduced model itself, K_r x = omega^2 M_r x (free-free: six ~0).

    Returns:
        (omega^2 ascending [rad^2/s^2], mass-normalised vectors in reduced coordinates).
    """
    return generalized_eigh(reduced.stiffness, reduced.mass)


def reduced_frequencies_hz(reduced: CraigBampton):
    """Natural frequencies of the reduced model [Hz], ascending, rigid-body modes as 0."""
    return frequencies_hz(reduced_eigenvalues(reduced)[0])


def condensed_boundary_stiffness(reduced: CraigBampton):
    """K_r's boundary block condensed over the modal coordinates: K_bb - K_bm K_mm^-1 K_mb.

    Equals :func:`guyan_stiffness` of the full model (K_bm = 0 in exact arithmetic).
    """
    nb = reduced.n_boundary
    k = reduced.stiffness
    k_bm, k_mm = k[:nb, nb:], k[nb:, nb:]
    return k[:nb, :nb] - k_bm @ jnp.linalg.solve(k_mm, k_bm.T)


def rigid_body_coordinates(reduced: CraigBampton, rigid_modes):
    """Reduced coordinates of the rigid-body fields: Q = (R_b, 0), shape (nb + nm, 6).

    Args:
        reduced: the reduced component.
        rigid_modes: R, the full model's rigid fields (``beam.rigid_body_modes``),
            shape (n_dof, 6).
    """
    r_b = rigid_modes[np.asarray(reduced.boundary_dofs)]
    return jnp.concatenate([r_b, jnp.zeros((reduced.n_modes, r_b.shape[1]))], axis=0)


class RigidElasticSplit(eqx.Module):
    """Reduced model in rigid + elastic coordinates, q = B (a, e).

    Attributes:
        transformation: B, shape (nr, nr), constant in the motion.
        stiffness: B^T K_r B; its first six rows and columns vanish (rigid motion is
            strain-free).
        mass: B^T M_r B; ``mass[:6, :6]`` is the rigid mass matrix about the reference node,
            and with mean axes ``mass[:6, 6:]`` = 0.
    """

    transformation: jax.Array
    stiffness: jax.Array
    mass: jax.Array

    @property
    def n_rigid(self) -> int:
        return 6


def rigid_elastic_split(
    reduced: CraigBampton, rigid_modes, reference_positions, mean_axes: bool = True
) -> RigidElasticSplit:
    """Separate rigid motion from elastic deformation in the reduced coordinates.

    Rigid coordinates a (6) are the displacement and rotation of a reference node (its six
    boundary DOFs, at ``reference_positions`` in the boundary list): the rigid basis is
    Q = (R_b R_ref^-1, 0), so a = u_ref under rigid motion. Elastic coordinates e are the
    other boundary DOFs' displacements relative to the rigid motion of the reference node,
    plus the modal coordinates: E = (S, 0; 0, I) with S selecting the non-reference
    boundary DOFs. With ``mean_axes`` E is replaced by its M_r-orthogonal complement
    E - Q (Q^T M_r Q)^-1 Q^T M_r E (Tisserand/mean-axis conditions Q^T M_r E = 0), which
    decouples rigid and elastic inertia at the undeformed state. B = [Q, E].

    Args:
        reduced: the reduced (free-free) component.
        rigid_modes: full-model rigid fields R, shape (n_dof, 6).
        reference_positions: static, six positions in ``reduced.boundary_dofs`` holding the
            reference node's (u_x, u_y, u_z, theta_x, theta_y, theta_z).
        mean_axes: static; M-orthogonalise the elastic basis against rigid motion.

    Returns:
        :class:`RigidElasticSplit`.
    """
    ref = np.asarray(reference_positions, dtype=int)
    nb, nm = reduced.n_boundary, reduced.n_modes
    others = np.setdiff1d(np.arange(nb), ref)
    r_b = rigid_modes[np.asarray(reduced.boundary_dofs)]
    q_b = r_b @ jnp.linalg.inv(r_b[ref])
    rigid = jnp.concatenate([q_b, jnp.zeros((nm, 6))], axis=0)
    n_elastic = nb - 6 + nm
    elastic = jnp.zeros((nb + nm, n_elastic))
    elastic = elastic.at[others, np.arange(len(others))].set(1.0)
    elastic = elastic.at[nb + np.arange(nm), len(others) + np.arange(nm)].set(1.0)
    m = reduced.mass
    if mean_axes:
        m_rr = rigid.T @ m @ rigid
        elastic = elastic - rigid @ jnp.linalg.solve(m_rr, rigid.T @ m @ elastic)
    b = jnp.concatenate([rigid, elastic], axis=1)
    k_s = b.T @ reduced.stiffness @ b
    m_s = b.T @ m @ b
    return RigidElasticSplit(
        transformation=b, stiffness=0.5 * (k_s + k_s.T), mass=0.5 * (m_s + m_s.T)
    )
