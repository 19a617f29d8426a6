"""Figures of optim (the only matplotlib import in optim); each function writes one PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def history_figures(history: list[dict], folder) -> list[Path]:
    """optimise_history.png (objective, constraints, gradient norm against iteration) and
    design_trajectory.png (each variable, in its unit, against iteration)."""
    plt = _plt()
    folder = Path(folder)
    steps = [r["step"] for r in history]
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(steps, [r["objective"] for r in history], "o-")
    axes[0].set_ylabel("objective [J/cycle or Pa]")
    gkeys = [k for k in history[0] if k.startswith("g_")]
    for k in gkeys:
        axes[1].plot(steps, [r[k] for r in history], label=k[2:])
    axes[1].axhline(0.0, color="k", lw=0.8)
    axes[1].set_ylabel("constraint g [-] (feasible <= 0)")
    if gkeys:
        axes[1].legend(fontsize=7)
    axes[2].semilogy(steps, [max(r["grad_norm"], 1e-16) for r in history])
    axes[2].set_ylabel("projected gradient norm [-]")
    axes[2].set_xlabel("iteration")
    fig.tight_layout()
    a = folder / "optimise_history.png"
    fig.savefig(a, dpi=100)
    plt.close(fig)
    names = [k[len("x_") :] for k in history[0] if k.startswith("x_")]  # varied parameters
    vkeys = [k for k in history[0] if k.rsplit("_", 1)[0] in names]  # their display columns
    fig, axes = plt.subplots(len(vkeys), 1, figsize=(7, 2.2 * len(vkeys) + 0.5), sharex=True)
    for ax, k in zip(np.atleast_1d(axes), vkeys, strict=True):
        ax.plot(steps, [r[k] for r in history], "o-")
        ax.set_ylabel(k)
    np.atleast_1d(axes)[-1].set_xlabel("iteration")
    fig.tight_layout()
    b = folder / "design_trajectory.png"
    fig.savefig(b, dpi=100)
    plt.close(fig)
    return [a, b]


def sweep_figure(data: dict, labels, factors, folder, of: str = "loss_total") -> Path:
    """sweep.png: `of` against the swept parameter (1-D) or a map over the first two
    (2-D and more: the best member of each cell pair), best successful member marked;
    failed members marked with crosses."""
    plt = _plt()
    x = data["designs"] / np.asarray(factors)
    y = np.asarray(data[of])
    ok = np.asarray(data["ok"]) & np.asarray(data["done"])
    fig, ax = plt.subplots(figsize=(7, 5))
    if x.shape[1] == 1:
        order = np.argsort(x[:, 0])
        ax.plot(x[order, 0][ok[order]], y[order][ok[order]], "o-")
        ax.set_xlabel(labels[0])
        ax.set_ylabel(of)
        if ok.any():
            i = np.flatnonzero(ok)[np.argmin(y[ok])]
            ax.plot(x[i, 0], y[i], "r*", ms=16, label="best")
    else:
        sc = ax.scatter(x[ok, 0], x[ok, 1], c=y[ok], cmap="viridis")
        fig.colorbar(sc, ax=ax, label=of)
        if ok.sum() >= 3 and x.shape[1] == 2:
            ax.tricontourf(x[ok, 0], x[ok, 1], y[ok], levels=12, alpha=0.5)
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        if ok.any():
            i = np.flatnonzero(ok)[np.argmin(y[ok])]
            ax.plot(x[i, 0], x[i, 1], "r*", ms=16, label="best")
    if (~ok).any():
        ax.plot(
            x[~ok, 0],
            x[~ok, min(1, x.shape[1] - 1)] if x.shape[1] > 1 else np.zeros((~ok).sum()),
            "kx",
            label="failed",
        )
    ax.legend()
    fig.tight_layout()
    path = Path(folder) / "sweep.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def tornado(labels, sensitivities, of: str, folder) -> Path:
    """tornado.png: the normalised sensitivities of `of`, largest magnitude at the top."""
    plt = _plt()
    s = np.asarray(sensitivities)
    order = np.argsort(np.abs(s))
    fig, ax = plt.subplots(figsize=(7, 0.35 * len(s) + 1.5))
    colours = ["tab:red" if v > 0 else "tab:blue" for v in s[order]]
    ax.barh(np.arange(len(s)), s[order], color=colours)
    ax.set_yticks(np.arange(len(s)), [labels[i] for i in order])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel(f"d ln({of}) / d ln(p) [-]")
    fig.tight_layout()
    path = Path(folder) / "tornado.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
