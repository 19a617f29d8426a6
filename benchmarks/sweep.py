"""Benchmark: a sweep of N designs, `vmap` against a Python loop over the jitted single
simulation, for N = 1, 8, 64, 256 (designs per second).

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/sweep.py                  # one transient cycle a design
    .venv/bin/python benchmarks/sweep.py --periodic       # the periodic orbit a design
    .venv/bin/python benchmarks/sweep.py --elastic both --sizes 8,32   # elastic bodies
    .venv/bin/python benchmarks/sweep.py --sizes 1,8 --json /tmp/sweep.json   # smoke run
    JAXENGINE_CPU_DEVICES=1 .venv/bin/python benchmarks/sweep.py   # one CPU device only
    .venv/bin/python benchmarks/sweep.py --sizes 256 --interleaved 4   # paired rounds

With more than one device (jaxengine's default on a CPU host: one CPU device per core,
`JAXENGINE_CPU_DEVICES`; README) each size is also run dealt out: the N designs split
into one block per device, each block the same vmapped program on its own device,
dispatched as `optim.sweep` does with whole chunks: all before any is awaited, so the
devices run at once, except on CPU devices for a program that makes batched LAPACK calls
(then one after the other: two batched LAPACK calls at once deadlock XLA's pool of one
worker per core; `optim.sweep`'s docstring). The rigid model's programs make none
(`jaxengine.numerics.linalg`).

The designs are a Latin hypercube (seed 0) around the E6 preset in crank offset
(+-3 mm), skirt and bearing clearance (x0.8-1.25) and ring tension (x0.8-1.25); the
first N of the same 256 designs make the size-N sweep. One design is `je.simulate` of the
coupled model (default numerics) returning the total friction loss, `ok` and its steps:
by default one cycle from rest (`je.Transient(cycles=1)`), with --periodic the periodic
steady state; rigid bodies unless --elastic names the elastic crank, rod or both (the
preset's).

The loop is one jitted single-design function called design by design (compiled once,
on the first design, which is not timed); its time for N designs is the time of the
first N calls of one pass over all designs. Each vmapped size is its own compiled program
(first call = compile + run, then a timed second call). Both paths must agree: the
largest relative difference of the losses is printed and recorded. So are the loop's
solver steps per design (accepted + rejected) and, per size, their max / mean: a vmapped
while loop steps every lane until the last is done, so a fraction 1 - mean / max of the
batch's lane-steps goes to lanes already finished.

With --interleaved R the largest size is then timed again in R rounds that alternate the
two paths (the loop over the round's 1/R of the designs, the batch of all of them), so
that a host whose speed drifts over minutes (this project's 2-core hosts: the loop's
throughput moved 25 % between runs) slows both alike; the ratio of the summed
throughputs is recorded under "interleaved".

Prints a table and writes it with the machine to benchmarks/results/sweep.json (default).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scipy_baseline import machine  # noqa: E402

from optim.sweep import latin_hypercube, runs_side_by_side  # noqa: E402

NAMES = ("crank_offset", "skirt_clearance", "bearing_clearance", "ring_tension")
SIZES = (1, 8, 64, 256)


def designs(engine: je.Engine, n: int, seed: int = 0) -> np.ndarray:
    """n designs [SI] of a Latin hypercube (rows: NAMES)."""
    base = {p: float(je.get_param(engine, p)) for p in NAMES}
    bounds = {p: (0.8 * v, 1.25 * v) for p, v in base.items()}
    bounds["crank_offset"] = (base["crank_offset"] - 3e-3, base["crank_offset"] + 3e-3)
    return latin_hypercube(engine, bounds, n, seed)


def single(engine: je.Engine, periodic: bool, **options):
    """x (NAMES, SI) -> (total friction [J], ok, solver steps of the kept cycle: accepted
    + rejected) of one simulation (`options`: more of `je.simulate`'s options, e.g.
    solver=je.Rodas4(max_steps=...)); one cycle from rest unless `periodic`."""
    run_option = je.Periodic() if periodic else je.Transient(cycles=1)

    def run(x):
        design = je.with_params(engine, **dict(zip(NAMES, x, strict=True)))
        result = je.simulate(design, run=run_option, throw=False, **options)
        steps = result.stats["accepted_steps"] + result.stats["rejected_steps"]
        return result.losses["total"], result.ok, steps

    return run


def _timed(f, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    return out, time.perf_counter() - t0


def _dealt(vmapped, xs, devices, at_once):
    """vmapped on one block of xs per device, dispatched as `optim.sweep` does (all
    before any is awaited when `at_once`, else each awaited before the next); joined on
    the host."""
    blocks = np.array_split(np.asarray(xs), len(devices))
    running = []
    for b, d in zip(blocks, devices, strict=True):
        running.append(vmapped(jax.device_put(b, d)))
        if not at_once:
            jax.block_until_ready(running[-1])
    losses, oks, _ = zip(*jax.block_until_ready(running), strict=True)
    return np.concatenate([np.asarray(v) for v in losses]), np.concatenate(
        [np.asarray(v) for v in oks]
    )


def add_elastic_argument(parser: argparse.ArgumentParser) -> None:
    """--elastic {none, crank, rod, both}: which of the E6 preset's bodies are elastic."""
    parser.add_argument(
        "--elastic",
        choices=("none", "crank", "rod", "both"),
        default="none",
        help="elastic bodies of the E6 preset (default: the rigid coupled model)",
    )


