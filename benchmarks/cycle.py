"""Benchmark: compile time, wall time per simulated cycle, solver steps, periodic orbit
and gradient time.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/cycle.py --model coupled --cycles 3 --periodic --gradient

It prints one line per model (foundation; coupled; coupled-elastic-crank, -rod and -both:
the coupled model with the elastic crankshaft and/or connecting rod of
`presets.ricardo_e6(elastic_crank=..., elastic_rod=...)`, `--crank-modes` of the crank's
modes kept; `--solver` picks the ODE solver, `--tangent-pass` how the periodic gradient's
tangents are taken): the first call (compile + run) and then the mean wall time of the
cycles that follow, with the accepted and rejected steps of the kept cycle, its friction
losses and its energy-balance terms; with --periodic the periodic orbit (first call and a
second, warm call) and its shooting iterations; with --gradient `jax.grad` of the periodic
total friction with respect to crank_offset, skirt_clearance, bearing_clearance and
ring_tension (first call and warm call, and the ratio of the warm gradient to the warm
periodic solve; with `--tangent-tol-ratio R ...` the gradient with the tangent pass at R
times the tolerance, each R compiled once and then timed in two alternating rounds with a
periodic solve, best of the rounds). Timings depend on the machine; the script records what
it ran on. The first calls compile from scratch unless `--cache` turns on the persistent
compilation cache the CLI uses.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import time

import equinox as eqx
import jax

import jaxengine as je
from jaxengine import options
from jaxengine.cache import enable_compilation_cache

_COUPLED = je.Model(secondary_motion=True, journal_motion=True, conjunctions=True)
MODELS = {
    "foundation": je.Model(secondary_motion=False, journal_motion=False, conjunctions=False),
    "coupled": _COUPLED,
    "coupled-elastic-crank": _COUPLED,
    "coupled-elastic-rod": _COUPLED,
    "coupled-elastic-both": _COUPLED,
}
"""Model name -> `je.Model`; the elastic ones differ in the engine (`ELASTIC`)."""

SOLVERS, TANGENT_PASSES = options.SOLVERS, options.TANGENTS
"""`--solver` and `--tangent-pass` names -> their option classes."""

ELASTIC = {
    "coupled-elastic-crank": (True, False),
    "coupled-elastic-rod": (False, True),
    "coupled-elastic-both": (True, True),
}
"""Model name -> (elastic crank, elastic rod) of the preset."""


def options_for(model: str, rtol: float, solver: str) -> dict:
    """`je.simulate`'s model= and solver= of the command line's names (throw=False)."""
    return dict(model=MODELS[model], solver=SOLVERS[solver](rtol=rtol, atol=rtol), throw=False)


def periodic_run(tangent_pass: str, tol_ratio: float | None = None) -> je.Periodic:
    """The periodic run whose gradient takes its tangents by `tangent_pass` at `tol_ratio`
    times the solver's tolerances (None: the pass's default)."""
    return je.Periodic(tangents=TANGENT_PASSES[tangent_pass](tol_ratio=tol_ratio))


def engine_for(model: str, crank_modes: int | None = None):
    """The E6 preset with the model's elastic bodies (`crank_modes` of the crank's modes)."""
    crank, rod = ELASTIC.get(model, (False, False))
    engine = je.presets.ricardo_e6(elastic_crank=crank, elastic_rod=rod)
    if crank and crank_modes is not None:
        crankshaft = dataclasses.replace(engine.crankshaft, modes=crank_modes)
        engine = eqx.tree_at(lambda e: e.crankshaft, engine, crankshaft)
    return engine


GRADIENT_PARAMS = ("crank_offset", "skirt_clearance", "bearing_clearance", "ring_tension")


def _timed(f, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    return out, time.perf_counter() - t0


def periodic(engine, options: dict, tangent_pass: str) -> dict:
    run = periodic_run(tangent_pass)

    def solve():
        return je.simulate(engine, run=run, **options).losses

    _, first = _timed(solve)
    result, warm = _timed(lambda: je.simulate(engine, run=run, **options))
    return {
        "periodic_first_call_s (compile + solve)": round(first, 1),
        "periodic_warm_s": round(warm, 2),
        "periodic_iterations": int(result.stats["periodic_iterations"]),
        "periodicity_residual": float(result.stats["periodicity_residual"]),
        "periodic_total_loss_J": float(result.losses["total"]),
    }


def _periodic_total(engine, options: dict, tangent_pass: str):
    """(the engine's values of GRADIENT_PARAMS, total(x, tol_ratio=None): the periodic
    total friction [J] of the engine with x set, its tangent pass at tol_ratio)."""
    values = {p: je.get_param(engine, p) for p in GRADIENT_PARAMS}

    def total(x, tol_ratio=None):
        run = periodic_run(tangent_pass, tol_ratio)
        return je.simulate(je.with_params(engine, **x), run=run, **options).losses["total"]

    return values, total


def gradient(engine, options: dict, tangent_pass: str, warm_solve_s: float) -> dict:
    values, total = _periodic_total(engine, options, tangent_pass)
    grad = jax.grad(total)
    _, first = _timed(grad, values)
    g, warm = _timed(grad, values)
    return {
        "gradient_first_call_s (compile + run)": round(first, 1),
        "gradient_warm_s": round(warm, 2),
        "gradient_over_periodic_solve": round(warm / warm_solve_s, 2),
        "gradient_J_per_SI": {k: float(v) for k, v in g.items()},
    }


def gradient_by_ratio(
    engine, options: dict, tangent_pass: str, ratios: list[float], rounds: int = 2
) -> dict:
    """The periodic gradient with the tangent pass at each of `ratios` times the tolerance,
    in this process: each compiled once, then `rounds` rounds of warm calls, the ratios
    and a warm periodic solve alternating within a round (best of the rounds)."""
    values, total = _periodic_total(engine, options, tangent_pass)
    grads = {r: jax.jit(jax.grad(functools.partial(total, tol_ratio=r))) for r in ratios}
    run = periodic_run(tangent_pass)
    solve = jax.jit(lambda: je.simulate(engine, run=run, **options).losses["total"])
    _timed(solve)
    out = {
        r: {"first_call_s": round(_timed(g, values)[1], 1), "warm_s": []} for r, g in grads.items()
    }
    solve_s = []
    for _ in range(rounds):
        solve_s.append(_timed(solve)[1])
        for r, g in grads.items():
            slopes, warm = _timed(g, values)
            out[r]["warm_s"].append(round(warm, 2))
            out[r]["gradient_J_per_SI"] = {k: float(v) for k, v in slopes.items()}
    for row in out.values():
        row["over_periodic_solve (best of rounds)"] = round(min(row["warm_s"]) / min(solve_s), 2)
    return {
        "periodic_warm_s (rounds)": [round(t, 2) for t in solve_s],
        "gradient_by_tangent_tol_ratio": {str(r): row for r, row in out.items()},
    }


def run(
    model: str,
    cycles: int,
    rtol: float,
    with_periodic=False,
    with_gradient=False,
    crank_modes: int | None = None,
    solver: str = "rodas4",
    tangent_pass: str = "sensitivity",
    tangent_tol_ratio: list[float] | None = None,
) -> dict:
    engine = engine_for(model, crank_modes)
    options = options_for(model, rtol, solver)
    t0 = time.perf_counter()
    first = je.simulate(engine, run=je.Transient(cycles=1), **options)
    jax.block_until_ready(first.losses)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = je.simulate(engine, run=je.Transient(cycles=cycles), **options)
    jax.block_until_ready(result.losses)
    per_cycle = (time.perf_counter() - t0) / cycles
    row = {
        "model": model,
        "crank_modes": engine.crankshaft.modes if engine.crankshaft is not None else 0,
        "rod_coordinates": 1 + engine.connecting_rod.modes if engine.connecting_rod else 0,
        "rtol": rtol,
        "solver": solver,
        "tangent_pass": tangent_pass,
        "first_call_s (compile + 1 cycle)": round(first_s, 2),
        "wall_s_per_cycle": round(per_cycle, 3),
        "accepted_steps_last_cycle": int(result.stats["accepted_steps"]),
        "rejected_steps_last_cycle": int(result.stats["rejected_steps"]),
        "ok": bool(result.ok),
        "losses_J": {k: round(float(v), 4) for k, v in result.losses.items()},
        "energy_J": {k: round(float(v), 4) for k, v in result.energy.items()},
    }
    if with_periodic or with_gradient:
        row.update(periodic(engine, options, tangent_pass))
    if with_gradient and tangent_tol_ratio:
        row.update(gradient_by_ratio(engine, options, tangent_pass, tangent_tol_ratio))
    elif with_gradient:
        row.update(gradient(engine, options, tangent_pass, row["periodic_warm_s"]))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=[*MODELS, "all"], default="all")
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--rtol", type=float, default=1e-6)
    parser.add_argument("--periodic", action="store_true", help="also time the periodic orbit")
    parser.add_argument("--gradient", action="store_true", help="also time jax.grad of it")
    parser.add_argument("--solver", choices=SOLVERS, default="rodas4")
    parser.add_argument("--tangent-pass", choices=TANGENT_PASSES, default="sensitivity")
    parser.add_argument(
        "--tangent-tol-ratio",
        type=float,
        nargs="*",
        default=None,
        help="with --gradient: the periodic gradient with its tangent pass at each of these "
        "multiples of rtol and atol, timed alternately in this process (default: the pass's "
        "own ratio, timed once)",
    )
    parser.add_argument(
        "--json", default="benchmarks/results/cycle.json", help="write the rows here"
    )
    parser.add_argument(
        "--cache",
        action="store_true",
        help="use jaxengine's persistent compilation cache (as the CLI does): run twice to "
        "time a first call that finds its programs compiled on disk",
    )
    parser.add_argument(
        "--crank-modes",
        type=int,
        nargs="*",
        default=None,
        help="elastic crank models: run once per number of crank modes (default: preset's 6)",
    )
    args = parser.parse_args()
    cache = enable_compilation_cache() if args.cache else None
    machine = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "load_average_1_5_15min_at_start": os.getloadavg(),
        "compilation_cache": str(cache) if cache else None,
    }
    print(json.dumps(machine))
    rows = []
    for model in MODELS if args.model == "all" else [args.model]:
        counts = args.crank_modes if args.crank_modes and ELASTIC.get(model, (0,))[0] else [None]
        for n in counts:
            rows.append(
                run(
                    model,
                    args.cycles,
                    args.rtol,
                    args.periodic,
                    args.gradient,
                    n,
                    args.solver,
                    args.tangent_pass,
                    args.tangent_tol_ratio,
                )
            )
            print(json.dumps(rows[-1]), flush=True)
    machine["load_average_1_5_15min_at_end"] = os.getloadavg()
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
