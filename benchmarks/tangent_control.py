"""Benchmark: the periodic gradient's tangent pass against its error control.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/tangent_control.py scan --solver rodas4 --weight 0.01
    .venv/bin/python benchmarks/tangent_control.py gradient --solver rodas4 --weight 0.01

`scan`: the offset study's slope program (`experiments/offset_study.py`, d total friction /
d crank offset at 0, vmapped) over neighbouring operating points (default 1200 rpm x 40,
40.0001, 40.001, 40.01, 39.999, 20, 20.001, 20.0001, 19.999 N m): a tangent pass that
lets a bad step through shows as one point far from its neighbours.

`gradient`: cycle.py's periodic gradient (coupled model, crank offset, skirt and bearing
clearance, ring tension at rtol 1e-6): the periodic solve and `jax.grad` of its total
friction, each timed on the first call and warm (fastest of two).

`--weight` sets `periodic.TANGENT_WEIGHT` (0: the step control on the state alone, the
tangents' error not controlled), a module constant read while tracing, set here before
anything is compiled; `--tangent-pass` picks the pass (`je.SensitivityTangents` or
`je.ForwardModeTangents`) and `--ratio` its tolerance over the primal one (their
`tol_ratio`; default `periodic.TANGENT_TOL_RATIO`). docs/performance.md, "Error control
on the tangents", has the tables this prints.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from cycle import (
    GRADIENT_PARAMS,
    SOLVERS,
    TANGENT_PASSES,
    _timed,
    engine_for,
    options_for,
    periodic_run,
)
from scipy_baseline import machine

import jaxengine as je
from jaxengine.numerics import periodic

SCAN_POINTS = (
    "1200/40,1200/40.0001,1200/40.001,1200/40.01,1200/39.999,"
    "1200/20,1200/20.001,1200/20.0001,1200/19.999"
)
_OFFSET_STUDY = pathlib.Path(__file__).parents[1] / "experiments" / "offset_study.py"


def _slope_program(options: dict):
    spec = importlib.util.spec_from_file_location("offset_study", _OFFSET_STUDY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.slope_program(options)


def scan(solver: str, tangent_pass: str, ratio: float | None, points: str) -> dict:
    """Slopes [J/m] at crank offset 0 over `points` ("rpm/N m,..."), one vmapped call."""
    from optim.problem import MODELS as OPTIM_MODELS

    pairs = [tuple(float(v) for v in p.split("/")) for p in points.split(",")]
    rpm = 2 * math.pi / 60
    program = _slope_program(
        {
            **OPTIM_MODELS["coupled"],
            "run": periodic_run(tangent_pass, ratio),
            "solver": SOLVERS[solver](),
        }
    )
    t0 = time.perf_counter()
    value, slope, ok = (
        np.asarray(a)
        for a in program(
            je.presets.ricardo_e6(),
            jnp.zeros(len(pairs)),
            jnp.array([s for s, _ in pairs]) * rpm,
            jnp.array([lo for _, lo in pairs]),
        )
    )
    return {
        "points_rpm_Nm": pairs,
        "total_loss_J": value.tolist(),
        "slope_J_per_m": slope.tolist(),
        "ok": ok.tolist(),
        "wall_s (compile + run)": round(time.perf_counter() - t0, 1),
    }


def gradient(solver: str, tangent_pass: str, ratio: float | None) -> dict:
    """cycle.py's periodic solve and gradient, first call and warm."""
    engine = engine_for("coupled")
    options = dict(options_for("coupled", 1e-6, solver), run=periodic_run(tangent_pass, ratio))
    _, solve_first = _timed(lambda: je.simulate(engine, **options).losses)
    _, solve_warm = _timed(lambda: je.simulate(engine, **options).losses)
    values = {p: je.get_param(engine, p) for p in GRADIENT_PARAMS}
    grad = jax.grad(lambda x: je.simulate(je.with_params(engine, **x), **options).losses["total"])
    _, grad_first = _timed(grad, values)
    g, warm_1 = _timed(grad, values)
    _, warm_2 = _timed(grad, values)
    grad_warm = min(warm_1, warm_2)
    return {
        "periodic_warm_s": round(solve_warm, 2),
        "periodic_first_call_s": round(solve_first, 1),
        "gradient_warm_s": round(grad_warm, 2),
        "gradient_first_call_s": round(grad_first, 1),
        "gradient_over_periodic_solve": round(grad_warm / solve_warm, 2),
        "gradient_J_per_SI": {k: float(v) for k, v in g.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("scan", "gradient"))
    parser.add_argument("--solver", choices=SOLVERS, default="rodas4")
    parser.add_argument("--tangent-pass", choices=TANGENT_PASSES, default="sensitivity")
    parser.add_argument("--weight", type=float, default=periodic.TANGENT_WEIGHT)
    parser.add_argument("--ratio", type=float, default=None, help="default: the pass's")
    parser.add_argument("--points", default=SCAN_POINTS, help='scan: "rpm/N m,..."')
    parser.add_argument(
        "--json", default="benchmarks/results/tangent_control.json", help="write the result here"
    )
    options = parser.parse_args()
    periodic.TANGENT_WEIGHT = options.weight
    ratio = options.ratio
    settings = {
        "solver": options.solver,
        "tangent_pass": options.tangent_pass,
        "tangent_weight": periodic.TANGENT_WEIGHT,
        "tangent_tol_ratio": periodic.TANGENT_TOL_RATIO[options.tangent_pass]
        if ratio is None
        else ratio,
    }
    if options.what == "scan":
        out = scan(options.solver, options.tangent_pass, ratio, options.points)
    else:
        out = gradient(options.solver, options.tangent_pass, ratio)
    row = {"machine": machine(), **settings, **out}
    print(json.dumps(row), flush=True)
    if options.json:
        with open(options.json, "w") as f:
            json.dump(row, f, indent=2)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
