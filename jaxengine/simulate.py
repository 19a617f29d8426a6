"""`simulate`: the only place diffrax is configured.

The crank angle phi is the independent variable (dt/dphi = 1/omega, omega a state), so
one four-stroke cycle is exactly 4 pi and saved points land on a uniform crank-angle
grid. By default the periodic steady state is found by single shooting on one cycle
(Broyden on Phi(z) - z) and differentiated implicitly (see `periodic.py`).
"""

from __future__ import annotations

import dataclasses
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import dynamics, linalg
from . import model as model_lib
from ._diffrax import diffeqsolve
from .dynamics import Mechanism
from .kinematics import tdc_angle
from .params import Engine
from .results import Result, assemble, make_result
from .rodas import Rodas4
from .rosw import Ros34PW2

CYCLE = 4.0 * math.pi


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
            `jaxengine.rodas`), "ros34pw2" (Rosenbrock-W, `jaxengine.rosw`: order 3,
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
            "discrete" (ros34pw2 with jacobian_age 1 only: `jaxengine.adjoint`, the
            step map's transpose with the stages recomputed in vmapped chunks; no
            forward mode through it).
        tangent_pass: how the periodic gradient's tangents of the kept cycle are
            computed: "sensitivity" (`jaxengine.sensitivity`: ROS34PW2 steps carrying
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
        return len(model_lib.extra_names(self.mechanism))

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
    return 2 * mechanism.size - 1 + len(model_lib.extra_names(mechanism))


_PERIODIC_TOL_OVER_RTOL = 100.0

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
    """The model (structure + pressure table) and the state layout for one engine."""
    model = model_lib.make_model(engine, mechanism, drive)
    return model, make_layout(engine, model)


def make_layout(engine: Engine, model: model_lib.Model) -> Layout:
    mech = model.mechanism
    omega0 = engine.operating.speed
    rigid = mech.coordinates[1 : mech.n_rigid]
    q_scale = jnp.asarray([_COORDINATE_SCALES[n](engine) for n in rigid], dtype=jnp.float64)
    q_scale = q_scale.reshape(-1)
    if mech.crank_modes:  # a modal coordinate that deflects some interface by a clearance
        largest = jnp.max(jnp.abs(model.crank.shapes[:, 0:3, :]), axis=(0, 1))
        q_scale = jnp.concatenate([q_scale, engine.bearings.clearance / largest])
    if mech.elastic_rod:  # rod coordinates are deflections [m]: a skirt clearance
        q_scale = jnp.concatenate([q_scale, jnp.full(mech.rod_size, engine.skirt.clearance)])
    qd_scale = jnp.concatenate([jnp.atleast_1d(omega0), q_scale * omega0])
    extra_scale = jnp.asarray(
        [_EXTRA_SCALES[n](engine) for n in model_lib.extra_names(mech)], dtype=jnp.float64
    ).reshape(-1)
    return Layout(
        mechanism=mech,
        power_names=("load",) + model_lib.power_names(model),
        q_scale=q_scale,
        qd_scale=qd_scale,
        extra_scale=extra_scale,
        t_scale=1.0 / omega0,
        energy_scale=_energy_scales(engine, ("load",) + model_lib.power_names(model)),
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


def accelerations(engine: Engine, model: model_lib.Model, t, q, qd, extras):
    """Coordinate accelerations [SI], absorbed drive torque [N m] and the evaluation."""
    mech = model.mechanism
    mass, h = dynamics.lagrange_terms(engine, mech, q, qd, model.crank, model.rod)
    ev = model_lib.evaluate(engine, model, t, q, qd, extras)
    rhs = h + ev.generalised_force
    if model.drive == "dynamometer":
        direction = dynamics.drive_direction(mech, model.crank, q.dtype)  # at the flywheel
        torque = model_lib.drive_torque(engine, direction @ qd)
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
    engine, model, layout = args
    t, q_rest, qd, extras, _ = layout.split(y)
    q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
    qdd, torque, ev = accelerations(engine, model, t, q, qd, extras)
    omega = qd[0]
    flywheel_speed = dynamics.drive_direction(model.mechanism, model.crank, y.dtype) @ qd
    drive_power = torque * (flywheel_speed if model.drive == "dynamometer" else omega)
    powers = jnp.stack([drive_power] + [ev.powers[n] for n in layout.power_names[1:]])
    return layout.join(
        1.0 / omega, qd[1:] / omega, qdd / omega, ev.extra_rates / omega, powers / omega
    )


SOLVERS = ("rodas4", "ros34pw2", "kvaerno5")
TANGENT_PASSES = ("sensitivity", "forward_mode")
ADJOINTS = ("checkpoint", "discrete")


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
    raise ValueError(f"solver={name!r}: allowed {SOLVERS}")


def vector_field_from_start(t, y, args):
    """`vector_field` at the crank angle t past a start phi0, args = (engine, model,
    layout, phi0): for solves whose times must not move with the design (the cycle's
    start, its TDC, does)."""
    engine, model, layout, phi0 = args
    return vector_field(phi0 + t, y, (engine, model, layout))


def save_offsets(numerics: Numerics) -> jax.Array:
    """Crank angles of the output grid past the cycle's start [rad]: n_save over 4 pi."""
    return CYCLE * jnp.arange(numerics.n_save) / numerics.n_save


def step_controller(numerics: Numerics) -> diffrax.PIDController:
    """The cycle's step-size controller (PI) at the tolerances of numerics."""
    return diffrax.PIDController(rtol=numerics.rtol, atol=numerics.atol, pcoeff=0.3, icoeff=0.4)


def integrate_cycle(engine, model, layout, numerics, y0, *, save_grid, adjoint):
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
        args=(engine, model, layout),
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
        [_EXTRA_INITIAL[k] for k in model_lib.extra_names(layout.mechanism)], dtype=jnp.float64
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


@eqx.filter_jit
def _transient_cycle(engine, model, layout, numerics, y0):
    """One cycle from y0 (saving the output grid). Returns (grid + final states, code, steps).
    The model and layout come from `_start`'s program: the set-up (the elastic bodies'
    modes, the pressure table) is compiled and run once, not in every cycle's program."""
    if numerics.adjoint == "discrete":
        return _transient_cycle_discrete_adjoint(engine, model, layout, numerics, y0)
    adjoint = reverse_adjoint(numerics)
    sol = integrate_cycle(engine, model, layout, numerics, y0, save_grid=True, adjoint=adjoint)
    return sol.ys, sol.result, sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"]


def integrate_cycle_by_adjoint(engine, model, layout, numerics, y0, *, save_grid):
    """`integrate_cycle` by `adjoint.solve_with_adjoint` (ROS34PW2, its reverse mode the
    discrete adjoint; crank angle counted from the cycle's start). Returns (grid states
    (n_save or 0, n), final state, accepted steps, rejected steps, result)."""
    from .adjoint import solve_with_adjoint

    offsets = CYCLE * np.arange(numerics.n_save) / numerics.n_save if save_grid else np.zeros(0)
    return solve_with_adjoint(
        (y0, (engine, model, layout, cycle_start(engine))),
        vector_field_from_start,
        CYCLE,
        offsets,
        step_controller(numerics),
        numerics.max_steps,
        tuple(range(1 + layout.n_periodic)),
    )


def _transient_cycle_discrete_adjoint(engine, model, layout, numerics, y0):
    """`_transient_cycle` by `integrate_cycle_by_adjoint`."""
    ys, y1, n_acc, n_rej, result = integrate_cycle_by_adjoint(
        engine, model, layout, numerics, y0, save_grid=True
    )
    return jnp.concatenate([ys, y1[None]]), result, n_acc, n_rej


@eqx.filter_jit
def _start(engine, mechanism, drive):
    """(model, layout, initial state) of a transient run: one compiled program, not the
    eager operations of the model's set-up (hundreds of small compilations for elastic
    bodies)."""
    model, layout = setup(engine, mechanism, drive)
    return model, layout, initial_state(engine, layout)


@eqx.filter_jit
def _assemble(engine, model, layout, numerics, y0, ys, n_acc, n_rej, residual):
    return assemble(engine, model, layout, y0, ys, n_acc, n_rej, residual, numerics)


@eqx.filter_jit
def _orbit_search(engine, mechanism, drive, numerics, start):
    """Periodic orbit by shooting and its kept cycle (`periodic.find_orbit`, from rest or
    from `start`); one compiled program, the same whether or not the run is
    differentiated."""
    from .periodic import find_orbit

    return find_orbit(engine, mechanism, drive, numerics, start)


@eqx.filter_jit
def _periodic_cycle(engine, mechanism, drive, numerics, orbit):
    """The channels of the orbit's kept cycle; the orbit's derivative with respect to the
    engine by `periodic.implicit_orbit` (its tangent pass is in this program)."""
    from .periodic import implicit_orbit

    model, layout = setup(engine, mechanism, drive)
    orbit = implicit_orbit(engine, orbit, mechanism, drive, numerics)
    y0 = layout.with_periodic_part(initial_state(engine, layout), orbit.z)
    out = assemble(
        engine,
        model,
        layout,
        y0,
        orbit.ys,
        orbit.accepted_steps,
        orbit.rejected_steps,
        orbit.residual,
        numerics,
    )
    out[3]["periodic_iterations"] = orbit.iterations
    return out, orbit.ys, orbit.result, orbit.z


def mechanism_of(
    engine: Engine,
    secondary_motion: bool = True,
    journal_motion: bool = True,
    conjunctions: bool = True,
    skirt_friction_moment: bool = False,
    elastic: bool = True,
) -> Mechanism:
    """The degrees of freedom `simulate` models for these keyword arguments (its docstring)."""
    return Mechanism(
        secondary_motion=secondary_motion,
        journal_motion=journal_motion,
        conjunctions=conjunctions,
        skirt_friction_moment=skirt_friction_moment,
        crank_modes=engine.crankshaft.modes
        if elastic and journal_motion and engine.crankshaft is not None
        else 0,
        elastic_rod=elastic and engine.connecting_rod is not None,
        rod_modes=engine.connecting_rod.modes
        if elastic and engine.connecting_rod is not None
        else 0,
    )


def orbit_start_size(engine: Engine, **options) -> int:
    """Length of `Result.orbit_start` (`simulate`'s `start`) for `simulate(engine, **options)`."""
    flags = (
        "secondary_motion",
        "journal_motion",
        "conjunctions",
        "skirt_friction_moment",
        "elastic",
    )
    return periodic_size(mechanism_of(engine, **{k: options[k] for k in flags if k in options}))


def simulate(
    engine: Engine,
    *,
    cycles: int | None = None,
    drive: str = "dynamometer",
    secondary_motion: bool = True,
    journal_motion: bool = True,
    conjunctions: bool = True,
    skirt_friction_moment: bool = False,
    elastic: bool = True,
    rtol: float = 1e-6,
    atol: float = 1e-6,
    max_steps: int = 20_000,
    n_save: int = 720,
    newton_tol: float | None = None,
    max_newton: int = 30,
    warmup_cycles: int = 1,
    solver: str = "rodas4",
    jacobian_age: int = 1,
    checkpoints: int | None = None,
    adjoint: str = "checkpoint",
    tangent_pass: str | None = None,
    tangent_tol_ratio: float | None = None,
    start=None,
    progress=None,
    throw: bool = True,
) -> Result:
    """Simulate the engine; by default its periodic steady state.

    Args:
        engine: parameters (SI). Validated first when concrete.
        cycles: None for the periodic steady state (shooting + implicit differentiation);
            N for a transient of N cycles from the initial state (set speed, everything
            else at rest), keeping the last cycle.
        drive: "dynamometer" (load torque + speed governor) or "prescribed_speed".
        secondary_motion, journal_motion: model the piston's lateral motion and tilt,
            the crank journals' motion in the main bearings (default: both, the paper's
            model).
        conjunctions: the ring film and the friction of ring, skirt and main bearings;
            False gives the frictionless mechanism (energy balance of gas and load only).
            All three False is the rigid "foundation" model.
        skirt_friction_moment: apply skirt friction at the skirt surface (its tilting
            moment about the pin) rather than on the piston axis (see `Mechanism`).
        elastic: model the engine's elastic bodies where it has them: the crankshaft
            (`engine.crankshaft`, Craig–Bampton modes; it needs the journal motion, the
            bearings carry the crank, so without journal motion the crank is rigid) and
            the connecting rod (`engine.connecting_rod`). False: rigid bodies.
        rtol, atol: tolerances on the scaled state (order-one variables). At the
            default 1e-6 the coupled E6's total friction is within 3e-6 of its value at
            1e-7 (docs/validation.md).
        max_steps: solver step limit per cycle.
        n_save: output grid points per cycle (uniform in crank angle).
        newton_tol: tolerance on the RMS periodicity residual of the scaled state
            (default 100 * rtol: the one-cycle map carries integration noise ~10-30 rtol
            in the ring-film component, so a tighter default only spends cycles on noise).
        max_newton, warmup_cycles: shooting controls.
        solver: "rodas4" (Rosenbrock, the default), "ros34pw2" (Rosenbrock-W: order 3,
            its derivatives with the Jacobian held constant, so gradients need no second
            derivatives of the vector field; docs/performance.md) or "kvaerno5"
            (ESDIRK + Newton).
        jacobian_age: ros34pw2 only: accepted steps one Jacobian serves (1: a fresh
            one every step; more saves Jacobians in unbatched runs, costs steps).
        checkpoints: transient cycles: solver states a reverse-mode gradient (`jax.grad`)
            stores per cycle (`reverse_adjoint`; None: diffrax's default, 199); steps
            beyond it are recomputed more than once. More costs memory (~0.3 kB each for
            the rigid coupled model).
        adjoint: transient cycles: how `jax.grad` differentiates them: "checkpoint"
            (diffrax's checkpointed reverse pass through the solver, the default) or
            "discrete" (solver "ros34pw2" only: the discrete adjoint of its steps,
            `jaxengine.adjoint`, ~2x faster; `jax.jvp` through it is not defined).
        tangent_pass: periodic runs: how `jax.grad` gets the kept cycle's tangents:
            "sensitivity" (the default, whatever the solver: ROS34PW2 steps carrying
            them beside the state with their error controlled, `jaxengine.sensitivity`)
            or "forward_mode" (`jax.jvp` through the solver, at 1e-2 of the tolerance).
            docs/performance.md compares them.
        tangent_tol_ratio: periodic runs: the tangent pass runs at rtol and atol times
            this (floored at 1e-12); None: the pass's default
            (`periodic.default_tangent_tol_ratio`: 1 for "sensitivity", 3 for it with an
            elastic crank or rod, 1e-2 for "forward_mode"). 3 makes the elastic crank's
            4-parameter periodic gradient 26 % cheaper than 1 (both bodies elastic 32 %)
            with its slopes as accurate (docs/performance.md, session 26).
        start: periodic runs: where the orbit search starts instead of from rest: the
            `Result.orbit_start` (or that Result) of an earlier periodic run of the same
            model, e.g. of a nearby design (continuation: an optimiser's previous
            iterate, the previous point of a speed sweep). The search then skips the
            warm-up cycle and, on the E6 model within a few percent of a design, takes 2
            cycles instead of 4 (docs/performance.md, "Orbit searches from a nearby
            design"); the orbit is the same to the shooting tolerance `newton_tol`. A
            start with a non-finite entry (NaN, a failed run's) searches from rest, so
            under `jit` or `vmap` one program serves cold and warm starts.
        progress: callable(cycle_index, n_cycles) for transient runs (CLI progress).
        throw: raise `SimulationError` (with the crank angle and the reason) on a solver
            failure when values are concrete; False returns the Result with `ok` False.

    Returns:
        Result with channels on the uniform grid of the kept cycle and losses [J].
    """
    from .config import validate

    validate(engine)
    mechanism = mechanism_of(
        engine, secondary_motion, journal_motion, conjunctions, skirt_friction_moment, elastic
    )
    if solver not in SOLVERS:
        raise ValueError(f"solver={solver!r}: allowed {SOLVERS}")
    if not (isinstance(jacobian_age, int) and jacobian_age >= 1):
        raise ValueError(f"jacobian_age={jacobian_age!r}: allowed integers >= 1")
    if checkpoints is not None and not (isinstance(checkpoints, int) and checkpoints >= 1):
        raise ValueError(f"checkpoints={checkpoints!r}: allowed None or integers >= 1")
    if adjoint not in ADJOINTS:
        raise ValueError(f"adjoint={adjoint!r}: allowed {ADJOINTS}")
    if adjoint == "discrete" and (solver != "ros34pw2" or jacobian_age != 1):
        raise ValueError(
            f"adjoint='discrete': allowed with solver='ros34pw2' and jacobian_age=1 only, "
            f"not solver={solver!r}, jacobian_age={jacobian_age}"
        )
    if tangent_pass is not None and tangent_pass not in TANGENT_PASSES:
        raise ValueError(f"tangent_pass={tangent_pass!r}: allowed None or {TANGENT_PASSES}")
    if tangent_tol_ratio is not None and not (
        isinstance(tangent_tol_ratio, int | float)
        and not isinstance(tangent_tol_ratio, bool)
        and 0.0 < tangent_tol_ratio < math.inf
    ):
        raise ValueError(
            f"tangent_tol_ratio={tangent_tol_ratio!r}: allowed None or a finite number > 0"
        )
    if jacobian_age != 1 and solver != "ros34pw2":
        raise ValueError(
            f"jacobian_age={jacobian_age}: only solver='ros34pw2' keeps a Jacobian; "
            f"allowed 1 with solver={solver!r}"
        )
    numerics = Numerics(
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        n_save=n_save,
        newton_tol=_PERIODIC_TOL_OVER_RTOL * rtol if newton_tol is None else newton_tol,
        max_newton=max_newton,
        warmup_cycles=warmup_cycles,
        solver=solver,
        jacobian_age=jacobian_age,
        checkpoints=checkpoints,
        adjoint=adjoint,
        tangent_pass=tangent_pass,
        tangent_tol_ratio=None if tangent_tol_ratio is None else float(tangent_tol_ratio),
    )
    if drive not in model_lib.DRIVES:
        raise ValueError(f"drive={drive!r}: allowed {model_lib.DRIVES}")
    start = _checked_start(start, mechanism, cycles)
    orbit_start = None
    if cycles is None:
        orbit = _orbit_search(jax.lax.stop_gradient(engine), mechanism, drive, numerics, start)
        out, ys, code, orbit_start = _periodic_cycle(engine, mechanism, drive, numerics, orbit)
        codes, residual = [code], out[3]["periodicity_residual"]
    else:
        if cycles < 1:
            raise ValueError(f"cycles={cycles}: allowed cycles >= 1")
        model, layout, y0 = _start(engine, mechanism, drive)
        codes = []
        for k in range(cycles):
            if k:
                y0 = reset_energies(layout, ys[-1])
            ys, code, n_acc, n_rej = _transient_cycle(engine, model, layout, numerics, y0)
            codes.append(code)
            if progress is not None:
                progress(k + 1, cycles)
            if not isinstance(code._value, jax.core.Tracer) and code != diffrax.RESULTS.successful:
                break  # later cycles would start from a failed state; report this one
        residual = None
        out = _assemble(engine, model, layout, numerics, y0, ys, n_acc, n_rej, None)
    result = make_result(out, ys[: numerics.n_save], codes, residual, numerics, orbit_start)
    if result.failure:
        where = _last_finite_point(engine, ys[: numerics.n_save], numerics)
        if where is not None:
            detail = diagnose(engine, mechanism, drive, *where)
            failure = f"{result.failure.rstrip('.')}; {detail}"
            result = dataclasses.replace(result, failure=failure)
    if throw:
        result.raise_if_failed()
    return result


def _checked_start(start, mechanism: Mechanism, cycles):
    """`simulate`'s start as an array (n_z,) or None; a one-line ValueError otherwise."""
    if start is None:
        return None
    if isinstance(start, Result):
        if start.orbit_start is None:
            raise ValueError("start: a Result of a transient run; allowed a periodic run's")
        start = start.orbit_start
    if cycles is not None:
        raise ValueError(f"start: allowed with cycles=None (periodic runs), not cycles={cycles}")
    n_z = periodic_size(mechanism)
    if jnp.shape(start) != (n_z,):
        raise ValueError(
            f"start: shape {jnp.shape(start)}; allowed ({n_z},), a periodic run's "
            f"Result.orbit_start of the same model"
        )
    return jnp.asarray(start, dtype=jnp.float64)


_STATE_OWNERS = {
    "phi": "crank rotation",
    "lateral": "piston skirt",
    "tilt": "piston skirt",
    "jx": "main bearings",
    "jy": "main bearings",
    "ax": "main bearings",
    "ay": "main bearings",
    "ring_film": "compression ring",
}


def state_names(layout: Layout) -> tuple[str, ...]:
    """Name of every component of the flat solver state, in order."""
    coordinates = layout.mechanism.coordinates
    return (
        ("time",)
        + tuple(coordinates[1:])
        + tuple(f"{c}_rate" for c in coordinates)
        + model_lib.extra_names(layout.mechanism)
        + tuple(f"{p}_energy" for p in layout.power_names)
    )


def _last_finite_point(engine, grid_states, numerics):
    """(crank angle phi, state) of the last finite saved grid state where the integration
    stopped part-way; None when it ran through (or never started)."""
    if isinstance(grid_states, jax.core.Tracer):
        return None
    finite = np.all(np.isfinite(np.asarray(grid_states)), axis=1)
    if finite.all() or not finite.any():
        return None
    i = int(np.nonzero(finite)[0][-1])
    return float(cycle_start(engine)) + CYCLE * i / numerics.n_save, grid_states[i]


@eqx.filter_jit
def _rates_and_channels(engine, mechanism, drive, phi, y):
    model, layout = setup(engine, mechanism, drive)
    t, q_rest, qd, extras, _ = layout.split(y)
    q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
    channels = model_lib.evaluate(engine, model, t, q, qd, extras).channels
    return vector_field(phi, y, (engine, model, layout)), channels


def diagnose(engine: Engine, mechanism: Mechanism, drive: str, phi, y) -> str:
    """Which conjunction and quantity drive the solver at (phi, y): the state changing
    fastest (largest scaled rate) and the films there. For failure messages."""
    _, layout = setup(engine, mechanism, drive)
    rates, channels = _rates_and_channels(engine, mechanism, drive, phi, y)
    names = state_names(layout)
    periodic = slice(1, 1 + layout.n_periodic)
    rates = np.abs(np.asarray(rates))[periodic]
    k = int(np.argmax(rates))
    name = names[periodic][k]
    base = name.removesuffix("_rate")
    if base.startswith("crank_mode"):
        owner = "elastic crankshaft"
    elif base.startswith("rod_"):
        owner = "elastic connecting rod"
    else:
        owner = _STATE_OWNERS[base]
    films = []
    for key, label in (
        ("ring_film", "ring film"),
        ("skirt_thrust_film", "thrust film"),
        ("skirt_antithrust_film", "anti-thrust film"),
    ):
        if key in channels:
            films.append(f"{label} {float(channels[key]) * 1e6:.3g} um")
    for i in (1, 2, 3):
        if f"bearing{i}_eccentricity" in channels:
            films.append(
                f"bearing{i} eccentricity {float(channels[f'bearing{i}_eccentricity']):.3f}"
            )
    there = f" ({', '.join(films)})" if films else ""
    return f"fastest state there: {name} of the {owner}, scaled rate {rates[k]:.3g} per rad{there}"
