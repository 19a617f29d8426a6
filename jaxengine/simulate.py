"""`simulate`: validate the engine and the options, prepare the engine, find the periodic
orbit or run the transient, and return a `Result`.

By default the periodic steady state is found by single shooting on one cycle (Broyden
on Phi(z) - z) and differentiated implicitly (`numerics.periodic`); the compiled programs
are `numerics.programs`'.
"""

from __future__ import annotations

import dataclasses
import warnings

import diffrax
import jax
import jax.numpy as jnp

from .design.params import Engine
from .design.toml import validate
from .numerics import programs
from .numerics.cycle import PERIODIC_TOL_OVER_RTOL, Numerics, periodic_size, reset_energies
from .numerics.diagnose import diagnose, last_finite_point
from .options import (
    OLD_KEYWORDS,
    SOLVERS,
    AbstractAdjoint,
    AbstractRun,
    AbstractSolver,
    CheckpointAdjoint,
    DiscreteAdjoint,
    ForwardModeTangents,
    Model,
    Output,
    Periodic,
    Rodas4,
    Ros34PW2,
    Transient,
    options_from_keywords,
    replacement_hint,
)
from .physics.multibody import Mechanism
from .result import Result, make_result

_FAMILIES = {
    "run": (AbstractRun, Periodic, "Periodic(...) or Transient(cycles=N)"),
    "model": (Model, Model, "Model(...)"),
    "solver": (AbstractSolver, Rodas4, "Rodas4(...), Ros34PW2(...) or Kvaerno5(...)"),
    "adjoint": (AbstractAdjoint, CheckpointAdjoint, "CheckpointAdjoint(...) or DiscreteAdjoint()"),
    "output": (Output, Output, "Output(...)"),
}
_SOLVER_NAMES = {kind: name for name, kind in SOLVERS.items()}


def mechanism_of(engine: Engine, model: Model | None = None) -> Mechanism:
    """The degrees of freedom `simulate` integrates for this engine and `Model`."""
    model = Model() if model is None else model
    crank, rod = engine.crankshaft, engine.connecting_rod
    elastic_crank = model.elastic and model.journal_motion and crank is not None
    return Mechanism(
        secondary_motion=model.secondary_motion,
        journal_motion=model.journal_motion,
        conjunctions=model.conjunctions,
        skirt_friction_moment=model.skirt_friction_moment,
        crank_modes=crank.modes if elastic_crank else 0,
        elastic_rod=model.elastic and rod is not None,
        rod_modes=rod.modes if model.elastic and rod is not None else 0,
    )


def _deprecated(old: dict, stacklevel: int) -> None:
    if old:
        warnings.warn(
            f"deprecated keyword arguments {', '.join(old)}; give the options as objects: "
            f"{replacement_hint(old)} (jaxengine.options)",
            DeprecationWarning,
            stacklevel=stacklevel + 1,
        )


def _options(given: dict, cycles, old: dict) -> dict:
    """The option objects of one call: those given, else the deprecated keyword form's
    (one DeprecationWarning), else the defaults; a one-line ValueError for a wrong type
    or an option given both ways."""
    for family in ("solver", "adjoint"):  # solver="ros34pw2", adjoint="discrete": the old form
        if isinstance(given[family], str):
            old = {**old, family: given[family]}
            given = {**given, family: None}
    if cycles is not None and given["run"] is not None:
        raise ValueError(f"cycles={cycles} and run=: give one (run=Transient(cycles={cycles}))")
    translated = options_from_keywords(dict(old), cycles)
    _deprecated(old, stacklevel=3)  # the caller of simulate
    options = {}
    for family, (kind, default, allowed) in _FAMILIES.items():
        value = given[family]
        if value is not None and translated[family] is not None:
            names = ", ".join(k for k in OLD_KEYWORDS[family] if k in old)
            raise ValueError(f"{family}= and {names}: the same option given twice; give {family}=")
        value = translated[family] if value is None else value
        if value is not None and not isinstance(value, kind):
            raise ValueError(f"{family}={value!r}: allowed {allowed}")
        options[family] = default() if value is None else value
    return options


def _check_together(run, solver, adjoint) -> None:
    """The checks between options (before any tracing)."""
    if isinstance(adjoint, DiscreteAdjoint) and not (
        isinstance(solver, Ros34PW2) and solver.jacobian_age == 1 and isinstance(run, Transient)
    ):
        raise ValueError(
            f"adjoint=DiscreteAdjoint(): allowed with solver=Ros34PW2(jacobian_age=1) and "
            f"run=Transient(...) only, not solver={solver!r}, run={run!r}"
        )


def numerics_of(run, solver, adjoint, output) -> Numerics:
    """The internal solver settings (`numerics.cycle.Numerics`) of the option objects."""
    periodic = run if isinstance(run, Periodic) else Periodic()
    tangents = periodic.tangents
    newton_tol = periodic.newton_tol
    return Numerics(
        rtol=solver.rtol,
        atol=solver.atol,
        max_steps=solver.max_steps,
        n_save=output.n_save,
        newton_tol=PERIODIC_TOL_OVER_RTOL * solver.rtol if newton_tol is None else newton_tol,
        max_newton=periodic.max_newton,
        warmup_cycles=periodic.warmup_cycles,
        solver=_SOLVER_NAMES[type(solver)],
        jacobian_age=solver.jacobian_age if isinstance(solver, Ros34PW2) else 1,
        checkpoints=adjoint.checkpoints if isinstance(adjoint, CheckpointAdjoint) else None,
        adjoint="discrete" if isinstance(adjoint, DiscreteAdjoint) else "checkpoint",
        tangent_pass="forward_mode" if isinstance(tangents, ForwardModeTangents) else "sensitivity",
        tangent_tol_ratio=tangents.tol_ratio,
    )


