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
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import jaxengine as je
from optim import objectives as obj
from optim import plots
from optim.optimise import Variables, optimise
from optim.pipeline import Pipeline
from optim.problem import MODELS, RING_ONLY, quantities, simulate_design
from optim.records import add_wall_time, reset_wall_times, write_json
from optim.sweep import latin_hypercube, sweep

NAMES = ["crank_offset", "skirt_clearance", "bearing_clearance", "ring_tension"]
CTOL = 1e-3
"""Feasible: no normalised constraint above this (the optimiser's `ctol`), for the
optimum and the hypercube designs alike."""


def check_gradient(pipe, keys, variables, rel_step=1e-2) -> dict:
    """d(total loss)/dx at the baseline by one reverse pass (the optimiser's compiled
    program, differentiating `keys`) against central differences (step `rel_step` of each
    variable's box width) of fresh simulations. The step must lift the difference above
    the periodic solve's noise (~1e-5 J on the total): at 1e-3 of the box (0.02 mm of
    crank offset) FD of the crank offset was off by 1e-2 (-26.63 vs -26.93 J/m); at 1e-2
    it agreed to 5e-4."""
    _, jac, _ = pipe.jacobian(pipe.p0, keys=keys)
    out = {}
    for name, lo, hi in zip(variables.names, variables.lo, variables.hi, strict=True):
        h = rel_step * (hi - lo)
        fd = float(pipe.central_difference(name, h))
        ad = float(jac["loss_total"][pipe.params.index(name)])
        out[name] = dict(ad=ad, fd=fd, step_si=h, rel_diff=abs(ad - fd) / max(abs(fd), 1e-300))
        print(f"gradient check {name}: jax {ad:.6g}, central differences {fd:.6g}", flush=True)
    return out


