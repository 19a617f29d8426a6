"""Benchmark: a sweep on one CPU host, one process against K processes under
`jax.distributed` on localhost (one per core), designs per second.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/sweep_processes.py                 # 32 designs, 2 processes
    .venv/bin/python benchmarks/sweep_processes.py --designs 64 --processes 2 --chunk 8

XLA's CPU backend spreads one vmapped program over the cores only in part (its process's
CPU time ~1.6x its wall time on 2 cores), and forced CPU devices
(`--xla_force_host_platform_device_count`) run their chunks in turn (`optim.sweep`'s
docstring), so on a CPU host the cores are used by processes: each runs its share of
every round of chunks and the results are exchanged. Both runs are `optim.sweep` of the
first --designs designs of `sweep.py`'s Latin hypercube (one coupled cycle from rest a
design) in chunks of --chunk; each run first sweeps one round to compile (not timed).
Prints both, their ratio and whether the K-process sweep is bitwise the one-process
sweep, and writes them with the machine to benchmarks/results/sweep_processes.json.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(processes: int, rank: int, port: int, n: int, chunk: int, out: str) -> None:
    """One process of a `processes`-process sweep; rank 0 writes its timings to `out`."""
    import jax

    if processes > 1:
        jax.distributed.initialize(f"localhost:{port}", num_processes=processes, process_id=rank)
    import jaxengine as je

    je.configure_cpu()  # the worker owns its process: one CPU device per core
    sys.path.insert(0, HERE)
    from sweep import NAMES, designs

    from optim.sweep import sweep

    engine = je.presets.ricardo_e6()
    xs = designs(engine, n)
    options = {"run": je.Transient(cycles=1)}
    t0 = time.perf_counter()
    sweep(engine, list(NAMES), xs[: chunk * processes], options=options, chunk=chunk)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = sweep(engine, list(NAMES), xs, options=options, chunk=chunk)
    wall = time.perf_counter() - t0
    if rank == 0:
        np.save(out + ".npy", result["loss_total"])
        with open(out + ".json", "w") as f:
            json.dump({"first_round_s": first, "sweep_s": wall, "ok": bool(result["ok"].all())}, f)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def run(processes: int, n: int, chunk: int, work: str) -> dict:
    """Run a `processes`-process sweep in subprocesses; rank 0's timings and losses."""
    out = os.path.join(work, f"p{processes}")
    port = _free_port()
    cmd = [sys.executable, os.path.abspath(__file__), "--worker"]
    args = [str(processes), "{rank}", str(port), str(n), str(chunk), out]
    procs = [
        subprocess.Popen(cmd + [a.format(rank=rank) for a in args], stdout=subprocess.DEVNULL)
        for rank in range(processes)
    ]
    codes = [p.wait() for p in procs]
    if any(codes):
        raise SystemExit(f"{processes}-process sweep failed: exit codes {codes}")
    with open(out + ".json") as f:
        report = json.load(f)
    report["losses"] = np.load(out + ".npy")
    return report


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        p, rank, port, n, chunk = (int(a) for a in sys.argv[2:7])
        worker(p, rank, port, n, chunk, sys.argv[7])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=32)
    parser.add_argument("--processes", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--chunk", type=int, default=8)
    parser.add_argument("--json", default=os.path.join(HERE, "results", "sweep_processes.json"))
    args = parser.parse_args()
    sys.path.insert(0, HERE)
    from scipy_baseline import machine

    info = machine()
    print(json.dumps(info), flush=True)
    with tempfile.TemporaryDirectory() as work:
        one = run(1, args.designs, args.chunk, work)
        many = run(args.processes, args.designs, args.chunk, work)
    rate_one = args.designs / one["sweep_s"]
    rate_many = args.designs / many["sweep_s"]
    bitwise = bool(np.array_equal(one["losses"], many["losses"]))
    print(
        f"{args.designs} designs in chunks of {args.chunk}: 1 process {one['sweep_s']:.2f} s"
        f" ({rate_one:.2f} designs/s), {args.processes} processes {many['sweep_s']:.2f} s"
        f" ({rate_many:.2f} designs/s): {rate_many / rate_one:.2f}x; bitwise the same: {bitwise}"
    )
    info["load_average_at_end"] = os.getloadavg()
    report = {
        "command": " ".join(["benchmarks/sweep_processes.py", *sys.argv[1:]]),
        "machine": info,
        "designs": args.designs,
        "chunk": args.chunk,
        "processes": args.processes,
        "one_process": {k: v for k, v in one.items() if k != "losses"},
        "processes_run": {k: v for k, v in many.items() if k != "losses"},
        "speedup": rate_many / rate_one,
        "bitwise_equal": bitwise,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, "w") as f:
        json.dump(report, f, indent=2)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
