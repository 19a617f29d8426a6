"""Benchmark: the transient cycle's design gradient by reverse mode, by forward mode
through diffrax, and by the forward sensitivities of `jaxengine.numerics.sensitivity`.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/gradient_modes.py [--rtol 3e-6]

On scipy_baseline's cycle (the coupled E6 from its start state, ROS34PW2 with the
tolerance given), the gradient of the total friction loss with respect to the 14 design
parameters of `scipy_baseline.GRADIENT_PARAMS`:

- reverse mode, `jax.grad` with `scipy_baseline.GRADIENT_CHECKPOINTS` stored states;
- forward mode through the solve, `jax.jacfwd` with `diffrax.ForwardMode`;
- forward sensitivities, `sensitivity.solve_with_sensitivities` (14 directions, their
  error controlled as in the periodic gradient's pass, `periodic.TANGENT_WEIGHT`);
- the discrete adjoint, `jax.grad` through `adjoint.solve_with_adjoint` (what
  `je.simulate(adjoint=je.DiscreteAdjoint())` runs), beside its own forward solve.

Each is timed on its first call (compile + run) and as the fastest of three more, beside
the forward cycle; the JSON (--json) records the gradients and their largest relative
difference from reverse mode.

With `--sensitivity-ladder 3e-5:0.01,1e-5:0.01` (rtol:tangent weight pairs) it times
instead the forward cycle and the forward sensitivities at each pair and gives the
sensitivities' largest relative error against the `reference` gradient of a
gradient_ladder.py JSON (`--reference`, default its committed ROS34PW2 run at rtol 1e-8).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import diffrax
import jax
import jax.numpy as jnp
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
from jaxengine.numerics.periodic import TANGENT_WEIGHT
from jaxengine.numerics.sensitivity import solve_with_sensitivities

REPEATS = 3
MAX_STEPS = 20_000
REFERENCE = pathlib.Path(__file__).parent / "results" / "gradient_ladder.json"


def _cycle_args(engine, x):
    """(engine, model, layout, cycle start) of the engine with the parameters x."""
    eng = je.with_params(engine, **x)
    model, layout = S.setup(eng, MECHANISM, DRIVE)
    return eng, model, layout, S.cycle_start(eng)


def friction(engine, x, y0, rtol, adjoint):
    """(total friction, steps) of one cycle from y0 by ROS34PW2
    (`numerics.cycle.integrate_cycle`)."""
    eng, model, layout, _ = _cycle_args(engine, x)
    numerics = S.Numerics(rtol=rtol, atol=rtol, max_steps=MAX_STEPS, solver="ros34pw2")
    sol = S.integrate_cycle(eng, model, layout, numerics, y0, save_grid=False, adjoint=adjoint)
    steps = sol.stats["num_accepted_steps"] + sol.stats["num_rejected_steps"]
    return total_friction(layout, sol.ys[-1]), steps


def adjoint_friction(engine, x, y0, rtol):
    """(total friction, steps) of one cycle from y0 by
    `numerics.cycle.integrate_cycle_by_adjoint`."""
    eng, model, layout, _ = _cycle_args(engine, x)
    numerics = S.Numerics(rtol=rtol, atol=rtol, max_steps=MAX_STEPS, solver="ros34pw2")
    _, y1, accepted, rejected, _ = S.integrate_cycle_by_adjoint(
        eng, model, layout, numerics, y0, save_grid=False
    )
    return total_friction(layout, y1), accepted + rejected


def sensitivity_gradient(engine, x, y0, rtol, tangent_weight=TANGENT_WEIGHT):
    """(total friction, its gradient w.r.t. x, steps) by forward sensitivities."""
    keys = list(x)
    directions = {k: jnp.eye(len(keys))[i] for i, k in enumerate(keys)}

    def build(x):
        return y0, _cycle_args(engine, x)

    layout = _cycle_args(engine, x)[2]
    ys, dys, sol = solve_with_sensitivities(
        S.vector_field_from_start,
        build,
        x,
        directions,
        span=S.CYCLE,
        save_ts=None,
        controller=S.step_controller(S.Numerics(rtol=rtol, atol=rtol)),
        max_steps=MAX_STEPS,
        active=tuple(range(1 + layout.n_periodic)),
        tangent_weight=tangent_weight,
    )
    # the loss reads the energy scales of the layout, which move with the design too
    _, d_layout = jax.vmap(
        lambda d: jax.jvp(lambda x: _cycle_args(engine, x)[2], (x,), (d,)),
        out_axes=(None, 0),
    )(directions)
    loss, d_loss = jax.vmap(
        lambda dl, dy: jax.jvp(total_friction, (layout, ys[-1]), (dl, dy)), out_axes=(None, 0)
    )(d_layout, dys[:, -1])
    steps = sol.stats["num_accepted_steps"] + sol.stats["num_rejected_steps"]
    return loss, dict(zip(keys, d_loss, strict=True)), steps


def _timed(f, *args) -> tuple:
    """(output, first call s, fastest of REPEATS warm calls s)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    warm = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        warm.append(time.perf_counter() - t0)
    return out, first, min(warm)


