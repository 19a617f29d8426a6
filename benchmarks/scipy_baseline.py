"""Benchmark: one coupled E6 cycle, jaxengine's solver vs SciPy's stiff solvers.

Not a timed test: run it by hand, e.g.

    .venv/bin/python benchmarks/scipy_baseline.py            # full run (~15 min, 2 cores)
    .venv/bin/python benchmarks/scipy_baseline.py --quick    # smoke run: short ladders, no gradient

All solvers integrate the same cycle of the default E6 engine (`je.presets.ricardo_e6()`,
coupled model: secondary and journal motion, conjunctions; dynamometer drive) from a
common start state: the state after one transient cycle from rest (jaxengine at its
default rtol = atol = 1e-7), with time and energy accumulators reset, i.e. the start of
the kept cycle of `je.simulate(engine, run=je.Transient(cycles=2))`. Compared are

* jaxengine's own solvers (`numerics.cycle.integrate_cycle` with the PID controller): its
  default Rodas4 (Rosenbrock, `jaxengine/numerics/solvers/rosenbrock.py`) and diffrax's Kvaerno5 + Newton, at
  rtol = atol in a ladder, and
* `scipy.integrate.solve_ivp` with Radau, BDF and LSODA on the same vector field
  (`numerics.cycle.vector_field`, jit-compiled with its arguments closed over, called with
  NumPy arrays) and its jit-compiled forward-mode Jacobian passed as `jac=`, at
  rtol = atol (on the scaled state) in a ladder.

The quantity compared is the cycle's total friction loss (minus the sum of the friction
accumulators: all but gas, load and film_normal). A tight jaxengine run (rtol = atol =
1e-10, else 1e-9) is the reference; for each solver the ladder goes from loose to tight
and stops at the first tolerance within 0.1 % of it ("equal accuracy"). Wall times
exclude compilation: jaxengine's is a second call of the compiled solve, SciPy's jitted
functions are warmed up before the solves.

The gradient of the total friction with respect to every design parameter of
`je.DESIGN_PARAMS` (all but speed and load torque, the operating point; the model rebuilt
from the engine inside the differentiated function; start state held fixed in the scaled
variables) is taken by jaxengine in reverse mode through `integrate_cycle`
(RecursiveCheckpointAdjoint) at its equal-accuracy tolerance, and by central finite
differences with the fastest SciPy solver at its equal-accuracy tolerance (two solves a
parameter; step 1e-2 of the value, 10 um for a zero offset).

`--span DEG` integrates only the first DEG degrees of the cycle from the rest state
(no transient cycle, reference at 1e-9): a development aid, not a benchmark.

Prints a table and writes it with the machine to benchmarks/results/scipy_baseline.json
(full runs; `--json` to choose). Timings depend on the machine and its load (recorded).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import sys
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy
from scipy.integrate import solve_ivp

import jaxengine as je
from jaxengine.cache import enable_compilation_cache
from jaxengine.physics.multibody import Mechanism

S = importlib.import_module("jaxengine.numerics.cycle")

MECHANISM = Mechanism(secondary_motion=True, journal_motion=True, conjunctions=True)
DRIVE = "dynamometer"
# every design parameter but the operating point (speed and load torque)
GRADIENT_PARAMS = tuple(p for p in je.DESIGN_PARAMS if p not in ("speed", "load_torque"))
JAXENGINE_SOLVERS = ("rodas4", "ros34pw2", "ros34pw2:2", "kvaerno5")
GRADIENT_SOLVERS = ("rodas4", "ros34pw2")  # reverse mode through each
GRADIENT_REFERENCE = ("ros34pw2", 1e-8)  # solver and rtol of the tight reference gradient
REPEATS = 3  # timed solves per row (the fastest is kept)
NOT_FRICTION = ("gas", "load", "film_normal")
ACCURACY = 1e-3  # relative error on the total friction that counts as "equal accuracy"
START_RTOL = 1e-7  # the transient cycle that makes the common start state
LADDER_MAX_STEPS = 20_000  # jaxengine's default (simulate's max_steps)
GRADIENT_CHECKPOINTS = 4096  # reverse mode's stored states (numerics.cycle.reverse_adjoint)
REFERENCE_MAX_STEPS = 200_000
FD_RELATIVE_STEP = 1e-2
FD_ZERO_STEP = 10e-6  # m, for a parameter at zero (the crank offset)

LADDERS = {
    "full": {
        "jaxengine": (1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7),  # same loose end as SciPy's
        "scipy": (1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8),
    },
    # 1e-7 shares its compiled program with the transient cycle to the start state
    "quick": {"jaxengine": (1e-7,), "scipy": (1e-5, 1e-6)},
}
REFERENCE_RTOLS = {"full": (1e-10, 1e-9), "quick": (1e-9,), "span": (1e-9,)}
SCIPY_METHODS = ("Radau", "BDF", "LSODA")


# --- jaxengine -----------------------------------------------------------------------------


def total_friction(layout, y):
    """Total friction loss [J] from the energy accumulators of the scaled state y."""
    energies = layout.split(y)[4]
    frictions = [
        e for e, n in zip(energies, layout.power_names, strict=True) if n not in NOT_FRICTION
    ]
    return -sum(frictions, jnp.zeros(()))


def _integrate(
    engine, model, layout, y0, rtol, span, max_steps, adjoint, solver="rodas4", controller=None
):
    """Final state, accepted and rejected steps and result code of jaxengine's solve.

    solver: a name of `jaxengine.options.SOLVERS`, for ros34pw2 optionally with ":N", its
    jacobian_age. span None and no controller: `numerics.cycle.integrate_cycle` (the whole
    cycle). Otherwise the same solver and controller (copied from integrate_cycle) over the
    first `span` radians (None: the whole cycle), with `controller` (PIDController keyword
    arguments, e.g. pcoeff, icoeff, factormax) overriding integrate_cycle's coefficients."""
    name, _, age = solver.partition(":")
    age = int(age or 1)
    if span is None and controller is None:
        numerics = S.Numerics(
            rtol=rtol, atol=rtol, max_steps=max_steps, solver=name, jacobian_age=age
        )
        sol = S.integrate_cycle(
            engine, model, layout, numerics, y0, save_grid=False, adjoint=adjoint
        )
    else:
        phi0 = S.cycle_start(engine)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(S.vector_field),
            S._solver(name, layout, age),
            t0=phi0,
            t1=phi0 + (S.CYCLE if span is None else span),
            dt0=1e-3,
            y0=y0,
            args=(engine, model, layout),
            saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=diffrax.PIDController(
                rtol=rtol, atol=rtol, **{"pcoeff": 0.3, "icoeff": 0.4, **(controller or {})}
            ),
            max_steps=max_steps,
            adjoint=adjoint,
            throw=False,
        )
    stats = sol.stats
    return sol.ys[-1], stats["num_accepted_steps"], stats["num_rejected_steps"], sol.result


