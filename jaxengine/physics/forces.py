"""The applied forces on the mechanism and everything reported about them.

One function, `evaluate`, computes at a state every generalised force that drives the
dynamics *and* every diagnostic channel and power that is reported; the vector field and
the output channels both call it, so no force has a second implementation for reporting.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..design.params import Engine
from . import gas, kinematics, multibody, tribology
from .elastic.flex import INTERFACE, CrankModes, RodModes, crank_modes, rod_modes
from .multibody import Mechanism
from .narrow import narrow_jvp, tangent_fence

DRIVES = ("dynamometer", "prescribed_speed")
SKIRT_SIDES = (1.0, -1.0)  # thrust (+x), anti-thrust: the order of the skirt results
# Simpson segments of the skirt law in the vector field. On the states of a coupled E6
# cycle the law converges to first order (the pressure clip at ambient is a step on the
# grid's scale); against 8192 segments, 32 give friction within 2.9e-5 and lateral force
# within 1.6e-6 of their peaks (64: 1.5e-5, 7.9e-7) and the cycle's total friction loss
# within 5e-7 (docs/performance.md, "The skirt grid and the reverse pass's checkpoints";
# benchmarks/skirt_grid.py). A Rodas4 cycle at rtol 1e-2 takes 0.053 s with 32, 0.076 s
# with 64.
SKIRT_GRID = 32


class Prepared(eqx.Module):
    """The engine prepared for a solve: the mechanism (static structure), the drive, and
    what is precomputed from the engine once per solve: the cylinder-pressure table and,
    for elastic bodies, their modes."""

    mechanism: Mechanism
    pressure: gas.PressureTable
    drive: str = eqx.field(static=True, default="dynamometer")
    crank: CrankModes | None = None
    rod: RodModes | None = None


def prepare(engine: Engine, mechanism: Mechanism, drive: str = "dynamometer") -> Prepared:
    """`Prepared` of the engine for this mechanism and drive ("dynamometer" or
    "prescribed_speed")."""
    if drive not in DRIVES:
        raise ValueError(f"drive={drive!r}: allowed {DRIVES}")
    crank = None
    if mechanism.crank_modes:
        if engine.crankshaft is None or engine.crankshaft.modes != mechanism.crank_modes:
            raise ValueError("mechanism.crank_modes must equal engine.crankshaft.modes")
        crank = crank_modes(
            engine.crankshaft, engine.geometry.crank_radius, engine.bearings.positions
        )
    rod = None
    if mechanism.elastic_rod:
        if engine.connecting_rod is None or engine.connecting_rod.modes != mechanism.rod_modes:
            raise ValueError("mechanism.rod_modes must equal engine.connecting_rod.modes")
        rod = rod_modes(engine.connecting_rod, engine.geometry.conrod_length)
    return Prepared(
        mechanism=mechanism,
        pressure=gas.pressure_table(engine),
        drive=drive,
        crank=crank,
        rod=rod,
    )


class Evaluation(eqx.Module):
    """Forces and diagnostics at one state."""

    generalised_force: jax.Array  # N or N m per coordinate (without the drive torque)
    extra_rates: jax.Array  # d/dt of the first-order states (ring film), SI
    powers: dict  # W, for the energy accumulators (see `power_names`)
    channels: dict  # reported diagnostics, SI


def extra_names(mechanism: Mechanism) -> tuple[str, ...]:
    """First-order (non-inertial) states: the ring film when conjunctions are modelled."""
    return ("ring_film",) if mechanism.conjunctions else ()


def power_names(prepared: Prepared) -> tuple[str, ...]:
    """Powers `evaluate` returns (static order), accumulated into energies per cycle.

    `gas` is the gas force's power; the conjunction names carry their friction power
    (negative: dissipated); `film_normal` the power of the films' normal forces on the
    piston and journals (squeeze-film dissipation, part of the energy balance);
    `elastic_damping` the structural damping's power in the elastic crank and rod.
    """
    mech = prepared.mechanism
    names = ["gas"]
    if mech.conjunctions:
        names.append("ring")
        if mech.secondary_motion:
            names += ["skirt_thrust", "skirt_antithrust"]
        if mech.journal_motion:
            names += ["bearing1", "bearing2", "bearing3"]
    if mech.secondary_motion or mech.journal_motion:
        names.append("film_normal")
    if mech.crank_modes or mech.elastic_rod:
        names.append("elastic_damping")
    return tuple(names)


def _coords(prepared: Prepared, q) -> dict:
    """Named coordinates (and the elastic crank's deflections) at q."""
    return multibody.unpack(prepared.mechanism, q, prepared.crank)


class Points(eqx.Module):
    """The points where applied forces act (`applied_points`): their values, velocities
    (J q') and Jacobians J = d value/dq, one dict entry each (a Jacobian's shape is the
    value's shape + (n,)); a force F on a point does the generalised work J^T F."""

    value: dict
    velocity: dict
    jacobian: dict

    def force(self, name: str, force) -> jax.Array:
        """Generalised force [N or N m] of `force` (the point's shape) acting on point `name`."""
        jac = self.jacobian[name]
        return jnp.tensordot(force, jac, axes=force.ndim)


def applied_points(engine: Engine, prepared: Prepared, q, qd) -> Points:
    """The coordinates where the applied forces act, from one forward-mode Jacobian of
    the kinematics (not a derivative trace per point):

        ring_belt        piston axis at the ring's height, y [m]: where the ring friction
                         and the gas force act (axial; any point on the axis gives the gas
                         force the same generalised force);
        skirt            (2,) the thrust and anti-thrust skirt surface points at mid-skirt,
                         y [m] (their friction); without skirt_friction_moment both are
                         the point on the axis, computed once;
        pin              (2,) gudgeon pin centre (x, y) [m];
        journals         (3, 2) main journal centres from the nominal axis (x, y) [m];
        journal_turns    (3,) rotation of the crank at each journal [rad] (friction torque);
        flywheel_tilt    nodding of the flywheel about x [rad].

    Only the entries the mechanism uses: no skirt without secondary motion and
    conjunctions, no journals without journal motion."""
    mech = prepared.mechanism

    def points(q):
        c = _coords(prepared, q)
        pin = multibody.gudgeon_pin(engine, c)
        cos, sin = jnp.cos(c["tilt"]), jnp.sin(c["tilt"])

        def on_piston(z, x_from_axis=0.0):
            """y of a piston point (`multibody._piston_point_from_pin`), the tilt's cos, sin
            shared."""
            return pin[1] - sin * (x_from_axis - engine.geometry.pin_offset) + cos * z

        out = {"ring_belt": on_piston(engine.ring.height_above_pin), "pin": pin}
        if mech.conjunctions and mech.secondary_motion:
            skirt = engine.skirt
            z_mid = skirt.top_above_pin - 0.5 * skirt.length
            if mech.skirt_friction_moment:
                arm = 0.5 * engine.geometry.bore
                out["skirt"] = jnp.stack([on_piston(z_mid, side * arm) for side in SKIRT_SIDES])
            else:
                out["skirt"] = jnp.broadcast_to(on_piston(z_mid), (len(SKIRT_SIDES),))
        if mech.journal_motion:
            axis = jnp.stack([engine.geometry.crank_offset, jnp.zeros((), q.dtype)])
            out["journals"] = jnp.stack(
                [multibody.bearing_journal(engine, c, i) - axis for i in range(3)]
            )
            out["journal_turns"] = jnp.stack([multibody.crank_rotation(c, i) for i in range(3)])
            out["flywheel_tilt"] = multibody.flywheel_tilt(c)
        return out

    jacobian, value = multibody.jacobian_and_values(points, q)
    velocity = jax.tree.map(lambda jac: jac @ qd, jacobian)
    return Points(value=value, velocity=velocity, jacobian=jacobian)


def _finite_or(x, fallback):
    """x where finite, else fallback (keeps root finds and linear solves well-posed)."""
    ok = jnp.isfinite(x)
    return jnp.where(ok, x, fallback)


def _viscosity(engine: Engine, temperature_c):
    lub = engine.lubricant
    return tribology.vogel_viscosity(temperature_c, a=lub.vogel_a, b=lub.vogel_b, c=lub.vogel_c)


def _ring(engine: Engine, points: Points, h_ring, p_gas, piston_velocity, channels, powers):
    """Ring film rate, friction generalised force; seed eqs 6-7, 13-15."""
    ring, lub, bore = engine.ring, engine.lubricant, engine.geometry.bore
    circumference = jnp.pi * bore
    u = piston_velocity
    thermal = tribology.thermal_viscosity(
        u,
        tribology.ring_film(h_ring, ring.roughness),  # > 0 whatever state the solver tries
        ring.face_width,
        lub.liner_temperature,
        lub.density,
        lub.specific_heat,
        lub.conductivity,
        vogel_a=lub.vogel_a,
        vogel_b=lub.vogel_b,
        vogel_c=lub.vogel_c,
        length=circumference,
    )
    # A failing implicit stage can hand the vector field non-finite states; the root finds
    # inside the ring law must see finite numbers so the solver can reject the step.
    u, h_ring, p_gas = (_finite_or(x, 1.0) for x in (u, h_ring, p_gas))
    # the laws' tangents stored once, not recomputed in each use (`narrow.tangent_fence`)
    thermal = tangent_fence(thermal)
    h_rate, _, _ = tribology.ring_radial_balance(
        thermal.viscosity,
        u,
        h_ring,
        p_gas,
        ring,
        engine.surfaces,
        bore,
        engine.combustion.crankcase_pressure,
    )
    h_rate = tangent_fence(h_rate)
    res = tangent_fence(
        tribology.ring_conjunction(
            thermal.viscosity, u, h_ring, h_rate, ring, engine.surfaces, circumference
        )
    )

    force = points.force("ring_belt", res.friction)
    powers["ring"] = res.friction * points.velocity["ring_belt"]
    channels.update(
        ring_film=h_ring,
        ring_load_hydro=res.hydro_load,
        ring_load_asperity=res.asperity_load,
        ring_friction=res.friction,
        ring_friction_coefficient=res.friction_coefficient,
        ring_heat_convection=thermal.heat_convection,
        ring_heat_conduction=thermal.heat_conduction,
        ring_power_loss=res.power_loss,
        ring_temperature=thermal.effective_temperature,
        ring_squeeze_velocity=h_rate,
    )
    return force, h_rate


@narrow_jvp
def _skirt_both_sides(
    eta, piston_velocity, lateral, tilt, lateral_velocity, tilt_rate, skirt, surfaces
):
    """SkirtResult of the thrust (index 0) and anti-thrust (1) sides: one vmapped law.

    A narrow JVP (`narrow.py`): in the solvers' Jacobian its ~5 live inputs (piston
    velocity, lateral, tilt and their rates) carry the 16 state tangents across its grid."""
    return jax.vmap(
        lambda side: tribology.skirt_side(
            side,
            eta,
            piston_velocity,
            lateral,
            tilt,
            lateral_velocity,
            tilt_rate,
            skirt,
            surfaces,
            n_grid=SKIRT_GRID,
        )
    )(jnp.array(SKIRT_SIDES))


def _skirt(engine: Engine, prepared, points: Points, qd, c, cd, piston_velocity, channels, powers):
    """Thrust and anti-thrust skirt films: lateral force, moment and friction.

    Both sides come from one vmapped call of the same law (compiled once)."""
    mech = prepared.mechanism
    skirt = engine.skirt
    eta = _viscosity(engine, engine.lubricant.liner_temperature)
    res = _skirt_both_sides(
        eta,
        piston_velocity,
        c["lateral"],
        c["tilt"],
        cd["lateral"],
        cd["tilt"],
        skirt,
        engine.surfaces,
    )
    normal = multibody.coordinate_torque(
        mech, "lateral", jnp.sum(res.force_x)
    ) + multibody.coordinate_torque(mech, "tilt", jnp.sum(res.moment))
    total = normal
    for k, name in enumerate(("thrust", "antithrust")):
        if mech.conjunctions:
            total = total + res.friction[k] * points.jacobian["skirt"][k]
            powers[f"skirt_{name}"] = res.friction[k] * points.velocity["skirt"][k]
        channels.update(
            {
                f"skirt_{name}_film": res.min_film[k],
                f"skirt_{name}_squeeze_velocity": res.squeeze_velocity[k],
                f"skirt_{name}_squeeze_roll": res.squeeze_roll[k],
                f"skirt_{name}_friction": res.friction[k],
                f"skirt_{name}_friction_coefficient": res.friction_coefficient[k],
                f"skirt_{name}_power_loss": res.power_loss[k],
                f"skirt_{name}_load": res.hydro_load[k] + res.asperity_load[k],
                f"skirt_{name}_asperity_load": res.asperity_load[k],
            }
        )
    return total, jnp.dot(normal, qd)


def _bearings(engine: Engine, prepared, points: Points, qd, omega, channels, powers):
    """Three main bearings: film forces on the journals (at their deflected centres) and
    friction torques on the crank (at the journals' rotation, twist included).

    The three bearings come from one vmapped call of the law (compiled once)."""
    mech = prepared.mechanism
    b, surf = engine.bearings, engine.surfaces
    eta = _viscosity(engine, b.inlet_temperature)

    def one(e, v):
        return tribology.journal_bearing(
            eta,
            omega,
            b.radius,
            b.length,
            b.clearance,
            e[0],
            e[1],
            v[0],
            v[1],
            b.roughness,
            b.composite_modulus,
            surf.eta_sigma_beta,
            surf.sigma_over_beta,
            eyring_stress=surf.eyring_stress,
            boundary_coefficient=surf.boundary_coefficient,
        )

    e = points.value["journals"]
    res = tangent_fence(jax.vmap(one)(e, points.velocity["journals"]))
    normal = points.force("journals", jnp.stack([res.force_x, res.force_y], axis=1))
    total = normal
    for i in range(3):
        name = f"bearing{i + 1}"
        if mech.conjunctions:
            total = total + res.friction_torque[i] * points.jacobian["journal_turns"][i]
            powers[name] = res.friction_torque[i] * points.velocity["journal_turns"][i]
        channels.update(
            {
                f"{name}_x": e[i, 0],
                f"{name}_y": e[i, 1],
                f"{name}_eccentricity": res.eccentricity_ratio[i],
                f"{name}_radial_velocity": res.radial_velocity[i],
                f"{name}_friction_coefficient": res.friction_coefficient[i],
                f"{name}_friction_torque": res.friction_torque[i],
                f"{name}_power_loss": res.power_loss[i],
                f"{name}_min_film": res.min_film[i],
                f"{name}_load": jnp.hypot(res.force_x[i], res.force_y[i]),
            }
        )
    return total, jnp.dot(normal, qd)


def _crank_elastic(engine: Engine, prepared: Prepared, q, qd, c, channels):
    """The elastic crank's modal damping force (-2 zeta omega xi' on each mode) and its
    channels: modal coordinates, interface deflections (global x, y), flywheel twist, and
    the crankpin's deflection from the line through main journals 1 and 2 (the throw's
    own bending, free of the shaft's motion as a whole)."""
    mech, crank = prepared.mechanism, prepared.crank
    xi_rate = multibody.named(mech, qd)["modes"]
    force = jnp.zeros_like(q).at[mech.crank_slice].set(-crank.damping * xi_rate)
    for k in range(mech.crank_modes):
        channels[f"crank_mode{k}"] = c["modes"][k]
    for i, node in enumerate(INTERFACE):
        channels[f"{node}_deflection_x"] = c["elastic_xy"][i, 0]
        channels[f"{node}_deflection_y"] = c["elastic_xy"][i, 1]
    channels["flywheel_twist"] = c["elastic_twist"][4]
    z, xy = engine.bearings.positions, c["elastic_xy"]
    journal_line = xy[0] + (0.0 - z[0]) / (z[1] - z[0]) * (xy[1] - xy[0])  # at the throw z=0
    channels["crankpin_bending_x"] = xy[3, 0] - journal_line[0]
    channels["crankpin_bending_y"] = xy[3, 1] - journal_line[1]
    channels["crank_strain_energy"] = multibody.crank_strain_energy(mech, q, crank)
    return force


def _rod_elastic(prepared: Prepared, q, qd, c, channels):
    """The elastic rod's damping force (-c_k s_k' on each coordinate) and its channels:
    the stretch, the modal coordinates, the largest lateral deflection along the rod and
    the rod's strain energy."""
    mech, rod = prepared.mechanism, prepared.rod
    s_rate = multibody.named(mech, qd)["rod"]
    force = jnp.zeros_like(q).at[mech.rod_slice].set(-rod.damping * s_rate)
    channels["rod_stretch"] = c["rod_stretch"]
    for k in range(mech.rod_modes):
        channels[f"rod_mode{k}"] = c["rod"][1 + k]
    lateral = rod.lateral @ c["rod"]
    channels["rod_bending_deflection"] = lateral[jnp.argmax(jnp.abs(lateral))]
    channels["rod_strain_energy"] = multibody.rod_strain_energy(mech, q, rod)
    return force


def evaluate(engine: Engine, prepared: Prepared, t, q, qd, extras) -> Evaluation:
    """All applied generalised forces (except the crank drive) and the reported quantities.

    Args:
        t: time, s. q, qd: active coordinates and their rates (SI). extras: first-order
            states in `extra_names` order (SI).
    """
    mech = prepared.mechanism
    c, cd = _coords(prepared, q), multibody.named(mech, qd)
    theta = kinematics.cycle_angle(c["phi"], engine.geometry)
    p = gas.cylinder_pressure(theta, prepared.pressure)
    area = jnp.pi * engine.geometry.bore**2 / 4
    gas_force = -(p - engine.combustion.crankcase_pressure) * area

    points = applied_points(engine, prepared, q, qd)
    q_total = points.force("ring_belt", gas_force)
    powers = {"gas": gas_force * points.velocity["ring_belt"]}
    pin, pin_velocity = points.value["pin"], points.velocity["pin"]
    channels = {
        "gas_pressure": p,
        "piston_position": pin[1],
        "piston_velocity": pin_velocity[1],
        "gas_force": gas_force,
    }
    rates = []
    normal_power = jnp.zeros(())
    if mech.conjunctions:
        force, h_rate = _ring(engine, points, extras[0], p, pin_velocity[1], channels, powers)
        q_total = q_total + force
        rates.append(h_rate)
    if mech.secondary_motion:
        force, power = _skirt(
            engine, prepared, points, qd, c, cd, pin_velocity[1], channels, powers
        )
        q_total, normal_power = q_total + force, normal_power + power
        channels.update(piston_lateral=c["lateral"], piston_tilt=c["tilt"])
    if mech.journal_motion:
        force, power = _bearings(engine, prepared, points, qd, cd["phi"], channels, powers)
        q_total, normal_power = q_total + force, normal_power + power
        tilt_rate = points.velocity["flywheel_tilt"]
        channels["flywheel_nodding_velocity"] = engine.masses.flywheel_radius * tilt_rate
    if mech.secondary_motion or mech.journal_motion:
        powers["film_normal"] = normal_power
    damping = jnp.zeros_like(q)
    if mech.crank_modes:
        damping = damping + _crank_elastic(engine, prepared, q, qd, c, channels)
    if mech.elastic_rod:
        damping = damping + _rod_elastic(prepared, q, qd, c, channels)
    if mech.crank_modes or mech.elastic_rod:
        powers["elastic_damping"] = jnp.dot(damping, qd)
        q_total = q_total + damping
    return Evaluation(
        generalised_force=q_total,
        extra_rates=jnp.stack(rates) if rates else jnp.zeros((0,), q.dtype),
        powers=powers,
        channels=channels,
    )


def drive_torque(engine: Engine, omega) -> jax.Array:
    """Torque the dynamometer absorbs [N m]: load torque plus the speed governor,
    T = T_load + k_gov (omega - omega_set)."""
    op = engine.operating
    return op.load_torque + op.governor_gain * (omega - op.speed)
