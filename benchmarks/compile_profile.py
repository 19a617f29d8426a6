"""Benchmark: where a first simulation's time goes: tracing, lowering to MLIR and XLA's
compilation, program by program, and how many programs are compiled.

Not a timed test: run it by hand, one process per measurement (a first call compiles
only once in a process), e.g.

    JAXENGINE_NO_CACHE=1 .venv/bin/python benchmarks/compile_profile.py --model coupled-elastic-both
    JAXENGINE_NO_CACHE=1 XLA_FLAGS=--xla_cpu_use_fusion_emitters=true \\
        .venv/bin/python benchmarks/compile_profile.py --model coupled   # XLA's new CPU emitters

One transient cycle (`je.simulate(run=je.Transient(cycles=1))`, the model's default
numerics) of the model of `cycle.py`; JAX's monitoring events give the durations by program.
After the timed call it counts the equations of the vector field and of its Jacobian
(`rodas.linearise`, what each Rosenbrock step traces) at the initial state: what tracing and
differentiation produce, before XLA removes common subexpressions; and the Jacobian's
equations by the jaxengine functions on their tracebacks (where the program's size comes
from).
"""

from __future__ import annotations

import argparse
import collections
import importlib
import json
import os
import time

import jax
import jax.numpy as jnp
from cycle import ELASTIC, MODELS, engine_for

import jaxengine as je
from jaxengine.numerics.solvers.rosenbrock import linearise

S = importlib.import_module("jaxengine.numerics.cycle")
EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "tracing",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
    "/jax/core/compile/backend_compile_duration": "XLA compilation",
}


def equations(jaxpr) -> int:
    """Equations of a jaxpr, those of its sub-jaxprs (loops, conds, custom rules) included."""
    return sum(1 + sum(equations(sub) for sub in sub_jaxprs(eqn)) for eqn in jaxpr.eqns)


def sub_jaxprs(eqn):
    """The jaxprs inside an equation's parameters (loops, conds, custom rules)."""
    for param in eqn.params.values():
        for sub in param if isinstance(param, (list, tuple)) else [param]:
            if hasattr(sub, "eqns"):
                yield sub
            elif hasattr(getattr(sub, "jaxpr", None), "eqns"):
                yield sub.jaxpr


def equation_sources(jaxpr, largest: int = 15) -> dict:
    """Equations of a jaxpr by jaxengine function, inclusive: each equation counts once
    for every jaxengine function on its traceback (file:function), sub-jaxprs included."""
    counts = collections.Counter()

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            frames = eqn.source_info.traceback.frames if eqn.source_info.traceback else []
            counts.update(
                {
                    f"{f.file_name.split('jaxengine/')[-1]}:{f.function_name}"
                    for f in frames
                    if "/jaxengine/" in f.file_name
                }
            )
            for sub in sub_jaxprs(eqn):
                walk(sub)

    walk(jaxpr)
    return dict(counts.most_common(largest))


def field_equations(engine, model_name: str) -> dict:
    """Equation counts of the vector field and of its Jacobian at the initial state."""
    crank, rod = ELASTIC.get(model_name, (False, False))
    mechanism = S.Mechanism(
        secondary_motion=True,
        journal_motion=True,
        conjunctions=True,
        skirt_friction_moment=True,
        crank_modes=engine.crankshaft.modes if crank else 0,
        elastic_rod=rod,
        rod_modes=engine.connecting_rod.modes if rod else 0,
    )
    model, layout = S.setup(engine, mechanism, "dynamometer")
    y0 = S.initial_state(engine, layout)
    active = tuple(range(1 + layout.n_periodic))

    def field(t, y):
        return S.vector_field(t, y, (engine, model, layout))

    t0 = jnp.asarray(0.1)
    jacobian = jax.make_jaxpr(lambda t, y: linearise(field, t, y, active))(t0, y0).jaxpr
    return {
        "vector_field": equations(jax.make_jaxpr(field)(t0, y0).jaxpr),
        "jacobian (linearise)": equations(jacobian),
        "jacobian by function (inclusive, largest)": equation_sources(jacobian),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model", default="coupled", choices=[m for m in MODELS if m != "foundation"]
    )
    parser.add_argument(
        "--json", default="benchmarks/results/compile_profile.json", help="write the profile here"
    )
    options = parser.parse_args()
    durations = collections.defaultdict(lambda: collections.defaultdict(float))
    compilations = collections.Counter()

    def listen(event, seconds, fun_name="?", **_):
        if event in EVENTS:
            durations[EVENTS[event]][fun_name] += seconds
            if EVENTS[event] == "XLA compilation":
                compilations[fun_name] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    engine = engine_for(options.model)
    t0 = time.perf_counter()
    result = je.simulate(engine, run=je.Transient(cycles=1), model=MODELS[options.model])
    jax.block_until_ready(result.losses["total"])
    first = time.perf_counter() - t0
    profile = {
        "model": options.model,
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
        "first_call_s (compile + 1 cycle)": round(first, 1),
        "compilations": sum(compilations.values()),
        "s by phase": {k: round(sum(v.values()), 1) for k, v in durations.items()},
        "s by program (largest)": {
            phase: {k: round(s, 2) for k, s in sorted(v.items(), key=lambda kv: -kv[1])[:4]}
            for phase, v in durations.items()
        },
        "equations": field_equations(engine, options.model),
        "total_friction_J": round(float(result.losses["total"]), 6),
    }
    print(json.dumps(profile, indent=1))
    if options.json:
        with open(options.json, "w") as f:
            json.dump(profile, f, indent=1)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