def e6_preset(elastic: str) -> je.Engine:
    """The E6 preset with the bodies `--elastic` names elastic."""
    return je.presets.ricardo_e6(
        elastic_crank=elastic in ("crank", "both"), elastic_rod=elastic in ("rod", "both")
    )


def _side_by_side(vmapped, xs, devices) -> bool:
    """Whether `_dealt` may dispatch the blocks of xs to the devices all at once
    (`optim.sweep.runs_side_by_side` on the first block)."""
    return runs_side_by_side(vmapped, (np.array_split(np.asarray(xs), len(devices))[0],), devices)


def _interleaved(looped, vmapped, xs, devices, rounds) -> dict:
    """The loop and the batched sweep timed in alternation, so that both see the same
    host: R rounds, each the loop over the round's 1/R of the designs, then the batch of
    all of them (dealt over the devices when there are several, as `optim.sweep` does).
    The ratio of the rounds' summed throughputs is the one to read on a drifting host."""
    n = xs.shape[0]
    batch = np.asarray(xs)
    if len(devices) > 1:
        at_once = _side_by_side(vmapped, batch, devices)

        def batched():
            return _dealt(vmapped, batch, devices, at_once)
    else:

        def batched():
            return jax.block_until_ready(vmapped(xs))

    loop_s, batch_s = [], []
    print(f"interleaved, N = {n}: round, loop designs/s, batch designs/s, ratio", flush=True)
    for r, part in enumerate(np.array_split(batch, rounds)):
        t0 = time.perf_counter()
        for x in part:
            jax.block_until_ready(looped(jnp.asarray(x)))
        loop_s.append(time.perf_counter() - t0)
        _, wall = _timed(batched)
        batch_s.append(wall)
        loop_rate, batch_rate = len(part) / loop_s[-1], n / wall
        print(f"  {r:>3} {loop_rate:>8.3f} {batch_rate:>8.3f} {batch_rate / loop_rate:>6.2f}")
    ratio = (rounds * n / sum(batch_s)) / (n / sum(loop_s))
    print(f"  all {n / sum(loop_s):>8.3f} {rounds * n / sum(batch_s):>8.3f} {ratio:>6.2f}")
    return {
        "N": n,
        "rounds": rounds,
        "batch": "dealt" if len(devices) > 1 else "vmap",
        "loop_s": loop_s,
        "batch_s": batch_s,
        "batch_over_loop_throughput": ratio,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periodic", action="store_true", help="periodic orbit per design")
    add_elastic_argument(parser)
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)))
    parser.add_argument("--json", default=None, help="default: benchmarks/results/sweep.json")
    parser.add_argument(
        "--interleaved",
        type=int,
        default=0,
        metavar="R",
        help="then R rounds at the largest size, each the loop over 1/R of its designs and"
        " the batched sweep (dealt over the devices, or vmap on one) of all of them",
    )
    args = parser.parse_args()
    sizes = tuple(int(s) for s in args.sizes.split(","))
    info = machine()
    print(json.dumps(info), flush=True)
    engine = e6_preset(args.elastic)
    xs = jnp.asarray(designs(engine, max(sizes)))
    run = single(engine, args.periodic)

    looped = jax.jit(run)
    _, loop_compile = _timed(looped, xs[0])
    loop_losses, loop_ok, loop_steps, loop_elapsed = [], [], [], []
    t0 = time.perf_counter()
    for x in xs:
        loss, ok, steps = jax.block_until_ready(looped(x))
        loop_losses.append(float(loss))
        loop_ok.append(bool(ok))
        loop_steps.append(int(steps))
        loop_elapsed.append(time.perf_counter() - t0)
    loop_losses, loop_steps = np.array(loop_losses), np.array(loop_steps)

    devices = jax.devices()
    print(
        f"{'N':>5} {'loop s':>9} {'loop /s':>8} {'vmap s':>9} {'vmap /s':>8} {'ratio':>6}"
        f" {'compile s':>9} {'max rel diff':>12} {'failed':>6} {'steps max/mean':>14}"
        + (f" {'dealt s':>9} {'ratio':>6} {'dealt diff':>10}" if len(devices) > 1 else "")
    )
    rows = []
    vmapped = jax.jit(jax.vmap(run))
    for n in sizes:
        out, first = _timed(vmapped, xs[:n])
        (losses, oks, _), wall = _timed(vmapped, xs[:n])
        losses = np.asarray(losses)
        loop_s = loop_elapsed[n - 1]
        diff = np.max(np.abs(losses - loop_losses[:n]) / np.abs(loop_losses[:n]))
        row = {
            "N": n,
            "loop_s": loop_s,
            "loop_designs_per_s": n / loop_s,
            "vmap_s": wall,
            "vmap_designs_per_s": n / wall,
            "vmap_over_loop_throughput": loop_s / wall,
            "vmap_compile_s": first - wall,
            "max_relative_difference": float(diff),
            "failed_vmap": int(np.sum(~np.asarray(oks))),
            "failed_loop": int(np.sum(~np.array(loop_ok[:n]))),
            "steps_mean": float(np.mean(loop_steps[:n])),
            "steps_max": int(np.max(loop_steps[:n])),
        }
        dealt = ""
        if len(devices) > 1 and n >= len(devices):
            at_once = _side_by_side(vmapped, xs[:n], devices)
            _timed(_dealt, vmapped, xs[:n], devices, at_once)  # compiles the block size
            (d_losses, d_oks), d_wall = _timed(_dealt, vmapped, xs[:n], devices, at_once)
            d_diff = np.max(np.abs(d_losses - loop_losses[:n]) / np.abs(loop_losses[:n]))
            row.update(
                devices=len(devices),
                dealt_s=d_wall,
                dealt_designs_per_s=n / d_wall,
                dealt_over_loop_throughput=loop_s / d_wall,
                dealt_max_relative_difference=float(d_diff),
                failed_dealt=int(np.sum(~d_oks)),
            )
            dealt = f" {d_wall:>9.2f} {loop_s / d_wall:>6.2f} {d_diff:>10.2e}"
        rows.append(row)
        print(
            f"{n:>5} {loop_s:>9.2f} {n / loop_s:>8.3f} {wall:>9.2f} {n / wall:>8.3f}"
            f" {loop_s / wall:>6.2f} {first - wall:>9.1f} {diff:>12.2e}"
            f" {row['failed_vmap']:>6} {row['steps_max'] / row['steps_mean']:>14.3f}" + dealt,
            flush=True,
        )
    interleaved = (
        _interleaved(looped, vmapped, xs, devices, args.interleaved) if args.interleaved else None
    )
    info["load_average_at_end"] = os.getloadavg()
    out = {
        "command": " ".join(["benchmarks/sweep.py", *sys.argv[1:]]),
        "machine": info,
        "simulation": "periodic orbit" if args.periodic else "one cycle from rest (cycles=1)",
        "elastic_bodies": args.elastic,
        "designs": {"names": NAMES, "values_SI": np.asarray(xs).tolist()},
        "loop_steps_per_design": loop_steps.tolist(),
        "loop_compile_s": loop_compile,
        "peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rows": rows,
        "interleaved": interleaved,
    }
    path = args.json or os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "results", "sweep.json"
    )
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    print(f"wrote {path}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
