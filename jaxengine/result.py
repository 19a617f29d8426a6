"""`Result`: channels on the kept cycle, energy per cycle, and solver diagnostics.

Also the engine-order spectrum of any channel.
"""

from __future__ import annotations

import json
import os

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .physics import forces, multibody


class SimulationError(RuntimeError):
    """A solver failure, with the crank angle where it happened and why."""


class Result(eqx.Module):
    """Outcome of `simulate`.

    Attributes:
        channels: name -> array over the uniform crank-angle grid of the kept cycle (SI;
            `crank_angle` in degrees, 0 = firing TDC, from -360 to 360).
        losses: name -> energy per cycle, J (friction per conjunction, `total`, and the
            balance terms `gas_work`, `load_work`, `kinetic_energy_change`,
            `potential_energy_change`).
        ok: True when every cycle integrated and the periodic orbit converged.
        stats: solver diagnostics (accepted and rejected steps of the kept cycle, the
            periodicity residual).
        failure: a sentence saying where and why the run failed ("" when ok), available
            when values are concrete.
        orbit_start: periodic runs: the orbit's periodic part of the scaled state at
            the cycle start (`simulate`'s `start` for a nearby design); None for
            transient runs.
    """

    channels: dict
    losses: dict
    ok: jax.Array
    stats: dict
    orbit_start: jax.Array | None = None
    failure: str = eqx.field(static=True, default="")

    def raise_if_failed(self):
        if isinstance(self.ok, jax.core.Tracer):
            return
        if not bool(self.ok):
            raise SimulationError(self.failure or "simulation failed")

    def save(self, directory: str) -> None:
        """Write `result.npz` (channels) and `summary.json` (losses, stats) to directory."""
        os.makedirs(directory, exist_ok=True)
        np.savez(
            os.path.join(directory, "result.npz"),
            **{k: np.asarray(v) for k, v in self.channels.items()},
        )
        summary = {
            "losses_J": {k: float(v) for k, v in self.losses.items()},
            "ok": bool(self.ok),
            "stats": {k: _json_number(v) for k, v in self.stats.items()},
            "failure": self.failure,
            "units": {"losses_J": "J per cycle", "channels": "SI; crank_angle in deg"},
        }
        with open(os.path.join(directory, "summary.json"), "w") as f:
            json.dump(summary, f, indent=2)


def _json_number(v):
    v = np.asarray(v)
    return v.item() if v.ndim == 0 else v.tolist()


def _failure_message(ys_grid, theta_deg, codes, newton_residual, newton_tol):
    """Say where (crank angle) and why a run failed, from concrete values; '' if fine."""
    if isinstance(ys_grid, jax.core.Tracer) or isinstance(newton_residual, jax.core.Tracer):
        return ""
    ys_grid = np.asarray(ys_grid)
    for k, code in enumerate(codes):
        if code != diffrax.RESULTS.successful:
            bad = ~np.all(np.isfinite(ys_grid), axis=1)
            where = (
                f"at crank angle {theta_deg[max(np.argmax(bad) - 1, 0)]:.1f}"
                f"..{theta_deg[np.argmax(bad)]:.1f} deg"
                + (" of the kept cycle" if len(codes) == 1 else f" of cycle {k + 1}")
                if k == len(codes) - 1 and bad.any()
                else f"in cycle {k + 1}"
            )
            return f"solver failed {where}: {diffrax.RESULTS[code]}"
    if not np.all(np.isfinite(ys_grid)):
        first = np.argmax(~np.all(np.isfinite(ys_grid), axis=1))
        return f"non-finite state at crank angle {theta_deg[first]:.1f} deg"
    if newton_residual is not None and float(newton_residual) > newton_tol:
        return (
            f"periodic orbit did not converge: periodicity residual {float(newton_residual):.2e}"
            f" > tolerance {newton_tol:.1e} (try more warmup_cycles or max_newton)"
        )
    return ""


