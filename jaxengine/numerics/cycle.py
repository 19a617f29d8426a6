"""One engine cycle as an ODE in the crank angle: state layout, vector field, solvers, grid.

The crank angle phi is the independent variable (dt/dphi = 1/omega, omega a state), so
one four-stroke cycle is exactly 4 pi and saved points land on a uniform crank-angle
grid. The flat solver state is scaled to order one (`Layout`); `vector_field` is its rate;
`integrate_cycle` runs the kept cycle with the chosen solver.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ..design.params import Engine
from ..physics import forces, multibody
from ..physics.kinematics import CYCLE, tdc_angle
from ..physics.multibody import Mechanism
from . import linalg
from .adjoint import solve_with_adjoint
from .diffrax_checks import diffeqsolve
from .solvers.rodas4 import Rodas4
from .solvers.ros34pw2 import Ros34PW2


class Numerics(eqx.Module):
    """Solver settings (static: they select code, not physics).

    Attributes:
        rtol, atol: step-size controller tolerances on the scaled state.
        max_steps: per cycle.
        n_save: points of the uniform crank-angle output grid per cycle.
        newton_tol: tolerance on the RMS periodicity residual of the scaled state.
        max_newton: most cycles the shooting problem may integrate (warm-up included).
        warmup_cycles: plain transient cycles from rest before Broyden starts learning.
        solver: "rodas4" (default: Rosenbrock, one Jacobian and LU per step,
            `jaxengine.numerics.solvers.rosenbrock`), "ros34pw2" (Rosenbrock-W, `jaxengine.numerics.solvers.ros34pw2`: order 3,
            the Jacobian kept `jacobian_age` steps and held constant in derivatives) or
            "kvaerno5" (diffrax's ESDIRK with Newton iterations).
        jacobian_age: ros34pw2 only: accepted steps a Jacobian serves (1: every step).
        tangent_tol_ratio: the periodic gradient's tangent pass through the kept cycle
            runs at rtol and atol times this (floored at 1e-12), with max_steps times
            `TANGENT_STEP_FACTOR`; None: `periodic.default_tangent_tol_ratio`, 1 for
            "sensitivity" (3 with an elastic body), 1e-2 for "forward_mode" (`periodic`:
            why).
        checkpoints: solver states a reverse-mode derivative of a transient cycle keeps
            (`reverse_adjoint`; None: diffrax's default).
        adjoint: how reverse mode differentiates a transient cycle: "checkpoint"
            (diffrax's `RecursiveCheckpointAdjoint` through the solver's loop) or
            "discrete" (ros34pw2 with jacobian_age 1 only: `jaxengine.numerics.adjoint`, the
            step map's transpose with the stages recomputed in vmapped chunks; no
            forward mode through it).
        tangent_pass: how the periodic gradient's tangents of the kept cycle are
            computed: "sensitivity" (`jaxengine.numerics.sensitivity`: ROS34PW2 steps carrying
            the tangents beside the state, their error controlled; whatever the solver)
            or "forward_mode" (`jax.jvp` through the solver, `diffrax.ForwardMode`, the
            step control on the state alone). None: "sensitivity" (`tangent_pass_of`).
    """

    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-6)
    max_steps: int = eqx.field(static=True, default=20_000)
    n_save: int = eqx.field(static=True, default=720)
    newton_tol: float = eqx.field(static=True, default=1e-6)
    max_newton: int = eqx.field(static=True, default=30)
    warmup_cycles: int = eqx.field(static=True, default=1)
    solver: str = eqx.field(static=True, default="rodas4")
    jacobian_age: int = eqx.field(static=True, default=1)
    tangent_tol_ratio: float | None = eqx.field(static=True, default=None)
    checkpoints: int | None = eqx.field(static=True, default=None)
    adjoint: str = eqx.field(static=True, default="checkpoint")
    tangent_pass: str | None = eqx.field(static=True, default=None)


class Layout(eqx.Module):
    """Where each quantity sits in the flat solver state, and its scale (state = SI/scale).

    The flat state is [t, q (without phi), qd (omega first), extras, energy accumulators];
    the periodic part is q, qd and extras.
    """

    mechanism: Mechanism
    power_names: tuple[str, ...] = eqx.field(static=True)
    q_scale: jax.Array  # scales of the non-phi coordinates
    qd_scale: jax.Array  # scales of all coordinate rates
    extra_scale: jax.Array  # scales of the first-order states (ring film)
    t_scale: jax.Array
    energy_scale: jax.Array  # one per accumulator (`_energy_scales`)

    @property
    def n_q(self) -> int:
        return self.mechanism.size - 1

    @property
    def n_extra(self) -> int:
        return len(forces.extra_names(self.mechanism))

    @property
    def n_periodic(self) -> int:
        return periodic_size(self.mechanism)

    def split(self, y):
        """(t, q_rest, qd, extras, energies) in SI from the scaled flat state."""
        n_q, n, n_x = self.n_q, self.mechanism.size, self.n_extra
        i = 1
        t = y[0] * self.t_scale
        q_rest = y[i : i + n_q] * self.q_scale
        qd = y[i + n_q : i + n_q + n] * self.qd_scale
        extras = y[i + n_q + n : i + n_q + n + n_x] * self.extra_scale
        energies = y[i + n_q + n + n_x :] * self.energy_scale
        return t, q_rest, qd, extras, energies

    def join(self, t, q_rest, qd, extras, energies):
        return jnp.concatenate(
            [
                jnp.atleast_1d(t / self.t_scale),
                q_rest / self.q_scale,
                qd / self.qd_scale,
                extras / self.extra_scale,
                energies / self.energy_scale,
            ]
        )

    def periodic_part(self, y):
        return y[1 : 1 + self.n_periodic]

    def with_periodic_part(self, y, z):
        return y.at[1 : 1 + self.n_periodic].set(z)


def periodic_size(mechanism: Mechanism) -> int:
    """Components of the periodic part of the state: coordinates less phi, their rates
    with omega, and the first-order states (`Layout.periodic_part`)."""
    return 2 * mechanism.size - 1 + len(forces.extra_names(mechanism))


PERIODIC_TOL_OVER_RTOL = 100.0  # `Periodic.newton_tol` None: this times the solver rtol


_COORDINATE_SCALES = {
    "lateral": lambda e: e.skirt.clearance,
    "tilt": lambda e: e.skirt.clearance / e.skirt.length,
    "jx": lambda e: e.bearings.clearance,
    "jy": lambda e: e.bearings.clearance,
    "ax": lambda e: e.bearings.clearance / 0.1,
    "ay": lambda e: e.bearings.clearance / 0.1,
}


_EXTRA_SCALES = {"ring_film": lambda e: e.ring.roughness}


_EXTRA_INITIAL = {"ring_film": 2e-6}  # m: a typical mid-stroke ring film to start from


def setup(engine: Engine, mechanism: Mechanism, drive: str):
    """The engine prepared for a solve (`forces.Prepared`: structure, pressure table,
    modes) and the state layout."""
    prepared = forces.prepare(engine, mechanism, drive)
    return prepared, make_layout(engine, prepared)


def make_layout(engine: Engine, prepared: forces.Prepared) -> Layout:
    mech = prepared.mechanism
    omega0 = engine.operating.speed
    rigid = mech.coordinates[1 : mech.n_rigid]
    q_scale = jnp.asarray([_COORDINATE_SCALES[n](engine) for n in rigid], dtype=jnp.float64)
    q_scale = q_scale.reshape(-1)
    if mech.crank_modes:  # a modal coordinate that deflects some interface by a clearance
        largest = jnp.max(jnp.abs(prepared.crank.shapes[:, 0:3, :]), axis=(0, 1))
        q_scale = jnp.concatenate([q_scale, engine.bearings.clearance / largest])
    if mech.elastic_rod:  # rod coordinates are deflections [m]: a skirt clearance
        q_scale = jnp.concatenate([q_scale, jnp.full(mech.rod_size, engine.skirt.clearance)])
    qd_scale = jnp.concatenate([jnp.atleast_1d(omega0), q_scale * omega0])
    extra_scale = jnp.asarray(
        [_EXTRA_SCALES[n](engine) for n in forces.extra_names(mech)], dtype=jnp.float64
    ).reshape(-1)
    return Layout(
        mechanism=mech,
        power_names=("load",) + forces.power_names(prepared),
        q_scale=q_scale,
        qd_scale=qd_scale,
        extra_scale=extra_scale,
        t_scale=1.0 / omega0,
        energy_scale=_energy_scales(engine, ("load",) + forces.power_names(prepared)),
    )


_FRICTION_ENERGY_FRACTION = 1e-3  # scale of a friction integral, in units of the work scale


def _energy_scales(engine: Engine, names: tuple[str, ...]) -> jax.Array:
    """Scales of the energy accumulators [J]: the cycle's work (4 pi x load torque, at
    least 100 J) for the gas and load work, 1e-3 of it (~0.5 J on the E6) for friction and
    squeeze-film work. The step-size controller bounds each component's error by
    atol + rtol |y| in these units, so the friction integrals, the quantities of interest,
    are resolved to their own size rather than to the gas work's (with one scale for all,
    a friction loss moved by ~1e-6 relative between runs at rtol 1e-10)."""
    work = jnp.maximum(CYCLE * jnp.abs(engine.operating.load_torque), 100.0)
    return jnp.stack(
        [work if n in ("load", "gas") else _FRICTION_ENERGY_FRACTION * work for n in names]
    )


def accelerations(engine: Engine, prepared: forces.Prepared, t, q, qd, extras):
    """Coordinate accelerations [SI], absorbed drive torque [N m] and the evaluation."""
    mech = prepared.mechanism
    mass, h = multibody.lagrange_terms(engine, mech, q, qd, prepared.crank, prepared.rod)
    ev = forces.evaluate(engine, prepared, t, q, qd, extras)
    rhs = h + ev.generalised_force
    if prepared.drive == "dynamometer":
        direction = multibody.drive_direction(mech, prepared.crank, q.dtype)  # at the flywheel
        torque = forces.drive_torque(engine, direction @ qd)
        qdd = linalg.solve(mass, rhs - torque * direction)
    else:  # prescribed speed: phi'' = 0, the drive supplies what the phi equation lacks
        if mech.size > 1:
            qdd_rest = linalg.solve(mass[1:, 1:], rhs[1:])
        else:
            qdd_rest = jnp.zeros((0,), q.dtype)
        torque = rhs[0] - mass[0, 1:] @ qdd_rest  # absorbed torque = - applied drive torque
        qdd = jnp.concatenate([jnp.zeros((1,), q.dtype), qdd_rest])
    return qdd, torque, ev


def vector_field(phi, y, args):
    """d(state)/d(phi) of the scaled flat state."""
    engine, prepared, layout = args
    t, q_rest, qd, extras, _ = layout.split(y)
    q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
    qdd, torque, ev = accelerations(engine, prepared, t, q, qd, extras)
    omega = qd[0]
    flywheel_speed = multibody.drive_direction(prepared.mechanism, prepared.crank, y.dtype) @ qd
    drive_power = torque * (flywheel_speed if prepared.drive == "dynamometer" else omega)
    powers = jnp.stack([drive_power] + [ev.powers[n] for n in layout.power_names[1:]])
    return layout.join(
        1.0 / omega, qd[1:] / omega, qdd / omega, ev.extra_rates / omega, powers / omega
    )


def tangent_pass_of(numerics: Numerics) -> str:
    """The periodic gradient's tangent pass: `numerics.tangent_pass`, or by default
    "sensitivity" (ROS34PW2 steps carrying the tangents, their error controlled with the
    state's; whatever solver found the orbit)."""
    return "sensitivity" if numerics.tangent_pass is None else numerics.tangent_pass


def _solver(name: str, layout: Layout, jacobian_age: int = 1):
    """The ODE solver by name. The Rosenbrock solvers' Jacobians skip the energy
    accumulators' columns: no rate depends on an accumulator."""
    active = tuple(range(1 + layout.n_periodic))
    if name == "rodas4":
        return Rodas4(active=active)
    if name == "ros34pw2":
        return Ros34PW2(active=active, jacobian_age=jacobian_age, frozen_jacobian=True)
    if name == "kvaerno5":
        root_finder = diffrax.with_stepsize_controller_tols(optx.Newton)()
        return diffrax.Kvaerno5(root_finder=root_finder)
    raise ValueError(f"solver={name!r}: allowed rodas4, ros34pw2, kvaerno5")


def vector_field_from_start(t, y, args):
    """`vector_field` at the crank angle t past a start phi0, args = (engine, prepared,
    layout, phi0): for solves whose times must not move with the design (the cycle's
    start, its TDC, does)."""
    engine, prepared, layout, phi0 = args
    return vector_field(phi0 + t, y, (engine, prepared, layout))


def save_offsets(numerics: Numerics) -> jax.Array:
    """Crank angles of the output grid past the cycle's start [rad]: n_save over 4 pi."""
    return CYCLE * jnp.arange(numerics.n_save) / numerics.n_save


def step_controller(numerics: Numerics) -> diffrax.PIDController:
    """The cycle's step-size controller (PI) at the tolerances of numerics."""
    return diffrax.PIDController(rtol=numerics.rtol, atol=numerics.atol, pcoeff=0.3, icoeff=0.4)


def integrate_cycle(engine, prepared, layout, numerics, y0, *, save_grid, adjoint):
    """Integrate the kept cycle from its start (`cycle_start`) over 4 pi. Returns the
    diffrax Solution; with save_grid its ys are the n_save grid states, then the final one."""
    phi0 = cycle_start(engine)
    phi1 = phi0 + CYCLE
    if save_grid:
        ts = phi0 + save_offsets(numerics)
        saveat = diffrax.SaveAt(ts=ts, t1=True)
    else:
        saveat = diffrax.SaveAt(t1=True)
    return diffeqsolve(
        diffrax.ODETerm(vector_field),
        _solver(numerics.solver, layout, numerics.jacobian_age),
        t0=phi0,
        t1=phi1,
        dt0=1e-3,
        y0=y0,
        args=(engine, prepared, layout),
        saveat=saveat,
        stepsize_controller=step_controller(numerics),
        max_steps=numerics.max_steps,
        adjoint=adjoint,
        throw=False,
    )


def cycle_start(engine: Engine) -> jax.Array:
    """Geometric crank angle at the start of the kept cycle: gas-exchange TDC
    (cycle angle -360 deg)."""
    return tdc_angle(engine.geometry) - 0.5 * CYCLE


def initial_state(engine: Engine, layout: Layout) -> jax.Array:
    """Start of a transient: crank at the set speed, all other coordinates at rest."""
    n = layout.mechanism.size
    qd = jnp.zeros(n).at[0].set(engine.operating.speed)
    extras = jnp.asarray(
        [_EXTRA_INITIAL[k] for k in forces.extra_names(layout.mechanism)], dtype=jnp.float64
    ).reshape(-1)
    return layout.join(0.0, jnp.zeros(n - 1), qd, extras, jnp.zeros(len(layout.power_names)))


def reset_energies(layout: Layout, y):
    """Zero time and accumulators, keep the mechanical state (start of a new cycle)."""
    t, q_rest, qd, extras, e = layout.split(y)
    return layout.join(jnp.zeros_like(t), q_rest, qd, extras, jnp.zeros_like(e))


def reverse_adjoint(numerics: Numerics) -> diffrax.RecursiveCheckpointAdjoint:
    """How reverse mode (`jax.grad`) goes back through a cycle's solve: diffrax's
    checkpointed loop with `numerics.checkpoints` (at most max_steps) stored solver states,
    None: diffrax's default, ~sqrt(2 max_steps) (199 at 20 000 steps).

    Going back, each step is recomputed from the nearest stored state before it; with a
    state stored for every step of the cycle that is one recomputation per step, with
    fewer some steps are recomputed more than once. With 4096 the 855-step gradient of
    the coupled E6 cycle at rtol 3e-6 (ROS34PW2) took 2.83 s against 3.95 s with the
    default (docs/performance.md, "The skirt grid and the reverse pass's checkpoints"); a
    stored state is the solver's carry, ~0.3 kB for the rigid coupled E6. It is not the
    default: with 4096, two ring-only gradients at rtol 1e-8 and 1e-10 (more steps than
    that) moved by 2e-3 and 1.5e-2 (tests/test_rod_flex.py, tests/test_optim.py), not
    explained yet.
    """
    if numerics.checkpoints is None:
        return diffrax.RecursiveCheckpointAdjoint()
    return diffrax.RecursiveCheckpointAdjoint(
        checkpoints=min(numerics.checkpoints, numerics.max_steps)
    )


def integrate_cycle_by_adjoint(engine, prepared, layout, numerics, y0, *, save_grid):
    """`integrate_cycle` by `adjoint.solve_with_adjoint` (ROS34PW2, its reverse mode the
    discrete adjoint; crank angle counted from the cycle's start). Returns (grid states
    (n_save or 0, n), final state, accepted steps, rejected steps, result)."""
    offsets = CYCLE * np.arange(numerics.n_save) / numerics.n_save if save_grid else np.zeros(0)
    return solve_with_adjoint(
        (y0, (engine, prepared, layout, cycle_start(engine))),
        vector_field_from_start,
        CYCLE,
        offsets,
        step_controller(numerics),
        numerics.max_steps,
        tuple(range(1 + layout.n_periodic)),
    )
