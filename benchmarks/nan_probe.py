"""Diagnostic: where does a loose cycle's vector field have non-finite values or VJPs?

    .venv/bin/python benchmarks/nan_probe.py --solver rodas4 --rtol 1e-2

Integrates the coupled E6 cycle of `scipy_baseline.py` (same start state) with the
vector-field VJP (cotangent of ones) evaluated at every stage state of every step,
accepted or rejected (`rodas.rosenbrock_stages` patched for the run), and records each
state where the field or its VJP is not finite. Such a state makes a reverse-mode
gradient NaN even when its step is rejected (zero cotangent times NaN partials). For the
first recorded state with finite coordinates it then evaluates the VJP op by op under
`jax_debug_nans` and prints the jaxengine frames of the primitive that made the NaN.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
import jaxengine.numerics.solvers.ros34pw2
from jaxengine.numerics.solvers import rosenbrock as rodas

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scipy_baseline as B  # noqa: E402

RECORDS = []


def _record(t, y, f, gy):
    RECORDS.append((float(t), np.asarray(y), np.asarray(f), np.asarray(gy)))


def checked(field):
    """field, recording (t, y, f, VJP) where f or its VJP is not finite."""

    def check(t, y):
        f, vjp = jax.vjp(field, t, y)
        gt, gy = vjp(jnp.ones_like(f))
        ok = jnp.all(jnp.isfinite(f)) & jnp.all(jnp.isfinite(gy)) & jnp.isfinite(gt)
        jax.lax.cond(ok, lambda: None, lambda: jax.debug.callback(_record, t, y, f, gy))
        return f

    return check


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="rodas4")
    parser.add_argument("--rtol", type=float, default=1e-2)
    args = parser.parse_args()
    stages = rodas.rosenbrock_stages

    def patched(field, t0, y0, *rest):
        checked(field)(t0, y0)
        return stages(checked(field), t0, y0, *rest)

    rodas.rosenbrock_stages = patched
    jaxengine.numerics.solvers.ros34pw2.rosenbrock_stages = patched
    engine = je.presets.ricardo_e6()
    model, layout = B.S.setup(engine, B.MECHANISM, B.DRIVE)
    y0 = B.start_state(engine, layout, None)
    RECORDS.clear()
    loss, _, n_acc, n_rej, ok = B.jaxengine_solve(
        engine, y0, args.rtol, None, B.LADDER_MAX_STEPS, args.solver
    )
    print(f"{args.solver} rtol {args.rtol:g}: friction {float(loss):.6f} J, steps "
          f"{int(n_acc)} + {int(n_rej)} rejected, ok {bool(ok)}")  # fmt: skip
    print(f"stage states with a non-finite field or VJP: {len(RECORDS)}")
    for t, y, f, _ in RECORDS:
        print(f"  t {t:.6f}: state finite {np.all(np.isfinite(y))}, field non-finite at "
              f"{np.where(~np.isfinite(f))[0].tolist()}")  # fmt: skip
    finite = [r for r in RECORDS if np.all(np.isfinite(r[1]))]
    if not finite:
        return
    t, y, _, _ = finite[0]

    def field(t, y):
        return B.S.vector_field(t, y, (engine, model, layout))

    jax.config.update("jax_debug_nans", True)
    try:
        with jax.disable_jit():
            f, vjp = jax.vjp(field, jnp.asarray(t), jnp.asarray(y))
            vjp(jnp.ones_like(f))
        print("no NaN raised op by op (an inf?)")
    except FloatingPointError:
        frames = traceback.format_exc().splitlines()
        print("\n".join(ln for ln in frames if "jaxengine" in ln or "Error" in ln))


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
