"""`Result`: channels on the kept cycle, friction losses and energy terms per cycle, and
solver diagnostics.

Also the engine-order spectrum of any channel.
"""

from __future__ import annotations

import json
import os
import warnings

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .numerics.outputs import CycleOutputs


class SimulationError(RuntimeError):
    """A solver failure, with the crank angle where it happened and why."""


class Losses(dict):
    """The friction losses per cycle [J]: one entry per conjunction and their `total`.

    Iterating or summing it gives only these. For one release a balance term
    (`gas_work`, `load_work`, ... now in `Result.energy`) can still be read from it
    (`losses["gas_work"]`, `losses.get(...)`), with a DeprecationWarning. A pytree (its
    entries and the energy terms it forwards), so `jax.jit` and `jax.vmap` return it."""

    def __init__(self, friction=(), energy=None):
        super().__init__(friction)
        self.energy = dict(energy or {})

    def _deprecated(self, key):
        warnings.warn(
            f"Result.losses[{key!r}]: the energy balance terms moved to Result.energy; "
            f"read Result.energy[{key!r}]",
            DeprecationWarning,
            stacklevel=3,
        )
        return self.energy[key]

    def __missing__(self, key):
        if key in self.energy:
            return self._deprecated(key)
        raise KeyError(key)

    def get(self, key, default=None):
        if key in self:
            return dict.__getitem__(self, key)
        if key in self.energy:
            return self._deprecated(key)
        return default


jax.tree_util.register_pytree_node(
    Losses,
    lambda losses: ((dict(losses), losses.energy), None),
    lambda _, children: Losses(*children),
)


class Result(eqx.Module):
    """Outcome of `simulate`.

    Attributes:
        channels: name -> array over the uniform crank-angle grid of the kept cycle (SI;
            `crank_angle` in degrees, 0 = firing TDC, from -360 to 360).
        losses: name -> friction energy per cycle, J: per conjunction and `total` (a
            `Losses`, built from `friction` and `energy`).
        energy: name -> the energy balance's other terms per cycle, J: `gas_work`,
            `load_work`, `kinetic_energy_change`, `potential_energy_change`, and where
            modelled `film_normal_work`, `elastic_damping_work`
            (`numerics.outputs.energy_terms`).
        ok: True when every cycle integrated and the periodic orbit converged.
        stats: solver diagnostics (accepted and rejected steps of the kept cycle, the
            periodicity residual).
        failure: a sentence saying where and why the run failed ("" when ok), available
            when values are concrete.
        orbit_start: periodic runs: the orbit's periodic part of the scaled state at
            the cycle start (`Periodic(start=...)` for a nearby design); None for
            transient runs.
    """

    channels: dict
    friction: dict
    energy: dict
    ok: jax.Array
    stats: dict
    orbit_start: jax.Array | None = None
    failure: str = eqx.field(static=True, default="")

    @property
    def losses(self) -> Losses:
        return Losses(self.friction, self.energy)

    def raise_if_failed(self):
        if isinstance(self.ok, jax.core.Tracer):
            return
        if not bool(self.ok):
            raise SimulationError(self.failure or "simulation failed")

    def save(self, directory: str) -> None:
        """Write `result.npz` (channels) and `summary.json` (losses, energy terms, stats)
        to directory."""
        os.makedirs(directory, exist_ok=True)
        np.savez(
            os.path.join(directory, "result.npz"),
            **{k: np.asarray(v) for k, v in self.channels.items()},
        )
        summary = {
            "losses_J": {k: float(v) for k, v in self.friction.items()},
            "energy_J": {k: float(v) for k, v in self.energy.items()},
            "ok": bool(self.ok),
            "stats": {k: _json_number(v) for k, v in self.stats.items()},
            "failure": self.failure,
            "units": {
                "losses_J": "J per cycle",
                "energy_J": "J per cycle",
                "channels": "SI; crank_angle in deg",
            },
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
            f" > tolerance {newton_tol:.1e} (try a larger Periodic(max_newton=...))"
        )
    return ""


def make_result(
    out: CycleOutputs, grid_states, codes, residual, numerics, orbit_start=None
) -> Result:
    """Result from `numerics.outputs.assemble`'s outputs and the solver codes of every
    cycle run."""
    channels = out.channels
    ok = out.ok & jnp.all(jnp.stack([c == diffrax.RESULTS.successful for c in codes]))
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
        friction=out.losses,
        energy=out.energy,
        ok=ok,
        stats=out.stats,
        failure=failure,
        orbit_start=orbit_start,
    )


def energy_balance_residual(terms) -> jax.Array:
    """Energy per cycle that the balance misses [J]:
    W_gas - W_load - friction - squeeze-film work - modal damping work - change of kinetic
    and potential (gravity + strain) energy. Zero up to the integration tolerance.

    Args:
        terms: a Result, its `losses`, or a mapping with `total` and the energy terms
            (`Result.energy`'s names)."""
    if isinstance(terms, Result):
        terms = terms.losses
    if isinstance(terms, Losses):
        terms = {**terms.energy, "total": dict.__getitem__(terms, "total")}
    return (
        terms["gas_work"]
        - terms["load_work"]
        - terms["total"]
        - terms.get("film_normal_work", 0.0)
        - terms.get("elastic_damping_work", 0.0)
        - terms["kinetic_energy_change"]
        - terms["potential_energy_change"]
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
