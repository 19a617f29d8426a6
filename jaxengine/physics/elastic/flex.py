"""The elastic crankshaft in the multibody model: free-free modes in the crank's body frame.

The crankshaft's beam model (`components.crankshaft`) is reduced by Craig–Bampton (interface:
the three main journals, the crankpin and the flywheel), then orthonormalised: the rigid
motion is split off with mean axes (`craig_bampton.rigid_elastic_split`) and the elastic
block is diagonalised, K_ee x = omega^2 M_ee x. The lowest `ElasticCrank.modes` of these
free-free modes are the crank's elastic coordinates xi (mass-normalised, m sqrt(kg)); with
mean axes they carry no momentum or angular momentum of their own, so the rigid coordinates
of `dynamics` (crank angle, axis translation and tilts) stay those of the body frame.

The body frame spins with the crank angle phi about z. With the FE velocity field
v = phi' (R_z + A Phi xi) + Phi xi' (R_z: the rigid rotation field about the crank axis,
A: e_z x on nodal translations, Phi: the mode shapes) the kinetic energy beyond the rigid
body's is

    T_el = xi'^T xi' / 2 + phi' xi'^T G xi + phi'^2 (c^T xi + xi^T S xi / 2),

G = Phi^T M A Phi (Coriolis), c = (A Phi)^T M R_z (centrifugal load), S = (A Phi)^T M A Phi
(spin softening); the term phi' xi'^T Phi^T M R_z vanishes by the mean-axis conditions. The
products of the elastic rates with the small axis translation and tilt rates are neglected
(second order in small motions). Strain energy V_el = xi^T Omega^2 xi / 2, modal damping
force -2 zeta Omega xi'.

Everything is a jnp function of the FE dimensions, so `jax.grad` reaches them.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ...design.bodies import ElasticCrank, ElasticRod
from . import beam, components
from .craig_bampton import craig_bampton, generalized_eigh, rigid_elastic_split

INTERFACE = ("bearing1", "bearing2", "bearing3", "crankpin", "flywheel")
"""Interface nodes of the crankshaft, in the order of `CrankModes.shapes`."""


class CrankModes(eqx.Module):
    """The kept free-free modes of the crank in its body frame (drawn at phi = 0).

    Attributes:
        omega: natural frequencies [rad/s], shape (n,).
        damping: modal damping coefficients 2 zeta omega [1/s], shape (n,).
        shapes: displacement (u_x, u_y, u_z) [m] and rotation (theta_x, theta_y,
            theta_z) [rad] of each `INTERFACE` node per unit modal coordinate,
            shape (5, 6, n).
        coriolis: G, shape (n, n); centrifugal: c, shape (n,) [m sqrt(kg)];
            softening: S, shape (n, n) (see the module docstring).
    """

    omega: jax.Array
    damping: jax.Array
    shapes: jax.Array
    coriolis: jax.Array
    centrifugal: jax.Array
    softening: jax.Array

    @property
    def size(self) -> int:
        return self.omega.shape[0]


def _spin_field(field, dofs_per_node: int = beam.DOFS_PER_NODE):
    """e_z x (nodal translation) for every column of a nodal field whose nodes carry
    u_x, u_y first (`dofs_per_node` DOFs each: 6 for the full beam, 3 in-plane); the
    other DOFs -> 0."""
    n = field.shape[0] // dofs_per_node
    u = field.reshape(n, dofs_per_node, -1)
    out = jnp.zeros_like(u).at[:, 0].set(-u[:, 1]).at[:, 1].set(u[:, 0])
    return out.reshape(field.shape)


def crank_fe(crank: ElasticCrank, crank_radius, bearing_positions) -> components.FEComponent:
    """The crankshaft's beam model with the engine's crank radius and bearing positions."""
    geometry = eqx.tree_at(
        lambda g: (g.crank_radius, g.bearing_positions),
        crank.geometry,
        (jnp.asarray(crank_radius), jnp.asarray(bearing_positions)),
    )
    return components.crankshaft(geometry)


def free_free_modes(stiffness, mass, interface_dofs, nodes, n_modes: int, n_interior: int):
    """(omega^2 [rad^2/s^2], full-DOF mass-normalised shapes) of the lowest `n_modes`
    elastic modes of the Craig–Bampton model (`n_interior` fixed-interface modes),
    orthonormalised against rigid motion with mean axes."""
    reduced = craig_bampton(stiffness, mass, interface_dofs, n_interior)
    rigid = beam.rigid_body_modes(nodes, jnp.zeros(3))
    split = rigid_elastic_split(reduced, rigid, np.arange(6), mean_axes=True)
    lam, vec = generalized_eigh(split.stiffness[6:, 6:], split.mass[6:, 6:])
    reduced_shapes = split.transformation[:, 6:] @ vec[:, :n_modes]
    return lam[:n_modes], reduced.transformation @ reduced_shapes


def crank_modes(crank: ElasticCrank, crank_radius, bearing_positions) -> CrankModes:
    """The kept modes and their rotating-frame coefficients (module docstring).

    Args:
        crank: the elastic crank.
        crank_radius: the engine's crank radius [m].
        bearing_positions: the engine's main-bearing axial positions [m], shape (3,).
    """
    fe = crank_fe(crank, crank_radius, bearing_positions)
    stiffness = crank.stiffness_scale * fe.stiffness
    lam, phi = free_free_modes(
        stiffness,
        fe.mass,
        fe.interface_dofs,
        fe.nodes,
        crank.modes,
        crank.fixed_interface_modes,
    )
    omega = jnp.sqrt(lam)
    spin_rigid = beam.rigid_body_modes(fe.nodes, jnp.zeros(3))[:, 5]
    a_phi = _spin_field(phi)
    shapes = phi[fe.interface_dofs].reshape(len(INTERFACE), beam.DOFS_PER_NODE, -1)
    return CrankModes(
        omega=omega,
        damping=2.0 * crank.damping_ratio * omega,
        shapes=shapes,
        coriolis=phi.T @ fe.mass @ a_phi,
        centrifugal=a_phi.T @ fe.mass @ spin_rigid,
        softening=a_phi.T @ fe.mass @ a_phi,
    )


# --- the elastic connecting rod ------------------------------------------------------

_IN_PLANE = np.array([0, 1, 5])  # u_x, u_y, theta_z of a node: the mechanism's plane


class RodModes(eqx.Module):
    """The rod's elastic coordinates s = (stretch, pinned-pinned modes) in its chord frame.

    The in-plane nodal field of the rod (body frame: y along the chord from the big end,
    x across it) is u = R3 V + Psi s, with R3 the rigid fields of the frame (translations
    x, y and the rotation about the big end) and Psi the elastic shapes (stretch: unit
    axial displacement of the small end; each mode normalised to a unit largest lateral
    displacement), so every coordinate is in metres. With V = (R^T v_big_end, theta') the
    frame's velocity in body axes and A the e_z x on nodal translations, the FE kinetic
    energy beyond the rigid rod's is

        dT = V^T (theta' C1 s + C2 s') + s'^T M_s s' / 2 + theta' s'^T G s
             + theta'^2 s^T S s / 2,

    C1 = R3^T M A Psi, C2 = R3^T M Psi, M_s = Psi^T M Psi, G = Psi^T M A Psi,
    S = (A Psi)^T M A Psi; strain energy s^T K_s s / 2 with K_s = Psi^T K Psi diagonal
    (Craig–Bampton constraint and fixed-interface modes are K-orthogonal).

    Attributes:
        stiffness: diagonal of K_s [N/m], shape (m,) (entry 0: the axial stiffness).
        mass: M_s [kg], shape (m, m).
        damping: viscous coefficients 2 zeta sqrt(K_s,kk M_s,kk) [N s/m], shape (m,).
        frame_coupling: C2 [kg; kg m], shape (3, m); spin_coupling: C1, shape (3, m).
        coriolis: G [kg], shape (m, m); softening: S [kg], shape (m, m).
        omega: sqrt(K_s,kk / M_s,kk) [rad/s], shape (m,): the pinned-pinned frequencies
            (entry 0: the stretch on the rod's own mass).
        stations: axial positions of the beam nodes [m], shape (n_nodes,).
        shapes: Psi per node: (u_x [-], u_y [-], theta_z [rad/m]) per unit coordinate,
            shape (n_nodes, 3, m) (u_x, u_y zero at both ends except the stretch's u_y).
    """

    stiffness: jax.Array
    mass: jax.Array
    damping: jax.Array
    frame_coupling: jax.Array
    spin_coupling: jax.Array
    coriolis: jax.Array
    softening: jax.Array
    omega: jax.Array
    stations: jax.Array
    shapes: jax.Array

    @property
    def size(self) -> int:
        return self.stiffness.shape[0]

    @property
    def lateral(self) -> jax.Array:
        """Lateral (x) displacement of each node per unit coordinate, (n_nodes, m)."""
        return self.shapes[:, 0, :]


def rod_fe(rod: ElasticRod, conrod_length) -> components.FEComponent:
    """The connecting rod's beam model with the engine's conrod length."""
    geometry = eqx.tree_at(lambda g: g.length, rod.geometry, jnp.asarray(conrod_length))
    return components.conrod(geometry)


def in_plane(fe: components.FEComponent):
    """(K, M, node y [m]) of the rod's in-plane DOFs (u_x, u_y, theta_z per node, node by
    node); a straight rod's in-plane and out-of-plane fields are uncoupled."""
    n = fe.nodes.shape[0]
    dofs = (beam.DOFS_PER_NODE * np.arange(n)[:, None] + _IN_PLANE).reshape(-1)
    return fe.stiffness[np.ix_(dofs, dofs)], fe.mass[np.ix_(dofs, dofs)], fe.nodes[:, 1]


def _chord_frame_fields(stations):
    """R3: in-plane rigid fields of the chord frame (x, y, rotation about the big end),
    shape (3 n_nodes, 3)."""
    n = stations.shape[0]
    one, zero = jnp.ones(n), jnp.zeros(n)
    fields = [
        jnp.stack([one, zero, zero], axis=1),
        jnp.stack([zero, one, zero], axis=1),
        jnp.stack([-stations, zero, one], axis=1),
    ]
    return jnp.stack([f.reshape(-1) for f in fields], axis=1)


def rod_modes(rod: ElasticRod, conrod_length) -> RodModes:
    """The rod's chord-frame coordinates and their coefficients (`RodModes`).

    Craig–Bampton on the in-plane beam model with the four end translations as the
    interface: the small end's axial constraint mode is the stretch (the other three are
    the frame's rigid motion), the fixed-interface modes are the pinned-pinned ones.
    """
    fe = rod_fe(rod, conrod_length)
    stiffness, mass, stations = in_plane(fe)
    stiffness = rod.stiffness_scale * stiffness
    last = 3 * (stations.shape[0] - 1)
    boundary = (0, 1, last, last + 1)  # big end u_x, u_y; small end u_x, u_y
    reduced = craig_bampton(stiffness, mass, boundary, rod.modes)
    bending = reduced.transformation[:, 4:]
    n = stations.shape[0]
    largest = jnp.max(jnp.abs(bending.reshape(n, 3, -1)[:, 0:2]), axis=(0, 1))
    psi = jnp.concatenate([reduced.transformation[:, 3:4], bending / largest], axis=1)
    a_psi = _spin_field(psi, dofs_per_node=len(_IN_PLANE))
    frame = _chord_frame_fields(stations)
    k_s = jnp.diag(psi.T @ stiffness @ psi)
    m_s = psi.T @ mass @ psi
    m_s = 0.5 * (m_s + m_s.T)
    omega = jnp.sqrt(k_s / jnp.diag(m_s))
    return RodModes(
        stiffness=k_s,
        mass=m_s,
        damping=2.0 * rod.damping_ratio * omega * jnp.diag(m_s),
        frame_coupling=frame.T @ mass @ psi,
        spin_coupling=frame.T @ mass @ a_psi,
        coriolis=psi.T @ mass @ a_psi,
        softening=a_psi.T @ mass @ a_psi,
        omega=omega,
        stations=stations,
        shapes=psi.reshape(n, 3, -1),
    )
