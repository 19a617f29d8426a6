"""Where and why a run failed: the state changing fastest where the integration stopped.

For the failure messages of `Result.failure`; works on concrete values only.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..physics import forces
from ..physics.kinematics import CYCLE
from .cycle import Layout, cycle_start, setup, vector_field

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
        + forces.extra_names(layout.mechanism)
        + tuple(f"{p}_energy" for p in layout.power_names)
    )


def last_finite_point(engine, grid_states, n_save: int):
    """(crank angle phi, state) of the last finite saved grid state where the integration
    stopped part-way; None when it ran through, never started, or values are traced."""
    if isinstance(grid_states, jax.core.Tracer):
        return None
    finite = np.all(np.isfinite(np.asarray(grid_states)), axis=1)
    if finite.all() or not finite.any():
        return None
    i = int(np.nonzero(finite)[0][-1])
    return float(cycle_start(engine)) + CYCLE * i / n_save, grid_states[i]


@eqx.filter_jit
def _rates_and_channels(engine, mechanism, drive, phi, y):
    prepared, layout = setup(engine, mechanism, drive)
    t, q_rest, qd, extras, _ = layout.split(y)
    q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
    channels = forces.evaluate(engine, prepared, t, q, qd, extras).channels
    return vector_field(phi, y, (engine, prepared, layout)), channels


def _owner(name: str) -> str:
    base = name.removesuffix("_rate")
    if base.startswith("crank_mode"):
        return "elastic crankshaft"
    if base.startswith("rod_"):
        return "elastic connecting rod"
    return _STATE_OWNERS[base]


def _films(channels) -> list[str]:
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
    return films


def diagnose(engine, mechanism, drive: str, phi, y) -> str:
    """Which conjunction and quantity drive the solver at (phi, y): the state changing
    fastest (largest scaled rate) and the films there. For failure messages."""
    _, layout = setup(engine, mechanism, drive)
    rates, channels = _rates_and_channels(engine, mechanism, drive, phi, y)
    names = state_names(layout)
    periodic = slice(1, 1 + layout.n_periodic)
    rates = np.abs(np.asarray(rates))[periodic]
    k = int(np.argmax(rates))
    name = names[periodic][k]
    films = _films(channels)
    there = f" ({', '.join(films)})" if films else ""
    return (
        f"fastest state there: {name} of the {_owner(name)}, scaled rate {rates[k]:.3g} "
        f"per rad{there}"
    )