@eqx.filter_jit
def jaxengine_solve(engine, y0, rtol, span, max_steps, solver="rodas4", mechanism=MECHANISM):
    """(total friction, final state, accepted, rejected, ok) of one solve; rtol, span,
    max_steps, solver and mechanism are static (Python values): one compiled program per
    tolerance."""
    model, layout = S.setup(engine, mechanism, DRIVE)
    y1, n_acc, n_rej, code = _integrate(
        engine,
        model,
        layout,
        y0,
        rtol,
        span,
        max_steps,
        S.reverse_adjoint(S.Numerics(max_steps=max_steps, checkpoints=GRADIENT_CHECKPOINTS)),
        solver,
    )
    ok = (code == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(y1))
    return total_friction(layout, y1), y1, n_acc, n_rej, ok


def _timed(f, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    return out, time.perf_counter() - t0


def failed_row(solver: str, rtol: float, message: str) -> dict:
    """The ladder row of a solve that raised."""
    return {
        "solver": solver,
        "rtol": rtol,
        "atol": rtol,
        "friction_J": float("nan"),
        "wall_s": float("nan"),
        "first_call_s": None,
        "accepted_steps": 0,
        "rejected_steps": None,
        "nfev": None,
        "njev": None,
        "ok": False,
        "message": message,
    }


def run_jaxengine(
    engine, y0, rtol, span, max_steps=LADDER_MAX_STEPS, warm=True, solver="rodas4"
) -> dict:
    """One tolerance: a first call (compile + run) and, with warm, a timed second call
    (without, wall_s is the first call's: used for the reference)."""
    try:
        out, first = _timed(jaxengine_solve, engine, y0, rtol, span, max_steps, solver)
    except eqx.EquinoxRuntimeError as exc:  # e.g. Kvaerno5's Newton hitting a NaN at 1e-3
        message = next(  # the reason, not equinox's "stack outside of JIT" preamble
            (ln for ln in str(exc).splitlines() if "non-finite" in ln or "Error:" in ln),
            type(exc).__name__,
        )
        return failed_row(f"jaxengine {solver}", rtol, message)
    wall = first
    if warm:
        walls = []
        for _ in range(REPEATS):
            out, w = _timed(jaxengine_solve, engine, y0, rtol, span, max_steps, solver)
            walls.append(w)
        wall = min(walls)
    loss, _, n_acc, n_rej, ok = out
    return {
        "solver": f"jaxengine {solver}",
        "rtol": rtol,
        "atol": rtol,
        "friction_J": float(loss),
        "wall_s": wall,
        "first_call_s": first,
        "accepted_steps": int(n_acc),
        "rejected_steps": int(n_rej),
        "nfev": None,
        "njev": None,
        "ok": bool(ok),
    }


# --- SciPy -----------------------------------------------------------------------------------


def _numpy_functions(f, jac):
    def fun(t, y):
        return np.asarray(f(np.float64(t), np.asarray(y, dtype=np.float64)))

    def jacobian(t, y):
        return np.asarray(jac(np.float64(t), np.asarray(y, dtype=np.float64)))

    return fun, jacobian


def scipy_functions(engine, model, layout):
    """Vector field and Jacobian for solve_ivp: jit-compiled, args closed over."""
    args = (engine, model, layout)

    def field(phi, y):
        return S.vector_field(phi, y, args)

    return _numpy_functions(jax.jit(field), jax.jit(jax.jacfwd(field, argnums=1)))


_FIELD_WITH_ARGS = jax.jit(S.vector_field)
_JACOBIAN_WITH_ARGS = jax.jit(jax.jacfwd(S.vector_field, argnums=1))


def scipy_functions_of(engine):
    """Same, with (engine, model, layout) passed as a jit argument: one compiled program
    for every perturbed engine (finite differences)."""
    model, layout = _setup_jit(engine)
    args = (engine, model, layout)
    return (
        _numpy_functions(
            lambda t, y: _FIELD_WITH_ARGS(t, y, args),
            lambda t, y: _JACOBIAN_WITH_ARGS(t, y, args),
        ),
        layout,
    )


@eqx.filter_jit
def _setup_jit(engine):
    return S.setup(engine, MECHANISM, DRIVE)


def _friction_numpy(layout, y) -> float:
    return float(total_friction(layout, jnp.asarray(y)))


def scipy_solve(fun, jac, layout, phi0, span, y0, method, rtol, repeats=1):
    """One solve_ivp run (the fastest of `repeats`); a solver that raises (e.g. BDF's LU
    of a non-finite matrix at loose tolerance) gives a failed row."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            sol = solve_ivp(
                fun, (phi0, phi0 + span), y0, method=method, rtol=rtol, atol=rtol, jac=jac
            )
        except (ValueError, np.linalg.LinAlgError) as exc:
            return failed_row(f"scipy {method}", rtol, f"{type(exc).__name__}: {exc}")
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    y1 = sol.y[:, -1]
    ok = bool(sol.success and np.all(np.isfinite(y1)))
    return {
        "solver": f"scipy {method}",
        "rtol": rtol,
        "atol": rtol,
        "friction_J": _friction_numpy(layout, y1) if ok else float("nan"),
        "wall_s": wall,
        "first_call_s": None,
        "accepted_steps": len(sol.t) - 1,  # solve_ivp keeps every accepted step
        "rejected_steps": None,  # not reported by solve_ivp
        "nfev": int(sol.nfev),
        "njev": int(sol.njev),
        "nlu": int(sol.nlu),
        "ok": ok,
        "message": sol.message if not ok else "",
    }


# --- ladders ---------------------------------------------------------------------------------


def climb(run, ladder, reference, label):
    """Run the ladder from loose to tight until one is within ACCURACY of reference."""
    rows = []
    for rtol in ladder:
        row = run(rtol)
        row["relative_error"] = abs(row["friction_J"] - reference) / abs(reference)
        row["passes"] = bool(row["ok"] and row["relative_error"] <= ACCURACY)
        rows.append(row)
        print(_format_row(row), flush=True)
        if row["passes"]:
            break
    chosen = next((r for r in rows if r["passes"]), None)
    if chosen is None:
        print(f"  {label}: no tolerance of {ladder} within {ACCURACY:.1%}", flush=True)
    return rows, chosen


HEADER = (
    f"{'solver':<28} {'rtol=atol':>9} {'friction J':>12} {'rel.err':>9} {'wall s':>8}"
    f" {'steps acc/rej':>14} {'nfev':>7} {'njev':>6} {'pass':>5}"
)


def _format_row(row) -> str:
    steps = (
        f"{row['accepted_steps']}/{'-' if row['rejected_steps'] is None else row['rejected_steps']}"
    )
    nfev = "-" if row["nfev"] is None else str(row["nfev"])
    njev = "-" if row["njev"] is None else str(row["njev"])
    return (
        f"{row['solver']:<28} {row['rtol']:>9.0e} {row['friction_J']:>12.6f}"
        f" {row.get('relative_error', 0.0):>9.2e} {row['wall_s']:>8.2f} {steps:>14}"
        f" {nfev:>7} {njev:>6} {'yes' if row.get('passes') else 'no':>5}"
    )


# --- gradient --------------------------------------------------------------------------------


def _perturbations(values):
    steps = {}
    for name, v in values.items():
        v = float(v)
        steps[name] = FD_ZERO_STEP if v == 0.0 else FD_RELATIVE_STEP * abs(v)
    return steps


def _gradient_values(engine):
    return {p: jnp.asarray(je.get_param(engine, p), dtype=jnp.float64) for p in GRADIENT_PARAMS}


def ad_gradient(engine, y0, rtol, span, solver, warm=True) -> dict:
    """jax.grad of the total friction through `solver` (reverse mode) at rtol: the first
    call (compile + run) and, with warm, the fastest of REPEATS further calls."""
    values = _gradient_values(engine)

    def friction_of(x):
        eng = je.with_params(engine, **x)
        return jaxengine_solve(eng, y0, rtol, span, LADDER_MAX_STEPS, solver)[0]

    grad = jax.jit(jax.grad(friction_of))
    g, first = _timed(grad, values)
    walls = [_timed(grad, values)[1] for _ in range(REPEATS if warm else 0)]
    return {
        "solver": solver,
        "rtol": rtol,
        "first_call_s (compile + run)": first,
        "warm_s": min(walls) if walls else None,
        "gradient": {k: float(v) for k, v in g.items()},
    }


def fd_gradient(engine, y0, span, method, scipy_rtol, steps=None) -> dict:
    """Central differences with SciPy: two solves a parameter, one compiled field and
    Jacobian for all perturbed engines. steps: {parameter: step, SI} (None: the standard
    `_perturbations`)."""
    values = _gradient_values(engine)
    y0_np = np.asarray(y0)
    (fun, jac), _ = scipy_functions_of(engine)
    phi0 = float(S.cycle_start(engine))
    fun(phi0, y0_np), jac(phi0, y0_np)  # warm-up (compile)
    length = S.CYCLE if span is None else span
    steps = _perturbations(values) if steps is None else steps
    g_fd, fd_solves, fd_failed = {}, [], False
    t0 = time.perf_counter()
    for name in GRADIENT_PARAMS:
        sides = []
        for sign in (1.0, -1.0):
            eng = je.with_params(engine, **{name: float(values[name]) + sign * steps[name]})
            (fun, jac), layout = scipy_functions_of(eng)
            row = scipy_solve(
                fun, jac, layout, float(S.cycle_start(eng)), length, y0_np, method, scipy_rtol
            )
            fd_failed |= not row["ok"]
            fd_solves.append(row["wall_s"])
            sides.append(row["friction_J"])
        g_fd[name] = (sides[0] - sides[1]) / (2.0 * steps[name])
    return {
        "method": method,
        "rtol": scipy_rtol,
        "fd_steps": steps,
        "solves": len(fd_solves),
        "wall_s": time.perf_counter() - t0,
        "solve_wall_s": fd_solves,
        "any_failed": fd_failed,
        "gradient": g_fd,
    }


def relative_errors(gradient: dict, reference: dict) -> dict:
    return {
        k: abs(gradient[k] - reference[k]) / max(abs(reference[k]), 1e-300) for k in GRADIENT_PARAMS
    }


# --- main ------------------------------------------------------------------------------------


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "diffrax": diffrax.__version__,
        "equinox": eqx.__version__,
        "scipy": scipy.__version__,
        "numpy": np.__version__,
        "device": str(jax.devices()[0]),
        "device_count": len(jax.devices()),
        "load_average_at_start": os.getloadavg(),
    }


def start_state(engine, layout, span, mechanism=MECHANISM):
    """Common start state: after one transient cycle from rest, energies and time reset.
    With a span (development) the rest state itself."""
    y_rest = S.initial_state(engine, layout)
    if span is not None:
        return y_rest
    _, y1, _, _, ok = jaxengine_solve(
        engine, y_rest, START_RTOL, None, LADDER_MAX_STEPS, mechanism=mechanism
    )
    if not bool(ok):
        raise RuntimeError("the transient cycle to the start state failed")
    return S.reset_energies(layout, y1)


def gradients(engine, y0, span, chosen, summary, passing) -> dict:
    """The design gradient by jaxengine's reverse mode (each solver of GRADIENT_SOLVERS at
    its equal-accuracy tolerance) and by SciPy central differences (the fastest SciPy
    solver at its equal-accuracy tolerance), each against a tight reference gradient."""
    ref_solver, ref_rtol = GRADIENT_REFERENCE
    reference = ad_gradient(engine, y0, ref_rtol, span, ref_solver, warm=False)
    out = {"parameters": {k: float(v) for k, v in _gradient_values(engine).items()}}
    out["reference"] = reference
    for solver in GRADIENT_SOLVERS:
        row = chosen[f"jaxengine {solver}"]
        if row is None:
            continue
        ad = ad_gradient(engine, y0, row["rtol"], span, solver)
        ad["forward_s"] = row["wall_s"]
        ad["gradient_over_forward"] = ad["warm_s"] / row["wall_s"]
        ad["relative_error"] = relative_errors(ad["gradient"], reference["gradient"])
        out[f"jaxengine {solver}"] = ad
    fastest = summary["fastest_scipy"]
    fd = fd_gradient(engine, y0, span, fastest, passing[fastest]["rtol"])
    fd["relative_error"] = relative_errors(fd["gradient"], reference["gradient"])
    out["scipy_central_differences"] = fd

    names = [k for k in out if k.startswith("jaxengine")]
    print(
        f"\ngradient of the total friction [J per SI unit]; reference {ref_solver} at {ref_rtol:g}"
    )
    print(
        f"{'parameter':<18} {'reference':>13}"
        + "".join(f" {n[10:]:>13} {'err':>8}" for n in names)
        + f" {'SciPy FD':>13} {'err':>8}"
    )
    for k in GRADIENT_PARAMS:
        line = f"{k:<18} {reference['gradient'][k]:>13.6e}"
        for n in names:
            line += f" {out[n]['gradient'][k]:>13.6e} {out[n]['relative_error'][k]:>8.1e}"
        line += f" {fd['gradient'][k]:>13.6e} {fd['relative_error'][k]:>8.1e}"
        print(line)
    for n in names:
        ad = out[n]
        ad["fd_over_ad_time"] = fd["wall_s"] / ad["warm_s"]
        print(
            f"{n} reverse mode at rtol {ad['rtol']:g}: {ad['warm_s']:.2f} s warm "
            f"({ad['first_call_s (compile + run)']:.1f} s first call), "
            f"{ad['gradient_over_forward']:.2f}x its forward cycle; SciPy {fastest} central "
            f"differences ({2 * len(GRADIENT_PARAMS)} solves at {fd['rtol']:g}) "
            f"{fd['wall_s']:.2f} s: {ad['fd_over_ad_time']:.1f}x the AD time"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short ladders, no gradient")
    parser.add_argument("--span", type=float, default=None, help="degrees (development)")
    parser.add_argument("--no-gradient", action="store_true")
    parser.add_argument("--methods", default=",".join(SCIPY_METHODS))
    parser.add_argument("--reference-rtol", type=float, default=None)
    parser.add_argument(
        "--json",
        default=None,
        help="output file (default for full runs: benchmarks/results/scipy_baseline.json)",
    )
    args = parser.parse_args()
    enable_compilation_cache()
    ladders = LADDERS["quick" if args.quick else "full"]
    span = None if args.span is None else math.radians(args.span)
    methods = tuple(m for m in args.methods.split(",") if m)
    t_script = time.perf_counter()

    info = machine()
    print(json.dumps(info), flush=True)
    engine = je.presets.ricardo_e6()
    model, layout = S.setup(engine, MECHANISM, DRIVE)
    y0 = start_state(engine, layout, span)
    phi0 = float(S.cycle_start(engine))
    length = S.CYCLE if span is None else span

    # reference
    if args.reference_rtol:
        ref_rtols = (args.reference_rtol,)
    else:
        ref_rtols = REFERENCE_RTOLS["span" if span else "quick" if args.quick else "full"]
    for ref_rtol in ref_rtols:
        reference = run_jaxengine(engine, y0, ref_rtol, span, REFERENCE_MAX_STEPS, warm=False)
        if reference["ok"]:
            break
        print(f"reference at {ref_rtol:g} failed", flush=True)
    if not reference["ok"]:
        raise RuntimeError("no reference solution")
    ref = reference["friction_J"]
    reference["relative_error"] = 0.0
    print(HEADER)
    print(_format_row(reference) + "  (reference; wall s: first call)", flush=True)

    rows, chosen = [], {}
    for solver in JAXENGINE_SOLVERS:
        je_rows, chosen[f"jaxengine {solver}"] = climb(
            lambda r, s=solver: run_jaxengine(engine, y0, r, span, solver=s),
            ladders["jaxengine"],
            ref,
            f"jaxengine {solver}",
        )
        rows += je_rows

    fun, jac = scipy_functions(engine, model, layout)
    y0_np = np.asarray(y0)
    t0 = time.perf_counter()
    fun(phi0, y0_np), jac(phi0, y0_np)
    scipy_compile_s = time.perf_counter() - t0
    for method in methods:
        m_rows, chosen[method] = climb(
            lambda r, m=method: scipy_solve(
                fun, jac, layout, phi0, length, y0_np, m, r, repeats=REPEATS
            ),
            ladders["scipy"],
            ref,
            method,
        )
        rows += m_rows

    print("\nequal accuracy (loosest tolerance within 0.1 % of the reference):")
    print(HEADER)
    for row in chosen.values():
        if row is not None:
            print(_format_row(row))
    je_row = chosen["jaxengine rodas4"]  # the default solver
    passing = {m: chosen[m] for m in methods if chosen[m] is not None}
    summary = {}
    if je_row is not None and passing:
        fastest = min(passing, key=lambda m: passing[m]["wall_s"])
        summary = {
            "fastest_scipy": fastest,
            "fastest_scipy_over_jaxengine_time": passing[fastest]["wall_s"] / je_row["wall_s"],
            "scipy_over_jaxengine_time": {
                m: r["wall_s"] / je_row["wall_s"] for m, r in passing.items()
            },
            "fastest_scipy_over_each_jaxengine_solver_time": {
                name: passing[fastest]["wall_s"] / r["wall_s"]
                for name, r in chosen.items()
                if name.startswith("jaxengine") and r is not None
            },
            "kvaerno5_over_rodas4_time": (
                chosen["jaxengine kvaerno5"]["wall_s"] / je_row["wall_s"]
                if chosen["jaxengine kvaerno5"] is not None
                else None
            ),
        }
        print(
            f"\nfastest SciPy ({fastest}) / jaxengine wall time at equal accuracy: "
            f"{summary['fastest_scipy_over_jaxengine_time']:.2f}"
        )
        for m, ratio in summary["scipy_over_jaxengine_time"].items():
            print(f"  {m} / jaxengine: {ratio:.2f}")
        for name, ratio in summary["fastest_scipy_over_each_jaxengine_solver_time"].items():
            print(f"  {fastest} / {name}: {ratio:.2f}")

    grad = None
    if not (args.quick or args.no_gradient) and je_row is not None and summary:
        grad = gradients(engine, y0, span, chosen, summary, passing)

    info["load_average_at_end"] = os.getloadavg()
    out = {
        "command": " ".join(["benchmarks/scipy_baseline.py", *sys.argv[1:]]),
        "machine": info,
        "setup": {
            "engine": "ricardo_e6",
            "mechanism": "coupled (secondary_motion, journal_motion, conjunctions)",
            "drive": DRIVE,
            "span_rad": length,
            "start": "after one transient cycle from rest (jaxengine rtol=atol=1e-7), "
            "energies and time reset"
            if span is None
            else "rest state (development span)",
            "accuracy_criterion": ACCURACY,
            "scipy_jit_compile_s (field + Jacobian)": scipy_compile_s,
        },
        "reference": reference,
        "rows": rows,
        "equal_accuracy": chosen,
        "summary": summary,
        "gradient": grad,
        "script_wall_s": time.perf_counter() - t_script,
    }
    path = args.json
    if path is None and not (args.quick or span is not None):
        path = os.path.join(
            os.path.dirname(os.path.abspath(__file__)), "results", "scipy_baseline.json"
        )
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            json.dump(out, f, indent=2)
        print(f"wrote {path}")
    print(f"script wall time {out['script_wall_s']:.0f} s")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
