"""3D Euler–Bernoulli frame elements: element matrices, rotation to global, assembly.

Each node carries six degrees of freedom, in this order (global axes)::

    (u_x, u_y, u_z, theta_x, theta_y, theta_z)   [m, m, m, rad, rad, rad]

so node ``n`` owns the global DOFs ``6 n + 0 .. 6 n + 5``.

The two-node element has local axes ``x`` along the element (node 1 to node 2), ``y`` and
``z`` the principal axes of its cross-section, fixed by an *orientation vector* ``v``: local
``z`` is along ``x × v`` and local ``y = z × x`` (so ``v`` lies in the local x-y plane).
Section properties follow that frame:

* ``area`` A [m^2];
* ``iy`` [m^4], second moment about local ``y``: bending in the local x-z plane (``w``,
  ``theta_y``);
* ``iz`` [m^4], second moment about local ``z``: bending in the local x-y plane (``v``,
  ``theta_z``);
* ``torsion_constant`` J [m^4] (St Venant); for a circle J = Iy + Iz, for a rectangle
  see :func:`rectangle_section`;
* the polar mass moment of the section uses ``iy + iz`` (true for every section), not J.

Axial and torsional fields are linear, bending fields cubic Hermite (Przemieniecki, *Theory
of Matrix Structural Analysis*, 1968, ch. 5 eq. 5.116 for stiffness and ch. 11 eqs
11.34–11.42 for the consistent mass; Cook, Malkus, Plesha & Witt, *Concepts and Applications
of Finite Element Analysis*, 4th ed., 2002, §2.4 and §11.3). Everything is pure
``jax.numpy`` in float64, so matrices are differentiable with respect to node coordinates
and section dimensions; connectivity (which DOFs an element touches) is static numpy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

DOFS_PER_NODE = 6

# Local DOF indices (within the element's 12) of each decoupled field.
_AXIAL = np.array([0, 6])  # u_x at nodes 1, 2
_TORSION = np.array([3, 9])  # theta_x
_BEND_XY = np.array([1, 5, 7, 11])  # (v1, theta_z1, v2, theta_z2)
_BEND_XZ = np.array([2, 4, 8, 10])  # (w1, theta_y1, w2, theta_y2)
# In the x-z plane theta_y = -dw/dx, so the Hermite matrices written for (v, dv/dx)
# take this sign change on their rotation entries (Przemieniecki eq. 5.116).
_XZ_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def circle_section(radius):
    """Solid circular section.

    Args:
        radius: section radius r [m].

    Returns:
        (A, Iy, Iz, J): A = pi r^2 [m^2], Iy = Iz = pi r^4 / 4 and J = pi r^4 / 2 [m^4].
    """
    i = jnp.pi * radius**4 / 4.0
    return jnp.pi * radius**2, i, i, 2.0 * i


def rectangle_section(width_y, depth_z):
    """Solid rectangular section with sides ``width_y`` (local y) and ``depth_z`` (local z).

    St Venant torsion constant from Roark's Formulas for Stress and Strain (Young & Budynas,
    7th ed., Table 10.7 case 4): J = a b^3 [1/3 - 0.21 (b/a)(1 - b^4 / (12 a^4))] with a
    the long and b the short side (error < 1 % of the series solution).

    Args:
        width_y: side along the local y axis [m].
        depth_z: side along the local z axis [m].

    Returns:
        (A, Iy, Iz, J) [m^2, m^4, m^4, m^4]: Iy = b_y d_z^3 / 12 (about local y),
        Iz = d_z b_y^3 / 12 (about local z).
    """
    a = jnp.maximum(width_y, depth_z)
    b = jnp.minimum(width_y, depth_z)
    j = a * b**3 * (1.0 / 3.0 - 0.21 * (b / a) * (1.0 - b**4 / (12.0 * a**4)))
    return width_y * depth_z, width_y * depth_z**3 / 12.0, depth_z * width_y**3 / 12.0, j


# Element matrices as static patterns: entry (i, j) of each block is scale * C_ij * L^P_ij,
# with C the textbook matrix at L = 1 and P the number of rotation DOFs among (i, j). Built
# this way the traced graph is a few element-wise ops per block instead of scatters, which
# keeps compile times of gradients through the assembly short.
_BAR = np.array([[1.0, -1.0], [-1.0, 1.0]])  # k [[1, -1], [-1, 1]], k = EA/L or GJ/L
_BAR_MASS = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0  # m/6 [[2, 1], [1, 2]], m = rho A L
# Cubic Hermite bending, DOFs (v1, v1', v2, v2'), at L = 1:
_HERMITE_STIFFNESS = np.array(  # x EI / L^3 (Przemieniecki eq. 5.116)
    [
        [12.0, 6.0, -12.0, 6.0],
        [6.0, 4.0, -6.0, 2.0],
        [-12.0, -6.0, 12.0, -6.0],
        [6.0, 2.0, -6.0, 4.0],
    ]
)
_HERMITE_MASS = np.array(  # x rho A L / 420 (Przemieniecki eq. 11.34; Cook eq. 11.3-5)
    [
        [156.0, 22.0, 54.0, -13.0],
        [22.0, 4.0, 13.0, -3.0],
        [54.0, 13.0, 156.0, -22.0],
        [-13.0, -3.0, -22.0, 4.0],
    ]
)
_HERMITE_ROTARY = np.array(  # x rho I / (30 L) (Przemieniecki eq. 11.41)
    [
        [36.0, 3.0, -36.0, 3.0],
        [3.0, 4.0, -3.0, -1.0],
        [-36.0, -3.0, 36.0, -3.0],
        [3.0, -1.0, -3.0, 4.0],
    ]
)
_HERMITE_POWERS = np.add.outer([0, 1, 0, 1], [0, 1, 0, 1])  # powers of L per entry


def _pattern(idx, small, powers=None, sign=None):
    """Embed a small (2x2 or 4x4) matrix and its L-powers into 12x12 static arrays."""
    c = np.zeros((12, 12))
    p = np.zeros((12, 12))
    small = small if sign is None else sign[:, None] * small * sign[None, :]
    c[np.ix_(idx, idx)] = small
    if powers is not None:
        p[np.ix_(idx, idx)] = powers
    return c, p


_K_AXIAL = _pattern(_AXIAL, _BAR)
_K_TORSION = _pattern(_TORSION, _BAR)
_K_BEND_XY = _pattern(_BEND_XY, _HERMITE_STIFFNESS, _HERMITE_POWERS)
_K_BEND_XZ = _pattern(_BEND_XZ, _HERMITE_STIFFNESS, _HERMITE_POWERS, _XZ_SIGN)
_M_AXIAL = _pattern(_AXIAL, _BAR_MASS)
_M_TORSION = _pattern(_TORSION, _BAR_MASS)
_M_BEND_XY = _pattern(_BEND_XY, _HERMITE_MASS, _HERMITE_POWERS)
_M_BEND_XZ = _pattern(_BEND_XZ, _HERMITE_MASS, _HERMITE_POWERS, _XZ_SIGN)
_M_ROT_XY = _pattern(_BEND_XY, _HERMITE_ROTARY, _HERMITE_POWERS)
_M_ROT_XZ = _pattern(_BEND_XZ, _HERMITE_ROTARY, _HERMITE_POWERS, _XZ_SIGN)


def _block(scale, pattern, length):
    c, p = pattern
    return scale * jnp.asarray(c) * length ** jnp.asarray(p)


def element_stiffness_local(length, young, shear, area, iy, iz, torsion_constant):
    """Frame-element stiffness in local axes, 12x12 (Przemieniecki eq. 5.116).

    Axial EA/L [[1, -1], [-1, 1]], torsion GJ/L [[1, -1], [-1, 1]], and the cubic-Hermite
    bending blocks EI/L^3 [[12, 6L, -12, 6L], [6L, 4L^2, -6L, 2L^2], ...] with I_z in the
    x-y plane (v, theta_z) and I_y in the x-z plane (w, theta_y, theta_y = -dw/dx).

    Args:
        length: element length L [m].
        young: Young's modulus E [Pa].
        shear: shear modulus G [Pa].
        area: A [m^2].
        iy, iz: second moments about local y and z [m^4].
        torsion_constant: J [m^4].

    Returns:
        K_e [N/m, N, N m, per the DOF pair] in local DOF order.
    """
    L = length
    return (
        _block(young * area / L, _K_AXIAL, L)
        + _block(shear * torsion_constant / L, _K_TORSION, L)
        + _block(young * iz / L**3, _K_BEND_XY, L)
        + _block(young * iy / L**3, _K_BEND_XZ, L)
    )


def element_mass_local(length, density, area, iy, iz, rotary_inertia: bool = False):
    """Consistent frame-element mass in local axes, 12x12 (Przemieniecki ch. 11).

    Axial rho A L/6 [[2, 1], [1, 2]]; torsion rho (Iy + Iz) L/6 [[2, 1], [1, 2]] (polar mass
    moment of the section); bending rho A L/420 [[156, 22L, 54, -13L], ...] per plane. With
    ``rotary_inertia`` the sections' rotary inertia in bending, rho I/(30 L) [[36, 3L, -36,
    3L], ...], is added (Rayleigh beam); leave it off to reproduce classical Euler–Bernoulli
    frequencies.

    Args:
        length: element length L [m].
        density: rho [kg/m^3].
        area: A [m^2].
        iy, iz: second moments about local y and z [m^4].
        rotary_inertia: static; include bending rotary inertia.

    Returns:
        M_e [kg, kg m, kg m^2, per the DOF pair] in local DOF order.
    """
    L = length
    m = density * area * L
    out = (
        _block(m, _M_AXIAL, L)
        + _block(density * (iy + iz) * L, _M_TORSION, L)
        + _block(m / 420.0, _M_BEND_XY, L)
        + _block(m / 420.0, _M_BEND_XZ, L)
    )
    if rotary_inertia:
        out = out + _block(density * iz / (30.0 * L), _M_ROT_XY, L)
        out = out + _block(density * iy / (30.0 * L), _M_ROT_XZ, L)
    return out


def element_rotation(node1, node2, orientation):
    """Direction cosines Lambda (3x3, rows = local x, y, z in global axes) and the length.

    Local x = (x2 - x1)/L, local z = x × v / |x × v|, local y = z × x, with v the
    orientation vector (any vector not parallel to the element).

    Args:
        node1, node2: end coordinates [m], shape (3,).
        orientation: orientation vector v, shape (3,).

    Returns:
        (Lambda, L): rotation global -> local (u_local = Lambda u_global) and length [m].
    """
    axis = node2 - node1
    length = jnp.sqrt(jnp.sum(axis**2))
    ex = axis / length
    ez = jnp.cross(ex, orientation)
    ez = ez / jnp.sqrt(jnp.sum(ez**2))
    ey = jnp.cross(ez, ex)
    return jnp.stack([ex, ey, ez]), length


def element_matrices_global(node1, node2, orientation, section, rotary_inertia: bool = False):
    """Stiffness and mass of one element in global axes: K = T^T K_e T, M = T^T M_e T.

    T = blockdiag(Lambda, Lambda, Lambda, Lambda) (Cook eq. 2.10-6).

    Args:
        node1, node2: end coordinates [m], shape (3,).
        orientation: orientation vector, shape (3,).
        section: (E, G, rho, A, Iy, Iz, J) scalars [Pa, Pa, kg/m^3, m^2, m^4, m^4, m^4].
        rotary_inertia: static; see :func:`element_mass_local`.

    Returns:
        (K, M), each 12x12 in global DOF order of the two nodes.
    """
    young, shear, density, area, iy, iz, torsion_constant = section
    lam, length = element_rotation(node1, node2, orientation)
    t = jnp.kron(jnp.eye(4), lam)
    k_local = element_stiffness_local(length, young, shear, area, iy, iz, torsion_constant)
    m_local = element_mass_local(length, density, area, iy, iz, rotary_inertia)
    return t.T @ k_local @ t, t.T @ m_local @ t


def element_dofs(elements) -> np.ndarray:
    """Global DOF indices of each element, shape (n_elements, 12), static numpy."""
    elements = np.asarray(elements)
    local = np.arange(DOFS_PER_NODE)
    return np.concatenate(
        [DOFS_PER_NODE * elements[:, :1] + local, DOFS_PER_NODE * elements[:, 1:2] + local],
        axis=1,
    )


def point_mass_matrix(mass, inertia, offset):
    """6x6 mass matrix, at a node, of a rigid body whose mass centre is offset from it.

    The body's points move as u_p = u + theta × d, so with [d]x the cross-product matrix
    its kinetic energy gives (rigid-body mass matrix about a reference point)::

        M = [[m I,      -m [d]x],
             [m [d]x,   I_c - m [d]x [d]x]]

    Args:
        mass: m [kg].
        inertia: inertia tensor about the body's own mass centre I_c [kg m^2], shape (3, 3).
        offset: mass centre minus node position d [m], shape (3,).

    Returns:
        6x6 matrix [kg, kg m, kg m^2] on (u_x, u_y, u_z, theta_x, theta_y, theta_z).
    """
    dx = jnp.array(
        [
            [0.0, -offset[2], offset[1]],
            [offset[2], 0.0, -offset[0]],
            [-offset[1], offset[0], 0.0],
        ]
    )
    eye = jnp.eye(3)
    return jnp.block([[mass * eye, -mass * dx], [mass * dx, inertia - mass * dx @ dx]])


def assemble(
    nodes,
    elements,
    orientations,
    sections,
    point_nodes=None,
    point_masses=None,
    rotary_inertia: bool = False,
):
    """Global stiffness and mass of a frame mesh, by scatter-add of element matrices.

    K = sum_e A_e^T K_e A_e, M likewise plus the lumped 6x6 blocks of point masses, where
    A_e picks element e's 12 DOFs (static connectivity, so no control flow on traced
    values).

    Args:
        nodes: node coordinates [m], shape (n_nodes, 3).
        elements: node index pairs, static, shape (n_elements, 2).
        orientations: orientation vector per element, shape (n_elements, 3).
        sections: tuple (E, G, rho, A, Iy, Iz, J) of arrays shape (n_elements,) in
            [Pa, Pa, kg/m^3, m^2, m^4, m^4, m^4].
        point_nodes: static node indices carrying lumped bodies, shape (n_points,).
        point_masses: their 6x6 matrices (see :func:`point_mass_matrix`), shape
            (n_points, 6, 6).
        rotary_inertia: static; see :func:`element_mass_local`.

    Returns:
        (K, M), dense, shape (6 n_nodes, 6 n_nodes), in N/m, kg and their rotational kin.
    """
    elements = np.asarray(elements)
    n_dof = DOFS_PER_NODE * nodes.shape[0]
    k_el, m_el = jax.vmap(
        lambda a, b, v, s: element_matrices_global(a, b, v, s, rotary_inertia),
    )(nodes[elements[:, 0]], nodes[elements[:, 1]], orientations, tuple(sections))
    dofs = element_dofs(elements)
    rows, cols = dofs[:, :, None], dofs[:, None, :]
    stiffness = jnp.zeros((n_dof, n_dof)).at[rows, cols].add(k_el)
    mass = jnp.zeros((n_dof, n_dof)).at[rows, cols].add(m_el)
    if point_nodes is not None and len(point_nodes) > 0:
        pdofs = DOFS_PER_NODE * np.asarray(point_nodes)[:, None] + np.arange(DOFS_PER_NODE)
        mass = mass.at[pdofs[:, :, None], pdofs[:, None, :]].add(point_masses)
    # Scatter-add in floating point leaves symmetry to rounding; make it exact.
    return 0.5 * (stiffness + stiffness.T), 0.5 * (mass + mass.T)


def rigid_body_modes(nodes, reference):
    """The six rigid-body displacement fields of a frame mesh, shape (6 n_nodes, 6).

    Columns 0-2: unit translations along x, y, z. Columns 3-5: unit rotations about x, y,
    z through ``reference``, u_n = e_k × (x_n - reference), theta_n = e_k.

    Args:
        nodes: node coordinates [m], shape (n_nodes, 3).
        reference: point the rotations are about [m], shape (3,).

    Returns:
        R [m or rad per unit rigid coordinate] with rows in global DOF order.
    """
    eye = jnp.eye(3)
    rel = nodes - reference

    def per_node(r):
        trans = jnp.concatenate([eye, jnp.zeros((3, 3))], axis=0)
        rot = jnp.concatenate([jnp.cross(eye, r[None, :]).T, eye], axis=0)
        return jnp.concatenate([trans, rot], axis=1)

    return jax.vmap(per_node)(rel).reshape(-1, 6)
