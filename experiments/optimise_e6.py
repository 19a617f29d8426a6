"""Optimise the Ricardo E6's crank offset, skirt clearance, bearing clearance and ring
tension for minimum friction under film, asperity and slap constraints, and compare with a
design-of-experiments user: a Latin-hypercube search with the same number of simulations,
and with ten times as many.

    python experiments/optimise_e6.py [--quick] [--steps N] [--out DIR]

`--quick` uses the ring-only model (rigid crank train, ring film, one transient cycle),
4 optimiser steps and Latin hypercubes of 1x and 4x the optimiser's simulations: a few
minutes on two cores; only ring tension and crank offset then act on the friction (skirt
and bearing clearances are inert and their constraints skipped). Without it the package's
model is used: the coupled tribo-dynamic model at its periodic steady state (~10 s a
simulation, ~80 s a simulation with the gradients of the 7 quantities the objective and
constraints read, on two cores), 20 steps, Latin hypercubes of 1x and 10x; the full run
also checks the baseline gradient of the total loss against central differences.
Writes DIR/history.csv, DIR/optimum.toml, DIR/doe_*x/sweep.npz, DIR/comparison.json and
figures (optimise_history.png, design_trajectory.png).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import jaxengine as je
from optim import objectives as obj
from optim import plots
from optim.optimise import Variables, optimise
from optim.pipeline import Pipeline
from optim.problem import MODELS, RING_ONLY, quantities, simulate_design
from optim.sweep import latin_hypercube, sweep

NAMES = ["crank_offset", "skirt_clearance", "bearing_clearance", "ring_tension"]


def check_gradient(pipe, keys, variables, rel_step=1e-3) -> dict:
    """d(total loss)/dx at the baseline by one reverse pass (the optimiser's compiled
    program, differentiating `keys`) against central differences (step `rel_step` of each
    variable's box width) of fresh simulations."""
    engine = pipe.engine
    _, jac, _ = pipe.jacobian(pipe.p0, keys=keys)
    out = {}
    for name, lo, hi in zip(variables.names, variables.lo, variables.hi, strict=True):
        h = rel_step * (hi - lo)
        x0 = float(je.get_param(engine, name))
        plus, _ = pipe.values(pipe.full([name], [x0 + h]))
        minus, _ = pipe.values(pipe.full([name], [x0 - h]))
        fd = (float(plus["loss_total"]) - float(minus["loss_total"])) / (2 * h)
        ad = float(jac["loss_total"][je.DESIGN_PARAMS.index(name)])
        out[name] = dict(ad=ad, fd=fd, step_si=h, rel_diff=abs(ad - fd) / max(abs(fd), 1e-300))
        print(f"gradient check {name}: jax {ad:.6g}, central differences {fd:.6g}", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="ring-only model (CI)")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--out", default="experiments/results/optimise_e6")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run")
    args = ap.parse_args(argv)
    options = dict(RING_ONLY) if args.quick else dict(MODELS["coupled"])
    steps = args.steps or (4 if args.quick else 20)
    factors = (1, 4) if args.quick else (1, 10)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    engine = je.presets.ricardo_e6()

    t_start = t = time.perf_counter()
    base = quantities(simulate_design(engine, options), engine)
    print(f"baseline: total friction {float(base['loss_total']):.5g} J/cycle")
    film = {"ring": 0.8 * float(base["film_ratio_ring"])}
    for i in (1, 2, 3):
        if f"film_ratio_bearing{i}" in base:
            film[f"bearing{i}"] = min(3.0, 0.9 * float(base[f"film_ratio_bearing{i}"]))
    spec = obj.Spec(film_limits=film, asperity_limits={"ring": 1.2 * float(base["asperity_ring"])})
    pipe = Pipeline(engine, options)
    res = optimise(
        engine,
        NAMES,
        spec,
        options=options,
        steps=steps,
        out=out,
        learning_rate=0.1,
        resume=args.resume,
        pipeline=pipe,
    )
    t_opt = time.perf_counter() - t
    plots.history_figures(res.history, out)
    best = je.with_params(engine, **res.x)
    je.dump(best, out / "optimum.toml")
    result = simulate_design(best, options)  # the optimiser's model and program
    if not bool(result.ok):
        raise je.SimulationError("the optimum's check simulation failed")
    check = quantities(result, best)
    g = {k: float(v) for k, v in obj.constraints(check, spec).items()}
    print(
        f"optimum ({res.steps} steps = simulations with gradients, {t_opt:.0f} s): "
        f"{float(check['loss_total']):.5g} J/cycle; constraints {g}; skipped {res.skipped}"
    )

    variables = Variables.make(engine, NAMES)
    box = dict(zip(NAMES, zip(variables.lo, variables.hi, strict=True), strict=True))
    gradient_check = None
    if not args.quick:
        gradient_check = check_gradient(pipe, spec.quantity_keys(), variables)
    report = {
        "mode": "quick (ring-only model)" if args.quick else "full (coupled model)",
        "options": {k: repr(v) for k, v in options.items()},
        "variables": NAMES,
        "box_si": {k: list(v) for k, v in box.items()},
        "film_limits": film,
        "asperity_limits": dict(spec.asperity_limits),
        "baseline_J": float(base["loss_total"]),
        "optimum_J": float(check["loss_total"]),
        "optimum": res.x,
        "optimum_constraints": g,
        "optimiser_simulations": res.steps,
        "optimiser_steps": res.steps,
        "optimiser_feasible": res.feasible,
        "optimiser_converged": res.converged,
        "optimiser_wall_s": t_opt,
        "skipped_constraints": res.skipped,
        "baseline_gradient_check": gradient_check,
    }
    chunk = max(1, res.steps)  # one compiled chunk size for every DOE
    for factor in factors:
        n = max(1, res.steps * factor)  # a step is one simulation (with gradients)
        designs = latin_hypercube(engine, box, n, seed=factor)
        t = time.perf_counter()
        data = sweep(
            engine,
            NAMES,
            designs,
            options=options,
            chunk=chunk,
            out=out / f"doe_{factor}x",
            resume=args.resume,
            progress=True,
        )
        wall = time.perf_counter() - t
        feasible = data["ok"].copy()
        for v in obj.constraints(data, spec).values():
            feasible &= np.asarray(v) <= 0
        best_doe = float(np.min(data["loss_total"][feasible])) if feasible.any() else None
        report[f"doe_{factor}x"] = {"simulations": n, "best_feasible_J": best_doe, "wall_s": wall}
        print(f"LHS with {n} simulations: best feasible {best_doe} J/cycle ({wall:.0f} s)")
    report["wall_s"] = time.perf_counter() - t_start
    (out / "comparison.json").write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