def assemble(engine, model, layout, y0, ys, n_acc, n_rej, residual, numerics):
    """Channels, losses, success flag and stats from the saved states of the kept cycle
    (n_save grid states followed by the final state). Pure arrays: runs under jit."""
    from .numerics.cycle import CYCLE, cycle_start

    mech = model.mechanism
    n = numerics.n_save
    phi = cycle_start(engine) + CYCLE * jnp.arange(n) / n
    grid, final = ys[:n], ys[n]

    def at(phi, y):
        t, q_rest, qd, extras, _ = layout.split(y)
        q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
        ev = forces.evaluate(engine, model, t, q, qd, extras)
        return t, qd[0], ev.channels

    t, omega, channels = jax.vmap(at)(phi, grid)
    theta_deg = -360.0 + 720.0 * jnp.arange(n) / n
    channels = {"time": t, "crank_angle": theta_deg, "speed": omega, **channels}

    def mechanical(phi, y):
        _, q_rest, qd, _, _ = layout.split(y)
        q = jnp.concatenate([jnp.atleast_1d(phi), q_rest])
        return multibody.energies(engine, mech, q, qd, model.crank, model.rod)

    t0_kin, t0_pot = mechanical(phi[0], y0)
    t1_kin, t1_pot = mechanical(phi[0] + CYCLE, final)
    energies = dict(zip(layout.power_names, layout.split(final)[4], strict=True))
    not_friction = ("gas", "load", "film_normal", "elastic_damping")
    frictions = {k: v for k, v in energies.items() if k not in not_friction}
    losses = {
        **{k: -v for k, v in frictions.items()},  # friction powers are negative (dissipated)
        "total": -sum(frictions.values(), jnp.zeros(())),
        "gas_work": energies["gas"],
        "load_work": energies["load"],
        "kinetic_energy_change": t1_kin - t0_kin,
        "potential_energy_change": t1_pot - t0_pot,
    }
    if "film_normal" in energies:
        losses["film_normal_work"] = -energies["film_normal"]  # squeeze-film dissipation
    if "elastic_damping" in energies:
        losses["elastic_damping_work"] = -energies["elastic_damping"]  # structural damping
    ok = jnp.all(jnp.isfinite(ys))
    stats = {"accepted_steps": n_acc, "rejected_steps": n_rej}
    if residual is not None:
        stats["periodicity_residual"] = residual
        ok = ok & (residual <= numerics.newton_tol)
    return channels, losses, ok, stats


def make_result(assembled, grid_states, codes, residual, numerics, orbit_start=None) -> Result:
    """Result from `assemble`'s output and the solver codes of every cycle run."""
    channels, losses, ok, stats = assembled
    ok = ok & jnp.all(jnp.stack([c == diffrax.RESULTS.successful for c in codes]))
    failure = _failure_message(
        grid_states,
        np.asarray(channels["crank_angle"])
        if not isinstance(channels["crank_angle"], jax.core.Tracer)
        else None,
        codes,
        residual,
        numerics.newton_tol,
    )
    return Result(
        channels=channels,
        losses=losses,
        ok=ok,
        stats=stats,
        failure=failure,
        orbit_start=orbit_start,
    )


def energy_balance_residual(losses: dict) -> jax.Array:
    """Energy per cycle that the balance misses [J] (MODEL.md 5):
    W_gas - W_load - friction - squeeze-film work - modal damping work - change of kinetic
    and potential (gravity + strain) energy. Zero up to the integration tolerance."""
    return (
        losses["gas_work"]
        - losses["load_work"]
        - losses["total"]
        - losses.get("film_normal_work", 0.0)
        - losses.get("elastic_damping_work", 0.0)
        - losses["kinetic_energy_change"]
        - losses["potential_energy_change"]
    )


def engine_order_spectrum(signal, cycles: int = 1):
    """Amplitude spectrum of a periodic channel in engine orders.

    Args:
        signal: samples over whole cycles on a uniform crank-angle grid.
        cycles: number of four-stroke cycles the samples span (2 crank revolutions each).

    Returns:
        (orders, amplitude): orders in multiples of crank speed (half orders appear at
        k / (2 cycles) resolution), single-sided amplitude in the signal's unit.
    """
    signal = jnp.asarray(signal)
    n = signal.shape[-1]
    spectrum = jnp.fft.rfft(signal - jnp.mean(signal, axis=-1, keepdims=True), axis=-1)
    amplitude = 2.0 * jnp.abs(spectrum) / n
    orders = jnp.arange(spectrum.shape[-1]) / (2.0 * cycles)
    return orders, amplitude
