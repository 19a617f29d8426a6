"""Rigid against elastic crankshaft and connecting rod on the E6 (1800 rpm, 40 N m): losses,
nodding spectrum, deflections, the stiff limit, the energy balance and the cost.

    python experiments/elastic_bodies.py [--quick] [--out DIR]

Runs the coupled model four times: rigid bodies (`presets.ricardo_e6()`), the elastic crank
(`ricardo_e6(elastic_crank=True)`: 6 free-free Craig–Bampton modes, 2 % damping), the
elastic crank and rod (`elastic_rod=True` too: chord stretch + 2 pinned-pinned modes) and
both with their stiffness x 1e6 (which must give the rigid losses). Without `--quick` each
at its periodic steady state; `--quick` runs two transient cycles each (what CI runs; a few
minutes). Writes DIR/elastic_bodies.json (losses, frequencies, the nodding spectrum's
change below and above the third engine order, the energy balances, the rod's stretch and
bending, wall times of the first and a second call) and DIR/nodding_spectrum_elastic.png,
DIR/crank_deflection.png, DIR/rod_deflection.png, DIR/nodding_rigid_elastic.png.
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
from jaxengine.physics.elastic import flex
from jaxengine.result import energy_balance_residual, engine_order_spectrum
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


def _stiffened(engine):
    """Both elastic bodies with their beam stiffness x STIFF."""
    return eqx.tree_at(
        lambda e: (e.crankshaft.stiffness_scale, e.connecting_rod.stiffness_scale),
        engine,
        (jnp.asarray(STIFF), jnp.asarray(STIFF)),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two transient cycles each (CI)")
    ap.add_argument("--out", default="experiments/results/elastic_bodies")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    options = dict(run=je.Transient(cycles=2)) if args.quick else {}
    both_engine = je.presets.ricardo_e6(elastic_crank=True, elastic_rod=True)
    engines = {
        "rigid": je.presets.ricardo_e6(),
        "crank": je.presets.ricardo_e6(elastic_crank=True),
        "crank_and_rod": both_engine,
        "stiff": _stiffened(both_engine),
    }
    runs, times = {}, {}
    for name, engine in engines.items():
        result, first, second = _run(engine, options, repeat=not args.quick and name != "stiff")
        runs[name] = result
        times[name] = dict(first_call_s=first, second_call_s=second)
        print(f"{name}: total friction {float(result.losses['total']):.6f} J/cycle ({first:.0f} s)")
    crank = flex.crank_modes(
        both_engine.crankshaft, both_engine.geometry.crank_radius, both_engine.bearings.positions
    )
    rod = flex.rod_modes(both_engine.connecting_rod, both_engine.geometry.conrod_length)
    # friction per conjunction and the energy balance's other terms, J per cycle
    losses = {
        n: {k: float(v) for k, v in {**r.losses, **r.energy}.items()} for n, r in runs.items()
    }
    conjunctions = [
        k for k in losses["rigid"] if k in ("total", "ring") or k.startswith(("skirt_", "bearing"))
    ]

    def change_pct(name):
        return {k: 100.0 * (losses[name][k] / losses["rigid"][k] - 1.0) for k in conjunctions}

    elastic = runs["crank_and_rod"].channels
    report = {
        "command": "python experiments/elastic_bodies.py" + (" --quick" if args.quick else ""),
        "model": "two transient cycles" if args.quick else "periodic steady state",
        "crank_mode_frequencies_hz": (np.asarray(crank.omega) / (2 * np.pi)).tolist(),
        "rod_frequencies_hz (stretch on the rod's own mass, pinned-pinned modes)": (
            np.asarray(rod.omega) / (2 * np.pi)
        ).tolist(),
        "losses_J": losses,
        "crank_vs_rigid_pct": change_pct("crank"),
        "crank_and_rod_vs_rigid_pct": change_pct("crank_and_rod"),
        "stiff_vs_rigid_rel": {
            k: abs(losses["stiff"][k] / losses["rigid"][k] - 1.0) for k in conjunctions
        },
        "energy_balance_residual_J": {
            n: float(energy_balance_residual(r.losses)) for n, r in runs.items()
        },
        "nodding_spectrum_change": band_change(runs["rigid"], runs["crank"]),
        "nodding_spectrum_change_crank_and_rod": band_change(runs["rigid"], runs["crank_and_rod"]),
        "rod_stretch_um": [
            1e6 * float(np.min(elastic["rod_stretch"])),
            1e6 * float(np.max(elastic["rod_stretch"])),
        ],
        "rod_bending_max_um": 1e6 * float(np.max(np.abs(elastic["rod_bending_deflection"]))),
        "crankpin_bending_max_um": 1e6
        * float(np.max(np.hypot(elastic["crankpin_bending_x"], elastic["crankpin_bending_y"]))),
        "accepted_steps": {n: int(r.stats["accepted_steps"]) for n, r in runs.items()},
        "wall_s": times,
    }
    three = [runs["rigid"], runs["crank"], runs["crank_and_rod"]]
    labels = ["rigid", "elastic crank", "elastic crank and rod"]
    figures = {
        "nodding_spectrum_elastic.png": plotting.nodding_spectra(three, labels),
        "crank_deflection.png": plotting.crank_deflection(runs["crank_and_rod"], both_engine),
        "rod_deflection.png": plotting.rod_deflection(runs["crank_and_rod"], both_engine),
        "nodding_rigid_elastic.png": plotting.overlay(
            three,
            labels,
            [("flywheel_nodding_velocity", "Velocity [mm/s]", 1e-3, "Flywheel nodding velocity")],
            "Flywheel nodding: rigid and elastic bodies",
        ),
    }
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=110)
    report["figures"] = list(figures)
    write_json(out / "elastic_bodies.json", report)
    print(f"nodding spectrum change: {report['nodding_spectrum_change']}")
    print(f"wrote {out}: elastic_bodies.json, {', '.join(figures)}")
    return 0


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    raise SystemExit(main())
