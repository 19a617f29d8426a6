"""Benchmark: compile time, wall time per simulated cycle and solver steps.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/cycle.py --model coupled --cycles 3

It prints one line per model: the first call (compile + run) and then the mean wall time
of the cycles that follow, with the accepted and rejected steps of the kept cycle and the
energy terms. Timings depend on the machine; the script records what it ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax

import jaxengine as je

MODELS = {
    "foundation": dict(secondary_motion=False, journal_motion=False, conjunctions=False),
    "coupled": dict(secondary_motion=True, journal_motion=True, conjunctions=True),
}


def run(model: str, cycles: int, rtol: float) -> dict:
    engine = je.presets.ricardo_e6()
    options = dict(MODELS[model], rtol=rtol, atol=rtol, throw=False)
    t0 = time.perf_counter()
    first = je.simulate(engine, cycles=1, **options)
    jax.block_until_ready(first.losses)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = je.simulate(engine, cycles=cycles, **options)
    jax.block_until_ready(result.losses)
    per_cycle = (time.perf_counter() - t0) / cycles
    return {
        "model": model,
        "rtol": rtol,
        "first_call_s (compile + 1 cycle)": round(first_s, 2),
        "wall_s_per_cycle": round(per_cycle, 3),
        "accepted_steps_last_cycle": int(result.stats["accepted_steps"]),
        "rejected_steps_last_cycle": int(result.stats["rejected_steps"]),
        "ok": bool(result.ok),
        "losses_J": {k: round(float(v), 4) for k, v in result.losses.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=[*MODELS, "all"], default="all")
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--rtol", type=float, default=1e-6)
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args()
    machine = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
    }
    print(json.dumps(machine))
    rows = []
    for model in MODELS if args.model == "all" else [args.model]:
        rows.append(run(model, args.cycles, args.rtol))
        print(json.dumps(rows[-1]), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