def problem_spec(engine, options):
    """(the problem's `obj.Spec`, the baseline's quantities): film limits 0.8 x the
    baseline's ring film ratio and min(3, 0.9 x) the bearings', the ring's asperity load
    <= 1.2 x the baseline's (the slap limit: the optimiser's own baseline)."""
    base = quantities(simulate_design(engine, options), engine)
    film = {"ring": 0.8 * float(base["film_ratio_ring"])}
    for i in (1, 2, 3):
        if f"film_ratio_bearing{i}" in base:
            film[f"bearing{i}"] = min(3.0, 0.9 * float(base[f"film_ratio_bearing{i}"]))
    asperity = {"ring": 1.2 * float(base["asperity_ring"])}
    return obj.Spec(film_limits=film, asperity_limits=asperity), base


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
    if not args.resume:
        reset_wall_times(out)
    engine = je.presets.ricardo_e6()

    t = time.perf_counter()
    spec, base = problem_spec(engine, options)
    print(f"baseline: total friction {float(base['loss_total']):.5g} J/cycle")
    # the optimiser sets the slap limit from its own first simulation (the baseline);
    # the checks below use the same limit, from `base`
    checked = spec.with_baseline(base)
    add_wall_time(out, "baseline_s", time.perf_counter() - t)

    t = time.perf_counter()
    pipe = Pipeline(engine, options)
    res = optimise(
        engine,
        NAMES,
        spec,
        options=options,
        steps=steps,
        out=out,
        ctol=CTOL,
        resume=args.resume,
        pipeline=pipe,
    )
    times = add_wall_time(out, "optimiser_s", time.perf_counter() - t)
    plots.history_figures(res.history, out)
    best = je.with_params(engine, **res.x)
    je.dump(best, out / "optimum.toml")
    t = time.perf_counter()
    result = simulate_design(best, options)  # the optimiser's model, a fresh simulation
    if not bool(result.ok):
        raise je.SimulationError("the optimum's check simulation failed")
    check = quantities(result, best)
    add_wall_time(out, "optimum_check_s", time.perf_counter() - t)
    g = {k: float(v) for k, v in obj.constraints(check, checked).items()}
    simulations = res.simulations
    print(
        f"optimum ({res.steps} steps, {simulations} simulations, {times['optimiser_s']:.0f} s, "
        f"stop: {res.stop}): "
        f"{float(check['loss_total']):.5g} J/cycle; constraints {g}; skipped {res.skipped}"
    )

    variables = Variables.make(engine, NAMES)
    box = dict(zip(NAMES, zip(variables.lo, variables.hi, strict=True), strict=True))
    gradient_check = None
    if not args.quick:
        path = out / "gradient_check.json"
        if args.resume and path.is_file():
            gradient_check = json.loads(path.read_text())
        else:
            t = time.perf_counter()
            gradient_check = check_gradient(pipe, spec.quantity_keys(), variables)
            write_json(path, gradient_check)
            add_wall_time(out, "gradient_check_s", time.perf_counter() - t)
    per_conjunction = {
        k[len("loss_") :]: dict(
            baseline_J=float(base[k]),
            optimum_J=float(check[k]),
            change_pct=100.0 * (float(check[k]) / float(base[k]) - 1.0),
        )
        for k in base
        if k.startswith("loss_")
    }
    report = {
        "mode": "quick (ring-only model)" if args.quick else "full (coupled model, periodic)",
        "command": "python experiments/optimise_e6.py" + (" --quick" if args.quick else ""),
        "options": {k: repr(v) for k, v in options.items()},
        "variables": NAMES,
        "box_si": {k: list(v) for k, v in box.items()},
        "film_limits": dict(spec.film_limits),
        "asperity_limits": dict(spec.asperity_limits),
        "slap_limit_J": checked.slap_limit,
        "baseline_J": float(base["loss_total"]),
        "optimum_J": float(check["loss_total"]),
        "optimum": res.x,
        "optimum_constraints": g,
        "optimum_feasible": bool(all(v <= CTOL for v in g.values())),
        "feasibility_tolerance": CTOL,
        "per_conjunction": per_conjunction,
        "optimiser_steps": res.steps,
        "optimiser_simulations": simulations,
        "optimiser_gradients": res.gradients,
        "optimiser_stop": res.stop,
        "optimiser_feasible": res.feasible,
        "optimiser_converged": res.converged,
        "skipped_constraints": res.skipped,
        "baseline_gradient_check": gradient_check,
    }
    chunk = max(1, simulations)  # one compiled chunk size for every DOE
    doe = {}
    for factor in factors:
        n = simulations * factor  # value-only trials and simulations with gradients alike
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
        times = add_wall_time(out, f"doe_{factor}x_s", time.perf_counter() - t)
        feasible = data["ok"].copy()
        for v in obj.constraints(data, checked).values():
            feasible &= np.asarray(v) <= CTOL
        doe[factor] = np.where(feasible, data["loss_total"], np.inf)
        best_doe = float(np.min(doe[factor])) if feasible.any() else None
        report[f"doe_{factor}x"] = {
            "simulations": n,
            "feasible": int(feasible.sum()),
            "best_feasible_J": best_doe,
            "best_design": None
            if best_doe is None
            else dict(zip(NAMES, designs[int(np.argmin(doe[factor]))].tolist(), strict=True)),
        }
        print(f"LHS with {n} simulations: best feasible {best_doe} J/cycle")
    report["wall_s"] = times
    report["figures"] = [draw_progress(res.history, doe, float(check["loss_total"]), out)]
    write_json(out / "comparison.json", report)
    return 0


def draw_progress(history, doe: dict, checked_optimum: float, out: Path) -> str:
    """Best feasible total loss against simulations run: the optimiser (each step's
    simulations, its value-only line-search trials included) and each Latin hypercube
    (in its sampling order)."""
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    simulations = np.array([r["simulations"] for r in history])
    feasible = np.array([r["objective"] if r["feasible"] else np.inf for r in history])
    ax.step(
        simulations, np.minimum.accumulate(feasible), where="post", lw=2, label="gradient-based"
    )
    ax.plot(
        simulations[-1], checked_optimum, "o", mfc="none", ms=9, label="optimum, fresh simulation"
    )
    for factor, values in doe.items():
        n = np.arange(1, len(values) + 1)
        ax.step(n, np.minimum.accumulate(values), where="post", label=f"Latin hypercube {factor}x")
    ax.set_xscale("log")
    ax.set(
        xlabel="simulations",
        ylabel="best feasible total friction [J/cycle]",
        title="Constrained optimum against simulations run",
    )
    ax.legend(fontsize=8)
    fig.savefig(out / "doe_vs_gradient.png", dpi=110)
    return "doe_vs_gradient.png"


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    raise SystemExit(main())
