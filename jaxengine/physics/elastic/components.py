"""Beam finite-element models of the crankshaft and the connecting rod.

Axes follow ``jaxengine.physics.kinematics``: ``z`` along the crank axis, ``y`` along the bore axis
toward the head, ``x`` lateral. Both bodies are drawn at geometric crank angle 0 (firing
TDC with zero offsets): the crank throw points along +y, the rod runs from the big end at
the crankpin centre to the small end along +y. Axial positions on the crank are measured
from the throw plane (the crankpin centre), as ``params.MainBearings.positions`` is.

Every dimension is an array leaf of an equinox Module, so K and M are differentiable with
respect to it; mesh densities are static. The paper gives none of these dimensions: each
default is marked (A) with its reason, for a Ricardo E6-size engine (bore 76.2 mm, stroke
111.1 mm). Note the project preset (``presets.ricardo_e6``) uses the paper's 75/120/240 mm
for bore, stroke and rod length; pass ``crank_radius``/``length`` to match it.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ...design.bodies import ConrodGeometry, CrankshaftGeometry
from . import beam

_MM = 1e-3


class FEComponent(eqx.Module):
    """An assembled beam model and its interface.

    Attributes:
        nodes: node coordinates [m], shape (n_nodes, 3).
        elements: static node pairs of each element.
        stiffness, mass: global K, M, shape (6 n_nodes, 6 n_nodes) (``beam`` DOF order).
        interface_nodes: static node index of each interface point.
        interface_names: static names of the interface points, same order.
        total_mass: m [kg], from the element and lumped masses (not from M).
        mass_centre: [m], shape (3,).
        inertia: inertia tensor about the mass centre [kg m^2], shape (3, 3), from the
            same line-and-lumped model (line inertia of each element + its section's
            rotary inertia as M contains it + lumped inertias).
    """

    nodes: jax.Array
    elements: tuple[tuple[int, int], ...] = eqx.field(static=True)
    stiffness: jax.Array
    mass: jax.Array
    interface_nodes: tuple[int, ...] = eqx.field(static=True)
    interface_names: tuple[str, ...] = eqx.field(static=True)
    total_mass: jax.Array
    mass_centre: jax.Array
    inertia: jax.Array

    @property
    def interface_dofs(self) -> np.ndarray:
        """All six DOFs of each interface node, node by node, shape (6 n_interface,)."""
        nodes = np.asarray(self.interface_nodes)[:, None]
        return (beam.DOFS_PER_NODE * nodes + np.arange(beam.DOFS_PER_NODE)).reshape(-1)


class _MeshBuilder:
    """Collects nodes and elements at trace time (structure static, coordinates traced).

    Nodes and sections are kept per chain as arrays, so the traced graph grows with the
    number of chains, not of elements (compile time).
    """

    def __init__(self):
        self.node_blocks, self.elements, self.orientations, self.sections = [], [], [], []
        self.n_nodes = 0

    def node(self, x) -> int:
        self.node_blocks.append(jnp.asarray(x, dtype=float)[None, :])
        self.n_nodes += 1
        return self.n_nodes - 1

    def _position(self, index: int):
        offset = 0
        for block in self.node_blocks:
            if index < offset + block.shape[0]:
                return block[index - offset]
            offset += block.shape[0]
        raise IndexError(index)

    def chain(self, start: int, end_x, n: int, orientation, section_at) -> int:
        """n elements from node ``start`` to a new node at ``end_x``; returns its index.

        ``section_at(s)`` gives (A, Iy, Iz, J) at the fractions s (array, in (0, 1)) along
        the chain, each element taking its midpoint's section.
        """
        x0 = self._position(start)
        fractions = jnp.arange(1, n + 1) / n
        self.node_blocks.append(x0 + fractions[:, None] * (jnp.asarray(end_x) - x0))
        first = self.n_nodes
        self.n_nodes += n
        previous = [start, *range(first, first + n - 1)]
        self.elements.extend(zip(previous, range(first, first + n), strict=True))
        self.orientations.append(jnp.tile(jnp.asarray(orientation, dtype=float), (n, 1)))
        midpoints = (jnp.arange(n) + 0.5) / n
        self.sections.append(tuple(jnp.broadcast_to(p, (n,)) for p in section_at(midpoints)))
        return self.n_nodes - 1

    def assemble(self, material, point_nodes, point_masses, rotary_inertia):
        nodes = jnp.concatenate(self.node_blocks)
        props = [jnp.concatenate(p) for p in zip(*self.sections, strict=True)]
        ones = jnp.ones(len(self.elements))
        sections = (
            material.young * ones,
            material.shear * ones,
            material.density * ones,
            *props,
        )
        orientations = jnp.concatenate(self.orientations)
        k, m = beam.assemble(
            nodes,
            np.asarray(self.elements),
            orientations,
            sections,
            np.asarray(point_nodes),
            jnp.stack(point_masses),
            rotary_inertia,
        )
        return nodes, orientations, sections, k, m


def _line_body_inertia(nodes, elements, orientations, sections, rotary_inertia):
    """Mass, first moment and inertia about the origin of the uniform beam elements.

    Each element: m_e = rho A L at its midpoint c with I_o = m_e (|c|^2 I - c c^T) +
    m_e L^2/12 (I - e e^T) (uniform rod) + rho L (Iy+Iz) e e^T (section polar) and, with
    rotary inertia, rho L (Iy ey ey^T + Iz ez ez^T).
    """
    elements = np.asarray(elements)
    _, _, rho, area, iy, iz, _ = sections
    a, b = nodes[elements[:, 0]], nodes[elements[:, 1]]
    lam, length = jax.vmap(beam.element_rotation)(a, b, orientations)
    ex, ey, ez = lam[:, 0], lam[:, 1], lam[:, 2]
    c = 0.5 * (a + b)
    m = rho * area * length
    eye = jnp.eye(3)
    outer = jnp.einsum

    i_o = (
        m[:, None, None] * (jnp.sum(c**2, 1)[:, None, None] * eye - outer("ni,nj->nij", c, c))
        + (m * length**2 / 12.0)[:, None, None] * (eye - outer("ni,nj->nij", ex, ex))
        + (rho * length * (iy + iz))[:, None, None] * outer("ni,nj->nij", ex, ex)
    )
    if rotary_inertia:
        i_o = i_o + (rho * length)[:, None, None] * (
            iy[:, None, None] * outer("ni,nj->nij", ey, ey)
            + iz[:, None, None] * outer("ni,nj->nij", ez, ez)
        )
    return jnp.sum(m), jnp.sum(m[:, None] * c, 0), jnp.sum(i_o, 0)


def _rigid_properties(nodes, elements, orientations, sections, lumped, rotary_inertia):
    """(total mass, mass centre, inertia about the mass centre) of elements + lumped bodies.

    ``lumped`` lists (position, mass, inertia about own centre) of the point bodies.
    """
    m, first, i_o = _line_body_inertia(nodes, elements, orientations, sections, rotary_inertia)
    eye = jnp.eye(3)
    for x, mp, ip in lumped:
        m = m + mp
        first = first + mp * x
        i_o = i_o + ip + mp * (jnp.dot(x, x) * eye - jnp.outer(x, x))
    centre = first / m
    i_c = i_o - m * (jnp.dot(centre, centre) * eye - jnp.outer(centre, centre))
    return m, centre, i_c


def crankshaft(geometry: CrankshaftGeometry, rotary_inertia: bool = True) -> FEComponent:
    """Beam model of the crankshaft; interface: bearings 1-3, crankpin centre, flywheel.

    Args:
        geometry: dimensions and materials [SI].
        rotary_inertia: static; section rotary inertia in the beam mass (stubby webs).

    Returns:
        :class:`FEComponent` with interface names ``("bearing1", "bearing2", "bearing3",
        "crankpin", "flywheel")``.
    """
    g = geometry
    n = g.elements_per_segment
    r = g.crank_radius
    z_web = 0.5 * (g.pin_length + g.web_thickness)  # web mid-planes at z = -/+ z_web
    journal = lambda s: beam.circle_section(g.journal_radius)  # noqa: E731
    pin = lambda s: beam.circle_section(g.pin_radius)  # noqa: E731
    web = lambda s: beam.rectangle_section(g.web_width, g.web_thickness)  # noqa: E731
    along_z, along_y = (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)  # orientation vectors

    mesh = _MeshBuilder()
    bearing1 = mesh.node(jnp.stack([0.0, 0.0, g.bearing_positions[0]]))
    axis1 = mesh.chain(bearing1, jnp.stack([0.0, 0.0, -z_web]), n, along_z, journal)
    pin1 = mesh.chain(axis1, jnp.stack([0.0, r, -z_web]), n, along_y, web)
    weight1 = mesh.chain(axis1, jnp.stack([0.0, -g.counterweight_radius, -z_web]), n, along_y, web)
    pin_centre = mesh.chain(pin1, jnp.stack([0.0, r, 0.0]), n, along_z, pin)
    pin2 = mesh.chain(pin_centre, jnp.stack([0.0, r, z_web]), n, along_z, pin)
    axis2 = mesh.chain(pin2, jnp.stack([0.0, 0.0, z_web]), n, along_y, web)
    weight2 = mesh.chain(axis2, jnp.stack([0.0, -g.counterweight_radius, z_web]), n, along_y, web)
    bearing2 = mesh.chain(axis2, jnp.stack([0.0, 0.0, g.bearing_positions[1]]), n, along_z, journal)
    bearing3 = mesh.chain(
        bearing2, jnp.stack([0.0, 0.0, g.bearing_positions[2]]), n, along_z, journal
    )
    flywheel = mesh.chain(bearing3, jnp.stack([0.0, 0.0, g.flywheel_position]), n, along_z, journal)

    zero_inertia = jnp.zeros((3, 3))  # counterweights as point masses: their own inertia
    # is small beside the webs' and does not change the interface behaviour much
    flywheel_inertia = jnp.diag(
        jnp.stack(
            [g.flywheel_diametral_inertia, g.flywheel_diametral_inertia, g.flywheel_polar_inertia]
        )
    )
    lumped = [
        (weight1, g.counterweight_mass, zero_inertia),
        (weight2, g.counterweight_mass, zero_inertia),
        (flywheel, g.flywheel_mass, flywheel_inertia),
    ]
    return _component(
        mesh,
        g.material,
        lumped,
        rotary_inertia,
        (bearing1, bearing2, bearing3, pin_centre, flywheel),
        ("bearing1", "bearing2", "bearing3", "crankpin", "flywheel"),
    )


def conrod(geometry: ConrodGeometry, rotary_inertia: bool = True) -> FEComponent:
    """Beam model of the connecting rod; interface: big-end and small-end centres.

    The rod lies along +y from the big end at the origin to the small end at (0, l, 0).

    Args:
        geometry: dimensions and materials [SI].
        rotary_inertia: static; section rotary inertia in the beam mass.

    Returns:
        :class:`FEComponent` with interface names ``("big_end", "small_end")``.
    """
    g = geometry

    def shank(s):
        depth = g.big_end_depth + s * (g.small_end_depth - g.big_end_depth)
        # local y = global x (in-plane depth), local z = -global z (out-of-plane width)
        return beam.rectangle_section(depth, g.width)

    mesh = _MeshBuilder()
    big_end = mesh.node(jnp.zeros(3))
    small_end = mesh.chain(
        big_end, jnp.stack([0.0, g.length, 0.0]), g.n_elements, (1.0, 0.0, 0.0), shank
    )
    lumped = [
        (big_end, g.big_end_mass, jnp.diag(g.big_end_inertia)),
        (small_end, g.small_end_mass, jnp.diag(g.small_end_inertia)),
    ]
    return _component(
        mesh,
        g.material,
        lumped,
        rotary_inertia,
        (big_end, small_end),
        ("big_end", "small_end"),
    )


def _component(mesh, material, lumped, rotary_inertia, interface, names):
    """Assemble a mesh with its lumped (node, mass, inertia) items, each centred on its
    node, into an FEComponent with the given interface nodes, and its rigid mass
    properties from the geometry."""
    point_matrices = [beam.point_mass_matrix(m, i, jnp.zeros(3)) for _, m, i in lumped]
    nodes, orientations, sections, k, m = mesh.assemble(
        material, [p for p, _, _ in lumped], point_matrices, rotary_inertia
    )
    total, centre, inertia = _rigid_properties(
        nodes,
        mesh.elements,
        orientations,
        sections,
        [(nodes[p], mp, ip) for p, mp, ip in lumped],
        rotary_inertia,
    )
    return FEComponent(
        nodes=nodes,
        elements=tuple(mesh.elements),
        stiffness=k,
        mass=m,
        interface_nodes=interface,
        interface_names=names,
        total_mass=total,
        mass_centre=centre,
        inertia=inertia,
    )


def rigid_mass_matrix(component: FEComponent, reference):
    """6x6 rigid-body mass matrix about ``reference`` from the analytic mass properties.

    Same form as ``beam.point_mass_matrix`` with the offset mass centre - reference; to be
    compared with R^T M R (``beam.rigid_body_modes(nodes, reference)``).
    """
    return beam.point_mass_matrix(
        component.total_mass, component.inertia, component.mass_centre - reference
    )
