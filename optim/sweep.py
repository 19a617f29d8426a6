"""Design sweeps: a grid or a Latin hypercube of designs, run with `vmap` in chunks.

Each chunk is one compiled, vmapped call (the last chunk is padded with copies of its
last design so the program compiles once); after each chunk the whole result so far is
rewritten to `sweep.npz` atomically (temporary file + `os.replace`), so a resumed sweep
continues with the designs not done yet, nothing lost or run twice. Members whose
simulation failed are kept, with `ok` False, and reported — never dropped.

Parallel: the chunks are dealt out in rounds, one chunk to every local device
(`jax.local_devices()`: GPUs, or CPU devices: `je.configure_cpu()`, which the `jaxengine`
command calls, makes one per core) of every process; the default chunk gives every device
a share of a short sweep. Under `jax.distributed` (several processes, one per host or per
GPU, all with the same number of local devices and the same arguments) each process runs
its share of a round and the results are exchanged (`multihost_utils.process_allgather`),
so every process returns the whole sweep and process 0 alone writes the file. Each chunk
runs the single-device program on the same members whatever the number of devices or
processes, so the results are bitwise those of the single-device sweep with the same
chunk (tests/test_sharding.py).

Where the devices of a round run at once: GPUs, whose programs are dispatched
asynchronously, and CPU devices when the chunk program makes no batched LAPACK call.
jaxengine's rigid models qualify: their solves go through `jaxengine.numerics.linalg`,
which runs a batch's LU factorisations and triangular solves as XLA loops, and their
cycle programs carry no host callbacks (jaxengine/numerics/diffrax_checks.py), so each
call returns at once and two CPU devices run two chunks side by side. The elastic bodies'
modal set-up calls LAPACK (eigh, Cholesky) on one matrix at a time when the swept
parameters leave the bodies alone, which runs in the caller's thread, so those chunks
run side by side too. A program with batched LAPACK calls (a sweep of an elastic body's
own dimensions) runs its chunks one after the other on the first CPU device: two such
calls at once block both workers of XLA's pool of one worker per core for good
(docs/performance.md, "Sweeps on all cores of one process"; a pool larger than the
cores, `NPROC`, prevents that but slows every single-design run 1.4-2x). One process per
core under `jax.distributed` (README, with `JAXENGINE_CPU_DEVICES=1`) uses the cores as
well.
"""

from __future__ import annotations

import functools
import itertools
import os
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np

import jaxengine as je

from .problem import as_numpy, check_bounds, check_names, quantities, simulate_design
from .records import write_npz

SWEEP_FILE = "sweep.npz"
_MEMBER_BYTES = 64e6  # assumed working memory of one vmapped member (transient ring model)


def grid(engine: je.Engine, ranges: dict) -> np.ndarray:
    """Full-factorial designs [SI], shape (N, len(ranges)).

    Args:
        ranges: name -> (start, stop, count) in SI; every value must be an allowed design.
    """
    check_names(list(ranges), engine)
    axes = []
    for name, (a, b, n) in ranges.items():
        n = int(n)
        if n < 1 or (n > 1 and not a < b) or (n == 1 and a != b and not a < b):
            raise je.ConfigError(
                f"{name}: empty range {a:g}:{b:g}:{n}; need start < stop and count >= 1", name
            )
        if n == 1:
            b = a
        else:
            check_bounds(engine, name, a, b)
        axes.append(np.linspace(a, b, n))
    return np.array(list(itertools.product(*axes)), dtype=np.float64).reshape(-1, len(axes))


