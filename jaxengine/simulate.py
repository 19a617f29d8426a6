"""`simulate`: validate the engine, build its model, find the orbit or run the transient,
and return a `Result`.

By default the periodic steady state is found by single shooting on one cycle (Broyden
on Phi(z) - z) and differentiated implicitly (`numerics.periodic`).
"""

from __future__ import annotations

import dataclasses
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .design.params import Engine
from .numerics.cycle import (
    _PERIODIC_TOL_OVER_RTOL,
    ADJOINTS,
    CYCLE,
    SOLVERS,
    TANGENT_PASSES,
    Numerics,
    cycle_start,
    initial_state,
    integrate_cycle,
    integrate_cycle_by_adjoint,
    periodic_size,
    reset_energies,
    reverse_adjoint,
    setup,
    state_names,
    vector_field,
)
from .physics import forces
from .physics.multibody import Mechanism
from .result import Result, assemble, make_result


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
    from .numerics.periodic import find_orbit

    return find_orbit(engine, mechanism, drive, numerics, start)


@eqx.filter_jit
def _periodic_cycle(engine, mechanism, drive, numerics, orbit):
    """The channels of the orbit's kept cycle; the orbit's derivative with respect to the
    engine by `periodic.implicit_orbit` (its tangent pass is in this program)."""
    from .numerics.periodic import implicit_orbit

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
            `jaxengine.numerics.adjoint`, ~2x faster; `jax.jvp` through it is not defined).
        tangent_pass: periodic runs: how `jax.grad` gets the kept cycle's tangents:
            "sensitivity" (the default, whatever the solver: ROS34PW2 steps carrying
            them beside the state with their error controlled, `jaxengine.numerics.sensitivity`)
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
    from .design.toml import validate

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
    if drive not in forces.DRIVES:
        raise ValueError(f"drive={drive!r}: allowed {forces.DRIVES}")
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
    channels = forces.evaluate(engine, model, t, q, qd, extras).channels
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
