"""Convergence and gradient checks of the coupled E6 model (issue 4 must-shows).

    .venv/bin/python experiments/convergence.py [--out experiments/results/convergence.json]

1. Periodic-orbit losses at rtol = atol = 1e-6, 1e-7 and 1e-8 (total must agree to 0.2 %).
2. Long brute-force transients (10 and 14 cycles from rest) against the periodic orbit
   (0.1 %).
3. `jax.grad` of the periodic total friction loss with respect to crank_offset,
   skirt_clearance, bearing_clearance and ring_tension against central finite differences
   of the periodic orbit (1e-3 relative), both at rtol 1e-7, FD steps 1 % of the value
   (100 um for the zero crank offset).
Each result is written to the JSON file as soon as it exists, with its wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax

import jaxengine as je

PARAMS = ("crank_offset", "skirt_clearance", "bearing_clearance", "ring_tension")
# FD step of a zero-valued offset = rel_step x this length. The loss changes on the mm
# scale, and 10 um moved it by only 2e-5 relative, where the solver noise limited the
# difference to 3e-3; 100 um (rel_step 1 %) resolves it.
_OFFSET_SCALE = 1e-2  # m


def _write(path, results):
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(results, f, indent=2)
    os.replace(tmp, path)


def tolerance_ladder(engine, results, path, tolerances):
    for rtol in tolerances:
        t0 = time.perf_counter()
        r = je.simulate(engine, solver=je.Rodas4(rtol=rtol, atol=rtol))
        results[f"periodic_rtol_{rtol:g}"] = {
            "losses_J": {k: float(v) for k, v in r.losses.items()},
            "energy_J": {k: float(v) for k, v in r.energy.items()},
            "stats": {k: float(v) for k, v in r.stats.items()},
            "wall_s": round(time.perf_counter() - t0, 1),
        }
        _write(path, results)
        print(rtol, results[f"periodic_rtol_{rtol:g}"], flush=True)


def brute_force(engine, results, path, rtol, cycles=(10, 14)):
    """Transients of increasing length from rest: the last cycle's losses against the
    orbit's. After the first cycle the start-up decays like 0.5^n (the slowest Floquet
    multiplier, the governed crank speed), so 10 and 14 cycles bracket convergence."""
    for n in cycles:
        t0 = time.perf_counter()
        r = je.simulate(engine, run=je.Transient(cycles=n), solver=je.Rodas4(rtol=rtol, atol=rtol))
        results[f"transient_{n}_cycles_rtol_{rtol:g}"] = {
            "losses_J": {k: float(v) for k, v in r.losses.items()},
            "energy_J": {k: float(v) for k, v in r.energy.items()},
            "wall_s": round(time.perf_counter() - t0, 1),
        }
        _write(path, results)
        print(n, results[f"transient_{n}_cycles_rtol_{rtol:g}"], flush=True)


def gradient_check(engine, results, path, rtol, rel_step):
    values = {p: je.get_param(engine, p) for p in PARAMS}

    def total(x):
        e = je.with_params(engine, **x)
        return je.simulate(e, solver=je.Rodas4(rtol=rtol, atol=rtol)).losses["total"]

    t0 = time.perf_counter()
    grad = jax.grad(total)(values)
    grad = {k: float(v) for k, v in grad.items()}
    grad_s = time.perf_counter() - t0
    fd = {}
    for p in PARAMS:
        h = rel_step * (abs(float(values[p])) if float(values[p]) != 0 else _OFFSET_SCALE)
        plus = float(total({**values, p: values[p] + h}))
        minus = float(total({**values, p: values[p] - h}))
        fd[p] = (plus - minus) / (2 * h)
    results["gradient"] = {
        "rtol": rtol,
        "relative_step": rel_step,
        "grad": grad,
        "central_fd": fd,
        "relative_difference": {p: abs(grad[p] - fd[p]) / abs(fd[p]) for p in PARAMS},
        "grad_wall_s (incl. compile)": round(grad_s, 1),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    _write(path, results)
    print(results["gradient"], flush=True)


def finite_differences(engine, path, rtol, rel_step, names):
    """Central differences of the periodic total for `names`, written into the gradient
    record of `path` (`--only grad` output) beside the autodiff values."""
    grad_path = path.replace("_fd.json", "_grad.json")
    results = json.load(open(grad_path))
    record = results["gradient"]
    values = {p: je.get_param(engine, p) for p in PARAMS}

    def total(x):
        e = je.with_params(engine, **x)
        return float(je.simulate(e, solver=je.Rodas4(rtol=rtol, atol=rtol)).losses["total"])

    for p in names:
        h = rel_step * (abs(float(values[p])) if float(values[p]) != 0 else _OFFSET_SCALE)
        fd = (total({**values, p: values[p] + h}) - total({**values, p: values[p] - h})) / (2 * h)
        record["central_fd"][p] = fd
        record.setdefault("fd_step", {})[p] = h
        record["relative_difference"][p] = abs(record["grad"][p] - fd) / abs(fd)
        _write(grad_path, results)
        print(p, h, fd, record["grad"][p], record["relative_difference"][p], flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results/convergence.json")
    parser.add_argument("--params", nargs="*", default=list(PARAMS), help="for --only fd")
    parser.add_argument("--only", choices=["ladder", "brute", "grad", "fd"], default=None)
    args = parser.parse_args()
    engine = je.presets.ricardo_e6()
    results = json.load(open(args.out)) if os.path.exists(args.out) else {}
    if args.only:  # another --only job may be writing the same file: keep separate files
        args.out = args.out.replace(".json", f"_{args.only}.json")
    results["machine"] = {"cores": os.cpu_count(), "jax": jax.__version__}
    if args.only in (None, "ladder"):
        tolerance_ladder(engine, results, args.out, (1e-6, 1e-7, 1e-8))
    if args.only in (None, "brute"):
        brute_force(engine, results, args.out, 1e-6)
    if args.only in (None, "grad"):
        gradient_check(engine, results, args.out, 1e-7, 1e-2)
    if args.only == "fd":  # redo the central differences of the saved gradient run only
        finite_differences(engine, args.out, 1e-7, 1e-2, args.params)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    main()
