"""Benchmark: ROS34PW2 with its Jacobian kept over several steps, against Rodas4.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/jacobian_reuse.py [--ages 1,2,3,5] [--rtols 1e-3,1e-4]

One coupled E6 cycle from the start state of `scipy_baseline.py` per solver and
tolerance: accepted + rejected steps, the error of the total friction against the
tight reference of that script (Rodas4 at rtol 1e-10, 12.691422341 J), and the fastest of
three warm calls. `jacobian_age` N: a Jacobian serves N accepted steps (1: every step).
"""

from __future__ import annotations

import argparse
import os
import time

import jax
from scipy_baseline import DRIVE, LADDER_MAX_STEPS, MECHANISM, S, jaxengine_solve, start_state

import jaxengine as je

REFERENCE_J = 12.691422341  # Rodas4 at rtol 1e-10 (docs/performance.md)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ages", default="1,2,3,5")
    parser.add_argument("--rtols", default="1e-3,1e-4")
    args = parser.parse_args()
    print(f"load average at start {os.getloadavg()}")
    engine = je.presets.ricardo_e6()
    model, layout = S.setup(engine, MECHANISM, DRIVE)
    y0 = start_state(engine, layout, None)
    solvers = ["rodas4"] + [f"ros34pw2:{a}" for a in args.ages.split(",")]
    for rtol in (float(r) for r in args.rtols.split(",")):
        for solver in solvers:
            jax.block_until_ready(jaxengine_solve(engine, y0, rtol, None, LADDER_MAX_STEPS, solver))
            walls = []
            for _ in range(3):
                t0 = time.perf_counter()
                out = jax.block_until_ready(
                    jaxengine_solve(engine, y0, rtol, None, LADDER_MAX_STEPS, solver)
                )
                walls.append(time.perf_counter() - t0)
            friction, _, n_acc, n_rej, ok = out
            print(
                f"{solver:<12} rtol {rtol:.0e}  steps {int(n_acc)} + {int(n_rej)}  "
                f"error {abs(float(friction) / REFERENCE_J - 1):.1e}  wall {min(walls):.3f} s"
                f"  ok {bool(ok)}",
                flush=True,
            )
    print(f"load average at end {os.getloadavg()}")


if __name__ == "__main__":
    main()
