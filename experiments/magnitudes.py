"""Friction magnitudes of the coupled E6 model beside published correlations.

    .venv/bin/python experiments/magnitudes.py [--losses experiments/results/convergence.json]

Takes the periodic-orbit losses (J/cycle) of `experiments/convergence.py` (rtol 1e-6),
converts them to friction power and FMEP, and prints them beside

* the Patton-Nitschke-Heywood friction correlation (SAE 890836, 1989) in the revised form
  of Sandoval & Heywood (SAE 2003-01-0725, 2003), evaluated for the E6's dimensions: main
  bearings (hydrodynamic term), piston skirt, ring tension; fmep in kPa with N in rpm,
  lengths in mm, mean piston speed in m/s:
      main bearings   3.03e-4 N D_b^3 L_b n_b / (B^2 S n_c)
      piston (skirt)  2.94e2 U_p / B
      rings (tension) 4.06e4 (1 + 500 / N) / B^2
  (their correlation covers a whole ring pack, oil-control ring included, and modern
  multi-cylinder engines with oil at ~90 C; we model one compression ring);
* Petrov's law for the main bearings at zero eccentricity, the closed-form floor of their
  hydrodynamic loss: P = 2 pi eta omega^2 R^3 L / c per bearing.
"""

from __future__ import annotations

import argparse
import json
import math

import jaxengine as je
from jaxengine.physics.kinematics import CYCLE


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--losses", default="experiments/results/convergence.json")
    parser.add_argument("--key", default="periodic_rtol_1e-06")
    args = parser.parse_args()
    losses = json.load(open(args.losses))[args.key]["losses_J"]
    e = je.presets.ricardo_e6()
    g, op, b = e.geometry, e.operating, e.bearings
    bore, stroke = float(g.bore), float(g.stroke)
    displacement = math.pi / 4 * bore**2 * stroke  # m^3
    omega = float(op.speed)
    rpm = omega * 60 / (2 * math.pi)
    cycles_per_s = omega / CYCLE
    mm = 1e3
    groups = {
        "main bearings": losses["bearing1"] + losses["bearing2"] + losses["bearing3"],
        "piston skirt": losses["skirt_thrust"] + losses["skirt_antithrust"],
        "compression ring": losses["ring"],
        "total": losses["total"],
    }
    mean_piston_speed = 2 * stroke * rpm / 60
    d_b, l_b = 2 * float(b.radius) * mm, float(b.length) * mm
    correlation_kpa = {
        "main bearings": 3.03e-4 * rpm * d_b**3 * l_b * 3 / ((bore * mm) ** 2 * stroke * mm),
        "piston skirt": 2.94e2 * mean_piston_speed / (bore * mm),
        "compression ring": 4.06e4 * (1 + 500 / rpm) / (bore * mm) ** 2,
    }
    correlation_kpa["total"] = sum(correlation_kpa.values())
    eta = float(
        je.tribology.vogel_viscosity(
            float(b.inlet_temperature),
            a=float(e.lubricant.vogel_a),
            b=float(e.lubricant.vogel_b),
            c=float(e.lubricant.vogel_c),
        )
    )
    petrov_w = 3 * 2 * math.pi * eta * omega**2 * float(b.radius) ** 3 * l_b / mm
    petrov_w /= float(b.clearance)
    print(
        f"E6: bore {bore * mm:.1f} mm, stroke {stroke * mm:.1f} mm, {rpm:.0f} rpm, "
        f"displacement {displacement * 1e6:.1f} cm^3, bearing oil {eta * 1e3:.2f} mPa s"
    )
    print(f"{'group':18s} {'J/cycle':>8s} {'W':>7s} {'FMEP kPa':>9s} {'PNH kPa':>8s}")
    rows = {}
    for name, energy in groups.items():
        fmep = energy / displacement / 1e3
        rows[name] = {
            "J_per_cycle": energy,
            "W": energy * cycles_per_s,
            "fmep_kPa": fmep,
            "pnh_kPa": correlation_kpa[name],
        }
        print(
            f"{name:18s} {energy:8.3f} {energy * cycles_per_s:7.1f} {fmep:9.2f} "
            f"{correlation_kpa[name]:8.2f}"
        )
    print(
        f"Petrov (concentric) floor of the three main bearings: {petrov_w:.1f} W "
        f"({petrov_w / cycles_per_s:.3f} J/cycle)"
    )
    return rows


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    main()
