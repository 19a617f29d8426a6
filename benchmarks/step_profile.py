"""Benchmark: what one solver step of the coupled E6 costs, piece by piece.

Not a timed test: run it by hand,

    .venv/bin/python benchmarks/step_profile.py
    .venv/bin/python benchmarks/step_profile.py --batch 256   # vmapped, ms per lane
    .venv/bin/python benchmarks/step_profile.py --elastic both --batch 8

Each piece is evaluated N times inside one compiled `fori_loop` (no dispatch overhead per
call) at the start state of `scipy_baseline.py`, and the fastest of five runs is printed
per evaluation: the vector field, one jvp, the Rosenbrock Jacobian (`rodas.linearise`:
one vmapped jvp per active column and one for d/dt), the same by reverse mode, and one
step of each Rosenbrock solver (Rodas4: Jacobian + 6 stages; ROS34PW2: Jacobian + 4
stages, and without the Jacobian, i.e. a step that reuses one). With --batch B each piece
is vmapped over B copies of the state (each moved by a relative 1e-6 k) and the time is
divided by B: the cost of a design in a vmapped sweep's step. Two laws alone at typical
inputs follow (`law_pieces`, batched too with --batch): the ring's radial balance and
the two-sided skirt law (value, 16 jvps, Jacobian in its 5 inputs). With --vjp, reverse
mode's pieces instead (`vjp_pieces`). With --elastic, the preset's elastic crank, rod or
both (their mechanism: the modal coordinates join the state and the Jacobian's columns).
"""

from __future__ import annotations

import argparse
import time

import diffrax
import jax
import jax.numpy as jnp
from scipy_baseline import DRIVE, S, start_state
from sweep import add_elastic_argument, e6_preset

import jaxengine as je
from jaxengine.numerics.solvers.ros34pw2 import Ros34PW2
from jaxengine.numerics.solvers.rosenbrock import linearise
from jaxengine.physics import tribology
from jaxengine.physics.forces import _skirt_both_sides as skirt_both_sides
from jaxengine.physics.forces import _viscosity as lubricant_viscosity
from jaxengine.simulate import mechanism_of

N = 200


def per_call_ms(g, y0, phi0, batch=0) -> float:
    """ms per evaluation of g(phi, y) (per lane with a batch)."""
    if batch:
        g = jax.vmap(g, in_axes=(None, 0))
        y0 = y0[None, :] * (1.0 + 1e-6 * jnp.arange(batch)[:, None])

    @jax.jit
    def run(y):
        def body(i, acc):
            out = g(phi0 + 1e-3 * i, y + 1e-12 * i)
            leaves = jax.tree_util.tree_leaves(out)
            return acc + sum(jnp.sum(leaf) for leaf in leaves)

        return jax.lax.fori_loop(0, N, body, jnp.zeros(()))

    jax.block_until_ready(run(y0))
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(run(y0))
        best = min(best, time.perf_counter() - t0)
    return best / N * 1e3 / max(batch, 1)


def law_pieces(engine, phi0, y0) -> dict:
    """Two laws of the vector field at typical mid-stroke inputs (t, and y through
    sum(y) / sum(y0), move them slightly, so that a batch's lanes differ): the ring's
    radial balance (its Newton solve for the squeeze velocity), and the two-sided skirt
    law: its value, 16 jvps through it (what the Jacobian of the field pushes across its
    grid) and its Jacobian with respect to its 5 inputs."""
    ring, lub = engine.ring, engine.lubricant
    eta = float(lubricant_viscosity(engine, lub.liner_temperature))
    inputs = jnp.array([5.0, 1e-5, 1e-4, 1e-3, 1e-2])  # U m/s, x m, tilt, x' m/s, tilt' 1/s
    directions = jnp.eye(16)[:, :5] + 0.1
    y0_sum = float(jnp.sum(y0))

    def moved(t, y):
        return (1.0 + 1e-6 * (t - phi0)) * jnp.sum(y) / y0_sum

    def ring_balance(t, y):
        film = 2e-6 * moved(t, y)
        return tribology.ring_radial_balance(
            eta, 5.0, film, 2e6, ring, engine.surfaces, engine.geometry.bore, 1e5
        )[0]

    def skirt(x):  # the vector field's two-sided block (plain derivatives outside narrowed())
        r = skirt_both_sides(eta, *x, engine.skirt, engine.surfaces)
        return jnp.stack([r.force_x, r.moment, r.friction])

    def skirt_value(t, y):
        return skirt(inputs * moved(t, y))

    def skirt_16_jvps(t, y):
        x = inputs * moved(t, y)
        return jax.vmap(lambda d: jax.jvp(skirt, (x,), (d,))[1])(directions)

    def skirt_5_inputs(t, y):
        return jax.jacfwd(skirt)(inputs * moved(t, y))

    return {
        "ring radial balance (law alone)": ring_balance,
        "skirt law, both sides (law alone)": skirt_value,
        "skirt law, 16 jvps": skirt_16_jvps,
        "skirt law, Jacobian in its 5 inputs": skirt_5_inputs,
    }


