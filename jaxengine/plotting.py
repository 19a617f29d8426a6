"""Figures of one simulated cycle: the only matplotlib import in jaxengine.

Every function takes a `Result` (and the `Engine` it came from) and returns a matplotlib
`Figure` drawn on the Agg canvas (no pyplot state, no display needed), or None when the
channels it needs are not in the result. `write_figures` writes all that exist as PNG.
Channels are SI; the conversion to engineers' units happens here, with the unit in
every axis label. Titles name the figure of Perera, Theodossiades & Rahnejat 2010
("seed") that a plot reproduces, where there is one.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .design.units import BAR, MM, RPM, UM
from .physics import kinematics
from .result import engine_order_spectrum

__all__ = ["FIGURES", "overlay", "write_figures"]

_SEED = "Perera et al. 2010"
_STROKES = (("intake", -270.0), ("compression", -90.0), ("power", 90.0), ("exhaust", 270.0))
_DEAD_CENTRES = (-360.0, -180.0, 0.0, 180.0, 360.0)
_CONJUNCTIONS = ("ring", "skirt_thrust", "skirt_antithrust", "bearing1", "bearing2", "bearing3")


# ---------------------------------------------------------------- helpers


def _new(rows: int = 1, cols: int = 1, size=(8.0, 4.5), **kw):
    """A Figure on the Agg canvas and its axes (an array when rows * cols > 1)."""
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=True, **kw)
    return fig, axes


def _ch(result, name: str) -> np.ndarray:
    return np.asarray(result.channels[name], dtype=np.float64)


def _has(result, *names: str) -> bool:
    return all(n in result.channels for n in names)


def _angle(result) -> np.ndarray:
    return _ch(result, "crank_angle")


def _strokes(ax, names: bool = True) -> None:
    """Crank-angle axis from -360 to 360 deg with the dead centres and strokes marked."""
    ax.set_xlim(-360.0, 360.0)
    ax.set_xticks(np.arange(-360.0, 361.0, 90.0))
    ax.set_xlabel("Crank angle [deg] (0 = firing TDC)")
    for x in _DEAD_CENTRES:
        ax.axvline(x, color="0.8", lw=0.8, zorder=0)
    if names:
        for label, x in _STROKES:
            ax.text(
                x,
                1.01,
                label,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=8,
                color="0.4",
            )
    ax.grid(True, axis="y", color="0.92")


def _lines(ax, result, items, scale: float = 1.0) -> None:
    """Plot (channel, label) pairs that exist against crank angle, scaled by 1/scale."""
    theta = _angle(result)
    for name, label in items:
        if name in result.channels:
            ax.plot(theta, _ch(result, name) / scale, lw=1.2, label=label)
    if len(ax.get_lines()) > 1:
        ax.legend(fontsize=8)


def _twin(ax, result, left, right, left_scale, right_scale, left_label, right_label) -> None:
    """Two channels on twin y axes (left in C0, right in C1) with a joint legend."""
    theta = _angle(result)
    (a,) = ax.plot(theta, _ch(result, left[0]) / left_scale, color="C0", lw=1.2, label=left[1])
    ax.set_ylabel(left_label, color="C0")
    other = ax.twinx()
    (b,) = other.plot(
        theta, _ch(result, right[0]) / right_scale, color="C1", lw=1.2, label=right[1]
    )
    other.set_ylabel(right_label, color="C1")
    ax.legend(handles=[a, b], fontsize=8, loc="upper right")


def _line_figure(result, items, ylabel: str, title: str, scale: float = 1.0):
    """One axis of the (channel, label) pairs that exist against crank angle, or None."""
    present = [(n, label) for n, label in items if n in result.channels]
    if not present:
        return None
    fig, ax = _new()
    _lines(ax, result, present, scale)
    _strokes(ax)
    ax.set_ylabel(ylabel)
    ax.set_title(title, pad=14)
    return fig


# ---------------------------------------------------------------- foundation figures


def pressure(result, engine) -> Figure | None:
    """Cylinder pressure [bar] over the cycle."""
    if not _has(result, "gas_pressure"):
        return None
    fig, ax = _new()
    p = _ch(result, "gas_pressure") / BAR
    theta = _angle(result)
    ax.plot(theta, p, lw=1.4, label="cylinder pressure")
    k = int(np.argmax(p))
    ax.plot(
        theta[k], p[k], "o", ms=4, color="C3", label=f"peak {p[k]:.1f} bar at {theta[k]:.0f} deg"
    )
    ax.legend(fontsize=8)
    _strokes(ax)
    ax.set_ylabel("Pressure [bar]")
    ax.set_title("Cylinder pressure", pad=14)
    return fig


def pv_diagram(result, engine) -> Figure | None:
    """Pressure-volume diagram on log-log axes, one colour per stroke."""
    if not _has(result, "gas_pressure"):
        return None
    theta = _angle(result)
    volume = np.asarray(
        kinematics.cylinder_volume(
            np.deg2rad(theta), engine.geometry, engine.combustion.compression_ratio
        )
    )
    p = _ch(result, "gas_pressure") / BAR
    fig, ax = _new(size=(6.5, 5.0))
    for label, centre in _STROKES:
        sel = (theta >= centre - 90.0) & (theta <= centre + 90.0)
        ax.loglog(volume[sel] * 1e6, p[sel], lw=1.3, label=label)
    ax.set_xlabel("Cylinder volume [cm^3]")
    ax.set_ylabel("Pressure [bar]")
    ax.set_title("p-V diagram (log-log)")
    ax.grid(True, which="both", color="0.92")
    ax.legend(fontsize=8)
    return fig


def piston_kinematics(result, engine) -> Figure | None:
    """Piston pin position [mm], velocity [m/s] and acceleration [m/s^2]."""
    if not _has(result, "piston_position", "piston_velocity"):
        return None
    fig, axes = _new(3, 1, size=(8.0, 8.0), sharex=True)
    theta = _angle(result)
    v = _ch(result, "piston_velocity")
    axes[0].plot(theta, _ch(result, "piston_position") / MM, lw=1.2)
    axes[0].set_ylabel("Pin position [mm]")
    axes[1].plot(theta, v, lw=1.2)
    axes[1].set_ylabel("Velocity [m/s]")
    if _has(result, "time"):
        axes[2].plot(theta, np.gradient(v, _ch(result, "time")), lw=1.2)
        axes[2].set_ylabel("Acceleration [m/s^2]")
    for i, ax in enumerate(axes):
        _strokes(ax, names=i == 0)
    for ax in axes[:-1]:
        ax.set_xlabel("")
    axes[0].set_title("Piston kinematics (along the bore axis)", pad=14)
    return fig


def crank_speed(result, engine) -> Figure | None:
    """Crank speed [rpm] over the cycle, with the set speed."""
    fig = _line_figure(
        result, [("speed", "crank speed")], "Crank speed [rpm]", "Crank speed over the cycle", RPM
    )
    if fig is not None:
        ax = fig.axes[0]
        ax.axhline(
            float(engine.operating.speed) / RPM, color="C3", lw=0.8, ls="--", label="set speed"
        )
        ax.legend(fontsize=8)
    return fig


# ---------------------------------------------------------------- tribology figures


def flywheel_nodding(result, engine) -> Figure | None:
    """Flywheel nodding velocity and its engine-order spectrum (seed Figs 8 and 10)."""
    if not _has(result, "flywheel_nodding_velocity"):
        return None
    fig, (top, bottom) = _new(2, 1, size=(8.0, 7.0))
    _lines(top, result, [("flywheel_nodding_velocity", "nodding velocity")], scale=MM)
    _strokes(top)
    top.set_ylabel("Velocity [mm/s]")
    top.set_title(f"Flywheel nodding velocity (cf. {_SEED}, Fig. 8)", pad=14)
    orders, amp = engine_order_spectrum(_ch(result, "flywheel_nodding_velocity"), cycles=1)
    keep = np.asarray(orders) <= 10.0
    bottom.set_axisbelow(True)
    bottom.bar(np.asarray(orders)[keep], np.asarray(amp)[keep] / MM, width=0.2, color="C0")
    bottom.set_xticks(np.arange(0.0, 10.01, 0.5), minor=True)
    bottom.set_xticks(np.arange(0.0, 10.01, 1.0))
    bottom.set_xlim(0.0, 10.0)
    bottom.set_xlabel("Engine order [-] (multiples of crank speed; half orders: 4-stroke cycle)")
    bottom.set_ylabel("Amplitude [mm/s]")
    bottom.set_title(f"Spectrum of the nodding velocity (cf. {_SEED}, Fig. 10)")
    bottom.grid(True, which="both", axis="x", color="0.92")
    return fig


def bearing_radial_velocity(result, engine) -> Figure | None:
    """Radial velocity of the journal centre in each main bearing (seed Fig. 11)."""
    items = [(f"bearing{i}_radial_velocity", f"bearing {i}") for i in (1, 2, 3)]
    title = f"Main bearing radial centre velocity (cf. {_SEED}, Fig. 11)"
    return _line_figure(result, items, "Radial velocity [mm/s]", title, MM)


def bearing_friction(result, engine) -> Figure | None:
    """Friction coefficient of each main bearing (seed Fig. 12)."""
    items = [(f"bearing{i}_friction_coefficient", f"bearing {i}") for i in (1, 2, 3)]
    title = f"Main bearing friction coefficient (cf. {_SEED}, Fig. 12)"
    return _line_figure(result, items, "Friction coefficient [-]", title)


def skirt_thrust(result, engine) -> Figure | None:
    """Thrust-side skirt film and squeeze velocity, and its friction coefficient (Fig. 13)."""
    if not _has(result, "skirt_thrust_film", "skirt_thrust_squeeze_velocity"):
        return None
    coefficient = _has(result, "skirt_thrust_friction_coefficient")
    fig, axes = _new(2 if coefficient else 1, 1, size=(8.0, 7.5 if coefficient else 4.5))
    axes = np.atleast_1d(axes)
    _twin(
        axes[0],
        result,
        ("skirt_thrust_film", "film thickness"),
        ("skirt_thrust_squeeze_velocity", "squeeze velocity"),
        UM,
        MM,
        "Film thickness [um]",
        "Squeeze velocity [mm/s]",
    )
    _strokes(axes[0])
    axes[0].set_title(
        f"Skirt, thrust side: film and squeeze velocity (cf. {_SEED}, Fig. 13a)", pad=14
    )
    if coefficient:
        _lines(axes[1], result, [("skirt_thrust_friction_coefficient", "thrust side")])
        _strokes(axes[1], names=False)
        axes[1].set_ylabel("Friction coefficient [-]")
        axes[1].set_title(f"Skirt, thrust side: friction coefficient (cf. {_SEED}, Fig. 13b)")
    return fig


def ring_load(result, engine) -> Figure | None:
    """Ring reaction split into hydrodynamic and asperity parts (seed Fig. 15)."""
    if not _has(result, "ring_load_hydro", "ring_load_asperity"):
        return None
    fig, ax = _new()
    theta = _angle(result)
    hydro, asperity = _ch(result, "ring_load_hydro"), _ch(result, "ring_load_asperity")
    ax.plot(theta, hydro + asperity, lw=1.4, color="k", label="total")
    ax.plot(theta, hydro, lw=1.2, label="hydrodynamic")
    ax.plot(theta, asperity, lw=1.2, label="asperity")
    ax.legend(fontsize=8)
    _strokes(ax)
    ax.set_ylabel("Ring reaction [N]")
    ax.set_title(f"Ring-liner reaction (cf. {_SEED}, Fig. 15)", pad=14)
    return fig


def ring_film_friction(result, engine) -> Figure | None:
    """Ring minimum film thickness and friction force on twin axes (seed Fig. 16)."""
    if not _has(result, "ring_film", "ring_friction"):
        return None
    fig, ax = _new()
    _twin(
        ax,
        result,
        ("ring_film", "minimum film"),
        ("ring_friction", "friction"),
        UM,
        1.0,
        "Minimum film thickness [um]",
        "Friction force [N]",
    )
    _strokes(ax)
    ax.set_title(f"Ring-liner film and friction (cf. {_SEED}, Fig. 16)", pad=14)
    return fig


def ring_heat(result, engine) -> Figure | None:
    """Heat carried away from the ring conjunction by the oil and by the solids (Fig. 17)."""
    if not _has(result, "ring_heat_convection") and not _has(result, "ring_heat_conduction"):
        return None
    items = [
        ("ring_heat_convection", "convection (oil)"),
        ("ring_heat_conduction", "conduction (ring and liner)"),
        ("ring_power_loss", "friction power"),
    ]
    title = f"Ring conjunction heat flows (cf. {_SEED}, Fig. 17)"
    return _line_figure(result, items, "Heat flow [W]", title)


def power_losses(result, engine) -> Figure | None:
    """Friction power of every conjunction that reports one, over the cycle."""
    names = sorted(n for n in result.channels if n.endswith("_power_loss"))
    items = [(n, n.removesuffix("_power_loss").replace("_", " ")) for n in names]
    return _line_figure(result, items, "Power loss [W]", "Friction power loss per conjunction")


def energy_losses(result, engine) -> Figure | None:
    """Share of the friction energy per cycle taken by each conjunction (seed Fig. 18)."""
    losses = {k: float(result.losses[k]) for k in _CONJUNCTIONS if k in result.losses}
    total = sum(losses.values())
    if not losses or not total > 0.0:
        return None
    fig, ax = _new(size=(7.0, 4.5))
    names = list(losses)
    values = np.array([losses[k] for k in names])
    bars = ax.barh(names, values, color=[f"C{i}" for i in range(len(names))])
    for bar, v in zip(bars, values, strict=True):
        ax.text(
            bar.get_width(),
            bar.get_y() + bar.get_height() / 2,
            f" {100.0 * v / total:.1f} %",
            va="center",
            fontsize=8,
        )
    ax.invert_yaxis()
    ax.set_xlim(0.0, 1.15 * float(values.max()))  # room for the percentage labels
    ax.set_axisbelow(True)
    ax.set_xlabel("Energy loss [J per cycle]")
    ax.set_title(f"Energy loss per conjunction, total {total:.2f} J\n(cf. {_SEED}, Fig. 18)")
    ax.grid(True, axis="x", color="0.92")
    return fig


def piston_secondary(result, engine) -> Figure | None:
    """Piston lateral displacement [um] and tilt [mrad] (secondary motion)."""
    if not _has(result, "piston_lateral", "piston_tilt"):
        return None
    fig, ax = _new()
    _twin(
        ax,
        result,
        ("piston_lateral", "lateral (+ toward thrust side)"),
        ("piston_tilt", "tilt"),
        UM,
        1e-3,
        "Lateral displacement [um]",
        "Tilt [mrad]",
    )
    _strokes(ax)
    ax.set_title("Piston secondary motion", pad=14)
    return fig


def bearing_orbits(result, engine) -> Figure | None:
    """Journal centre orbits [um] inside the clearance circle of each main bearing."""
    ids = [i for i in (1, 2, 3) if _has(result, f"bearing{i}_x", f"bearing{i}_y")]
    if not ids:
        return None
    fig, axes = _new(1, len(ids), size=(4.0 * len(ids), 4.2))
    axes = np.atleast_1d(axes)
    c = float(np.max(np.asarray(engine.bearings.clearance))) / UM
    circle = np.linspace(0.0, 2.0 * math.pi, 200)
    for ax, i in zip(axes, ids, strict=True):
        ax.plot(c * np.cos(circle), c * np.sin(circle), color="0.6", lw=0.8, label="clearance")
        ax.plot(
            _ch(result, f"bearing{i}_x") / UM,
            _ch(result, f"bearing{i}_y") / UM,
            lw=1.2,
            label="journal centre",
        )
        ax.set_aspect("equal")
        ax.set_xlabel("x [um]")
        ax.set_ylabel("y [um]")
        ax.set_title(f"Bearing {i} orbit")
    axes[0].legend(fontsize=8)
    return fig


# ---------------------------------------------------------------- comparisons


def overlay(results, labels, panels, title: str, size=None) -> Figure:
    """Channels of several results against crank angle, one panel per entry (seed Figs 19-21).

    Args:
        results: `Result`s of the same grid (e.g. a baseline and a design change).
        labels: one legend label per result (line styles solid, dashed, dotted, ...).
        panels: (channel, y label with unit, scale, panel title) per panel; the channel is
            divided by scale.
        title: figure title.
        size: figure size in inches (default 8 wide, 1.2 + 3.1 per panel tall).

    Returns:
        A Figure with one panel per entry of `panels`, stacked, sharing the crank-angle axis.
    """
    styles = ("-", "--", ":", "-.")
    fig, axes = _new(len(panels), 1, size=size or (8.0, 1.2 + 3.1 * len(panels)), sharex=True)
    axes = np.atleast_1d(axes)
    for i, (ax, (name, ylabel, scale, panel_title)) in enumerate(zip(axes, panels, strict=True)):
        for k, (result, label) in enumerate(zip(results, labels, strict=True)):
            ax.plot(
                _angle(result),
                _ch(result, name) / scale,
                ls=styles[k % len(styles)],
                color=f"C{k}",
                lw=1.3,
                label=label,
            )
        _strokes(ax, names=i == 0)
        if i < len(axes) - 1:
            ax.set_xlabel("")
        ax.set_ylabel(ylabel)
        ax.set_title(panel_title, pad=14 if i == 0 else 6, fontsize=10)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def nodding_spectra(results, labels, max_order: float = 30.0) -> Figure:
    """Engine-order spectra of the flywheel nodding velocity of several results (rigid
    against elastic crank), log amplitude, the third order marked."""
    fig, ax = _new(1, 1, size=(8.0, 4.5))
    for k, (result, label) in enumerate(zip(results, labels, strict=True)):
        orders, amp = engine_order_spectrum(_ch(result, "flywheel_nodding_velocity"), cycles=1)
        orders, amp = np.asarray(orders), np.asarray(amp) / MM
        keep = (orders > 0.0) & (orders <= max_order)
        ax.semilogy(orders[keep], amp[keep], "o-", ms=2.5, lw=1.0, color=f"C{k}", label=label)
    ax.axvline(3.0, color="0.5", lw=0.8, ls="--")
    ax.text(3.1, 0.98, "3rd order", transform=ax.get_xaxis_transform(), va="top", fontsize=8)
    ax.set_xlim(0.0, max_order)
    ax.set_xlabel("Engine order [-] (multiples of crank speed; half orders: 4-stroke cycle)")
    ax.set_ylabel("Amplitude [mm/s]")
    ax.set_title("Spectrum of the flywheel nodding velocity: rigid and elastic crankshaft")
    ax.grid(True, which="both", color="0.92")
    ax.legend(fontsize=8)
    return fig


def crank_deflection(result, engine) -> Figure | None:
    """Elastic deflection of the crank's interface nodes against crank angle (elastic
    crank only): crankpin and main journals, x (lateral) and y (bore axis)."""
    if not _has(result, "crankpin_deflection_x"):
        return None
    fig, axes = _new(2, 1, size=(8.0, 7.0), sharex=True)
    for ax, axis in zip(axes, ("x", "y"), strict=True):
        items = [
            (f"{n}_deflection_{axis}", n)
            for n in ("crankpin", "bearing1", "bearing2", "bearing3", "flywheel")
        ] + [(f"crankpin_bending_{axis}", "throw")]
        _lines(ax, result, items, scale=1e-6)
        _strokes(ax, names=axis == "x")
        ax.set_ylabel(f"Deflection {axis} [um]")
    axes[0].set_xlabel("")
    axes[0].set_title(
        "Elastic deflection of the crankshaft (relative to its mean axes; 'throw': the "
        "crankpin from the journal 1-2 line)",
        pad=14,
        fontsize=10,
    )
    return fig


def rod_deflection(result, engine) -> Figure | None:
    """The elastic rod's chord stretch and largest bending deflection against crank angle
    (elastic rod only)."""
    if not _has(result, "rod_stretch"):
        return None
    fig, axes = _new(2, 1, size=(8.0, 6.0), sharex=True)
    _lines(axes[0], result, [("rod_stretch", "chord stretch (+: longer)")], scale=1e-6)
    _lines(axes[1], result, [("rod_bending_deflection", "largest lateral deflection")], scale=1e-6)
    for ax, label in zip(axes, ("Stretch [um]", "Bending [um]"), strict=True):
        _strokes(ax, names=ax is axes[0])
        ax.set_ylabel(label)
    axes[0].set_xlabel("")
    axes[0].set_title("Elastic connecting rod: stretch and pinned-pinned bending", pad=14)
    return fig


FIGURES: dict[str, Callable] = {
    "pressure": pressure,
    "pv_diagram": pv_diagram,
    "piston_kinematics": piston_kinematics,
    "crank_speed": crank_speed,
    "flywheel_nodding": flywheel_nodding,
    "bearing_radial_velocity": bearing_radial_velocity,
    "bearing_friction": bearing_friction,
    "skirt_thrust": skirt_thrust,
    "ring_load": ring_load,
    "ring_film_friction": ring_film_friction,
    "ring_heat": ring_heat,
    "power_losses": power_losses,
    "energy_losses": energy_losses,
    "piston_secondary": piston_secondary,
    "bearing_orbits": bearing_orbits,
    "crank_deflection": crank_deflection,
    "rod_deflection": rod_deflection,
}
"""File stem -> figure function `(result, engine) -> Figure | None`."""


def write_figures(result, engine, out_dir: str | os.PathLike, dpi: int = 120) -> list[Path]:
    """Write every figure whose channels exist in `result` as `out_dir/<name>.png`.

    Args:
        result: a `jaxengine.Result` (concrete).
        engine: the engine it was simulated from (for volumes, clearances, set speed).
        out_dir: an existing folder.
        dpi: resolution of the PNG files.

    Returns:
        The paths written, in `FIGURES` order.
    """
    written = []
    for name, make in FIGURES.items():
        fig = make(result, engine)
        if fig is None:
            continue
        path = Path(out_dir) / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        written.append(path)
    return written
