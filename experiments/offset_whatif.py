"""The seed's crank-offset what-if (section 3.1) on the coupled model.

Runs the coupled tribo-dynamic model (piston secondary motion, ring film, crank in its
main bearings) for several crank offsets toward the thrust side and prints the friction
loss of every conjunction beside the seed's statement (offset: skirt thrust side -10 %,
anti-thrust +3 %, skirt total -4.5 %, main bearings ~unchanged).

    .venv/bin/python experiments/offset_whatif.py --cycles 4 --offsets-mm 0 6 12

`--periodic` solves the periodic orbit instead of a transient (several minutes per design
on a 2-core CPU). Writes a JSON file of the numbers (default
experiments/results/offset_whatif.json).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jaxengine as je

COUPLED = je.Model(secondary_motion=True, journal_motion=True, conjunctions=True)
KEYS = ("skirt_thrust", "skirt_antithrust", "ring", "bearing1", "bearing2", "bearing3", "total")


def losses_at(engine, offset_m: float, cycles: int, periodic: bool, rtol: float) -> dict:
    design = je.with_params(engine, crank_offset=offset_m)
    result = je.simulate(
        design,
        run=je.Periodic() if periodic else je.Transient(cycles=cycles),
        model=COUPLED,
        solver=je.Rodas4(rtol=rtol, atol=rtol),
    )
    out = {k: float(result.losses[k]) for k in KEYS}
    out["skirt_total"] = out["skirt_thrust"] + out["skirt_antithrust"]
    out["bearings_total"] = out["bearing1"] + out["bearing2"] + out["bearing3"]
    out["kinetic_energy_change"] = float(result.energy["kinetic_energy_change"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--offsets-mm", type=float, nargs="+", default=[0.0, 6.0, 12.0])
    parser.add_argument("--cycles", type=int, default=4)
    parser.add_argument("--periodic", action="store_true")
    parser.add_argument("--rtol", type=float, default=1e-6)
    parser.add_argument("--out", default="experiments/results/offset_whatif.json")
    args = parser.parse_args()
    engine = je.presets.ricardo_e6()
    rows = {}
    for mm in args.offsets_mm:
        t0 = time.perf_counter()
        rows[mm] = losses_at(engine, mm * 1e-3, args.cycles, args.periodic, args.rtol)
        print(
            f"offset {mm:5.1f} mm: {time.perf_counter() - t0:6.1f} s  "
            + "  ".join(f"{k} {v:.4f}" for k, v in rows[mm].items()),
            flush=True,
        )
    base = rows[args.offsets_mm[0]]
    print(
        "\nchange against the first offset [%]   (seed, ~offset unstated: thrust -10, "
        "anti-thrust +3, skirt total -4.5, bearings ~0)"
    )
    for mm, row in rows.items():
        change = {
            k: 100.0 * (row[k] / base[k] - 1.0)
            for k in ("skirt_thrust", "skirt_antithrust", "skirt_total", "bearings_total", "ring")
        }
        print(f"  {mm:5.1f} mm: " + "  ".join(f"{k} {v:+.2f}" for k, v in change.items()))
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(
            {"settings": vars(args), "losses_J": {str(k): v for k, v in rows.items()}}, f, indent=2
        )


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    main()
