"""Plot each tribology law of jaxengine for a by-eye check (one PNG per law).

Usage: python experiments/tribology_laws.py [--out DIR]
"""

from __future__ import annotations

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxengine as je  # noqa: E402
from jaxengine.design import presets  # noqa: E402
from jaxengine.physics.tribology.contact import (
    asperity_area,
    asperity_load,
    conjunction_friction,
    greenwood_tripp_F,
)
from jaxengine.physics.tribology.skirt import skirt_pressure, smooth_positive  # noqa: E402

ETA = 0.01  # Pa s, a warm engine oil for every plot


def plot_journal(engine, out):
    try:
        from jaxengine.physics.tribology.journal import short_bearing_force
    except ImportError as err:  # written by another helper; skip if not there yet
        print(f"journal plot skipped: {err}")
        return
    b = engine.bearings
    eps = jnp.linspace(0.02, 0.95, 200)
    omega = engine.operating.speed
    radial, tangential = short_bearing_force(ETA, omega, b.radius, b.length, b.clearance, eps)
    load = jnp.hypot(radial, tangential)
    attitude = jnp.degrees(jnp.arctan2(jnp.abs(tangential), jnp.abs(radial)))
    fig, ax = plt.subplots()
    ax.semilogy(eps, load, label="load |W| (short bearing)")
    ax.set_xlabel("eccentricity ratio eps [-]")
    ax.set_ylabel("film load [N]")
    ax2 = ax.twinx()
    ax2.plot(eps, attitude, "C1--", label="attitude angle")
    ax2.set_ylabel("attitude angle [deg]")
    ax.set_title(f"Main bearing, eta = {ETA * 1e3:.0f} mPa s, {float(omega) * 30 / np.pi:.0f} rpm")
    fig.legend(loc="upper center", bbox_to_anchor=(0.45, 0.85))
    fig.savefig(out / "journal_bearing.png", dpi=120)
    plt.close(fig)


def plot_ring(engine, out):
    try:
        from jaxengine.physics.tribology.ring import ring_hydro_load
    except ImportError as err:
        print(f"ring plot skipped: {err}")
        return
    r = engine.ring
    h = jnp.geomspace(0.2e-6, 20e-6, 200)
    circ = np.pi * engine.geometry.bore
    fig, ax = plt.subplots()
    for sq, style in ((0.0, "-"), (-1e-3, "--"), (1e-3, ":")):
        w = ring_hydro_load(ETA, 5.0, sq, h, r.crown_radius, circ)
        ax.loglog(h * 1e6, w, style, label=f"U = 5 m/s, dh/dt = {sq * 1e3:+.0f} mm/s")
    w0 = ring_hydro_load(ETA, 0.0, -1e-3, h, r.crown_radius, circ)
    ax.loglog(h * 1e6, w0, "-.", label="U = 0, dh/dt = -1 mm/s (pure squeeze)")
    ax.loglog(
        h * 1e6,
        2.448 * ETA * 5.0 * r.crown_radius / h * circ,
        "k",
        lw=0.6,
        label="2.448 eta U R / h (pure sliding check)",
    )
    ax.set_xlabel("minimum film h_m [um]")
    ax.set_ylabel("hydrodynamic ring load [N]")
    ax.legend(fontsize=8)
    ax.set_title("Compression ring load")
    fig.savefig(out / "ring_load.png", dpi=120)
    plt.close(fig)


def plot_skirt(engine, out):
    sk = engine.skirt
    cases = [
        ("wedge: x = 30 um, tilt = 1 mrad, v_p = -5 m/s", (1.0, ETA, -5.0, 30e-6, 1e-3, 0.0, 0.0)),
        ("squeeze: x = 20 um, dx/dt = 20 mm/s", (1.0, ETA, 0.0, 20e-6, 0.0, 0.02, 0.0)),
        ("wedge + squeeze, v_p = +6 m/s", (1.0, ETA, 6.0, 25e-6, -8e-4, 0.015, 0.5)),
    ]
    fig, ax = plt.subplots()
    for label, args in cases:
        z, _, _, p, _ = skirt_pressure(*args, sk, n_grid=128)
        ax.plot(z * 1e3, p / 1e6, "--", lw=0.8, color="gray")
        ax.plot(z * 1e3, smooth_positive(p, 100.0)[0] / 1e6, label=label)
    ax.set_xlabel("z above the pin axis [mm]")
    ax.set_ylabel("pressure [MPa] (grey: before the cavitation clip)")
    ax.legend(fontsize=8)
    ax.set_title("Skirt film pressure, thrust side")
    fig.savefig(out / "skirt_pressure.png", dpi=120)
    plt.close(fig)


def plot_greenwood_tripp(out):
    lam = jnp.linspace(0.0, 4.0, 300)
    fig, ax = plt.subplots()
    ax.semilogy(lam, greenwood_tripp_F(2.5, lam), label="F_5/2 exact")
    ax.semilogy(lam, greenwood_tripp_F(2, lam), label="F_2 exact")
    # The common fit (Hu et al. 1994; Teodorescu et al.), valid only for lam < 4.
    ax.semilogy(lam, 4.4086e-5 * (4.0 - lam) ** 6.804, "--", label="F_5/2 power-law fit")
    ax.set_xlabel("film parameter lambda = h / sigma [-]")
    ax.set_ylabel("F_n(lambda) [-]")
    ax.set_ylim(1e-8, 1.0)
    ax.legend()
    ax.set_title("Greenwood-Tripp statistical integrals")
    fig.savefig(out / "greenwood_tripp.png", dpi=120)
    plt.close(fig)


def plot_stribeck(engine, out):
    s, su = engine.skirt, engine.surfaces
    sigma, area = s.roughness, 1e-4
    lam = jnp.linspace(0.2, 6.0, 300)
    load = 300.0  # N on 1 cm^2, a fixed normal load
    fig, ax = plt.subplots()
    for u in (0.5, 2.0, 8.0):
        w_a = asperity_load(lam, area, s.composite_modulus, su.eta_sigma_beta, su.sigma_over_beta)
        a_a = asperity_area(lam, area, su.eta_sigma_beta)
        w_a = jnp.minimum(w_a, load)
        for mode, style in (("smooth", "-"), ("seed", "--")):
            v, b = conjunction_friction(
                ETA,
                u,
                lam * sigma,
                area,
                a_a,
                w_a,
                su.eyring_stress,
                su.boundary_coefficient,
                mode=mode,
                lam=lam,
            )
            ax.semilogy(lam, (v + b) / load, style, label=f"U = {u} m/s, {mode}")
    ax.set_xlabel("film parameter lambda = h / sigma [-]")
    ax.set_ylabel("friction coefficient (viscous + boundary) / W [-]")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Stribeck-type friction, W = 300 N on 1 cm^2")
    fig.savefig(out / "stribeck.png", dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="experiments/results/tribology_laws/")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    engine = presets.ricardo_e6(calibrate=False)
    with jax.default_device(jax.devices("cpu")[0]):
        plot_journal(engine, out)
        plot_ring(engine, out)
        plot_skirt(engine, out)
        plot_greenwood_tripp(out)
        plot_stribeck(engine, out)
    print(f"wrote {sorted(p.name for p in out.glob('*.png'))} to {out}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
