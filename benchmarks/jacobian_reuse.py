"""Benchmark: ROS34PW2 with its Jacobian kept over several steps, against Rodas4.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/jacobian_reuse.py [--ages 1,2,3,5] [--rtols 1e-3,1e-4]

One coupled E6 cycle from the start state of `scipy_baseline.py` per solver and
tolerance: accepted + rejected steps, the error of the total friction against the
tight reference of that script (Rodas4 at rtol 1e-10), and the fastest of three warm
calls (`scipy_baseline.run_jaxengine`). `jacobian_age` N: a Jacobian serves N accepted
steps (1: every step).
"""

from __future__ import annotations

import argparse
import os

from scipy_baseline import (
    DRIVE,
    MECHANISM,
    REFERENCE_MAX_STEPS,
    REFERENCE_RTOLS,
    S,
    run_jaxengine,
    start_state,
)

import jaxengine as je


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ages", default="1,2,3,5")
    parser.add_argument("--rtols", default="1e-3,1e-4")
    args = parser.parse_args()
    print(f"load average at start {os.getloadavg()}")
    engine = je.presets.ricardo_e6()
    model, layout = S.setup(engine, MECHANISM, DRIVE)
    y0 = start_state(engine, layout, None)
    reference = run_jaxengine(
        engine, y0, REFERENCE_RTOLS["full"][0], None, REFERENCE_MAX_STEPS, warm=False
    )
    solvers = ["rodas4"] + [f"ros34pw2:{a}" for a in args.ages.split(",")]
    for rtol in (float(r) for r in args.rtols.split(",")):
        for solver in solvers:
            row = run_jaxengine(engine, y0, rtol, None, solver=solver)
            error = abs(row["friction_J"] / reference["friction_J"] - 1)
            print(
                f"{solver:<12} rtol {rtol:.0e}  steps {row['accepted_steps']} + "
                f"{row['rejected_steps']}  error {error:.1e}  wall {row['wall_s']:.3f} s"
                f"  ok {row['ok']}",
                flush=True,
            )
    print(f"load average at end {os.getloadavg()}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
