"""Free-free modes of the elastic crankshaft and connecting rod: full FE vs Craig–Bampton.

Builds both components with their default (assumed) dimensions, reduces each to its
interface DOFs (crank: three main bearings, crankpin, flywheel; rod: big and small end)
plus the fixed-interface modes below a cut-off, prints the first elastic frequencies of the
full and reduced models, and draws the reduced model's first mode shapes (expanded to the
FE mesh, u = T q) as deformed beam lines.

    .venv/bin/python experiments/elastic_modes.py [--cutoff-hz 20000] [--modes 4]

Writes experiments/results/elastic_modes.png.
"""

from __future__ import annotations

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")

import jax  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxengine as je  # noqa: E402
import jaxengine.physics.elastic as el  # noqa: E402

RESULTS = pathlib.Path(__file__).parent / "results"


def reduce(component, cutoff_hz: float):
    """Craig–Bampton model with the fixed-interface modes below ``cutoff_hz``."""
    b = tuple(component.interface_dofs.tolist())
    n_modes = el.mode_count_below(component.stiffness, component.mass, b, cutoff_hz)
    return el.craig_bampton(component.stiffness, component.mass, b, n_modes)


def full_frequencies_hz(component):
    """Free-free frequencies of the full FE model [Hz] (JAX Cholesky-transformed eigh)."""
    w, _ = el.generalized_eigh(component.stiffness, component.mass)
    return np.asarray(el.frequencies_hz(w))


def mode_shapes(reduced, n_shapes: int):
    """First elastic mode shapes of the reduced model on the FE mesh, (n_shapes, n_dof)."""
    w, x = el.reduced_eigenvalues(reduced)
    u = np.asarray(reduced.transformation @ x[:, 6 : 6 + n_shapes]).T
    return np.asarray(el.frequencies_hz(w))[6 : 6 + n_shapes], u


def draw_mode(ax, component, shape, freq_hz: float, title: str) -> None:
    """Undeformed (grey) and deformed (colour) beam lines in mm, on a 3D axis."""
    nodes = np.asarray(component.nodes)
    disp = shape.reshape(-1, 6)[:, :3]
    size = np.ptp(nodes, axis=0).max()
    deformed = nodes + 0.12 * size * disp / np.abs(disp).max()
    for a, b in component.elements:
        for pts, style in ((nodes, dict(color="0.7", lw=1.0)), (deformed, dict(color="C0", lw=2))):
            seg = 1e3 * pts[[a, b]]
            ax.plot(seg[:, 2], seg[:, 0], seg[:, 1], **style)
    iface = 1e3 * nodes[list(component.interface_nodes)]
    ax.scatter(iface[:, 2], iface[:, 0], iface[:, 1], color="C3", s=12)
    ax.set_title(f"{title}\n{freq_hz:.0f} Hz", fontsize=9)
    ax.set_xlabel("z [mm]", fontsize=8)
    ax.set_ylabel("x [mm]", fontsize=8)
    ax.set_zlabel("y [mm]", fontsize=8)
    ax.tick_params(labelsize=6)
    lo, hi = 1e3 * nodes.min(axis=0), 1e3 * nodes.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.6 * (hi - lo).max()
    ax.set_xlim(centre[2] - half, centre[2] + half)
    ax.set_ylim(centre[0] - half, centre[0] + half)
    ax.set_zlim(centre[1] - half, centre[1] + half)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cutoff-hz", type=float, default=20e3, help="fixed-interface cut-off")
    parser.add_argument("--modes", type=int, default=4, help="mode shapes drawn per body")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "elastic_modes.png")
    args = parser.parse_args()

    bodies = {
        "crankshaft": jax.jit(el.crankshaft)(el.CrankshaftGeometry()),
        "conrod": jax.jit(el.conrod)(el.ConrodGeometry()),
    }
    fig = plt.figure(figsize=(3.2 * args.modes, 6.6))
    for row, (name, body) in enumerate(bodies.items()):
        red = reduce(body, args.cutoff_hz)
        full = full_frequencies_hz(body)
        cb = np.asarray(el.reduced_frequencies_hz(red))
        print(
            f"{name}: {body.stiffness.shape[0]} FE DOFs -> {red.n_boundary} interface + "
            f"{red.n_modes} modes (fixed-interface modes < {args.cutoff_hz:.0f} Hz); "
            f"mass {float(body.total_mass):.3f} kg"
        )
        print(f"  {'mode':>4} {'full [Hz]':>11} {'reduced [Hz]':>13} {'error [%]':>10}")
        for k in range(6, min(len(cb), 18)):
            print(f"  {k - 5:4d} {full[k]:11.1f} {cb[k]:13.1f} {100 * (cb[k] / full[k] - 1):10.4f}")
        freqs, shapes = mode_shapes(red, args.modes)
        for j in range(args.modes):
            ax = fig.add_subplot(2, args.modes, row * args.modes + j + 1, projection="3d")
            draw_mode(ax, body, shapes[j], freqs[j], f"{name} elastic mode {j + 1}")
    fig.suptitle("Free-free elastic modes, Craig–Bampton reduced (red dots: interface nodes)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    main()
