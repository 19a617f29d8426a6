"""Benchmark: how fine the skirt law's Simpson grid must be (the choice of model.SKIRT_GRID).

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/skirt_grid.py

1. The two-sided skirt law alone at the states of a coupled E6 cycle (`je.simulate(engine,
   run=je.Transient(cycles=2))`: piston speed, lateral position and tilt from its channels,
   their rates by central differences in crank angle), for each segment count against the
   Richardson limit 2 f(8192) - f(4096) (the law converges to first order): the largest
   error of the friction and of the lateral force over the cycle relative to their peaks,
   and the relative error of the cycle's friction power.
2. The whole coupled cycle from `scipy_baseline.py`'s start state (Rodas4 at rtol 1e-8)
   with the vector field's grid set to each count: the total friction loss.

Prints both tables and writes them to benchmarks/results/skirt_grid.json (`--json`).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
import scipy_baseline as B

import jaxengine as je
from jaxengine.physics import forces, tribology
from jaxengine.physics.forces import _viscosity as lubricant_viscosity

COUNTS = (16, 32, 64, 128)
LIMIT_COUNTS = (4096, 8192)
CYCLE_RTOL = 1e-8


def cycle_states(engine) -> dict:
    """Skirt-law inputs at the 720 grid points of the kept cycle of a 2-cycle transient."""
    ch = je.simulate(engine, run=je.Transient(cycles=2)).channels
    speed = float(engine.operating.speed)
    x, t = np.asarray(ch["piston_lateral"]), np.asarray(ch["piston_tilt"])
    d_angle = 4.0 * np.pi / x.size
    return {
        "piston_velocity": np.asarray(ch["piston_velocity"]),
        "lateral": x,
        "tilt": t,
        "lateral_velocity": np.gradient(x, d_angle) * speed,
        "tilt_rate": np.gradient(t, d_angle) * speed,
    }


def law_on_states(engine, states, side, n) -> tuple[np.ndarray, np.ndarray]:
    """(friction, lateral force) of one side's law with n segments at each state."""
    eta = lubricant_viscosity(engine, engine.lubricant.liner_temperature)
    args = [states[k] for k in ("piston_velocity", "lateral", "tilt")]
    args += [states["lateral_velocity"], states["tilt_rate"]]

    def one(*x):
        r = tribology.skirt_side(side, eta, *x, engine.skirt, engine.surfaces, n_grid=n)
        return r.friction, r.force_x

    friction, force = jax.jit(jax.vmap(one))(*args)
    return np.asarray(friction), np.asarray(force)


def law_table(engine, states) -> list[dict]:
    rows = []
    speed = states["piston_velocity"]
    for side, name in zip(forces.SKIRT_SIDES, ("thrust", "antithrust"), strict=True):
        coarse_limit, fine_limit = (law_on_states(engine, states, side, n) for n in LIMIT_COUNTS)
        friction_ref = 2.0 * fine_limit[0] - coarse_limit[0]
        force_ref = 2.0 * fine_limit[1] - coarse_limit[1]
        power_ref = np.mean(friction_ref * speed)
        for n in COUNTS:
            friction, force = law_on_states(engine, states, side, n)
            row = {
                "side": name,
                "segments": n,
                "friction max error / peak": float(
                    np.max(np.abs(friction - friction_ref)) / np.max(np.abs(friction_ref))
                ),
                "lateral force max error / peak": float(
                    np.max(np.abs(force - force_ref)) / np.max(np.abs(force_ref))
                ),
                "cycle friction power relative error": float(
                    abs(np.mean(friction * speed) - power_ref) / abs(power_ref)
                ),
            }
            rows.append(row)
            print(
                f"  {name:<10} {n:>5}  {row['friction max error / peak']:.2e}  "
                f"{row['lateral force max error / peak']:.2e}  "
                f"{row['cycle friction power relative error']:.2e}",
                flush=True,
            )
    return rows


def cycle_table(engine) -> list[dict]:
    """Total friction of the benchmark cycle with the vector field's grid set to each count
    (the module constant is read at trace time; caches are cleared between counts)."""
    _, layout = B.S.setup(engine, B.MECHANISM, B.DRIVE)
    y0 = B.start_state(engine, layout, None)
    kept = forces.SKIRT_GRID
    rows = []
    try:
        for n in COUNTS:
            forces.SKIRT_GRID = n
            jax.clear_caches()
            loss, _, n_acc, n_rej, ok = B.jaxengine_solve(
                engine, y0, CYCLE_RTOL, None, B.REFERENCE_MAX_STEPS
            )
            rows.append(
                {"segments": n, "friction_J": float(loss), "steps": int(n_acc) + int(n_rej)}
            )
            print(f"  {n:>5}  {float(loss):.7f} J  ok {bool(ok)}", flush=True)
    finally:
        forces.SKIRT_GRID = kept
        jax.clear_caches()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="benchmarks/results/skirt_grid.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    engine = je.presets.ricardo_e6()
    print(
        "law at the cycle's states: side, segments, friction max error / peak, "
        "lateral force max error / peak, cycle friction power relative error"
    )
    law = law_table(engine, cycle_states(engine))
    print(f"whole cycle, Rodas4 rtol {CYCLE_RTOL:g}: segments, total friction")
    cycle = cycle_table(engine)
    out = {
        "command": "benchmarks/skirt_grid.py",
        "machine": B.machine(),
        "law_on_cycle_states": law,
        "cycle_total_friction": cycle,
        "script_wall_s": time.perf_counter() - t0,
    }
    with open(args.json, "w") as f:
        json.dump(out, f, indent=1)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