def orbit_start_size(engine: Engine, model: Model | None = None, **old) -> int:
    """Length of `Result.orbit_start` (`Periodic(start=...)`) for runs of this `Model`.
    The keyword form of earlier releases (`secondary_motion=False`, ...; keywords of
    other options are ignored) is deprecated."""
    flags = {k: old[k] for k in OLD_KEYWORDS["model"] if k in old}
    _deprecated(old, stacklevel=2)
    if flags and model is not None:
        raise ValueError(f"model= and {', '.join(flags)}: the same option given twice")
    if flags:
        model = options_from_keywords(flags)["model"]
    return periodic_size(mechanism_of(engine, model))


def simulate(
    engine: Engine,
    *,
    run: AbstractRun | None = None,
    model: Model | None = None,
    solver: AbstractSolver | None = None,
    adjoint: AbstractAdjoint | None = None,
    output: Output | None = None,
    progress=None,
    throw: bool = True,
    cycles: int | None = None,
    **old_keywords,
) -> Result:
    """Simulate the engine; by default its periodic steady state.

    Args:
        engine: parameters (SI). Validated first when concrete.
        run: `Periodic()` (the default: the periodic steady state, its gradient implicit)
            or `Transient(cycles=N)` (N cycles from rest, the last one kept).
        model: `Model(...)`: the degrees of freedom and loads (default: the coupled
            model with the engine's elastic bodies).
        solver: `Rodas4()` (default), `Ros34PW2()` or `Kvaerno5()`, with their tolerances.
        adjoint: how `jax.grad` goes back through a transient: `CheckpointAdjoint()`
            (default) or `DiscreteAdjoint()` (with `Ros34PW2(jacobian_age=1)` only).
        output: `Output(n_save=...)`: the kept cycle's crank-angle grid.
        progress: callable(cycle_index, n_cycles) for transient runs (CLI progress).
        throw: raise `SimulationError` (with the crank angle and the reason) on a solver
            failure when values are concrete; False returns the Result with `ok` False.
        cycles: N: the same as `run=Transient(cycles=N)`.
        **old_keywords: the deprecated keyword form (`rtol=`, `solver="ros34pw2"`, ...).

    Returns:
        Result with channels on the uniform grid of the kept cycle, the friction losses
        and the energy terms [J per cycle].
    """
    given = dict(run=run, model=model, solver=solver, adjoint=adjoint, output=output)
    options = _options(given, cycles, old_keywords)
    run, model, solver = options["run"], options["model"], options["solver"]
    _check_together(run, solver, options["adjoint"])
    validate(engine)
    mechanism = mechanism_of(engine, model)
    drive = "prescribed_speed" if model.prescribed_speed else "dynamometer"
    numerics = numerics_of(run, solver, options["adjoint"], options["output"])
    if isinstance(run, Periodic):
        start = _checked_start(run.start, mechanism)
        orbit = programs.orbit_search(
            jax.lax.stop_gradient(engine), mechanism, drive, numerics, start
        )
        out, ys, code, orbit_start = programs.periodic_cycle(
            engine, mechanism, drive, numerics, orbit
        )
        codes, residual = [code], out.stats["periodicity_residual"]
    else:
        out, ys, codes = _transient(engine, mechanism, drive, numerics, run.cycles, progress)
        residual = orbit_start = None
    grid = ys[: numerics.n_save]
    result = make_result(out, grid, codes, residual, numerics, orbit_start)
    if result.failure:
        where = last_finite_point(engine, grid, numerics.n_save)
        if where is not None:
            detail = diagnose(engine, mechanism, drive, *where)
            result = dataclasses.replace(result, failure=f"{result.failure.rstrip('.')}; {detail}")
    if throw:
        result.raise_if_failed()
    return result


def _transient(engine, mechanism, drive, numerics, cycles, progress):
    """(outputs of the last cycle, its saved states, the solver result of every cycle)."""
    prepared, layout, y0 = programs.transient_start(engine, mechanism, drive)
    codes, ys = [], None
    for k in range(cycles):
        if k:
            y0 = reset_energies(layout, ys[-1])
        ys, code, n_acc, n_rej = programs.transient_cycle(engine, prepared, layout, numerics, y0)
        codes.append(code)
        if progress is not None:
            progress(k + 1, cycles)
        if _failed_concretely(code):
            break  # later cycles would start from a failed state; report this one
    out = programs.transient_outputs(engine, prepared, layout, numerics, y0, ys, n_acc, n_rej)
    return out, ys, codes


def _failed_concretely(code) -> bool:
    """True when the solver result `code` is a concrete failure; False when traced."""
    ok = code == diffrax.RESULTS.successful  # a boolean array, a tracer under jit or vmap
    return not isinstance(ok, jax.core.Tracer) and not bool(ok)


def _checked_start(start, mechanism: Mechanism):
    """`Periodic.start` as an array (n_z,) or None; a one-line ValueError otherwise."""
    if start is None:
        return None
    if isinstance(start, Result):
        if start.orbit_start is None:
            raise ValueError("start: a Result of a transient run; allowed a periodic run's")
        start = start.orbit_start
    n_z = periodic_size(mechanism)
    if jnp.shape(start) != (n_z,):
        raise ValueError(
            f"start: shape {jnp.shape(start)}; allowed ({n_z},), a periodic run's "
            f"Result.orbit_start of the same model"
        )
    return jnp.asarray(start, dtype=jnp.float64)
