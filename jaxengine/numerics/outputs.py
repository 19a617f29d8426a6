"""What a kept cycle reports: channels on its grid, friction losses, energy balance terms.

Pure arrays (runs under jit); `jaxengine.result` wraps them in a `Result`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..physics import forces, multibody
from ..physics.kinematics import CYCLE
from .cycle import cycle_start

NOT_FRICTION = ("gas", "load", "film_normal", "elastic_damping")
"""Energy accumulators that are not a conjunction's friction (`forces.power_names`)."""


class CycleOutputs(NamedTuple):
    """`assemble`'s outputs."""

    channels: dict  # name -> (n_save,) array, SI (crank_angle in deg)
    losses: dict  # friction per conjunction and their `total`, J per cycle
    energy: dict  # the balance terms, J per cycle (`energy_terms`)
    ok: jax.Array  # every saved state finite (and the orbit converged)
    stats: dict  # accepted and rejected steps, the periodicity residual


def energy_terms(energies: dict, kinetic, potential) -> dict:
    """The energy balance's terms other than friction [J per cycle]: `gas_work` (done by
    the gas on the piston), `load_work` (absorbed by the drive), `kinetic_energy_change`,
    `potential_energy_change` (gravity + strain), and where modelled `film_normal_work`
    (squeeze-film dissipation) and `elastic_damping_work` (structural damping). Balance:
    gas_work = load_work + friction total + film_normal_work + elastic_damping_work
    + kinetic_energy_change + potential_energy_change."""
    terms = {
        "gas_work": energies["gas"],
        "load_work": energies["load"],
        "kinetic_energy_change": kinetic,
        "potential_energy_change": potential,
    }
    if "film_normal" in energies:
        terms["film_normal_work"] = -energies["film_normal"]
    if "elastic_damping" in energies:
        terms["elastic_damping_work"] = -energies["elastic_damping"]
    return terms


def _channels(engine, prepared, layout, phi, grid, n):
    def at(phi, y):
        t, q_rest, qd, extras, _ = layout.split(y)
        q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
        ev = forces.evaluate(engine, prepared, t, q, qd, extras)
        return t, qd[0], ev.channels

    t, omega, channels = jax.vmap(at)(phi, grid)
    theta_deg = -360.0 + 720.0 * jnp.arange(n) / n
    return {"time": t, "crank_angle": theta_deg, "speed": omega, **channels}


def assemble(engine, prepared, layout, y0, ys, n_acc, n_rej, residual, numerics) -> CycleOutputs:
    """Channels, losses, energy terms, success flag and stats from the saved states of the
    kept cycle (n_save grid states followed by the final one)."""
    n = numerics.n_save
    phi = cycle_start(engine) + CYCLE * jnp.arange(n) / n
    grid, final = ys[:n], ys[n]
    channels = _channels(engine, prepared, layout, phi, grid, n)

    def mechanical(phi, y):
        _, q_rest, qd, _, _ = layout.split(y)
        q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
        mech = prepared.mechanism
        return multibody.energies(engine, mech, q, qd, prepared.crank, prepared.rod)

    t0_kin, t0_pot = mechanical(phi[0], y0)
    t1_kin, t1_pot = mechanical(phi[0] + CYCLE, final)
    energies = dict(zip(layout.power_names, layout.split(final)[4], strict=True))
    frictions = {k: v for k, v in energies.items() if k not in NOT_FRICTION}
    losses = {
        **{k: -v for k, v in frictions.items()},  # friction powers are negative (dissipated)
        "total": -sum(frictions.values(), jnp.zeros(())),
    }
    energy = energy_terms(energies, t1_kin - t0_kin, t1_pot - t0_pot)
    ok = jnp.all(jnp.isfinite(ys))
    stats = {"accepted_steps": n_acc, "rejected_steps": n_rej}
    if residual is not None:
        stats["periodicity_residual"] = residual
        ok = ok & (residual <= numerics.newton_tol)
    return CycleOutputs(channels, losses, energy, ok, stats)
