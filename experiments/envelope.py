"""Robustness envelope of the coupled model (issue 4, item 8), as one vmapped sweep.

    .venv/bin/python experiments/envelope.py --designs axes     # 14 designs (the slow test)
    .venv/bin/python experiments/envelope.py --designs corners  # all 64 corners

Factors and ranges: speed 1000-3000 rpm, load 10-50 N m (heat release recalibrated for
each point, so the dynamometer holds the load), crank offset 0-12 mm, skirt and bearing
clearances x0.5-x2 and ring tension x0.5-x2 of the preset. `axes` varies one factor at a
time to each end of its range and adds the all-low and all-high corners; `corners` is the
full 2^6 factorial. Each design runs `--cycles` transient cycles from rest in one
`jax.vmap` call; the script reports per design whether every channel and loss is finite,
the solver succeeded, and the smallest films (closed films are carried by asperities).
Results go to experiments/results/envelope_<designs>.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from jaxengine.design.units import RPM
from jaxengine.physics import gas

FACTORS = ("speed", "load_torque", "crank_offset", "skirt", "bearing", "ring")
RANGES = {
    "speed": (1000 * RPM, 3000 * RPM),
    "load_torque": (10.0, 50.0),
    "crank_offset": (0.0, 12e-3),
    "skirt": (0.5, 2.0),  # x preset skirt clearance
    "bearing": (0.5, 2.0),  # x preset bearing clearance
    "ring": (0.5, 2.0),  # x preset ring tension (elastic pressure)
}


def designs(kind: str, base: je.Engine) -> np.ndarray:
    """Rows of factor values (SI or multipliers) in FACTORS order."""
    centre = [
        float(base.operating.speed),
        float(base.operating.load_torque),
        float(base.geometry.crank_offset),
        1.0,
        1.0,
        1.0,
    ]
    if kind == "corners":
        return np.array(list(itertools.product(*(RANGES[f] for f in FACTORS))))
    rows = []
    for i, f in enumerate(FACTORS):
        for end in RANGES[f]:
            row = list(centre)
            row[i] = end
            rows.append(row)
    rows.append([RANGES[f][0] for f in FACTORS])
    rows.append([RANGES[f][1] for f in FACTORS])
    return np.array(rows)


def engine_at(base: je.Engine, x) -> je.Engine:
    engine = je.with_params(
        base,
        speed=x[0],
        load_torque=x[1],
        crank_offset=x[2],
        skirt_clearance=x[3] * base.skirt.clearance,
        bearing_clearance=x[4] * base.bearings.clearance,
        ring_tension=x[5] * base.ring.elastic_pressure,
    )
    return gas.calibrate_heat_release(engine)


def run(kind: str = "axes", cycles: int = 2, rtol: float = 1e-6, rows=None) -> dict:
    """Simulate the designs (`rows` selects some of them by index) in one vmapped call."""
    base = je.presets.ricardo_e6()
    x = designs(kind, base)
    if rows is not None:
        x = x[np.asarray(rows)]

    def one(row):
        r = je.simulate(
            engine_at(base, row),
            run=je.Transient(cycles=cycles),
            solver=je.Rodas4(rtol=rtol, atol=rtol),
            throw=False,
        )
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in r.channels.values()]))
        terms = [*r.losses.values(), *r.energy.values()]  # friction and the balance terms
        finite &= jnp.all(jnp.stack([jnp.isfinite(v) for v in terms]))
        films = {
            k: jnp.min(r.channels[k])
            for k in ("ring_film", "skirt_thrust_film", "skirt_antithrust_film")
        }
        eccentricity = jnp.max(
            jnp.stack([r.channels[f"bearing{i}_eccentricity"] for i in (1, 2, 3)])
        )
        return r.ok, finite, r.losses["total"], films, eccentricity

    t0 = time.perf_counter()
    ok, finite, total, films, eccentricity = jax.block_until_ready(jax.vmap(one)(jnp.asarray(x)))
    wall = time.perf_counter() - t0
    rows = []
    for i in range(len(x)):
        rows.append(
            {
                "factors": dict(zip(FACTORS, (float(v) for v in x[i]), strict=True)),
                "ok": bool(ok[i]),
                "finite": bool(finite[i]),
                "total_loss_J": float(total[i]),
                "min_film_um": {k: float(v[i]) * 1e6 for k, v in films.items()},
                "max_bearing_eccentricity": float(eccentricity[i]),
            }
        )
    return {"designs": kind, "cycles": cycles, "rtol": rtol, "wall_s": round(wall, 1), "rows": rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", choices=["axes", "corners"], default="axes")
    parser.add_argument("--cycles", type=int, default=2)
    parser.add_argument("--rtol", type=float, default=1e-6)
    args = parser.parse_args()
    out = run(args.designs, args.cycles, args.rtol)
    path = f"experiments/results/envelope_{args.designs}.json"
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    bad = [r for r in out["rows"] if not (r["ok"] and r["finite"])]
    print(f"{len(out['rows'])} designs, {len(bad)} failed, {out['wall_s']} s -> {path}")
    for r in bad:
        print("FAILED", r["factors"])


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    main()
