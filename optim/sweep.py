"""Design sweeps: a grid or a Latin hypercube of designs, run with `vmap` in chunks.

Each chunk is one compiled, vmapped call (the last chunk is padded with copies of its
last design so the program compiles once); after each chunk the whole result so far is
rewritten to `sweep.npz` atomically (temporary file + `os.replace`), so a resumed sweep
continues at the first unfinished chunk with nothing lost or run twice. Members whose
simulation failed are kept, with `ok` False, and reported — never dropped.
"""

from __future__ import annotations

import functools
import itertools
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from jaxengine.config import ConfigError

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
            raise ConfigError(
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
        raise ConfigError(f"latin hypercube of {n} designs: need at least 1")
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


@functools.partial(jax.jit, static_argnums=(0, 1))
def _run_chunk(names: tuple, options: tuple, engine, designs):
    """`quantities` of each row of `designs`, vmapped (one compilation per model and names)."""

    def one(x):
        e = je.with_params(engine, **dict(zip(names, x, strict=True)))
        return quantities(simulate_design(e, {**dict(options), "throw": False}), e)

    return jax.vmap(one)(designs)


def _runner(devices):
    """The chunk function for these devices: on several, the designs are placed split
    along the batch axis across them (`NamedSharding`) and XLA partitions the vmapped
    program; results agree with one device's to the solver's roundoff (not bitwise:
    tests/test_sharding.py)."""
    if len(devices) <= 1:
        return _run_chunk
    sharding = jax.sharding.NamedSharding(
        jax.sharding.Mesh(np.asarray(devices), ("design",)), jax.sharding.PartitionSpec("design")
    )

    def run(names, options, engine, designs):
        return _run_chunk(names, options, engine, jax.device_put(designs, sharding))

    return run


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
        chunk: members per vmapped call (default `default_chunk`).
        out: folder for `sweep.npz` (None: kept in memory only).
        resume: continue the sweep in `out` (same names and designs).
        max_chunks: stop after this many chunks in this call (an interruption).
        progress: show a tqdm progress bar on stderr.
        devices: the devices to split each chunk across (default: all local devices;
            the chunk is rounded up to a multiple of their number). Results agree
            across device counts to the solver's roundoff (see `_runner`).

    Returns:
        The sweep as `load_sweep` gives it.
    """
    names = check_names(names, engine)
    designs = np.atleast_2d(np.asarray(designs, dtype=np.float64))
    if designs.shape[1] != len(names) or designs.shape[0] == 0:
        raise ConfigError(f"designs of shape {designs.shape} for {len(names)} parameter(s)")
    n = designs.shape[0]
    chunk = default_chunk(n) if chunk is None else int(chunk)
    devices = list(jax.local_devices() if devices is None else devices)
    chunk = -(-chunk // len(devices)) * len(devices)
    run_chunk = _runner(devices)
    path = None if out is None else Path(out) / SWEEP_FILE
    done = np.zeros(n, dtype=bool)
    values: dict[str, np.ndarray] = {}
    if resume and path is not None and path.is_file():
        old = load_sweep(path)
        if (
            old["names"] != names
            or old["designs"].shape != designs.shape
            or not np.array_equal(old["designs"], designs)
        ):
            raise ConfigError(f"--resume: {path} holds another sweep; use a new --out")
        done = old["done"].copy()
        values = {
            k: np.asarray(v, dtype=np.float64)
            for k, v in old.items()
            if k not in ("names", "designs", "done")
        }
        values["ok"] = old["ok"].astype(np.float64)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    static = (tuple(names), tuple(sorted(dict(options or {}).items())))
    starts = [s for s in range(0, n, chunk) if not done[s : s + chunk].all()]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, initial=int(done.sum()), unit="design", desc="sweep")
    for i, s in enumerate(starts):
        if max_chunks is not None and i >= max_chunks:
            break
        block = designs[s : s + chunk]
        pad = np.concatenate([block, np.repeat(block[-1:], chunk - len(block), axis=0)])
        q = as_numpy(run_chunk(*static, engine, jnp.asarray(pad)))
        for k, v in q.items():
            if k not in values:
                values[k] = np.full(n, np.nan)
            values[k][s : s + len(block)] = v[: len(block)]
        done[s : s + len(block)] = True
        if path is not None:
            _save(path, names, designs, done, values)
        if bar is not None:
            bar.update(len(block))
    if bar is not None:
        bar.close()
    result = {"names": names, "designs": designs, "done": done, **values}
    result["ok"] = values.get("ok", np.zeros(n)) > 0.5
    return result
