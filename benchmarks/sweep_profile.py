"""Benchmark: where a vmapped sweep's time goes, by part of the solver step.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/sweep_profile.py            # 32 designs, one cycle each
    .venv/bin/python benchmarks/sweep_profile.py --batch 0  # one design, not vmapped
    .venv/bin/python benchmarks/sweep_profile.py --elastic both --batch 8 --max-steps 300

Runs `sweep.py`'s vmapped program (the first --batch designs of its Latin hypercube,
one coupled cycle from rest a design) once under `jax.profiler`, with XLA's optimised
HLO dumped beside the trace. Each executed XLA kernel (thunk) of the trace is named after
its HLO instruction, whose `op_name` says where in the program it came from; the kernels'
times are summed by part of the step (the Jacobian's vmapped jvps, the stages' vector
field, its mass-matrix solve and Newton loops, the LU factorisation and solves, diffrax's
loop outside the step). While loops and calls are not counted themselves (their bodies'
kernels are). The profiler keeps only the first part of a long run's kernels (~150 steps
here), which is why the shares, not the totals, are what to read; profiling also slows
every kernel by a fixed cost, so small kernels weigh more than they do in a plain run.
With elastic bodies (`--elastic`) the trace of a whole cycle outgrows 20 GiB of memory:
`--max-steps 300` stops each run there (a failed run, but its kernels' shares are those of
its steps).
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile

WORK = tempfile.mkdtemp(prefix="sweep_profile_")
os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "")
    + f" --xla_dump_to={WORK}/hlo --xla_dump_hlo_as_text --xla_dump_hlo_module_re=.*run.*"
)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import jaxengine as je  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sweep import add_elastic_argument, designs, e6_preset, single  # noqa: E402


def part(op_name: str) -> str:
    """The part of the program an HLO instruction's op_name places it in."""
    if "_jitted_step)" not in op_name:
        return "outside the step (diffrax's loop, saving)"
    inside = op_name.split("_jitted_step)", 1)[1]
    if "lu_solve" in inside or "solve_triangular" in inside:
        return "step: LU solves"
    if "lu_factor" in inside or re.search(r"/lu$", inside):
        return "step: LU factorisation"
    if inside.startswith("/while/body/closed_call"):  # the stage loop
        rest = inside[len("/while/body/closed_call") :]
        if "jit(solve)" in rest:
            return "stages' field: mass-matrix solve"
        if "/while" in rest:
            return "stages' field: Newton loops"
        return "stages' field: the rest"
    if "jvp" in inside:
        if "jit(solve)" in inside:
            return "Jacobian: mass-matrix solve"
        if re.search(r"jvp\(.*while", inside):
            return "Jacobian: Newton loops"
        return "Jacobian: the rest"
    return "step: the rest"


def instructions(hlo_dir: str) -> tuple[dict, dict]:
    """Where in the program every instruction of the dumped program comes from, and its
    result shape. A fusion is named after its root, which can be a reshape of the mass
    solve's input while the fusion computes a whole Jacobian's right-hand side (one such
    kernel held 11 % of the time), so a fusion's part is the most common part
    among the instructions it fuses (returned as a representative op_name)."""
    names, shapes, fused_calls = {}, {}, {}
    computations: dict[str, list[str]] = collections.defaultdict(list)
    files = sorted(glob.glob(f"{hlo_dir}/*jit_run*cpu_after_optimizations.txt"))
    computation = None
    for line in open(files[-1]):
        head = re.match(r"(?:ENTRY )?%([\w.\-]+) ", line)
        if head and line.rstrip().endswith("{"):
            computation = head.group(1)
            continue
        m = re.match(r"\s*(?:ROOT )?%([\w.\-]+) = (\S+) .*?op_name=\"([^\"]*)\"", line)
        if not m:
            continue
        computations[computation].append(m.group(3))
        if m.group(1) not in names:
            names[m.group(1)], shapes[m.group(1)] = m.group(3), m.group(2)
            called = re.search(r" fusion\(.*calls=%([\w.\-]+)", line)
            if called:
                fused_calls[m.group(1)] = called.group(1)
    for name, called in fused_calls.items():
        inside = computations.get(called)
        if inside:
            counts = collections.Counter(part(op) for op in inside)
            top = counts.most_common(1)[0][0]
            names[name] = next(op for op in inside if part(op) == top)
    return names, shapes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=32, help="designs (0: one, not vmapped)")
    parser.add_argument("--top", type=int, default=15, help="kernels listed by time")
    add_elastic_argument(parser)
    parser.add_argument(
        "--max-steps", type=int, default=20_000, help="solver steps a run may take (simulate's)"
    )
    options = parser.parse_args()
    engine = e6_preset(options.elastic)
    xs = jnp.asarray(designs(engine, max(options.batch, 1)))
    run = single(engine, periodic=False, solver=je.Rodas4(max_steps=options.max_steps))
    program = jax.jit(jax.vmap(run)) if options.batch else jax.jit(run)
    x = xs if options.batch else xs[0]
    jax.block_until_ready(program(x))  # compile
    jax.profiler.start_trace(f"{WORK}/trace", create_perfetto_trace=True)
    jax.block_until_ready(program(x))
    jax.profiler.stop_trace()
    names, shapes = instructions(f"{WORK}/hlo")
    traces = glob.glob(f"{WORK}/trace/**/*trace.json.gz", recursive=True)  # perfetto_trace...
    trace = sorted(traces)[-1]
    events = json.load(gzip.open(trace))["traceEvents"]
    by_part, by_kernel, calls = collections.Counter(), collections.Counter(), collections.Counter()
    for e in events:
        name = e.get("name", "")
        if e.get("ph") != "X" or name not in names or name.startswith(("while", "call", "cond")):
            continue
        by_part[part(names[name])] += e["dur"]
        by_kernel[name] += e["dur"]
        calls[name] += 1
    total = sum(by_part.values())
    print(f"{options.batch or 1} design(s); kernels' time recorded {total / 1e3:.1f} ms:")
    for name, us in by_part.most_common():
        print(f"  {name:<45} {us / 1e3:9.1f} ms {100 * us / total:5.1f} %")
    print(f"the {options.top} slowest kernels (ms, calls, result shape, op_name in the step):")
    for name, us in by_kernel.most_common(options.top):
        where = names[name].split("_jitted_step)")[-1][:70]
        print(f"  {us / 1e3:8.1f} {calls[name]:6d}  {shapes[name][:26]:<26} {where}")
    print(f"trace and HLO: {WORK}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
