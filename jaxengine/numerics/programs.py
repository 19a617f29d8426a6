"""The compiled programs `simulate` runs: one per stage of a run, each one `filter_jit`.

A transient run is `transient_start` (the engine prepared and the initial state), then
`transient_cycle` once per cycle and `transient_outputs` for the kept one; a periodic run
is `orbit_search` (Broyden shooting, not differentiated) then `periodic_cycle` (the kept
cycle's outputs, differentiable by the implicit orbit derivative). Splitting them so:
the set-up (the elastic bodies' modes, the pressure table) is compiled and run once, not
in every cycle's program, and a gradient's program does not compile the search again.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .cycle import (
    initial_state,
    integrate_cycle,
    integrate_cycle_by_adjoint,
    reverse_adjoint,
    setup,
)
from .outputs import assemble
from .periodic import find_orbit, implicit_orbit


@eqx.filter_jit
def transient_start(engine, mechanism, drive):
    """(prepared, layout, initial state) of a transient run: one compiled program, not
    the eager operations of the set-up (hundreds of small compilations for elastic
    bodies)."""
    prepared, layout = setup(engine, mechanism, drive)
    return prepared, layout, initial_state(engine, layout)


@eqx.filter_jit
def transient_cycle(engine, prepared, layout, numerics, y0):
    """One cycle from y0, saving the output grid: (grid + final states, solver result,
    accepted steps, rejected steps)."""
    if numerics.adjoint == "discrete":
        ys, y1, n_acc, n_rej, result = integrate_cycle_by_adjoint(
            engine, prepared, layout, numerics, y0, save_grid=True
        )
        return jnp.concatenate([ys, y1[None]]), result, n_acc, n_rej
    adjoint = reverse_adjoint(numerics)
    sol = integrate_cycle(engine, prepared, layout, numerics, y0, save_grid=True, adjoint=adjoint)
    return sol.ys, sol.result, sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"]


@eqx.filter_jit
def transient_outputs(engine, prepared, layout, numerics, y0, ys, n_acc, n_rej):
    """`outputs.assemble` of a transient run's kept cycle."""
    return assemble(engine, prepared, layout, y0, ys, n_acc, n_rej, None, numerics)


@eqx.filter_jit
def orbit_search(engine, mechanism, drive, numerics, start):
    """Periodic orbit by shooting and its kept cycle (`periodic.find_orbit`, from rest or
    from `start`); the same program whether or not the run is differentiated."""
    return find_orbit(engine, mechanism, drive, numerics, start)


@eqx.filter_jit
def periodic_cycle(engine, mechanism, drive, numerics, orbit):
    """(outputs of the orbit's kept cycle, its saved states, solver result, orbit start);
    differentiable with respect to the engine by `periodic.implicit_orbit` (its tangent
    pass is in this program)."""
    prepared, layout = setup(engine, mechanism, drive)
    orbit = implicit_orbit(engine, orbit, mechanism, drive, numerics)
    y0 = layout.with_periodic_part(initial_state(engine, layout), orbit.z)
    out = assemble(
        engine,
        prepared,
        layout,
        y0,
        orbit.ys,
        orbit.accepted_steps,
        orbit.rejected_steps,
        orbit.residual,
        numerics,
    )
    out.stats["periodic_iterations"] = orbit.iterations
    return out, orbit.ys, orbit.result, orbit.z
