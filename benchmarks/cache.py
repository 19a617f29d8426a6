"""Benchmark: first calls in a new process with JAX's persistent compilation cache filled
by an earlier one, against the process that filled it.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/cache.py                 # simulate, Pipeline, optim.sweep
    .venv/bin/python benchmarks/cache.py --work simulate # one of them

Runs the same script three times, each in a fresh Python process: with the cache off
(`JAXENGINE_NO_CACHE=1`), then twice with `JAXENGINE_CACHE_DIR` on one new temporary folder
(`je.enable_compilation_cache()`): the first of those compiles and writes the programs,
the second loads them. Each first call is timed (compile or load,
plus tracing, which no cache skips, plus the run): `je.simulate` of the coupled E6 model's
periodic orbit (README's main job without its figures), `optim.Pipeline`'s `values` and
`jacobian` of the total friction loss (what an optimiser's first step waits for), and
`optim.sweep` of 4 crank offsets in one chunk. Also printed: the programs each process
wrote to or loaded from the cache (JAX's cache log), so a program the cache refuses (one
with host callbacks) shows as written by neither. Results with the machine go to
benchmarks/results/cache.json (default).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scipy_baseline import machine  # noqa: E402

WORKS = ("simulate", "pipeline", "sweep")

# one process: the chosen works' first calls, then one JSON line
_PROCESS = """
import json, logging, sys, time
events = {"written": [], "loaded": []}
class Log(logging.Handler):
    def emit(self, record):
        m = record.getMessage()
        if m.startswith("Writing "):
            events["written"].append(m.split()[1])
        elif "cache hit for" in m:
            events["loaded"].append(m.split("'")[1])
for name in ("jax._src.compiler", "jax._src.compilation_cache"):
    log = logging.getLogger(name)
    log.setLevel(logging.DEBUG)
    log.addHandler(Log())
import numpy as np
import jaxengine as je
je.configure_cpu()
je.enable_compilation_cache()
engine = je.presets.ricardo_e6()
times = {}
def timed(name, f):
    t0 = time.perf_counter()
    f()
    times[name] = round(time.perf_counter() - t0, 2)
works = sys.argv[1].split(",")
if "simulate" in works:
    timed("simulate periodic", lambda: je.simulate(engine))
if "pipeline" in works:
    from optim.pipeline import Pipeline
    from optim.problem import MODELS
    p = Pipeline(engine, dict(MODELS["coupled"]))
    timed("Pipeline.values", lambda: p.values(p.p0))
    timed("Pipeline.jacobian", lambda: p.jacobian(p.p0, keys=("loss_total",)))
if "sweep" in works:
    from optim.sweep import sweep
    offsets = np.linspace(-1e-3, 1e-3, 4)[:, None]
    timed("optim.sweep 4 designs", lambda: sweep(engine, ["crank_offset"], offsets, chunk=4))
print(json.dumps({"first_call_s": times, **events}))
"""


def run_process(works: str, cache: str, enabled: bool = True) -> dict:
    env = {**os.environ, "JAXENGINE_CACHE_DIR": cache}
    env.pop("JAXENGINE_NO_CACHE", None)
    if not enabled:
        env["JAXENGINE_NO_CACHE"] = "1"
    done = subprocess.run(
        [sys.executable, "-c", _PROCESS, works],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", default=",".join(WORKS), help="comma-separated: " + ", ".join(WORKS)
    )
    parser.add_argument("--json", default=None, help="default: benchmarks/results/cache.json")
    args = parser.parse_args()
    unknown = set(args.work.split(",")) - set(WORKS)
    if unknown:
        parser.error(f"--work: unknown {sorted(unknown)}; allowed: {', '.join(WORKS)}")
    with tempfile.TemporaryDirectory(prefix="jaxengine_cache_") as cache:
        off = run_process(args.work, cache, enabled=False)
        first = run_process(args.work, cache)
        second = run_process(args.work, cache)
    print(json.dumps(machine()))
    print(f"{'first call':>24} {'no cache s':>10} {'filling s':>10} {'loading s':>10}")
    for name, s in first["first_call_s"].items():
        print(
            f"{name:>24} {off['first_call_s'][name]:>10.2f} {s:>10.2f}"
            f" {second['first_call_s'][name]:>10.2f}"
        )
    print("written by the first process:", ", ".join(first["written"]) or "-")
    print("loaded by the second:", ", ".join(second["loaded"]) or "-")
    out = args.json or os.path.join(os.path.dirname(__file__), "results", "cache.json")
    with open(out, "w") as f:
        json.dump(
            {"machine": machine(), "no_cache": off, "filling": first, "loading": second},
            f,
            indent=1,
        )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
