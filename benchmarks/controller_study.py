"""Benchmark: the step-size controller's coefficients against steps and accuracy on one cycle.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/controller_study.py

One coupled cycle from the start state of `scipy_baseline.py`, integrated as
`numerics.cycle.integrate_cycle` does (`scipy_baseline._integrate`: same solver, t0, dt0,
SaveAt) but with each PI(D) controller of CONTROLLERS (diffrax's PIDController: pcoeff,
icoeff, dcoeff; safety 0.9, factormax 10 unless the row says otherwise) at each
rtol = atol of RTOLS. Prints the
accepted and rejected steps, the error of the cycle's total friction against the
reference of `scipy_baseline.py` (Rodas4 at 1e-10) and the wall time (fastest of three
warm calls). Step counts and errors are deterministic; wall times are this machine's.
The package default is (0.3, 0.4, 0).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import diffrax
import jax

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scipy_baseline import (  # noqa: E402
    DRIVE,
    MECHANISM,
    S,
    _integrate,
    machine,
    start_state,
    total_friction,
)

import jaxengine as je  # noqa: E402

REFERENCE_J = 12.691422354  # Rodas4 at rtol 1e-10 (scipy_baseline.py's reference)
RTOLS = (1e-2, 3e-3, 1e-3)
# (pcoeff, icoeff, dcoeff, factormax)
CONTROLLERS = (
    (0.3, 0.4, 0.0, 10.0),  # the package default
    (0.0, 1.0, 0.0, 10.0),  # I controller
    (0.2, 0.4, 0.0, 10.0),
    (0.4, 0.3, 0.0, 10.0),
    (0.3, 0.3, 0.0, 10.0),
    (0.3, 0.4, 0.0, 3.0),
)


def solve(engine, y0, solver, rtol, controller):
    pcoeff, icoeff, dcoeff, factormax = controller
    model, layout = S.setup(engine, MECHANISM, DRIVE)
    coefficients = dict(pcoeff=pcoeff, icoeff=icoeff, dcoeff=dcoeff, factormax=factormax)

    @jax.jit
    def run(y0):
        y1, accepted, rejected, _ = _integrate(
            engine,
            model,
            layout,
            y0,
            rtol,
            None,
            100_000,
            diffrax.RecursiveCheckpointAdjoint(),
            solver,
            controller=coefficients,
        )
        return total_friction(layout, y1), accepted, rejected

    jax.block_until_ready(run(y0))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        out = jax.block_until_ready(run(y0))
        best = min(best, time.perf_counter() - t0)
    friction, acc, rej = (float(out[0]), int(out[1]), int(out[2]))
    return {
        "solver": solver,
        "rtol": rtol,
        "pcoeff": pcoeff,
        "icoeff": icoeff,
        "dcoeff": dcoeff,
        "factormax": factormax,
        "accepted": acc,
        "rejected": rej,
        "error": abs(friction / REFERENCE_J - 1.0),
        "wall_s": best,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solvers", default="rodas4")
    parser.add_argument("--json", default="benchmarks/results/controller_study.json")
    args = parser.parse_args()
    info = machine()
    print(json.dumps(info), flush=True)
    engine = je.presets.ricardo_e6()
    _, layout = S.setup(engine, MECHANISM, DRIVE)
    y0 = start_state(engine, layout, None)
    rows = []
    print(
        f"{'solver':<9} {'rtol':>6} {'p':>5} {'i':>5} {'d':>5} {'fmax':>5} {'acc':>5} "
        f"{'rej':>4} {'error':>9} {'wall s':>7}"
    )
    for solver in args.solvers.split(","):
        for rtol in RTOLS:
            for controller in CONTROLLERS:
                r = solve(engine, y0, solver, rtol, controller)
                rows.append(r)
                print(
                    f"{solver:<9} {rtol:>6.0e} {r['pcoeff']:>5.2f} {r['icoeff']:>5.2f} "
                    f"{r['dcoeff']:>5.2f} {r['factormax']:>5.1f} {r['accepted']:>5} "
                    f"{r['rejected']:>4} {r['error']:>9.2e} {r['wall_s']:>7.3f}",
                    flush=True,
                )
    info["load_average_at_end"] = os.getloadavg()
    with open(args.json, "w") as f:
        json.dump(
            {
                "command": " ".join(["benchmarks/controller_study.py", *sys.argv[1:]]),
                "machine": info,
                "reference_J": REFERENCE_J,
                "rows": rows,
            },
            f,
            indent=2,
        )
    print(f"wrote {args.json}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
