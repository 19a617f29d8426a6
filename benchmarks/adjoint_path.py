"""Benchmark: is the discrete adjoint's gradient error the method's or its steps'?

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/adjoint_path.py [--rtols 1e-6,3.2e-7,3e-7,2.8e-7,1e-7]

On scipy_baseline's cycle (the coupled E6 from its start state, 14 design parameters),
at each tolerance: the discrete adjoint (`gradient_modes.adjoint_friction`, what
`je.simulate(adjoint=je.DiscreteAdjoint())` runs: ROS34PW2, crank angle counted from the
cycle's start) and reverse mode through diffrax's checkpointed loop over the SAME solve (the same
field, solver, controller and start, so the same steps), each against the reference
gradient of a gradient_ladder.py JSON (default: the committed ROS34PW2 run at rtol 1e-8),
and the two against each other. Equal gradients with errors that jump between
neighbouring tolerances say the error is the step sequence's, not the adjoint's.
The tolerance is a traced argument: one compilation per method for all of them.
Prints a table and writes it with the machine (--json).
"""

from __future__ import annotations

import argparse
import json
import time

import diffrax
import jax
import jax.numpy as jnp
from gradient_modes import MAX_STEPS, REFERENCE, _cycle_args, adjoint_friction
from scipy_baseline import (
    DRIVE,
    GRADIENT_CHECKPOINTS,
    MECHANISM,
    S,
    _gradient_values,
    machine,
    start_state,
    total_friction,
)

import jaxengine as je

RTOLS = (1e-6, 3.2e-7, 3e-7, 2.8e-7, 1e-7)


def same_path_reverse_friction(engine, x, y0, rtol):
    """(total friction, steps) of the discrete adjoint's solve, differentiated by
    diffrax's checkpointed reverse mode instead."""
    eng, model, layout, phi0 = _cycle_args(engine, x)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(S.vector_field_from_start),
        S._solver("ros34pw2", layout),
        t0=0.0,
        t1=S.CYCLE,
        dt0=1e-3,
        y0=y0,
        args=(eng, model, layout, phi0),
        saveat=diffrax.SaveAt(t1=True),
        stepsize_controller=S.step_controller(S.Numerics(rtol=rtol, atol=rtol)),
        max_steps=MAX_STEPS,
        adjoint=diffrax.RecursiveCheckpointAdjoint(GRADIENT_CHECKPOINTS),
        throw=False,
    )
    steps = sol.stats["num_accepted_steps"] + sol.stats["num_rejected_steps"]
    return total_friction(layout, sol.ys[-1]), steps


def relative_errors(gradient, reference) -> dict:
    return {k: abs(float(gradient[k]) / float(reference[k]) - 1.0) for k in reference}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtols", default=",".join(map(str, RTOLS)))
    parser.add_argument("--reference", default=str(REFERENCE))
    parser.add_argument("--json", default="benchmarks/results/adjoint_path.json")
    options = parser.parse_args()
    with open(options.reference) as f:
        reference = json.load(f)["reference"]["gradient"]
    engine = je.presets.ricardo_e6()
    _, layout = S.setup(engine, MECHANISM, DRIVE)
    y0 = start_state(engine, layout, None)
    x = _gradient_values(engine)
    methods = {
        "discrete adjoint": lambda x, y, r: adjoint_friction(engine, x, y, r),
        "reverse mode, same solve": lambda x, y, r: same_path_reverse_friction(engine, x, y, r),
    }
    gradients = {k: jax.jit(jax.grad(lambda *a, f=f: f(*a)[0])) for k, f in methods.items()}
    steps = {k: jax.jit(lambda *a, f=f: f(*a)[1]) for k, f in methods.items()}
    first_call_s = {}
    for name, gradient in gradients.items():  # compile + run at the first tolerance
        t0 = time.perf_counter()
        jax.block_until_ready(gradient(x, y0, jnp.asarray(float(options.rtols.split(",")[0]))))
        first_call_s[name] = round(time.perf_counter() - t0, 1)
        print(f"{name}: first call (compile + run) {first_call_s[name]} s", flush=True)
    rows = []
    for rtol in map(float, options.rtols.split(",")):
        r = jnp.asarray(rtol)
        row = {"rtol": rtol}
        for name in methods:
            g = {k: float(v) for k, v in gradients[name](x, y0, r).items()}
            errors = relative_errors(g, reference)
            worst = max(errors, key=errors.get)
            row[name] = {
                "steps": int(steps[name](x, y0, r)),
                "max_relative_error": errors[worst],
                "worst_parameter": worst,
                "gradient": g,
            }
        a, b = (row[name]["gradient"] for name in methods)
        row["max_relative_difference"] = max(relative_errors(a, b).values())
        rows.append(row)
        print(
            f"rtol {rtol:8.2e}: "
            + "; ".join(
                f"{name} {row[name]['max_relative_error']:.2e} "
                f"({row[name]['worst_parameter']}, {row[name]['steps']} steps)"
                for name in methods
            )
            + f"; apart {row['max_relative_difference']:.1e}",
            flush=True,
        )
    if options.json:
        with open(options.json, "w") as f:
            json.dump(
                {
                    "machine": machine(),
                    "reference": options.reference,
                    "first_call_s (compile + run)": first_call_s,
                    "rows": rows,
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