def _state_vjp(g):
    """g(t, y) -> its VJP w.r.t. y with a cotangent of ones (primal included)."""

    def vjp(t, y):
        out, pull = jax.vjp(lambda y: g(t, y), y)
        return pull(jnp.ones_like(out))

    return vjp


def vjp_pieces(field, step, layout, reuse, reuse_state) -> dict:
    """What reverse mode pays per step, w.r.t. the state (the engine constant): the
    field's VJP, and a ROS34PW2 step and its VJP with a fresh Jacobian and with a given
    one (what a backward recomputation would cost if the Jacobian were stored)."""
    fresh = step(S._solver("ros34pw2", layout))
    kept = step(reuse, reuse_state)
    return {
        "vector field": field,
        "vector field VJP": _state_vjp(field),
        "ROS34PW2 step, fresh Jacobian": fresh,
        "ROS34PW2 step, fresh Jacobian, VJP": _state_vjp(fresh),
        "ROS34PW2 step, given Jacobian": kept,
        "ROS34PW2 step, given Jacobian, VJP": _state_vjp(kept),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=0, help="vmap over this many states")
    parser.add_argument(
        "--vjp", action="store_true", help="reverse mode's pieces instead (`vjp_pieces`)"
    )
    add_elastic_argument(parser)
    options = parser.parse_args()
    batch = options.batch
    engine = e6_preset(options.elastic)
    mechanism = mechanism_of(engine)  # the rigid preset's is scipy_baseline.MECHANISM
    model, layout = S.setup(engine, mechanism, DRIVE)
    y0 = start_state(engine, layout, None, mechanism)
    args = (engine, model, layout)
    phi0 = float(S.cycle_start(engine)) + 1.0
    active = tuple(range(1 + layout.n_periodic))
    term = diffrax.ODETerm(S.vector_field)

    def field(t, y):
        return S.vector_field(t, y, args)

    def step(solver, state=None):
        return lambda t, y: solver.step(term, t, t + 1e-3, y, args, state, False)[0]

    reuse = Ros34PW2(active=active, jacobian_age=2)
    reuse_state = reuse.init(term, phi0, phi0 + 1e-3, y0, args)
    reuse_state = (*reuse_state[:2], jnp.asarray(0, jnp.int32))  # age 0: keep this Jacobian
    pieces = {
        "vector field": field,
        "one jvp": lambda t, y: jax.jvp(field, (t, y), (1.0, jnp.ones_like(y))),
        f"Jacobian, {len(active) + 1} vmapped jvps": lambda t, y: linearise(field, t, y, active),
        "Jacobian by reverse mode (jacrev)": lambda t, y: jax.jacrev(field, argnums=1)(t, y),
        "Rodas4 step": step(S._solver("rodas4", layout)),
        "ROS34PW2 step, fresh Jacobian": step(S._solver("ros34pw2", layout)),
        "ROS34PW2 step, kept Jacobian": step(reuse, reuse_state),
    }
    if options.vjp:
        pieces = vjp_pieces(field, step, layout, reuse, reuse_state)
    else:  # the laws at typical inputs
        pieces.update(law_pieces(engine, phi0, y0))
    per = f"per lane of a batch of {batch}" if batch else "per evaluation"
    print(f"state size {y0.size}, {len(active)} active columns; ms {per}:")
    for name, g in pieces.items():
        print(f"  {name:<40} {per_call_ms(g, y0, phi0, batch):8.3f}", flush=True)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
