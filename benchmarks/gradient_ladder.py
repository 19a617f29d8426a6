"""Benchmark: the design gradient at equal accuracy, jaxengine's reverse mode vs SciPy
central differences.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/gradient_ladder.py                   # ~20 min, 2 cores
    .venv/bin/python benchmarks/gradient_ladder.py --fd-methods LSODA

The cycle, start state and parameters are those of `scipy_baseline.py` (the coupled E6
cycle after one transient cycle from rest; the gradient of its total friction loss with
respect to every design parameter of `je.DESIGN_PARAMS` but speed and load torque). The
forward benchmark compares solvers at the tolerance that gets the *loss* within 0.1 %;
a gradient needs its own: here each method climbs a ladder of tolerances, loose to
tight, and stops at the first whose gradient is within GRADIENT_ACCURACY (1e-3) of a
tight reference in EVERY component (relative to that component):

* jaxengine: `jax.grad` (reverse mode, RecursiveCheckpointAdjoint) through each solver
  of AD_SOLVERS. The tolerance is a traced argument of the compiled program (diffrax's
  PIDController takes arrays), so one compilation serves the whole ladder; the forward
  cycle at the same tolerance is timed beside it (gradient / forward ratio).
* SciPy: central differences with solve_ivp (each method of FD_METHODS, jit-compiled
  field and Jacobian as in `scipy_baseline.py`), two solves a parameter, step 1e-2 of
  the value (10 um for the zero crank offset).
* SciPy with studied steps (`--fd-step-study`, LSODA by default): the standard steps
  stop converging (truncation: the loss curves on a micrometre scale in pin offset), so
  a study first picks each parameter's step from the standard one times FD_STEP_SCALES
  at the ladder's tightest rtol, the one closest to the reference (an oracle, the most
  favourable choice for finite differences; the study's 84 solves are not counted), and
  these steps then climb the ladder.

The reference is REFERENCE (solver, rtol) in reverse mode; the other solver at the same
tolerance is printed against it as a check of the reference's own accuracy. A ladder
row whose gradient is not finite fails (and says so). Wall times exclude compilation
(best of REPEATS calls for jaxengine; one pass of all solves for finite differences);
each solver's programs are compiled once, for the reference and its ladder.

Prints the ladders and writes them with the machine to
benchmarks/results/gradient_ladder.json (`--json` to choose).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from jaxengine.cache import enable_compilation_cache

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scipy_baseline as B  # noqa: E402  (the shared cycle, start state and SciPy solve)

S = B.S
GRADIENT_ACCURACY = 1e-3
AD_SOLVERS = ("ros34pw2", "rodas4")
AD_LADDER = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7)
FD_METHODS = ("LSODA", "BDF")
FD_LADDER = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
FD_STEP_SCALES = (1.0, 0.1, 0.01)  # the step study's candidates, times the standard steps
REFERENCE = ("ros34pw2", 1e-8)
REPEATS = 3


def compiled_programs(engine, y0, solver):
    """(forward, gradient): jitted functions of (parameter dict, rtol array) giving the
    total friction [J] and its gradient w.r.t. the parameters through `solver`; one
    compilation each for every tolerance."""

    def friction_of(values, rtol):
        eng = je.with_params(engine, **values)
        return B.jaxengine_solve(eng, y0, rtol, float(S.CYCLE), B.LADDER_MAX_STEPS, solver)[0]

    return jax.jit(friction_of), jax.jit(jax.grad(friction_of))


def _best_of(f, *args, repeats=REPEATS):
    out, first = B._timed(f, *args)
    walls = [B._timed(f, *args)[1] for _ in range(repeats)]
    return out, first, min(walls) if walls else first


def max_relative_error(gradient: dict, reference: dict) -> float:
    """Largest per-component relative error; inf where a component is not finite."""
    errors = B.relative_errors(gradient, reference)
    return max(e if np.isfinite(e) else np.inf for e in errors.values())


def ad_ladder(engine, programs, solver, reference, ladder):
    """The reverse-mode ladder of `solver` (its `compiled_programs`) up to its first
    passing tolerance."""
    values = B._gradient_values(engine)
    forward, gradient = programs
    rows = []
    for rtol in ladder:
        r = jnp.asarray(rtol)
        g, first, warm = _best_of(gradient, values, r)
        loss, _, forward_s = _best_of(forward, values, r)
        g = {k: float(v) for k, v in g.items()}
        error = max_relative_error(g, reference)
        row = {
            "method": f"jaxengine {solver} reverse mode",
            "rtol": rtol,
            "friction_J": float(loss),
            "finite": bool(np.all(np.isfinite(list(g.values())))),
            "max_relative_error": error,
            "relative_error": B.relative_errors(g, reference),
            "passes": bool(error <= GRADIENT_ACCURACY),
            "wall_s": warm,
            "first_call_s": first,
            "forward_s": forward_s,
            "gradient_over_forward": warm / forward_s,
            "gradient": g,
        }
        rows.append(row)
        _print_row(row)
        if row["passes"]:
            break
    return rows


def fd_step_study(engine, y0, method, reference, rtol):
    """Each parameter's central-difference step: of the standard step times FD_STEP_SCALES,
    the one whose derivative at rtol is closest to the reference (an oracle choice, the
    most favourable to finite differences; its solves are not counted in the ladder)."""
    standard = B._perturbations(B._gradient_values(engine))
    runs = []
    for scale in FD_STEP_SCALES:
        steps = {k: scale * v for k, v in standard.items()}
        fd = B.fd_gradient(engine, y0, None, method, rtol, steps)
        runs.append({"scale": scale, "wall_s": fd["wall_s"], "gradient": fd["gradient"]})
        errors = B.relative_errors(fd["gradient"], reference)
        print(
            f"  step study {method} rtol {rtol:g}, steps x {scale:g}: worst "
            f"{max(errors.values()):.2e} ({max(errors, key=errors.get)})",
            flush=True,
        )
    best = {}
    for k in B.GRADIENT_PARAMS:
        errors = [abs(r["gradient"][k] - reference[k]) for r in runs]
        errors = [e if np.isfinite(e) else np.inf for e in errors]
        best[k] = FD_STEP_SCALES[int(np.argmin(errors))]
    chosen = {k: best[k] * standard[k] for k in B.GRADIENT_PARAMS}
    return {"method": method, "rtol": rtol, "runs": runs, "scale": best, "steps": chosen}


def fd_ladder(engine, y0, method, reference, ladder, steps=None, label="central differences"):
    """The central-difference ladder of SciPy's `method` up to its first passing rtol
    (steps: {parameter: step}; None: the standard ones)."""
    rows = []
    for rtol in ladder:
        fd = B.fd_gradient(engine, y0, None, method, rtol, steps)
        error = max_relative_error(fd["gradient"], reference)
        row = {
            "method": f"SciPy {method} {label}",
            "rtol": rtol,
            "finite": bool(np.all(np.isfinite(list(fd["gradient"].values())))),
            "max_relative_error": error,
            "relative_error": B.relative_errors(fd["gradient"], reference),
            "passes": bool(error <= GRADIENT_ACCURACY and not fd["any_failed"]),
            "wall_s": fd["wall_s"],
            "solves": fd["solves"],
            "fd_steps": fd["fd_steps"],
            "any_failed": fd["any_failed"],
            "gradient": fd["gradient"],
        }
        rows.append(row)
        _print_row(row)
        if row["passes"]:
            break
    return rows


def _print_row(row):
    worst = max(row["relative_error"], key=lambda k: row["relative_error"][k])
    extra = f"  ({row['gradient_over_forward']:.2f}x forward)" if "forward_s" in row else ""
    print(
        f"{row['method']:<36} {row['rtol']:>8.0e} {row['max_relative_error']:>9.2e} "
        f"{worst:<18} {row['wall_s']:>8.2f} {str(row['passes']):>6}{extra}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ad-solvers", default=",".join(AD_SOLVERS))
    parser.add_argument("--fd-methods", default=",".join(FD_METHODS))
    parser.add_argument(
        "--ad-ladder", default=None, help="comma-separated rtols (default: AD_LADDER)"
    )
    parser.add_argument(
        "--fd-step-study",
        default=FD_METHODS[0],
        help="SciPy method whose central differences, with per-parameter steps from a study "
        f"at rtol {FD_LADDER[-1]:g}, climb the ladder too ('' for none)",
    )
    parser.add_argument("--json", default="benchmarks/results/gradient_ladder.json")
    args = parser.parse_args()
    enable_compilation_cache()
    t_script = time.perf_counter()
    info = B.machine()
    print(json.dumps(info), flush=True)
    engine = je.presets.ricardo_e6()
    _, layout = S.setup(engine, B.MECHANISM, B.DRIVE)
    y0 = B.start_state(engine, layout, None)
    values = B._gradient_values(engine)

    ref_solver, ref_rtol = REFERENCE
    solvers = [s for s in args.ad_solvers.split(",") if s]
    ad_ladder_rtols = (
        AD_LADDER if args.ad_ladder is None else tuple(map(float, args.ad_ladder.split(",")))
    )
    programs = {s: compiled_programs(engine, y0, s) for s in {ref_solver, *solvers}}
    ref_gradient = programs[ref_solver][1]
    reference = {
        k: float(v) for k, v in B._timed(ref_gradient, values, jnp.asarray(ref_rtol))[0].items()
    }
    checks = {}
    for solver in solvers:
        if solver != ref_solver:
            g = programs[solver][1](values, jnp.asarray(ref_rtol))
            checks[solver] = max_relative_error({k: float(v) for k, v in g.items()}, reference)
            print(f"{solver} at {ref_rtol:g} against the reference: {checks[solver]:.2e}")

    print(f"\n{'method':<36} {'rtol':>8} {'max err':>9} {'worst':<18} {'wall s':>8} {'pass':>6}")
    ladders = {}
    for solver in solvers:
        ladders[f"jaxengine {solver}"] = ad_ladder(
            engine, programs[solver], solver, reference, ad_ladder_rtols
        )
    for method in filter(None, args.fd_methods.split(",")):  # --fd-methods "": none
        ladders[f"SciPy {method}"] = fd_ladder(engine, y0, method, reference, FD_LADDER)
    study = None
    if args.fd_step_study:
        method = args.fd_step_study
        study = fd_step_study(engine, y0, method, reference, FD_LADDER[-1])
        ladders[f"SciPy {method}, studied steps"] = fd_ladder(
            engine, y0, method, reference, FD_LADDER, study["steps"], "CD, studied steps"
        )

    chosen = {k: next((r for r in rows if r["passes"]), None) for k, rows in ladders.items()}
    fd = [r for k, r in chosen.items() if k.startswith("SciPy") and r is not None]
    fastest_fd = min(fd, key=lambda r: r["wall_s"]) if fd else None
    summary = {}
    print(f"\nequal gradient accuracy (every component within {GRADIENT_ACCURACY:g}):")
    for name, row in chosen.items():
        if row is None:
            print(f"  {name}: no tolerance of its ladder passes")
            continue
        line = f"  {name} at rtol {row['rtol']:g}: {row['wall_s']:.2f} s"
        if name.startswith("jaxengine"):
            if fastest_fd is not None:
                summary[f"{name}: fastest FD over AD time"] = fastest_fd["wall_s"] / row["wall_s"]
                line += f", {summary[f'{name}: fastest FD over AD time']:.1f}x faster than FD"
            summary[f"{name}: gradient over forward"] = row["gradient_over_forward"]
            line += f", {row['gradient_over_forward']:.2f}x its forward cycle"
        print(line)

    info["load_average_at_end"] = os.getloadavg()
    out = {
        "command": " ".join(["benchmarks/gradient_ladder.py", *sys.argv[1:]]),
        "machine": info,
        "accuracy_criterion": "max over parameters of |g - g_ref| / |g_ref| <= "
        f"{GRADIENT_ACCURACY:g}",
        "parameters": {k: float(v) for k, v in values.items()},
        "reference": {"solver": ref_solver, "rtol": ref_rtol, "gradient": reference},
        "reference_checks (max relative error of the other solver at the same rtol)": checks,
        "ladders": ladders,
        "fd_step_study": study,
        "chosen": chosen,
        "summary": summary,
        "script_wall_s": time.perf_counter() - t_script,
    }
    with open(args.json, "w") as f:
        json.dump(out, f, indent=1, default=float)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
