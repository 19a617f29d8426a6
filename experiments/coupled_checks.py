"""The seed's qualitative results on the coupled model, as numbers.

    .venv/bin/python experiments/coupled_checks.py            # periodic orbit (minutes)
    .venv/bin/python experiments/coupled_checks.py --quick    # 2-cycle transient

Prints where the ring film is thinnest and its friction largest, the mixed-lubrication
band, the bearing radial-velocity peaks, the skirt thrust-side friction coefficient after
firing TDC, the thrust-side film at the start of suction, the nodding spectrum in engine
orders, the piston's secondary motion, and the energy balance.
"""

from __future__ import annotations

import argparse

import numpy as np

import jaxengine as je
from jaxengine.result import energy_balance_residual

COUPLED = je.Model(secondary_motion=True, journal_motion=True, conjunctions=True)


def report(engine, result) -> None:
    c = {k: np.asarray(v) for k, v in result.channels.items()}
    theta = c["crank_angle"]
    L = {k: float(v) for k, v in result.losses.items()}
    E = {k: float(v) for k, v in result.energy.items()}
    balance = float(energy_balance_residual(result))
    print(f"energy balance residual {balance:.2e} J of gas work {E['gas_work']:.4f} J")
    print("losses [J/cycle]:", {k: round(v, 4) for k, v in L.items()})
    print("energy terms [J/cycle]:", {k: round(v, 4) for k, v in E.items()})
    i = np.argmin(c["ring_film"])
    j = np.argmax(np.abs(c["ring_friction"]))
    print(
        f"ring film min {c['ring_film'][i] * 1e6:.3f} um at {theta[i]:.0f} deg; "
        f"|ring friction| max {abs(c['ring_friction'][j]):.1f} N at {theta[j]:.0f} deg"
    )
    mixed = theta[c["ring_film"] / float(engine.ring.roughness) < 3.0]
    print("ring lambda < 3 at deg:", mixed)
    lam = c["ring_film"] / float(engine.ring.roughness)
    share = c["ring_load_asperity"] / (c["ring_load_asperity"] + c["ring_load_hydro"])
    for dc in (-360, -180, 0, 180):
        near = np.abs(theta - dc) <= 20
        print(
            f"ring at dead centre {dc:4d} deg: lambda min {lam[near].min():.2f}, "
            f"asperity share max {share[near].max():.2e}"
        )
    for b in (1, 2, 3):
        v = np.abs(c[f"bearing{b}_radial_velocity"])
        peaks = [i for i in range(len(v)) if v[i] >= v[i - 1] and v[i] >= v[(i + 1) % len(v)]]
        top = sorted(peaks, key=lambda i: -v[i])[:6]
        print(
            f"bearing{b} |radial velocity| peaks (deg, mm/s):",
            [(int(theta[i]), round(float(v[i]) * 1e3, 2)) for i in sorted(top)],
        )
    for b in (1, 2, 3):
        v = np.abs(c[f"bearing{b}_radial_velocity"])
        print(
            f"bearing{b}: |radial velocity| max {v.max() * 1e3:.2f} mm/s at "
            f"{theta[np.argmax(v)]:.0f} deg; max eccentricity "
            f"{c[f'bearing{b}_eccentricity'].max():.3f}"
        )
    near = (theta > -30) & (theta < 60)
    k = np.argmin(c["skirt_thrust_friction_coefficient"][near])
    print(
        f"skirt thrust friction coefficient min in -30..60 deg: "
        f"{c['skirt_thrust_friction_coefficient'][near][k]:.4f} at {theta[near][k]:.0f} deg"
    )
    intake = (theta >= -360) & (theta <= -300)
    film = c["skirt_thrust_film"][intake] * 1e6
    print(
        f"thrust film -360 -> -300 deg: {film[0]:.1f} -> {film[-1]:.1f} um "
        f"(range over cycle {c['skirt_thrust_film'].min() * 1e6:.1f}.."
        f"{c['skirt_thrust_film'].max() * 1e6:.1f} um)"
    )
    orders, amplitude = (
        np.asarray(a) for a in je.engine_order_spectrum(c["flywheel_nodding_velocity"])
    )
    print(
        "nodding RMS %.2f mm/s; orders:"
        % (np.sqrt(np.mean(c["flywheel_nodding_velocity"] ** 2)) * 1e3),
        {
            float(o): round(float(a) * 1e3, 3)
            for o, a in zip(orders[1:9], amplitude[1:9], strict=True)
        },
    )
    print(
        f"piston lateral {c['piston_lateral'].min() * 1e6:.1f}..{c['piston_lateral'].max() * 1e6:.1f}"
        f" um, tilt {c['piston_tilt'].min() * 1e3:.4f}..{c['piston_tilt'].max() * 1e3:.4f} mrad"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2-cycle transient")
    parser.add_argument("--rtol", type=float, default=1e-6)
    args = parser.parse_args()
    engine = je.presets.ricardo_e6()
    result = je.simulate(
        engine,
        run=je.Transient(cycles=2) if args.quick else je.Periodic(),
        model=COUPLED,
        solver=je.Rodas4(rtol=args.rtol, atol=args.rtol),
    )
    report(engine, result)


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    main()
