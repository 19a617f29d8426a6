"""Benchmark: a sweep's chunks on two CPU devices of one process, run at once.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/sweep_threads.py                  # 2 x 32 designs, threads
    .venv/bin/python benchmarks/sweep_threads.py --mode dispatch  # one thread, async calls
    .venv/bin/python benchmarks/sweep_threads.py --pool 2         # the default pool: hangs

One process with two CPU devices (`jax_num_cpu_devices`), each given --designs of
`sweep.py`'s Latin hypercube (one coupled cycle from rest a design) as one vmapped call
of the same jitted program. Timed in rounds: the two calls one after the other, then the
two at once, from two Python threads (`--mode threads`) or dispatched back to back from
one (`--mode dispatch`, below). Prints designs per second,
the gain, and whether the concurrent results are bitwise the serial ones; writes them
with the machine as JSON.

Two findings this measures (docs/performance.md, "Tried and not kept"):

* `--pool P` sets XLA's CPU thread pool to P threads (the `NPROC` environment variable,
  read when the CPU client is created; default here 2 x the cores). With the default
  pool (one thread per core) two vmapped programs running at once hang for good: each
  batched LAPACK call (the solver's LU, `jax.lax.linalg.lu`) splits its batch over the
  pool and blocks its own worker until the pieces are done, and with both workers so
  blocked nothing runs the pieces (gdb: both in `jax::ParallelBatchMap` inside
  `LuDecomposition`).
* diffrax checks traced save times with `eqx.error_if`, host callbacks under equinox's
  default; a program with them returns from its call only when done, so calls from one
  thread ran one after the other (`--mode dispatch` with EQX_ON_ERROR=nan shows the
  difference). jaxengine traces those checks without callbacks
  (jaxengine/numerics/diffrax_checks.py), so dispatched calls return at once and the two
  devices run together; threads need neither.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=32, help="designs per device")
    parser.add_argument("--mode", choices=("threads", "dispatch"), default="threads")
    parser.add_argument("--pool", type=int, default=2 * (os.cpu_count() or 1))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--json", default="benchmarks/results/sweep_threads.json", help="write the table here"
    )
    args = parser.parse_args()
    os.environ["NPROC"] = str(args.pool)  # before JAX creates its CPU client

    import jax
    import numpy as np

    jax.config.update("jax_num_cpu_devices", 2)
    import jaxengine as je

    je.configure_cpu()  # classic emitters; the two devices asked above stay
    sys.path.insert(0, HERE)
    from scipy_baseline import machine
    from sweep import designs, single

    engine = je.presets.ricardo_e6()
    n = args.designs
    xs = np.asarray(designs(engine, 2 * n))
    program = jax.jit(jax.vmap(single(engine, periodic=False)))
    blocks = [jax.device_put(b, d) for b, d in zip((xs[:n], xs[n:]), jax.devices(), strict=True)]
    t0 = time.perf_counter()
    jax.block_until_ready([program(b) for b in blocks])  # one compile per device
    print(f"first calls (compile + run) {time.perf_counter() - t0:.1f} s", flush=True)

    def at_once():
        if args.mode == "dispatch":
            return jax.block_until_ready([program(b) for b in blocks])
        with ThreadPoolExecutor(len(blocks)) as pool:
            return list(pool.map(lambda b: jax.block_until_ready(program(b)), blocks))

    rows = []
    for r in range(args.rounds):
        t0 = time.perf_counter()
        serial_out = [jax.block_until_ready(program(b)) for b in blocks]
        serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        both = at_once()
        together = time.perf_counter() - t0
        bitwise = all(
            np.array_equal(np.asarray(a), np.asarray(b))
            for s, c in zip(serial_out, both, strict=True)
            for a, b in zip(s, c, strict=True)
        )
        row = dict(
            round=r,
            serial_s=serial,
            together_s=together,
            serial_designs_per_s=2 * n / serial,
            together_designs_per_s=2 * n / together,
            gain=serial / together,
            bitwise=bitwise,
        )
        rows.append(row)
        print(
            f"round {r}: one after the other {serial:.2f} s ({row['serial_designs_per_s']:.2f}"
            f" designs/s), at once ({args.mode}) {together:.2f} s"
            f" ({row['together_designs_per_s']:.2f} designs/s): {row['gain']:.2f}x,"
            f" bitwise {bitwise}",
            flush=True,
        )
    if args.json:
        record = dict(
            machine=machine(),
            designs_per_device=n,
            mode=args.mode,
            pool=args.pool,
            eqx_on_error=os.environ.get("EQX_ON_ERROR", "raise"),
            rounds=rows,
        )
        with open(args.json, "w") as f:
            json.dump(record, f, indent=2)


if __name__ == "__main__":
    main()
