"""Rigid against elastic crankshaft on the E6 (1800 rpm, 40 N m): losses, nodding spectrum,
deflections, the stiff limit, and the cost.

    python experiments/elastic_crank.py [--quick] [--out DIR]

Runs the coupled model three times: rigid crank (`presets.ricardo_e6()`), elastic crank
(`ricardo_e6(elastic_crank=True)`: 6 free-free Craig–Bampton modes, 2 % damping) and the
elastic crank with its stiffness x 1e6 (which must give the rigid losses). Without
`--quick` each at its periodic steady state; `--quick` runs two transient cycles each
(what CI runs; a few minutes). Writes DIR/elastic_crank.json (losses, frequencies, the
nodding spectrum's change below and above the third engine order, the energy balance, wall
times of the first and a second call) and DIR/nodding_spectrum_elastic.png,
DIR/crank_deflection.png, DIR/nodding_rigid_elastic.png.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import jaxengine as je
from jaxengine import plotting
from jaxengine.results import energy_balance_residual, engine_order_spectrum
from optim.records import write_json

STIFF = 1e6


def _run(engine, options, repeat: bool):
    """(result, wall time of the first call [s], of a second call [s] or None)."""
    t = time.perf_counter()
    result = je.simulate(engine, **options)
    first = time.perf_counter() - t
    second = None
    if repeat:
        t = time.perf_counter()
        je.simulate(engine, **options)
        second = time.perf_counter() - t
    return result, first, second


def band_change(rigid, elastic, low_max=3.0, high_max=30.0) -> dict:
    """Relative change of the nodding spectrum, |A_el - A_rigid| / |A_rigid| over engine
    orders (0, low_max] and (low_max, high_max]."""
    orders, a_rigid = engine_order_spectrum(rigid.channels["flywheel_nodding_velocity"])
    _, a_elastic = engine_order_spectrum(elastic.channels["flywheel_nodding_velocity"])
    orders, a_rigid, a_elastic = map(np.asarray, (orders, a_rigid, a_elastic))
    out = {}
    for name, band in (
        ("up_to_3rd", (orders > 0) & (orders <= low_max)),
        ("3rd_to_30th", (orders > low_max) & (orders <= high_max)),
    ):
        diff = np.linalg.norm(a_elastic[band] - a_rigid[band])
        out[name] = float(diff / np.linalg.norm(a_rigid[band]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two transient cycles each (CI)")
    ap.add_argument("--out", default="experiments/results/elastic_crank")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    options = dict(cycles=2) if args.quick else {}
    rigid_engine = je.presets.ricardo_e6()
    elastic_engine = je.presets.ricardo_e6(elastic_crank=True)
    stiff_engine = eqx.tree_at(
        lambda e: e.crankshaft.stiffness_scale, elastic_engine, jnp.asarray(STIFF)
    )
    runs, times = {}, {}
    for name, engine in (
        ("rigid", rigid_engine),
        ("elastic", elastic_engine),
        ("stiff", stiff_engine),
    ):
        result, first, second = _run(engine, options, repeat=not args.quick and name != "stiff")
        runs[name] = result
        times[name] = dict(first_call_s=first, second_call_s=second)
        print(f"{name}: total friction {float(result.losses['total']):.6f} J/cycle ({first:.0f} s)")
    modes = je.elastic.flex.crank_modes(
        elastic_engine.crankshaft,
        elastic_engine.geometry.crank_radius,
        elastic_engine.bearings.positions,
    )
    losses = {n: {k: float(v) for k, v in r.losses.items()} for n, r in runs.items()}
    conjunctions = [
        k for k in losses["rigid"] if k in ("total", "ring") or k.startswith(("skirt_", "bearing"))
    ]
    report = {
        "command": "python experiments/elastic_crank.py" + (" --quick" if args.quick else ""),
        "model": "two transient cycles" if args.quick else "periodic steady state",
        "mode_frequencies_hz": (np.asarray(modes.omega) / (2 * np.pi)).tolist(),
        "losses_J": losses,
        "elastic_vs_rigid_pct": {
            k: 100.0 * (losses["elastic"][k] / losses["rigid"][k] - 1.0) for k in conjunctions
        },
        "stiff_vs_rigid_rel": {
            k: abs(losses["stiff"][k] / losses["rigid"][k] - 1.0) for k in conjunctions
        },
        "energy_balance_residual_J": {
            n: float(energy_balance_residual(r.losses)) for n, r in runs.items()
        },
        "nodding_spectrum_change": band_change(runs["rigid"], runs["elastic"]),
        "accepted_steps": {n: int(r.stats["accepted_steps"]) for n, r in runs.items()},
        "wall_s": times,
    }
    figures = {
        "nodding_spectrum_elastic.png": plotting.nodding_spectra(
            [runs["rigid"], runs["elastic"]], ["rigid crank", "elastic crank"]
        ),
        "crank_deflection.png": plotting.crank_deflection(runs["elastic"], elastic_engine),
        "nodding_rigid_elastic.png": plotting.overlay(
            [runs["rigid"], runs["elastic"]],
            ["rigid crank", "elastic crank"],
            [("flywheel_nodding_velocity", "Velocity [mm/s]", 1e-3, "Flywheel nodding velocity")],
            "Flywheel nodding: rigid and elastic crankshaft",
        ),
    }
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=110)
    report["figures"] = list(figures)
    write_json(out / "elastic_crank.json", report)
    print(f"nodding spectrum change: {report['nodding_spectrum_change']}")
    print(f"wrote {out}: elastic_crank.json, {', '.join(figures)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
