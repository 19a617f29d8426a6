"""Constrained Lagrangian dynamics of the crank train (seed eq 1) in minimal coordinates.

The bodies (crank + flywheel, connecting rod, piston + pin) are placed by one explicit
kinematic map from the generalised coordinates `q`: the joint constraints (crankpin
revolute, pin revolute, piston in the bore) are solved in closed form inside the map, so
`C(q(z)) = 0` holds identically and no multipliers or stabilisation are needed (see
docs/design.md). Kinetic and potential energy are written once per body; the mass matrix
and the velocity-product terms come from autodiff of the Lagrangian,

    M(q) q'' = Q(q, q', t) + dT/dq - (d^2 T / dq' dq) q' - dV/dq,     M = d^2 T / dq'^2,

and applied forces enter as generalised forces Q = sum J_p(q)^T F_p (virtual work) with
J_p the Jacobian of the point p where F_p acts (`model.applied_points`: one forward-mode
Jacobian of all of them).

Coordinates (SI), in this order; which ones are active is a static `Mechanism`:
    phi      geometric crank angle, rad (from +y, counter-clockwise about +z)
    lateral  piston skirt-axis lateral displacement at pin height, m (+x: thrust side)
    tilt     piston tilt about the pin, rad (+: points above the pin move toward +x)
    jx, jy   crank axis translation at the throw plane, m
    ax, ay   crank axis tilts about x and y, rad (small)
    crank_mode0, ...  elastic modal coordinates of the crankshaft, m sqrt(kg)
             (mass-normalised free-free modes in the body frame, `elastic.flex`)
    rod_stretch, rod_mode0, ...  elastic coordinates of the connecting rod in its chord
             frame, m (chord stretch; pinned-pinned modes scaled to a unit largest lateral
             displacement, `elastic.flex.RodModes`)
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..design.params import Engine
from .elastic.flex import CrankModes, RodModes

GRAVITY = 9.80665  # m/s^2, along -y

ALL_COORDINATES = ("phi", "lateral", "tilt", "jx", "jy", "ax", "ay")


class Mechanism(eqx.Module):
    """Which degrees of freedom are modelled (static structure, not physics numbers).

    Attributes:
        secondary_motion: piston lateral displacement and tilt in the skirt clearance;
            False keeps the piston on the bore axis (primary motion only).
        journal_motion: crank axis translations and tilts in the main bearings; False
            holds the crank axis fixed.
        conjunctions: the lubricated conjunctions (ring film, skirt and bearing friction)
            act on the dynamics; False leaves a frictionless mechanism.
        skirt_friction_moment: apply the skirt friction at the skirt surface (a tilting
            moment R * F about the pin) instead of on the piston axis. Off by default: on
            the straight-skirt preset it drives the piston into top-edge contact within a
            cycle and the solve stalls there (measured; see docs/validation.md).
        crank_modes: elastic modes of the crankshaft (0: rigid crank); their shapes and
            frequencies (`elastic.flex.CrankModes`) come with the model.
        elastic_rod: the connecting rod's chord stretch and `rod_modes` pinned-pinned
            modes (`elastic.flex.RodModes`, with the model); False: rigid rod.
    """

    secondary_motion: bool = eqx.field(static=True, default=False)
    journal_motion: bool = eqx.field(static=True, default=False)
    conjunctions: bool = eqx.field(static=True, default=False)
    skirt_friction_moment: bool = eqx.field(static=True, default=False)
    crank_modes: int = eqx.field(static=True, default=0)
    elastic_rod: bool = eqx.field(static=True, default=False)
    rod_modes: int = eqx.field(static=True, default=0)

    @property
    def coordinates(self) -> tuple[str, ...]:
        names = ["phi"]
        if self.secondary_motion:
            names += ["lateral", "tilt"]
        if self.journal_motion:
            names += ["jx", "jy", "ax", "ay"]
        names += [f"crank_mode{k}" for k in range(self.crank_modes)]
        if self.elastic_rod:
            names += ["rod_stretch"] + [f"rod_mode{k}" for k in range(self.rod_modes)]
        return tuple(names)

    @property
    def size(self) -> int:
        return len(self.coordinates)

    @property
    def rod_size(self) -> int:
        """Elastic coordinates of the rod (stretch + modes; 0 for a rigid rod)."""
        return 1 + self.rod_modes if self.elastic_rod else 0

    @property
    def n_rigid(self) -> int:
        """Rigid-body coordinates (phi first); the crank's modes follow, then the rod's."""
        return self.size - self.crank_modes - self.rod_size

    @property
    def crank_slice(self) -> slice:
        return slice(self.n_rigid, self.n_rigid + self.crank_modes)

    @property
    def rod_slice(self) -> slice:
        return slice(self.size - self.rod_size, self.size)


def named(mechanism: Mechanism, v: jax.Array) -> dict:
    """Named entries of a coordinate (or rate) vector, inactive ones 0; the crank's
    modal part as `modes` and the rod's elastic part as `rod` (empty when rigid), its
    stretch also as `rod_stretch` (0 when rigid). No deflections: see `unpack`."""
    values = dict.fromkeys(ALL_COORDINATES, jnp.zeros((), v.dtype))
    rigid = mechanism.coordinates[: mechanism.n_rigid]
    # one unstack, not a slice and squeeze per entry: this runs under up to three nested
    # derivatives in the vector field's Jacobian, where every equation costs trace time
    values.update(zip(rigid, jnp.unstack(v[: len(rigid)]), strict=True))
    values["modes"] = v[mechanism.crank_slice]
    values["rod"] = v[mechanism.rod_slice]
    values["rod_stretch"] = values["rod"][0] if mechanism.elastic_rod else jnp.zeros((), v.dtype)
    return values


def unpack(mechanism: Mechanism, q: jax.Array, crank: CrankModes | None = None) -> dict:
    """Named coordinates from the active-coordinate vector (`named`), and the crank's
    elastic deflection at its interface nodes (`elastic.flex.INTERFACE`: bearings 1-3,
    crankpin, flywheel) in the global frame, zero for a rigid crank: `elastic_xy` (5, 2)
    [m], `elastic_tilt` (5, 2) [rad] about x and y, `elastic_twist` (5,) [rad] about z.
    """
    values = named(mechanism, q)
    if mechanism.crank_modes:
        if crank is None:
            raise ValueError("an elastic crank needs its CrankModes (model.crank)")
        body = crank.shapes @ values["modes"]  # (5, 6): body-frame deflection per node
        cos, sin = jnp.cos(values["phi"]), jnp.sin(values["phi"])
        rotation = jnp.stack([jnp.stack([cos, -sin]), jnp.stack([sin, cos])])
        # displacements and tilts turned by phi together: (5, 2 kinds, 2) @ R^T
        turned = jnp.stack([body[:, 0:2], body[:, 3:5]], axis=1) @ rotation.T
        values["elastic_xy"] = turned[:, 0]
        values["elastic_tilt"] = turned[:, 1]
        values["elastic_twist"] = body[:, 5]
    else:
        values["elastic_xy"] = jnp.zeros((5, 2), q.dtype)
        values["elastic_tilt"] = jnp.zeros((5, 2), q.dtype)
        values["elastic_twist"] = jnp.zeros((5,), q.dtype)
    return values


def _rot(angle, vec):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1]])


def crank_axis(engine: Engine, c: dict) -> jax.Array:
    """Crank axis (x, y) at the throw plane z = 0, m."""
    return jnp.stack([engine.geometry.crank_offset + c["jx"], c["jy"]])


def journal_centre(engine: Engine, c: dict, z) -> jax.Array:
    """Crank axis (x, y) at axial position z [m]; small tilts: x += z ay, y -= z ax."""
    return jnp.stack([engine.geometry.crank_offset + c["jx"] + z * c["ay"], c["jy"] - z * c["ax"]])


def bearing_journal(engine: Engine, c: dict, i) -> jax.Array:
    """Centre (x, y) of main journal i (0-2) [m]: the crank axis there plus its elastic
    deflection."""
    return journal_centre(engine, c, engine.bearings.positions[i]) + c["elastic_xy"][i]


def crankpin(engine: Engine, c: dict) -> jax.Array:
    """Crankpin centre (x, y), m: axis + r (-sin phi, cos phi) + elastic deflection."""
    r = engine.geometry.crank_radius
    rigid = crank_axis(engine, c) + r * jnp.stack([-jnp.sin(c["phi"]), jnp.cos(c["phi"])])
    return rigid + c["elastic_xy"][3]


def crank_rotation(c: dict, node: int):
    """Rotation of the crank about z at interface node `node` [rad]: phi plus its twist
    (0-2: bearings, 3: crankpin, 4: flywheel)."""
    return c["phi"] + c["elastic_twist"][node]


def drive_direction(mechanism: Mechanism, crank: CrankModes | None, dtype=jnp.float64):
    """d(flywheel rotation)/dq: where a torque on the flywheel (the dynamometer's) acts,
    e_phi plus the flywheel's twist per modal coordinate; its speed is this . q'."""
    out = jnp.zeros(mechanism.size, dtype).at[0].set(1.0)
    if mechanism.crank_modes:
        out = out.at[mechanism.crank_slice].set(crank.shapes[4, 5])
    return out


def flywheel_tilt(c: dict) -> jax.Array:
    """Tilt of the flywheel about x [rad] (nodding): the axis tilt plus elastic rotation."""
    return c["ax"] + c["elastic_tilt"][4, 0]


def rod_chord(engine: Engine, c: dict) -> jax.Array:
    """Length of the rod's chord, big-end to small-end centre [m]: l + stretch."""
    return engine.geometry.conrod_length + c["rod_stretch"]


def rod_ends(engine: Engine, c: dict) -> tuple[jax.Array, jax.Array]:
    """(crankpin, gudgeon pin) centres (x, y) [m]: the pin's x from the piston's lateral
    position and pin offset, its y from the rod constraint |pin - crankpin| = chord
    (closed form, upper branch). Both at once: callers that need both (the rod's angle,
    the mass centres) evaluate the crankpin once."""
    g = engine.geometry
    cp = crankpin(engine, c)
    x_pin = c["lateral"] + g.pin_offset
    dx = x_pin - cp[0]
    return cp, jnp.stack([x_pin, cp[1] + jnp.sqrt(rod_chord(engine, c) ** 2 - dx**2)])


def gudgeon_pin(engine: Engine, c: dict) -> jax.Array:
    """Gudgeon pin centre (x, y), m (`rod_ends`)."""
    return rod_ends(engine, c)[1]


def _chord_angle(cp, pin) -> jax.Array:
    """Angle of the chord crankpin -> pin from +y, rad (positive toward -x)."""
    d = pin - cp
    return jnp.arctan2(-d[0], d[1])


def conrod_angle(engine: Engine, c: dict) -> jax.Array:
    """Angle of the rod axis (big end -> small end) from +y, rad (positive toward -x)."""
    return _chord_angle(*rod_ends(engine, c))


def _piston_point_from_pin(engine: Engine, pin, tilt, z, x_from_axis=0.0) -> jax.Array:
    """A point of the piston at height z above the pin and x_from_axis from the piston
    axis, m, from the pin centre (x, y) [m] and the tilt [rad] (`rod_ends`): the piston
    rotates about the pin by the tilt (exact rotation)."""
    local = jnp.stack([x_from_axis - engine.geometry.pin_offset, jnp.asarray(z)])
    # tilt > 0 moves points above the pin toward +x: a clockwise rotation about +z
    return pin + _rot(-tilt, local)


def crank_cg(engine: Engine, c: dict) -> jax.Array:
    """Mass centre (x, y) of crank + flywheel, m: unbalance u = m * offset toward the pin."""
    m = engine.masses
    offset = m.crank_unbalance / m.crank_mass
    axis = journal_centre(engine, c, m.crank_cg_position)
    return axis + offset * jnp.stack([-jnp.sin(c["phi"]), jnp.cos(c["phi"])])


def _points_and_big_end(engine: Engine, mechanism: Mechanism, q, crank=None):
    """(`_point_coordinates`, the big-end centre (x, y) [m]): the rod's chord frame is
    (big end, r[2]), whose rates the elastic rod's kinetic energy takes."""
    m = engine.masses
    c = unpack(mechanism, q, crank)
    cp, pin = rod_ends(engine, c)
    # the rigid rod rides the chord frame: its mass centre a fixed distance from the big end
    rod_cg = cp + (m.conrod_cg_from_big_end / rod_chord(engine, c)) * (pin - cp)
    piston_cg = _piston_point_from_pin(engine, pin, c["tilt"], -m.piston_cg_below_pin)
    points = jnp.concatenate(
        [
            rod_cg,
            jnp.atleast_1d(_chord_angle(cp, pin)),
            piston_cg,
            jnp.atleast_1d(-c["tilt"]),
            crank_cg(engine, c),
        ]
    )
    return points, cp


def _point_coordinates(engine: Engine, mechanism: Mechanism, q, crank=None):
    """Mass-centre coordinates and body angles r [m or rad] whose rates make up the
    translational and planar kinetic energy T = sum_k w_k (d r_k/dt)^2 / 2 (weights w_k
    from `_point_weights`, vertical entries marked by `_HEIGHTS`); r[2] is the rod's
    chord angle."""
    return _points_and_big_end(engine, mechanism, q, crank)[0]


def _point_weights(engine: Engine) -> jax.Array:
    """Masses [kg] and inertias [kg m^2] of the entries of `_point_coordinates`."""
    m = engine.masses
    m_piston = m.piston + m.pin
    return jnp.stack(
        [
            m.conrod,
            m.conrod,
            m.conrod_inertia,
            m_piston,
            m_piston,
            m.piston_inertia,
            m.crank_mass,
            m.crank_mass,
        ]
    )


_HEIGHTS = np.array([0, 1, 0, 0, 1, 0, 0, 1], dtype=bool)  # which entries of r are y


def _rotor_kinetic(engine: Engine, mechanism: Mechanism, q, qd, crank=None):
    """Spin and tilt kinetic energy [J] of crank + flywheel about its mass centre, and
    that of its elastic modes.

    Axisymmetric rotor with small tilts: T = I_t (ax'^2 + ay'^2)/2 + I_p (phi' + ax' ay)^2/2
    (the cross term carries the gyroscopic coupling). I_p here is the polar inertia about
    the mass centre: the unbalance's own m e^2 is in the translational part. An elastic
    crank adds T_el = xi'^T xi'/2 + phi' xi'^T G xi + phi'^2 (c^T xi + xi^T S xi/2) (the
    spinning body frame, `elastic.flex`).
    """
    m = engine.masses
    c, cd = named(mechanism, q), named(mechanism, qd)
    offset = m.crank_unbalance / m.crank_mass
    polar_about_cg = m.crank_inertia - m.crank_mass * offset**2
    spin = cd["phi"] + cd["ax"] * c["ay"]
    rigid = 0.5 * (
        m.crank_tilt_inertia * (cd["ax"] ** 2 + cd["ay"] ** 2) + polar_about_cg * spin**2
    )
    if not mechanism.crank_modes:
        return rigid
    xi, xi_d, w = c["modes"], cd["modes"], cd["phi"]
    elastic = 0.5 * xi_d @ xi_d + w * (xi_d @ crank.coriolis @ xi)
    elastic = elastic + w**2 * (crank.centrifugal @ xi + 0.5 * xi @ crank.softening @ xi)
    return rigid + elastic


def _rod_frame_kinetic(rod: RodModes, frame, frame_rate, s, s_rate):
    """Kinetic energy of the rod's elastic field beyond its rigid chord-frame motion [J]
    in the frame's coordinates p = (big end x, y [m], chord angle theta [rad]) and the
    rod's s (`elastic.flex.RodModes`): dT = V^T (theta' C1 s + C2 s') + s'^T M_s s'/2
    + theta' s'^T G s + theta'^2 s^T S s/2, V = (R(theta)^T big end', theta') the frame's
    velocity in body axes. It depends on p through theta only."""
    theta, theta_rate = frame[2], frame_rate[2]
    v = jnp.concatenate([_rot(-theta, frame_rate[:2]), jnp.atleast_1d(theta_rate)])
    coupling = v @ (theta_rate * (rod.spin_coupling @ s) + rod.frame_coupling @ s_rate)
    own = 0.5 * s_rate @ rod.mass @ s_rate + theta_rate * (s_rate @ rod.coriolis @ s)
    return coupling + own + 0.5 * theta_rate**2 * (s @ rod.softening @ s)


def _turn_left(vec):
    """e_z x vec for a plane vector: (-vec_y, vec_x); d(R(theta) v)/d theta = R(theta)
    applied to e_z x v."""
    return jnp.stack([-vec[1], vec[0]])


def _rod_frame_terms(rod: RodModes, frame, frame_rate, s, s_rate):
    """Lagrange's terms of `_rod_frame_kinetic` in its coordinates p = (big end c [m],
    chord angle theta [rad], s): (K, b) with d/dt dT/dp' - dT/dp = K p'' - b, in closed
    form (dT is quadratic in p'; the same terms as `_kinetic_terms` of it, fewer
    operations under the solver's derivatives).

    With R = R(theta), u = R^T c' (the big end's velocity in body axes), J = e_z x,
    a = C1 s, w = theta' a_xy + C2_xy s' (C_xy: rows 0-1 of C, C_t: row 2):
    K_cc = 0, K_c,theta = R a_xy, K_c,s = R C2_xy, K_theta,theta = 2 a_t + s^T S s,
    K_theta,s = C2_t + G s, K_ss = M_s; and b = dT/dp - (d/dt dT/dp' at p'' = 0):
    b_c = -theta' R (J w + C1_xy s'),
    b_theta = -(J u) . C2_xy s' - u . C1_xy s' - theta' (2 C1_t . s' + s'^T (S + S^T) s)
    - s'^T G s',
    b_s = theta' C1_xy^T u + theta'^2 C1_t + theta' (G^T - G) s' + theta'^2 (S + S^T) s / 2
    + theta' C2_xy^T J u.
    """
    theta, theta_rate = frame[2], frame_rate[2]
    c1, c2 = rod.spin_coupling, rod.frame_coupling
    softening = rod.softening + rod.softening.T
    a = c1 @ s
    c2_s_rate = c2[:2] @ s_rate
    c1_s_rate = c1[:2] @ s_rate
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    rotation = jnp.stack([jnp.stack([cos, -sin]), jnp.stack([sin, cos])])
    u = rotation.T @ frame_rate[:2]
    turned_u = _turn_left(u)
    w = theta_rate * a[:2] + c2_s_rate
    rotated_c2 = rotation @ c2[:2]
    k_c_theta = rotation @ a[:2]
    k_theta_theta = 2.0 * a[2] + s @ rod.softening @ s
    k_theta_s = c2[2] + rod.coriolis @ s
    top = jnp.concatenate([jnp.zeros((2, 2), s.dtype), k_c_theta[:, None], rotated_c2], axis=1)
    middle = jnp.concatenate([k_c_theta, k_theta_theta[None], k_theta_s])[None]
    bottom = jnp.concatenate([rotated_c2.T, k_theta_s[:, None], rod.mass], axis=1)  # M_s symmetric
    mass = jnp.concatenate([top, middle, bottom])
    b_c = -theta_rate * (rotation @ (_turn_left(w) + c1_s_rate))
    b_theta = (
        -turned_u @ c2_s_rate
        - u @ c1_s_rate
        - theta_rate * (2.0 * c1[2] @ s_rate + s_rate @ softening @ s)
        - s_rate @ rod.coriolis @ s_rate
    )
    b_s = (
        theta_rate * (c1[:2].T @ u + c2[:2].T @ turned_u)
        + theta_rate**2 * (c1[2] + 0.5 * softening @ s)
        + theta_rate * ((rod.coriolis.T - rod.coriolis) @ s_rate)
    )
    return mass, jnp.concatenate([b_c, b_theta[None], b_s])


def _rod_kinetic(
    engine: Engine, mechanism: Mechanism, q, qd, crank=None, rod: RodModes | None = None
):
    """`_rod_frame_kinetic` at the generalised coordinates q and rates qd [J]; 0 if rigid."""
    if not mechanism.elastic_rod:
        return jnp.zeros((), q.dtype)

    def frame(q):
        cp, pin = rod_ends(engine, unpack(mechanism, q, crank))
        return jnp.concatenate([cp, jnp.atleast_1d(_chord_angle(cp, pin))])

    p, p_rate = jax.jvp(frame, (q,), (qd,))
    s, s_rate = named(mechanism, q)["rod"], named(mechanism, qd)["rod"]
    return _rod_frame_kinetic(rod, p, p_rate, s, s_rate)


def crank_strain_energy(mechanism: Mechanism, q, crank=None):
    """Strain energy of the crank's modes, xi^T Omega^2 xi / 2 [J] (0 if rigid)."""
    if not mechanism.crank_modes:
        return jnp.zeros((), q.dtype)
    return 0.5 * jnp.sum((crank.omega * named(mechanism, q)["modes"]) ** 2)


def rod_strain_energy(mechanism: Mechanism, q, rod: RodModes | None = None):
    """Strain energy of the rod's coordinates, s^T K_s s / 2 [J] (0 if rigid)."""
    if not mechanism.elastic_rod:
        return jnp.zeros((), q.dtype)
    return 0.5 * jnp.sum(rod.stiffness * named(mechanism, q)["rod"] ** 2)


def strain_energy(mechanism: Mechanism, q, crank=None, rod=None):
    """Elastic strain energy of crank and rod [J] (0 for rigid bodies)."""
    return crank_strain_energy(mechanism, q, crank) + rod_strain_energy(mechanism, q, rod)


def energies(engine: Engine, mechanism: Mechanism, q, qd, crank=None, rod=None):
    """Total kinetic and potential (gravity + strain) energy of the mechanism, J."""
    r, v = jax.jvp(lambda q: _point_coordinates(engine, mechanism, q, crank), (q,), (qd,))
    w = _point_weights(engine)
    kinetic = 0.5 * jnp.sum(w * v**2) + _rotor_kinetic(engine, mechanism, q, qd, crank)
    kinetic = kinetic + _rod_kinetic(engine, mechanism, q, qd, crank, rod)
    potential = GRAVITY * jnp.sum(jnp.where(_HEIGHTS, w * r, 0.0))
    return kinetic, potential + strain_energy(mechanism, q, crank, rod)


def jacobian_and_values(fn, x):
    """(d fn/dx, fn(x)) by forward mode, fn's value from the Jacobian's own primal
    evaluation (a pytree of arrays: each Jacobian leaf has shape value.shape + x.shape)."""

    def with_value(x):
        value = fn(x)
        return value, value

    return jax.jacfwd(with_value, has_aux=True)(x)


def _kinetic_terms(kinetic, x, xd):
    """Lagrange's terms of a kinetic energy T(x, x'): (d^2T/dx'^2, dT/dx - (d^2T/dx' dx) x'),
    i.e. d/dt dT/dx' - dT/dx = M x'' - b. dT/dx' is differentiated along each e_i in x' (the
    mass matrix) and along x' in x (the mixed term) by one traced jvp, vmapped over the
    n + 1 directions: one copy of T's expression in the program, not three."""
    n = x.size
    tangents_x = jnp.zeros((n + 1, n), x.dtype).at[n].set(xd)
    tangents_xd = jnp.eye(n + 1, n, dtype=x.dtype)
    (d_kinetic_dx, _), (_, second) = jax.vmap(
        lambda tx, txd: jax.jvp(jax.grad(kinetic, argnums=(0, 1)), (x, xd), (tx, txd)),
        out_axes=((None, None), 0),
    )(tangents_x, tangents_xd)
    return second[:n], d_kinetic_dx - second[n]


def lagrange_terms(engine: Engine, mechanism: Mechanism, q, qd, crank=None, rod=None):
    """Mass matrix M(q) and the conservative right-hand side of seed eq (1).

    With elastic bodies (`crank`, `rod`: their modes) the strain energy's -dV/dq joins h
    and their elastic kinetic energy joins T.
    With T = sum_k w_k r_k'^2 / 2 + T_rotor and r = r(q), Lagrange's equations give
    M = J^T W J + d^2 T_rotor/dq'^2 and
    h = -J^T W (J' q') - J^T (g W e_y) + dT_rotor/dq - (d^2 T_rotor/dq' dq) q',
    J = dr/dq by forward-mode autodiff and J' q' = d^2 r/dt^2 at q'' = 0 by a nested jvp;
    the rotor's terms by autodiff of its Lagrangian (`_kinetic_terms`).

    The elastic rod's dT(p, p') is written in its own coordinates p = (chord frame, s)
    (`_rod_frame_kinetic`; its terms there in closed form, `_rod_frame_terms`); with
    G = dp/dq (p' = G q', p'' = G q'' + G' q'), Lagrange's operator transforms as
    E_q[T] = G^T E_p[T] (the G' terms of d/dt dT/dq' and of dT/dq cancel: d(G q')/dq = G'
    by the symmetry of second derivatives), so its terms are G^T M_p G and
    G^T (b_p - M_p G' q'), with G and G' q' of the frame rows of J and J' q'. The frame's
    kinematics is then differentiated twice, as the mass centres are, not under the four
    nested derivatives of autodiff of dT(q, q').

    Returns:
        (M, h).
    """
    elastic_rod = mechanism.elastic_rod

    def coords(q):
        points, big_end = _points_and_big_end(engine, mechanism, q, crank)
        return (points, big_end) if elastic_rod else (points,)

    w = _point_weights(engine)
    jac, values = jacobian_and_values(coords, q)
    _, convective = jax.jvp(lambda q: jax.jvp(coords, (q,), (qd,))[1], (q,), (qd,))
    weight = GRAVITY * jnp.where(_HEIGHTS, w, 0.0)
    mass = jac[0].T @ (w[:, None] * jac[0])
    h = -jac[0].T @ (w * convective[0] + weight)

    def rotor(q, qd):
        return _rotor_kinetic(engine, mechanism, q, qd, crank)

    rotor_mass, rotor_h = _kinetic_terms(rotor, q, qd)
    mass, h = mass + rotor_mass, h + rotor_h
    if elastic_rod:
        n_s = mechanism.rod_size
        select_s = jnp.eye(mechanism.size, dtype=q.dtype)[mechanism.rod_slice]
        to_p = jnp.concatenate([jac[1], jac[0][2:3], select_s])  # G = dp/dq
        p = jnp.concatenate([values[1], values[0][2:3], named(mechanism, q)["rod"]])
        p_convective = jnp.concatenate([convective[1], convective[0][2:3], jnp.zeros(n_s, q.dtype)])
        pd = to_p @ qd
        rod_mass, rod_b = _rod_frame_terms(rod, p[:3], pd[:3], p[3:], pd[3:])
        mass = mass + to_p.T @ rod_mass @ to_p
        h = h + to_p.T @ (rod_b - rod_mass @ p_convective)
    h = h - jax.grad(lambda q: strain_energy(mechanism, q, crank, rod))(q)
    return mass, h


def coordinate_torque(mechanism: Mechanism, name: str, value, dtype=jnp.float64) -> jax.Array:
    """Generalised force acting directly on one coordinate (a torque on phi, tilt, ...)."""
    out = jnp.zeros(mechanism.size, dtype)
    if name not in mechanism.coordinates:
        return out
    return out.at[mechanism.coordinates.index(name)].set(value)


def constraint_residuals(engine: Engine, mechanism: Mechanism, q) -> jax.Array:
    """The joint constraints C(q) of seed eq (1), which the kinematic map satisfies
    identically: |pin - crankpin| - chord (rod), |crankpin - axis| - r (crank throw, rigid
    crank), pin x - (lateral + pin offset)."""
    c = unpack(mechanism, q)
    cp, pin = rod_ends(engine, c)
    g = engine.geometry
    throw = cp - crank_axis(engine, c)
    return jnp.stack(
        [
            jnp.linalg.norm(pin - cp) - rod_chord(engine, c),
            jnp.linalg.norm(throw) - g.crank_radius,
            pin[0] - (c["lateral"] + g.pin_offset),
        ]
    )
