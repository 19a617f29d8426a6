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

from . import beam, components
from .craig_bampton import craig_bampton, generalized_eigh, rigid_elastic_split

INTERFACE = ("bearing1", "bearing2", "bearing3", "crankpin", "flywheel")
"""Interface nodes of the crankshaft, in the order of `CrankModes.shapes`."""


class ElasticCrank(eqx.Module):
    """An elastic crankshaft: its beam geometry and what of its modes to keep.

    The crank radius and the bearing positions of `geometry` are replaced by the engine's
    (`crank_modes`), so the beam model and the multibody model share their layout.

    Attributes:
        geometry: beam dimensions [SI] (defaults marked (A) in `components`).
        damping_ratio: modal damping ratio of every kept mode [-] (A: 2 %, typical of
            a steel crankshaft in its bearings).
        stiffness_scale: factor on the beam stiffness [-]; 1 is the steel crank, a large
            value tends to the rigid crank (the stiff-limit check).
        modes: static, elastic modes kept (the lowest free-free ones).
        fixed_interface_modes: static, Craig–Bampton interior modes before the
            orthonormalisation (more than `modes`, so the kept ones converge).
    """

    geometry: components.CrankshaftGeometry = components.CrankshaftGeometry()
    damping_ratio: jax.Array = eqx.field(default=0.02, converter=jnp.asarray)
    stiffness_scale: jax.Array = eqx.field(default=1.0, converter=jnp.asarray)
    modes: int = eqx.field(default=6, static=True)
    fixed_interface_modes: int = eqx.field(default=16, static=True)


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


def _spin_field(phi_full):
    """e_z x (nodal translation) for every column of a full-DOF field; rotations -> 0."""
    n = phi_full.shape[0] // beam.DOFS_PER_NODE
    u = phi_full.reshape(n, beam.DOFS_PER_NODE, -1)
    out = jnp.zeros_like(u)
    out = out.at[:, 0].set(-u[:, 1]).at[:, 1].set(u[:, 0])
    return out.reshape(phi_full.shape)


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