def latin_hypercube(engine: je.Engine, bounds: dict, n: int, seed: int = 0) -> np.ndarray:
    """`n` designs [SI] of a Latin hypercube in the box `bounds` (name -> (lo, hi) SI)."""
    check_names(list(bounds), engine)
    if n < 1:
        raise je.ConfigError(f"latin hypercube of {n} designs: need at least 1")
    for name, (a, b) in bounds.items():
        check_bounds(engine, name, a, b)
    rng = np.random.default_rng(seed)
    d = len(bounds)
    cells = np.stack([rng.permutation(n) for _ in range(d)], axis=1)
    unit = (cells + rng.uniform(size=(n, d))) / n
    lo = np.array([b[0] for b in bounds.values()])
    hi = np.array([b[1] for b in bounds.values()])
    return lo + unit * (hi - lo)


def default_chunk(n: int) -> int:
    """Members per vmapped call: what a quarter of the physical memory holds, 1..64."""
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        memory = 8e9
    return int(max(1, min(n, 64, memory * 0.25 // _MEMBER_BYTES)))


def _spread_chunk(n: int, static, engine, devices, processes: int) -> int:
    """The default chunk of a sweep of `n` designs: small enough that every device of
    every process gets a chunk where the sweep is short (at most `default_chunk`).
    On CPU devices whose chunks cannot run side by side (`runs_side_by_side`), the
    devices of one process take turns, so only the processes count."""
    parallel = processes * len(devices)
    spread = default_chunk(-(-n // parallel))
    if spread < default_chunk(n) and len(devices) > 1:
        probe = jax.device_put(np.zeros((spread, len(static[0]))), devices[0])
        if not _chunks_side_by_side((*static, engine, probe), devices):
            spread = default_chunk(-(-n // processes))
    return spread


@functools.partial(jax.jit, static_argnums=(0, 1))
def _run_chunk(names: tuple, options: tuple, engine, designs):
    """`quantities` of each row of `designs`, vmapped (one compilation per model and names)."""

    def one(x):
        e = je.with_params(engine, **dict(zip(names, x, strict=True)))
        return quantities(simulate_design(e, {**dict(options), "throw": False}), e)

    return jax.vmap(one)(designs)


def _run_round(static, engine, designs, blocks, chunk, devices) -> list[dict | None]:
    """Run this process's blocks of one round, block j on local device j, and return
    their quantities (numpy, padded to `chunk` rows) in block order, None where a
    device had no block. Where the devices run side by side (`runs_side_by_side`) each
    block is dispatched from a thread of its own, so that the first round compiles the
    program for every device at once (an executable belongs to one device) and all run
    before any is awaited; otherwise every block runs on the first device, each awaited
    before the next. Each block is the single-device program, so a member's result does
    not depend on how many devices or processes share the sweep."""

    def call(rows, device):
        block = designs[rows]
        pad = np.concatenate([block, np.repeat(block[-1:], chunk - len(block), axis=0)])
        return _run_chunk(*static, engine, jax.device_put(pad, device))

    first = (*static, engine, jax.device_put(designs[blocks[0][:1].repeat(chunk)], devices[0]))
    if len(blocks) > 1 and _chunks_side_by_side(first, devices):
        with ThreadPoolExecutor(len(blocks)) as pool:
            running = list(pool.map(call, blocks, devices))
    else:
        running = [jax.block_until_ready(call(rows, devices[0])) for rows in blocks]
    return [as_numpy(q) for q in running] + [None] * (len(devices) - len(running))


def runs_side_by_side(program, args, devices) -> bool:
    """Whether calls of the jitted `program` on `args` may run side by side on `devices`:
    on GPUs always; on CPU devices only when the program makes no batched LAPACK call
    (`batched_lapack_calls`; two at once deadlock XLA's CPU pool, module docstring).
    jaxengine's rigid models solve with `jaxengine.numerics.linalg`, whose batch path calls none;
    the elastic bodies' modal set-up calls LAPACK on one matrix at a time where the
    swept parameters leave the bodies alone. Lowers the program (tracing, no compile):
    call it once per program."""
    if all(d.platform != "cpu" for d in devices):
        return True
    return not batched_lapack_calls(program.lower(*args).as_text())


def batched_lapack_calls(stablehlo: str) -> list[str]:
    """The LAPACK custom calls of a lowered program (StableHLO text) with an operand of
    more than two dimensions: jaxlib splits such a call's batch over XLA's intra-op pool
    and blocks its worker until the pieces are done, while a call on one matrix runs in
    its caller's thread (jaxlib 0.10's `ParallelBatchMap` runs a batch that fits one
    piece inline)."""
    batched = []
    for line in stablehlo.splitlines():
        call = re.search(r"custom_call @(lapack_\w+)\(", line)
        if call is None:
            continue
        batch_dims = re.search(r'num_batch_dims = "([0-9]+)"', line)
        if batch_dims is not None:
            if int(batch_dims.group(1)) > 0:
                batched.append(call.group(1))
            continue
        operands = line[line.rindex(" : (") + 4 :].split(") -> ")[0]
        shapes = re.findall(r"tensor<((?:[0-9?]+x)*)\w+>", operands)
        if any(shape.count("x") > 2 for shape in shapes):
            batched.append(call.group(1))
    return batched


def _chunks_side_by_side(chunk_args, devices) -> bool:
    """`runs_side_by_side` for `_run_chunk`, kept per program."""
    key = (*chunk_args[:2], jax.tree.structure(chunk_args[2]), np.shape(chunk_args[3]))
    key += tuple(d.platform for d in devices)
    if key not in _SIDE_BY_SIDE:
        _SIDE_BY_SIDE[key] = runs_side_by_side(_run_chunk, chunk_args, devices)
    return _SIDE_BY_SIDE[key]


# (names, options, engine tree, chunk shape, device platforms) -> runs_side_by_side
_SIDE_BY_SIDE: dict = {}


def _gather(local: list[dict | None], keys: list[str], chunk: int) -> np.ndarray:
    """Every process's round results, (processes, local devices, chunk, len(keys)),
    NaN where a device had no block (`multihost_utils.process_allgather`)."""
    from jax.experimental import multihost_utils

    stacked = np.full((len(local), chunk, len(keys)), np.nan)
    for j, q in enumerate(local):
        if q is not None:
            stacked[j] = np.stack([np.asarray(q[k], dtype=np.float64) for k in keys], axis=-1)
    return np.asarray(multihost_utils.process_allgather(stacked))


def _save(path: Path, names, designs, done, values) -> None:
    write_npz(
        path,
        names=np.array(names),
        designs=designs,
        done=done,
        **{f"q_{k}": v for k, v in values.items()},
    )


def load_sweep(path) -> dict:
    """A sweep file as a dict: names, designs (N, d) SI, done (N,), ok (N,), and each
    quantity (N,) by its `problem.quantities` name."""
    with np.load(path, allow_pickle=False) as data:
        out = {
            "names": [str(n) for n in data["names"]],
            "designs": data["designs"],
            "done": data["done"],
        }
        out.update({k[2:]: data[k] for k in data.files if k.startswith("q_")})
    out["ok"] = out.get("ok", np.zeros(len(out["done"]))) > 0.5
    return out


def sweep(
    engine: je.Engine,
    names,
    designs,
    *,
    options: dict | None = None,
    chunk: int | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    max_chunks: int | None = None,
    progress: bool = False,
    devices=None,
) -> dict:
    """Simulate every design and collect its `problem.quantities`.

    Args:
        engine: the base engine (SI).
        names: the design parameters each row of `designs` sets.
        designs: (N, len(names)) values [SI].
        options: `je.simulate` keyword arguments (model, numerics); `throw` is False.
        chunk: members per vmapped call (default: `default_chunk` of the designs' share
            of one device, so that a short sweep still uses every device). A member's
            result is bitwise the same for the same chunk whatever the devices;
            another chunk compiles another program, whose results may differ within
            the solver's tolerance (one cycle at rtol 1e-6: 2e-7 relative in the losses).
        out: folder for `sweep.npz` (None: kept in memory only).
        resume: continue the sweep in `out` (same names and designs); only the designs
            not done yet are run, in chunks of `chunk`.
        max_chunks: stop after this many chunks in this call (an interruption).
        progress: show a tqdm progress bar on stderr.
        devices: this process's devices (default: all local devices); each runs whole
            chunks, one at a time, side by side with the others (on CPU devices only
            when the program calls no LAPACK kernel; module docstring).

    Returns:
        The sweep as `load_sweep` gives it.
    """
    names = check_names(names, engine)
    designs = np.atleast_2d(np.asarray(designs, dtype=np.float64))
    if designs.shape[1] != len(names) or designs.shape[0] == 0:
        raise je.ConfigError(f"designs of shape {designs.shape} for {len(names)} parameter(s)")
    n = designs.shape[0]
    devices = list(jax.local_devices() if devices is None else devices)
    processes, me = jax.process_count(), jax.process_index()
    static = (tuple(names), tuple(sorted(dict(options or {}).items())))
    chunk = _spread_chunk(n, static, engine, devices, processes) if chunk is None else int(chunk)
    path = None if out is None else Path(out) / SWEEP_FILE
    done, values = np.zeros(n, dtype=bool), {}
    if resume and path is not None and path.is_file():
        done, values = _resumed(path, names, designs)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    pending = np.flatnonzero(~done)
    blocks = [pending[s : s + chunk] for s in range(0, len(pending), chunk)][:max_chunks]
    bar = _progress_bar(n, int(done.sum())) if progress and me == 0 else None
    per_round = processes * len(devices)
    for start in range(0, len(blocks), per_round):
        round_blocks = blocks[start : start + per_round]
        results = _round_results(static, engine, designs, round_blocks, chunk, devices)
        for rows, q in zip(round_blocks, results, strict=False):
            for k, v in q.items():
                if k not in values:
                    values[k] = np.full(n, np.nan)
                values[k][rows] = v[: len(rows)]
            done[rows] = True
        if path is not None and me == 0:
            _save(path, names, designs, done, values)
        if bar is not None:
            bar.update(sum(len(rows) for rows in round_blocks))
    if bar is not None:
        bar.close()
    result = {"names": names, "designs": designs, "done": done, **values}
    result["ok"] = values.get("ok", np.zeros(n)) > 0.5
    return result


def _resumed(path: Path, names, designs) -> tuple[np.ndarray, dict]:
    """(done, quantities so far) of the sweep file at `path`, which must hold the same
    names and designs (ConfigError otherwise)."""
    old = load_sweep(path)
    if (
        old["names"] != names
        or old["designs"].shape != designs.shape
        or not np.array_equal(old["designs"], designs)
    ):
        raise je.ConfigError(f"--resume: {path} holds another sweep; use a new --out")
    values = {
        k: np.asarray(v, dtype=np.float64)
        for k, v in old.items()
        if k not in ("names", "designs", "done")
    }
    values["ok"] = old["ok"].astype(np.float64)
    return old["done"].copy(), values


def _progress_bar(total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="design", desc="sweep")


def _round_results(static, engine, designs, round_blocks, chunk, devices) -> list[dict]:
    """The quantities of every block of one round (all processes'), in block order."""
    processes, me = jax.process_count(), jax.process_index()
    mine = round_blocks[me * len(devices) : (me + 1) * len(devices)]
    # a process left without a block in the last round reruns one (discarded), so
    # that it knows the quantities' names and joins the gather with the same shape
    local = _run_round(static, engine, designs, mine or round_blocks[:1], chunk, devices)
    if processes == 1:
        return local
    keys = sorted(local[0])
    if not mine:
        local = [None] * len(devices)
    table = _gather(local, keys, chunk).reshape(-1, chunk, len(keys))
    return [dict(zip(keys, np.moveaxis(t, -1, 0), strict=True)) for t in table]