def sensitivity_ladder(engine, x, y0, pairs, reference) -> list[dict]:
    """Forward cycle and forward sensitivities at each (rtol, tangent weight): warm
    times, steps, and the sensitivities' largest relative error against `reference`."""
    rows, adjoint = [], diffrax.RecursiveCheckpointAdjoint()
    for rtol, weight in pairs:
        forward = jax.jit(lambda x, y, rtol=rtol: friction(engine, x, y, rtol, adjoint))
        carried = jax.jit(
            lambda x, y, rtol=rtol, w=weight: sensitivity_gradient(engine, x, y, rtol, w)
        )
        (_, forward_steps), _, forward_s = _timed(forward, x, y0)
        (_, g, steps), first, warm = _timed(carried, x, y0)
        errors = {k: abs(float(g[k]) / reference[k] - 1.0) for k in reference}
        worst = max(errors, key=errors.get)
        rows.append(
            {
                "rtol": rtol,
                "tangent_weight": weight,
                "forward_s": round(forward_s, 3),
                "forward_steps": int(forward_steps),
                "sensitivities_s": round(warm, 3),
                "sensitivities_first_call_s": round(first, 1),
                "sensitivities_steps": int(steps),
                "over_forward_cycle": round(warm / forward_s, 2),
                "max_relative_error": errors[worst],
                "worst_parameter": worst,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, default=3e-6)
    parser.add_argument(
        "--json", default="benchmarks/results/gradient_modes.json", help="write the table here"
    )
    parser.add_argument("--sensitivity-ladder", default=None, help='"rtol:weight,..."')
    parser.add_argument("--reference", default=str(REFERENCE))
    options = parser.parse_args()
    rtol = options.rtol
    engine = je.presets.ricardo_e6()
    _, layout = S.setup(engine, MECHANISM, DRIVE)
    y0 = start_state(engine, layout, None)
    x = _gradient_values(engine)
    if options.sensitivity_ladder:
        pairs = [
            tuple(float(v) for v in p.split(":")) for p in options.sensitivity_ladder.split(",")
        ]
        with open(options.reference) as f:
            reference = json.load(f)["reference"]["gradient"]
        rows = sensitivity_ladder(engine, x, y0, pairs, reference)
        if options.json:
            with open(options.json, "w") as f:
                json.dump(
                    {"machine": machine(), "reference": options.reference, "rows": rows},
                    f,
                    indent=2,
                )
        return
    reverse = S.reverse_adjoint(S.Numerics(max_steps=MAX_STEPS, checkpoints=GRADIENT_CHECKPOINTS))
    programs = {
        "forward cycle": jax.jit(lambda x, y: friction(engine, x, y, rtol, reverse)),
        "reverse mode": jax.jit(jax.grad(lambda x, y: friction(engine, x, y, rtol, reverse)[0])),
        "forward mode (jacfwd, ForwardMode)": jax.jit(
            jax.jacfwd(lambda x, y: friction(engine, x, y, rtol, diffrax.ForwardMode())[0])
        ),
        "forward sensitivities": jax.jit(lambda x, y: sensitivity_gradient(engine, x, y, rtol)),
        "discrete adjoint, its forward solve": jax.jit(
            lambda x, y: adjoint_friction(engine, x, y, rtol)
        ),
        "discrete adjoint": jax.jit(jax.grad(lambda x, y: adjoint_friction(engine, x, y, rtol)[0])),
    }
    rows, gradients = {}, {}
    for name, program in programs.items():
        out, first, warm = _timed(program, x, y0)
        rows[name] = {"first_call_s (compile + run)": round(first, 1), "warm_s": round(warm, 3)}
        if name in ("forward cycle", "discrete adjoint, its forward solve"):
            rows[name]["steps"] = int(out[1])
        elif name == "forward sensitivities":
            gradients[name] = out[1]
            rows[name]["steps"] = int(out[2])
        else:
            gradients[name] = out
        print(name, rows[name], flush=True)
    forward_s = rows["forward cycle"]["warm_s"]
    reference = gradients["reverse mode"]
    for name, g in gradients.items():
        rows[name]["over_forward_cycle"] = round(rows[name]["warm_s"] / forward_s, 2)
        rows[name]["max_relative_difference_from_reverse"] = max(
            abs(float(g[k]) / float(reference[k]) - 1.0) for k in reference
        )
        rows[name]["gradient"] = {k: float(v) for k, v in g.items()}
    own = rows["discrete adjoint, its forward solve"]["warm_s"]
    rows["discrete adjoint"]["over_its_forward_solve"] = round(
        rows["discrete adjoint"]["warm_s"] / own, 2
    )
    print(f"rtol {rtol:g}; s warm (first call), x the forward cycle:")
    for name, row in rows.items():
        ratio = row.get("over_forward_cycle", 1.0)
        diff = row.get("max_relative_difference_from_reverse")
        extra = "" if diff is None else f", differs from reverse mode by {diff:.1e}"
        first = row["first_call_s (compile + run)"]
        print(f"  {name:<36} {row['warm_s']:7.3f} ({first:5.1f}) {ratio:5.2f}x{extra}")
    if options.json:
        with open(options.json, "w") as f:
            json.dump({"machine": machine(), "rtol": rtol, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
