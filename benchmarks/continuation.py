"""Benchmark: `optim.Pipeline` by continuation (each orbit search from the previous
simulation's orbit) against searches from rest, on an optimiser-like walk of designs.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/continuation.py                  # coupled E6, periodic
    .venv/bin/python benchmarks/continuation.py --steps 2 --json /tmp/c.json   # smoke run
    .venv/bin/python benchmarks/continuation.py --optimise 20   # experiments/optimise_e6.py

The walk: from the E6 preset, `--steps` designs each a few percent from the last in
crank offset, skirt and bearing clearance and ring tension (seeded). Two Pipelines of the
same model share the compiled programs; one continues (the default), one starts every
search from rest (`continuation=False`). At each design both take the Jacobian of the
total friction (what `optimise` asks at an accepted step) and then its values at a
half-step trial (what a backtracking line search asks), timed alternately in one
process. Prints per design the wall times, the search cycles, and how far the two
total frictions and gradients are apart; writes them with the machine as JSON.

With `--optimise STEPS`: instead, `experiments/optimise_e6.py`'s problem (coupled E6,
four variables, its film and asperity limits, quasi-Newton) run for STEPS steps three
times in one process, from rest, by continuation, from rest again (the first run pays
the compile); prints each run's wall time, simulations, search cycles and optimum.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

import jaxengine as je

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scipy_baseline import machine  # noqa: E402

from optim.pipeline import Pipeline  # noqa: E402

NAMES = ("crank_offset", "skirt_clearance", "bearing_clearance", "ring_tension")
KEYS = ("loss_total",)


def walk(pipeline: Pipeline, steps: int, seed: int = 0) -> list[np.ndarray]:
    """Design vectors: the preset, then `steps` moves of up to 3 % (0.3 mm in offset)."""
    rng = np.random.default_rng(seed)
    p = np.array(pipeline.p0)
    out = [p.copy()]
    for _ in range(steps):
        for n in NAMES:
            i = pipeline.params.index(n)
            move = rng.uniform(-1.0, 1.0)
            p[i] += 3e-4 * move if n == "crank_offset" else 0.03 * move * pipeline.p0[i]
        out.append(p.copy())
    return out


def _timed(f, *args, **kw):
    t0 = time.perf_counter()
    out = f(*args, **kw)
    return out, time.perf_counter() - t0


def optimisations(engine: je.Engine, steps: int) -> list[dict]:
    """`optimise_e6`'s problem from rest, by continuation and from rest again."""
    sys.path.insert(
        0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "experiments")
    )
    from optimise_e6 import CTOL, problem_spec
    from optimise_e6 import NAMES as VARIABLES

    from optim.optimise import optimise
    from optim.problem import MODELS

    options = dict(MODELS["coupled"])
    spec = problem_spec(engine, options)[0]
    runs = []
    for continuation in (False, True, False):
        pipeline = Pipeline(engine, options, continuation=continuation)
        t0 = time.perf_counter()
        res = optimise(
            engine, VARIABLES, spec, options=options, steps=steps, ctol=CTOL, pipeline=pipeline
        )
        run = dict(
            continuation=continuation,
            wall_s=time.perf_counter() - t0,
            steps=res.steps,
            simulations=res.simulations,
            gradients=res.gradients,
            search_cycles=pipeline.search_cycles,
            stop=res.stop,
            objective=res.objective,
            x=res.x,
            objectives=[r["objective"] for r in res.history],
        )
        runs.append(run)
        print(
            f"{'continuation' if continuation else 'from rest':>12}: {run['wall_s']:.1f} s, "
            f"{res.simulations} simulations ({res.gradients} with gradients), "
            f"{pipeline.search_cycles} search cycles, objective {res.objective:.6f} J",
            flush=True,
        )
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--optimise", type=int, default=None, metavar="STEPS")
    parser.add_argument(
        "--json", default=None, help="default: benchmarks/results/continuation.json"
    )
    args = parser.parse_args()
    info = machine()
    print(json.dumps(info), flush=True)
    engine = je.presets.ricardo_e6()
    if args.optimise is not None:
        out = {
            "command": " ".join(["benchmarks/continuation.py", *sys.argv[1:]]),
            "machine": info,
            "optimisations": optimisations(engine, args.optimise),
        }
        _write(out, args.json or _default_path("continuation_optimise.json"))
        return
    warm = Pipeline(engine)
    cold = Pipeline(engine, continuation=False)
    designs = walk(warm, args.steps)
    (_, first) = _timed(warm.jacobian, designs[0], keys=KEYS)
    (_, first_values) = _timed(warm.values, designs[0])
    print(f"first calls (compile + run): jacobian {first:.1f} s, values {first_values:.1f} s")
    cold.jacobian(designs[0], keys=KEYS)
    rows = []
    print(
        f"{'design':>6} {'jac cont s':>10} {'jac rest s':>10} {'val cont s':>10}"
        f" {'val rest s':>10} {'cycles cont/rest':>16} {'friction diff':>13} {'grad diff':>9}"
    )
    for k, p in enumerate(designs[1:], 1):
        trial = 0.5 * (p + designs[k - 1])
        row = {"design": k}
        for name, pipe in (("continuation", warm), ("from_rest", cold)):
            c0 = pipe.search_cycles
            (q, dq, ok), tj = _timed(pipe.jacobian, p, keys=KEYS)
            (_, ok_v), tv = _timed(pipe.values, trial)
            row[name] = dict(
                jacobian_s=tj,
                values_s=tv,
                cycles=pipe.search_cycles - c0,
                loss_total=float(q["loss_total"]),
                gradient=np.asarray(dq["loss_total"]).tolist(),
                ok=bool(ok and np.all(ok_v)),
            )
        a, b = row["continuation"], row["from_rest"]
        row["friction_relative_difference"] = abs(a["loss_total"] / b["loss_total"] - 1.0)
        ga, gb = np.array(a["gradient"]), np.array(b["gradient"])
        cols = [warm.params.index(n) for n in NAMES]
        row["gradient_relative_difference"] = float(
            np.max(np.abs(ga[cols] - gb[cols]) / np.abs(gb[cols]))
        )
        rows.append(row)
        print(
            f"{k:>6} {a['jacobian_s']:>10.2f} {b['jacobian_s']:>10.2f} {a['values_s']:>10.2f}"
            f" {b['values_s']:>10.2f} {a['cycles']:>8d}/{b['cycles']:<7d}"
            f" {row['friction_relative_difference']:>13.1e}"
            f" {row['gradient_relative_difference']:>9.1e}",
            flush=True,
        )
    total = {
        n: sum(r[n]["jacobian_s"] + r[n]["values_s"] for r in rows)
        for n in ("continuation", "from_rest")
    }
    print(
        f"walk total: continuation {total['continuation']:.1f} s, from rest "
        f"{total['from_rest']:.1f} s ({total['from_rest'] / total['continuation']:.2f}x)"
    )
    out = {
        "command": " ".join(["benchmarks/continuation.py", *sys.argv[1:]]),
        "machine": info,
        "first_jacobian_s": first,
        "first_values_s": first_values,
        "rows": rows,
        "total_s": total,
    }
    _write(out, args.json or _default_path("continuation.json"))


def _default_path(name: str) -> str:
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", name)


def _write(out: dict, path: str) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    print(f"wrote {path}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
