"""Regenerate the result figures of Perera, Theodossiades & Rahnejat 2010 and a report.

One run simulates the Ricardo E6 preset at its operating point (1800 rpm, 40 N m), the
same engine with its crank offset toward the thrust side, and the same engine with the
paper's elastic crankshaft and connecting rod (Craig-Bampton, `elastic_crank=True,
elastic_rod=True`) for the nodding figures; draws the counterpart of every result figure of
the paper (Figs 8, 10-13, 15-21) and writes REPORT.md: per figure our picture, what the
paper says about it, and whether and where the two agree, with every number computed here
from the simulation.

    .venv/bin/python experiments/reproduce_paper.py            # periodic orbits (~10 min)
    .venv/bin/python experiments/reproduce_paper.py --quick    # 2-cycle transients

Full mode writes experiments/results/paper/*.png and experiments/results/REPORT.md;
`--quick` writes to out/reproduce_quick/ (git-ignored) unless `--out` is given, so a quick
run never overwrites the committed report.
"""

from __future__ import annotations

import time

_T0 = time.perf_counter()  # wall time of the whole run, imports and compiles included

import argparse  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import find_peaks  # noqa: E402

import jaxengine as je  # noqa: E402
from jaxengine import plotting  # noqa: E402
from jaxengine.design.units import RPM  # noqa: E402
from jaxengine.physics.kinematics import CYCLE, displacement_volume  # noqa: E402
from jaxengine.physics.tribology.ring import ring_back_pressure  # noqa: E402

CONJUNCTIONS = ("ring", "skirt_thrust", "skirt_antithrust", "bearing1", "bearing2", "bearing3")
DEAD_CENTRES = (-360.0, -180.0, 0.0, 180.0)  # 360 is -360 of the next cycle
MID_STROKES = (-270.0, -90.0, 90.0, 270.0)
PAPER = "Perera et al. 2010"
MAX_SEPARATION = 5e-3  # m/s, the ring's separation-speed cap (tribology.ring_radial_balance)

# file stem -> (paper figure(s), short title)
FIGS = {
    "fig08_10_flywheel_nodding": ("8, 10", "flywheel nodding velocity and its spectrum"),
    "fig11_bearing_radial_velocity": ("11", "main-bearing radial centre velocity"),
    "fig12_bearing_friction": ("12", "main-bearing friction coefficient"),
    "fig13_skirt_thrust": ("13", "thrust-side skirt film, squeeze velocity, friction coeff."),
    "fig15_ring_load": ("15", "ring-liner reaction, hydrodynamic and asperity"),
    "fig16_ring_film_friction": ("16", "ring film and friction"),
    "fig17_ring_heat": ("17", "ring conjunction heat flows"),
    "fig18_energy_losses": ("18", "energy loss per conjunction"),
    "fig19_skirt_friction_offset": ("19", "skirt friction with and without crank offset"),
    "fig20_skirt_squeeze_roll_offset": ("20", "skirt squeeze-roll ratio with/without offset"),
    "fig21_bearing_torque_offset": ("21", "main-bearing friction torque with/without offset"),
}


# ---------------------------------------------------------------- helpers


def _channels(result) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, dtype=np.float64) for k, v in result.channels.items()}


def _losses(result) -> dict[str, float]:
    """Friction per conjunction and the energy balance's other terms, J per cycle."""
    return {k: float(v) for k, v in {**result.losses, **result.energy}.items()}


def _distance(theta, centre) -> np.ndarray:
    """Crank-angle distance [deg] on the 720 deg cycle."""
    return np.abs((np.asarray(theta) - centre + 360.0) % 720.0 - 360.0)


def _near(theta, centre, half) -> np.ndarray:
    return _distance(theta, centre) <= half


def _nearest_dead_centre(angle) -> tuple[float, float]:
    d = [float(_distance(angle, c)) for c in DEAD_CENTRES]
    k = int(np.argmin(d))
    return DEAD_CENTRES[k], d[k]


def _stroke(theta, k) -> np.ndarray:
    """Mask of stroke k (0 intake, 1 compression, 2 power, 3 exhaust)."""
    lo = -360.0 + 180.0 * k
    return (theta >= lo) & (theta < lo + 180.0)


def _circular_peaks(signal, prominence) -> np.ndarray:
    """Indices of the peaks of a periodic signal (wrap-around handled)."""
    n = signal.size
    idx, _ = find_peaks(np.concatenate([signal, signal, signal]), prominence=prominence)
    return np.sort(idx[(idx >= n) & (idx < 2 * n)] - n)


def _pct(new, old) -> float:
    return 100.0 * (new / old - 1.0)


def _spans(ax, theta, mask, **kw) -> None:
    """Shade the crank-angle intervals where mask holds (one legend entry)."""
    step = float(theta[1] - theta[0])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    label = kw.pop("label", None)
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(theta[a] - step / 2, theta[b - 1] + step / 2, label=label, **kw)
        label = None


def _save(fig, out: Path, stem: str, dpi: int) -> str:
    path = out / f"{stem}.png"
    fig.savefig(path, dpi=dpi)
    return f"{out.name}/{path.name}"


# ---------------------------------------------------------------- figures


def _nodding_figure(elastic, base, engine):
    """Figs 8 and 10 of the elastic model (the paper's), the rigid model's trace and
    spectrum beside it in grey."""
    fig = plotting.flywheel_nodding(elastic, engine)
    top, bottom = fig.axes[0], fig.axes[1]
    top.lines[0].set_label("elastic crank and rod (the paper's model)")
    c = _channels(base)
    top.plot(
        c["crank_angle"],
        1e3 * c["flywheel_nodding_velocity"],
        color="0.55",
        lw=0.9,
        label="rigid crank and rod",
        zorder=1,
    )
    top.legend(fontsize=8, loc="lower left")
    orders, amp = (np.asarray(a) for a in je.engine_order_spectrum(c["flywheel_nodding_velocity"]))
    keep = orders <= 10.0
    bottom.containers[0].set_label("elastic")
    bottom.bar(orders[keep] + 0.2, 1e3 * amp[keep], width=0.2, color="0.6", label="rigid")
    bottom.legend(fontsize=8)
    return fig


def draw(base, offset, elastic, engine, offset_mm: float, out: Path, dpi: int) -> dict[str, str]:
    """Write the PNGs; returns file stem -> link relative to the report."""
    out.mkdir(parents=True, exist_ok=True)
    c = _channels(base)
    theta = c["crank_angle"]
    links = {}

    fig = _nodding_figure(elastic, base, engine)
    links["fig08_10_flywheel_nodding"] = _save(fig, out, "fig08_10_flywheel_nodding", dpi)
    fig = plotting.bearing_radial_velocity(base, engine)
    links["fig11_bearing_radial_velocity"] = _save(fig, out, "fig11_bearing_radial_velocity", dpi)

    fig = plotting.bearing_friction(base, engine)
    ax = fig.axes[0]
    notes = []
    for b in (1, 2, 3):
        mu, load = c[f"bearing{b}_friction_coefficient"], c[f"bearing{b}_load"]
        k = int(np.argmax(mu))
        if mu[k] > 0.1:
            notes.append(
                f"bearing {b} off scale: {mu[k]:.2f} at {theta[k]:.0f} deg, "
                f"where its load falls to {load[k]:.0f} N"
            )
    if notes:
        ax.set_ylim(0.0, 0.1)
        ax.legend(fontsize=8, loc="upper right")
        ax.text(
            0.01,
            0.97,
            "coefficient = |friction torque| / (journal radius x load)\n" + "\n".join(notes),
            transform=ax.transAxes,
            va="top",
            fontsize=8,
            bbox=dict(fc="white", ec="0.7"),
        )
    links["fig12_bearing_friction"] = _save(fig, out, "fig12_bearing_friction", dpi)

    fig = plotting.skirt_thrust(base, engine)
    _spans(
        fig.axes[1],
        theta,
        c["skirt_thrust_load"] < 50.0,
        color="0.9",
        zorder=0,
        label="thrust side carries < 50 N\n(coefficient = |F| / max(W, 10 N))",
    )
    fig.axes[1].legend(fontsize=8, loc="upper right")
    links["fig13_skirt_thrust"] = _save(fig, out, "fig13_skirt_thrust", dpi)

    for stem, make in (
        ("fig15_ring_load", plotting.ring_load),
        ("fig16_ring_film_friction", plotting.ring_film_friction),
        ("fig17_ring_heat", plotting.ring_heat),
        ("fig18_energy_losses", plotting.energy_losses),
    ):
        links[stem] = _save(make(base, engine), out, stem, dpi)

    pair, labels = (base, offset), ("in line (0 mm)", f"crank offset {offset_mm:g} mm")
    fig = plotting.overlay(
        pair,
        labels,
        [
            ("skirt_thrust_power_loss", "Power loss [W]", 1.0, "(a) thrust side: power loss"),
            ("skirt_antithrust_power_loss", "Power loss [W]", 1.0, "(b) anti-thrust side"),
            ("skirt_thrust_friction", "Friction force [N]", 1.0, "(a) thrust side: friction"),
            ("skirt_antithrust_friction", "Friction force [N]", 1.0, "(b) anti-thrust side"),
        ],
        f"Piston skirt friction with and without crank offset (cf. {PAPER}, Fig. 19)",
    )
    links["fig19_skirt_friction_offset"] = _save(fig, out, "fig19_skirt_friction_offset", dpi)
    fig = plotting.overlay(
        pair,
        labels,
        [
            ("skirt_thrust_squeeze_roll", "w*_s [-]", 1.0, "(a) thrust side"),
            ("skirt_antithrust_squeeze_roll", "w*_s [-]", 1.0, "(b) anti-thrust side"),
        ],
        "Skirt squeeze-roll ratio w*_s = (dh/dt) / |U| (< 0: film closing)\n"
        f"with and without crank offset (cf. {PAPER}, Fig. 20)",
    )
    away = ~np.any([_near(theta, d, 10.0) for d in DEAD_CENTRES], axis=0)
    for ax, side in zip(fig.axes, ("thrust", "antithrust"), strict=True):
        ws = [np.asarray(r.channels[f"skirt_{side}_squeeze_roll"]) for r in pair]
        lim = 1.15 * max(float(np.abs(ws[0]).max()), *(float(np.abs(w[away]).max()) for w in ws))
        if max(float(np.abs(w).max()) for w in ws) > lim:
            ax.set_ylim(-lim, lim)
            ax.text(
                0.01,
                0.96,
                "clipped at the dead centres (U -> 0): |w*_s| up to "
                + ", ".join(
                    f"{np.abs(w).max():.3f} ({lab})" for w, lab in zip(ws, labels, strict=True)
                ),
                transform=ax.transAxes,
                va="top",
                fontsize=8,
                bbox=dict(fc="white", ec="0.7"),
            )
    links["fig20_skirt_squeeze_roll_offset"] = _save(
        fig, out, "fig20_skirt_squeeze_roll_offset", dpi
    )
    fig = plotting.overlay(
        pair,
        labels,
        [
            (f"bearing{b}_friction_torque", "Friction torque [N m]", 1.0, f"bearing {b}")
            for b in (1, 2, 3)
        ],
        f"Main-bearing friction torque with and without crank offset (cf. {PAPER}, Fig. 21)",
    )
    links["fig21_bearing_torque_offset"] = _save(fig, out, "fig21_bearing_torque_offset", dpi)
    return links


# ---------------------------------------------------------------- checks


def _orders(velocity) -> dict[float, float]:
    """Engine order -> amplitude [mm/s] of a nodding velocity [m/s], orders 0..30."""
    orders, amp = (np.asarray(a) for a in je.engine_order_spectrum(1e3 * velocity))
    return {float(o): float(a) for o, a in zip(orders, amp, strict=True) if o <= 30.0}


def checks(base, offset, elastic, engine) -> dict[str, dict]:
    """Per figure: 'ours' (text with numbers), 'verdict' (agrees / partly / differs / ...).
    Figs 8 and 10 are read from `elastic` (the paper's elastic crank and rod), the rest
    from the rigid `base` and `offset`."""
    c, co = _channels(base), _channels(offset)
    theta = c["crank_angle"]
    step = float(theta[1] - theta[0])
    L, Lo = _losses(base), _losses(offset)
    out = {}

    # Figs 8 and 10: nodding velocity and its engine orders
    ce = _channels(elastic)
    v, v_rigid = 1e3 * ce["flywheel_nodding_velocity"], 1e3 * c["flywheel_nodding_velocity"]
    spectrum, spectrum_rigid = (
        _orders(ce["flywheel_nodding_velocity"]),
        _orders(c["flywheel_nodding_velocity"]),
    )
    amp_at = {o: a for o, a in spectrum.items() if o <= 5.0}
    top = max(amp_at.values())
    halves = {o: a for o, a in amp_at.items() if o % 1.0 == 0.5}
    listed = ", ".join(f"{o:g}: {a:.2f}" for o, a in amp_at.items() if o > 0)
    strong_halves = [o for o, a in halves.items() if a >= 0.1 * top]

    def band(lo, hi, amps):
        return float(np.sqrt(sum(a**2 for o, a in amps.items() if lo < o <= hi)))

    low, high = band(0.0, 3.0, spectrum), band(3.0, 30.0, spectrum)
    low_r, high_r = band(0.0, 3.0, spectrum_rigid), band(3.0, 30.0, spectrum_rigid)

    def rms(x):
        return float(np.sqrt(np.mean(x**2)))

    out["8"] = dict(
        ours=f"Elastic crank and rod: nodding velocity {v.min():.1f} to {v.max():.1f} mm/s "
        f"(RMS {rms(v):.1f} mm/s); largest excursions at {theta[np.argmin(v)]:.0f} and "
        f"{theta[np.argmax(v)]:.0f} deg. Rigid bodies: {v_rigid.min():.1f} to "
        f"{v_rigid.max():.1f} mm/s (RMS {rms(v_rigid):.1f} mm/s). The trace repeats only over "
        "the full 720 deg cycle.",
        verdict="qualitative only: the paper gives no amplitude in its text and its measured "
        "trace (Fig 7) is not available here as numbers",
    )
    out["10"] = dict(
        ours=f"Elastic crank and rod, amplitude by engine order [mm/s] ({listed}). Half "
        f"orders at or above 10 % of the largest line ({top:.2f} mm/s at order "
        f"{max(amp_at, key=amp_at.get):g}): {', '.join(f'{o:g}' for o in strong_halves)}. "
        f"RMS of the lines up to order 3 {low:.2f} mm/s (rigid {low_r:.2f}), orders 3-30 "
        f"{high:.3f} mm/s (rigid {high_r:.3f}): the flexibility changes the content above "
        f"the third order by {_pct(high, high_r):+.0f} % and below it by "
        f"{_pct(low, low_r):+.1f} %.",
        verdict=(
            "agrees: half-order (four-stroke) lines are present"
            if 0.5 in strong_halves and 1.5 in strong_halves
            else "differs: the half-order lines are weak"
        ),
    )

    # Fig 11: squeeze peaks every 180 deg
    lines, hits, total = [], 0, 0
    for b in (1, 2, 3):
        vr = np.abs(c[f"bearing{b}_radial_velocity"]) * 1e3
        peaks = _circular_peaks(vr, prominence=0.3 * vr.max())
        parts = []
        for k in peaks:
            dc, d = _nearest_dead_centre(theta[k])
            hits += d <= 30.0
            total += 1
            parts.append(f"{vr[k]:.1f} mm/s at {theta[k]:.0f} deg ({d:.0f} deg from {dc:.0f})")
        lines.append(f"bearing {b}: " + "; ".join(parts))
    out["11"] = dict(
        ours="Peaks of |radial velocity| (prominence >= 30 % of the bearing's largest): "
        + " | ".join(lines)
        + f". {hits} of {total} peaks lie within 30 deg of a dead centre.",
        verdict=(
            "agrees"
            if hits == total
            else "partly: squeeze peaks at or near the dead centres, but not every peak is at "
            "one and the spacing is not a regular 180 deg"
            if hits >= total / 2
            else "differs: most squeeze peaks are away from the dead centres"
        ),
    )

    # Fig 12: coefficient low before the peak load (squeeze), friction rising after it
    lines, ok = [], 0
    win = int(round(30.0 / step))
    for b in (1, 2, 3):
        mu, load = c[f"bearing{b}_friction_coefficient"], c[f"bearing{b}_load"]
        torque = np.abs(c[f"bearing{b}_friction_torque"])
        k = int(np.argmax(load))
        around = np.arange(k - win, k + win + 1) % theta.size
        k_mu = around[np.argmin(mu[around])]
        lead = float((theta[k] - theta[k_mu] + 360.0) % 720.0 - 360.0)
        t_after = float(torque[(k + win) % theta.size])
        ok += lead > 0.0 and t_after > torque[k]
        lines.append(
            f"bearing {b}: peak load {load[k] / 1e3:.2f} kN at {theta[k]:.0f} deg; lowest "
            f"coefficient {mu[k_mu]:.4f} at {theta[k_mu]:.0f} deg ({lead:+.0f} deg before the "
            f"peak); |friction torque| {torque[k]:.3f} N m at the peak, {t_after:.3f} N m "
            "30 deg later"
        )
    out["12"] = dict(
        ours="; ".join(lines) + ".",
        verdict=(
            "agrees: the coefficient is lowest just before the peak load and the friction "
            "torque rises past it"
            if ok == 3
            else f"partly ({ok} of 3 bearings)"
            if ok
            else "differs: the coefficient is not lowest before the peak load"
        ),
    )

    # Fig 13: thrust-side skirt
    sq, film = c["skirt_thrust_squeeze_velocity"] * 1e3, c["skirt_thrust_film"] * 1e6
    mu, load = c["skirt_thrust_friction_coefficient"], c["skirt_thrust_load"]
    power = (theta >= 0.0) & (theta <= 60.0)
    k_sq = np.flatnonzero(power)[np.argmax(np.abs(sq[power]))]
    k_glob = int(np.argmax(np.abs(sq)))
    loaded = (load > 100.0) & np.all([~_near(theta, d, 5.0) for d in DEAD_CENTRES], axis=0)
    k_mu = np.flatnonzero(loaded)[np.argmin(mu[loaded])]
    suction = _stroke(theta, 0)
    k_film = np.flatnonzero(suction)[np.argmax(film[suction])]
    k_open = int(np.argmax(sq))
    asperity = max(c["skirt_thrust_asperity_load"].max(), c["skirt_antithrust_asperity_load"].max())
    film_ok = 60.0 <= film[k_film] <= 80.0
    film_close = 50.0 <= film[k_film] <= 90.0
    out["13"] = dict(
        ours=f"(a) Largest squeeze velocity in the first 60 deg of the power stroke "
        f"{sq[k_sq]:.1f} mm/s at {theta[k_sq]:.0f} deg (cycle's largest |squeeze| "
        f"{abs(sq[k_glob]):.1f} mm/s at {theta[k_glob]:.0f} deg). Fastest opening "
        f"{sq[k_open]:.1f} mm/s at {theta[k_open]:.0f} deg. Film at the start of suction "
        f"{film[0]:.1f} um (-360 deg), opening to {film[k_film]:.1f} um at "
        f"{theta[k_film]:.0f} deg (cycle range {film.min():.1f}-{film.max():.1f} um). "
        f"(b) Lowest coefficient where the thrust side carries > 100 N (dead centres +-5 "
        f"deg excluded): {mu[k_mu]:.4f} at {theta[k_mu]:.0f} deg. Largest skirt asperity "
        f"load {asperity:.1e} N (fully hydrodynamic).",
        verdict=(
            ("agrees" if 0.0 < theta[k_sq] <= 30.0 else "differs")
            + " on the squeeze peak after firing TDC; "
            + ("agrees" if 0.0 <= theta[k_mu] <= 60.0 else "differs")
            + " on the lowest coefficient just after firing TDC; "
            + ("agrees" if -360.0 <= theta[k_open] <= -270.0 else "differs")
            + " on the fastest separation at the start of suction; film opening "
            + ("agrees with" if film_ok else "is close to" if film_close else "differs from")
            + " the paper's 60-80 um"
        ),
    )

    # Fig 15: ring reaction
    total = c["ring_load_hydro"] + c["ring_load_asperity"]
    ring = engine.ring
    tension = float(ring.elastic_pressure * ring.face_width * np.pi * engine.geometry.bore)
    means = [float(total[_stroke(theta, k)].mean()) for k in range(4)]
    tdc = _near(theta, 0.0, 10.0)
    spread = [
        (
            float(total[_stroke(theta, k) & ~tdc].min()),
            float(total[_stroke(theta, k) & ~tdc].max()),
        )
        for k in (0, 2)
    ]
    k_peak = int(np.argmax(total))
    share_tdc = float(c["ring_load_asperity"][tdc].max() / total[tdc].max())
    p_behind = np.asarray(
        ring_back_pressure(
            c["gas_pressure"], engine.combustion.crankcase_pressure, c["piston_velocity"]
        )
    )
    applied = tension + (p_behind - float(engine.combustion.crankcase_pressure)) * float(
        ring.face_width * np.pi * engine.geometry.bore
    )
    excess = total - applied
    capped = c["ring_squeeze_velocity"] >= 0.9 * MAX_SEPARATION
    down = _stroke(theta, 0) | _stroke(theta, 2)
    excess_note = (
        f" On the down-strokes the film opens at >= 90 % of the ring's separation-speed cap "
        f"({MAX_SEPARATION * 1e3:.0f} mm/s) over {100 * capped[down].mean():.0f} % of the "
        f"time; there the reaction exceeds the applied load (tension + back pressure) by up "
        f"to {excess[down & capped].max():.0f} N, elsewhere on the down-strokes by at most "
        f"{np.abs(excess[down & ~capped & ~tdc]).max():.1f} N."
        if (down & capped).any() and (down & ~capped & ~tdc).any()
        else ""
    )
    out["15"] = dict(
        ours=f"Mean reaction per stroke: intake {means[0]:.0f} N, compression {means[1]:.0f} N, "
        f"power {means[2]:.0f} N, exhaust {means[3]:.0f} N; ring tension alone "
        f"{tension:.0f} N. Range in intake {spread[0][0]:.0f}-{spread[0][1]:.0f} N, in power "
        f"{spread[1][0]:.0f}-{spread[1][1]:.0f} N (outside +-10 deg of firing TDC). Peak {total[k_peak]:.0f} N at "
        f"{theta[k_peak]:.0f} deg; within +-10 deg of firing TDC the asperities carry up to "
        f"{100 * share_tdc:.0f} % of the peak reaction, elsewhere "
        f"{c['ring_load_asperity'][~tdc].max():.1f} N at most." + excess_note,
        verdict="; ".join(
            [
                ("agrees" if means[1] > max(means[0], means[2]) else "differs")
                + " that compression carries a higher reaction",
                ("agrees" if means[3] > max(means[0], means[2]) else "differs")
                + " for the exhaust stroke (our exhaust back pressure is only "
                f"{(float(engine.combustion.exhaust_pressure) - float(engine.combustion.crankcase_pressure)) / 1e5:.2f} bar above the crankcase)",
                ("agrees" if share_tdc > 0.1 else "differs")
                + " on the asperity share near firing TDC",
                ("agrees" if max(spread[0][1], spread[1][1]) < 1.2 * tension else "differs")
                + " on a near-constant reaction on the down-strokes",
            ]
        ),
    )

    # Fig 16: ring film and friction at the reversals
    h, f = c["ring_film"] * 1e6, np.abs(c["ring_friction"])
    lam = c["ring_film"] / float(ring.roughness)
    lines, at_reversal, f_up = [], 0, 0
    f_mid = max(float(f[_near(theta, m, 30.0)].max()) for m in MID_STROKES)
    for dc in DEAD_CENTRES:
        w = _near(theta, dc, 30.0)
        kh = np.flatnonzero(w)[np.argmin(h[w])]
        kf = np.flatnonzero(w)[np.argmax(f[w])]
        side = h[_near(theta, dc, 90.0)].max()
        at_reversal += h[kh] < 0.5 * side
        f_up += f[kf] > f_mid
        lines.append(
            f"{dc:.0f} deg: film {h[kh]:.2f} um at {theta[kh]:.0f} deg, |F| {f[kf]:.1f} N "
            f"at {theta[kf]:.0f} deg"
        )
    kh, kf = int(np.argmin(h)), int(np.argmax(f))
    mixed = theta[lam < 3.0]
    band = f"{mixed.min():.0f} to {mixed.max():.0f} deg" if mixed.size else "nowhere"
    out["16"] = dict(
        ours="Near each dead centre (+-30 deg): "
        + "; ".join(lines)
        + f". Largest mid-stroke |F| {f_mid:.1f} N. Thinnest film {h[kh]:.2f} um at "
        f"{theta[kh]:.0f} deg, largest |friction| {f[kf]:.1f} N at {theta[kf]:.0f} deg; "
        f"lambda = h/sigma_ring < 3 {band}.",
        verdict=(
            ("agrees" if at_reversal == 4 else f"partly ({at_reversal} of 4 reversals)")
            + " that the film is smallest at the reversals; "
            + (
                "agrees"
                if _distance(theta[kh], 0) <= 10 and _distance(theta[kf], 0) <= 10
                else "differs"
            )
            + " that it is thinnest and friction largest at firing TDC; friction rises above "
            f"its mid-stroke level at {f_up} of 4 reversals (the paper: at all)"
        ),
    )

    # Fig 17: heat flows
    conv, cond = c["ring_heat_convection"], c["ring_heat_conduction"]
    mid = np.any([_near(theta, m, 30.0) for m in MID_STROKES], axis=0)
    dead = np.any([_near(theta, d, 10.0) for d in DEAD_CENTRES], axis=0)
    s_mid = float(conv[mid].sum() / (conv[mid] + cond[mid]).sum())
    s_dead = float(conv[dead].sum() / (conv[dead] + cond[dead]).sum())
    out["17"] = dict(
        ours=f"Convection's share of the heat removed: {100 * s_mid:.0f} % at mid-stroke "
        f"(+-30 deg), {100 * s_dead:.0f} % near the dead centres (+-10 deg). Peak convection "
        f"{conv.max():.1f} W, peak conduction {cond.max():.1f} W at "
        f"{theta[np.argmax(cond)]:.0f} deg.",
        verdict=(
            "agrees: convection dominates mid-stroke, conduction near the dead centres"
            if s_mid > 0.5 > s_dead
            else "partly: convection dominates mid-stroke and loses share at the dead "
            "centres, but conduction does not dominate there on average"
            if s_mid > s_dead
            else "differs"
        ),
    )

    # Fig 18: energy shares
    total_f = sum(L[k] for k in CONJUNCTIONS)
    shares = {k: 100.0 * L[k] / total_f for k in CONJUNCTIONS}
    bearings = shares["bearing1"] + shares["bearing2"] + shares["bearing3"]
    skirt = shares["skirt_thrust"] + shares["skirt_antithrust"]
    out["18"] = dict(
        ours=f"Of {total_f:.2f} J/cycle: main bearings {bearings:.1f} %, skirt {skirt:.1f} % "
        f"(thrust {shares['skirt_thrust']:.1f} %, anti-thrust "
        f"{shares['skirt_antithrust']:.1f} %), compression ring {shares['ring']:.1f} %.",
        verdict="qualitative only: the paper's percentages are in its figure, not its text",
    )

    # Figs 19-21: the crank offset
    def change(key):
        return _pct(Lo[key], L[key])

    d_thrust, d_anti = change("skirt_thrust"), change("skirt_antithrust")
    skirt_b = L["skirt_thrust"] + L["skirt_antithrust"]
    skirt_o = Lo["skirt_thrust"] + Lo["skirt_antithrust"]
    d_skirt = _pct(skirt_o, skirt_b)
    brg_b = sum(L[f"bearing{b}"] for b in (1, 2, 3))
    brg_o = sum(Lo[f"bearing{b}"] for b in (1, 2, 3))
    d_brg = _pct(brg_o, brg_b)
    pw = _stroke(theta, 2)
    fmax = {
        side: (
            float(np.abs(c[f"skirt_{side}_friction"][pw]).max()),
            float(np.abs(co[f"skirt_{side}_friction"][pw]).max()),
        )
        for side in ("thrust", "antithrust")
    }

    def close(ours, paper):
        """Agreement of a percentage change with the paper's (within 25 % or 1 point)."""
        if np.sign(ours) != np.sign(paper):
            return "differs in sign"
        if abs(ours - paper) <= max(1.0, 0.25 * abs(paper)):
            return "agrees"
        return f"same direction, {abs(ours / paper):.1f} x the paper's size"

    out["19"] = dict(
        ours=f"Skirt friction loss per cycle, thrust {L['skirt_thrust']:.4f} -> "
        f"{Lo['skirt_thrust']:.4f} J ({d_thrust:+.1f} %), anti-thrust "
        f"{L['skirt_antithrust']:.4f} -> {Lo['skirt_antithrust']:.4f} J ({d_anti:+.1f} %), "
        f"both {skirt_b:.4f} -> {skirt_o:.4f} J ({d_skirt:+.1f} %). Largest |friction| in "
        f"the power stroke: thrust {fmax['thrust'][0]:.2f} -> {fmax['thrust'][1]:.2f} N, "
        f"anti-thrust {fmax['antithrust'][0]:.2f} -> {fmax['antithrust'][1]:.2f} N.",
        verdict=f"thrust {close(d_thrust, -10.0)} (paper -10 %); anti-thrust "
        f"{close(d_anti, 3.0)} (paper +3 %); total {close(d_skirt, -4.5)} (paper -4.5 %); "
        "power-stroke friction peak "
        + (
            "falls with offset on the thrust side, as in the paper"
            if fmax["thrust"][1] < fmax["thrust"][0]
            else "does not fall with offset on the thrust side"
        ),
    )
    away = ~np.any([_near(theta, d, 10.0) for d in DEAD_CENTRES], axis=0)
    pw_in = (theta > 10.0) & (theta < 170.0)
    w = {
        side: (c[f"skirt_{side}_squeeze_roll"], co[f"skirt_{side}_squeeze_roll"])
        for side in ("thrust", "antithrust")
    }
    mean_pw = {s: (float(a[pw_in].mean()), float(b[pw_in].mean())) for s, (a, b) in w.items()}
    closing = {
        s: (float(a[away & (a < 0)].sum() * step), float(b[away & (b < 0)].sum() * step))
        for s, (a, b) in w.items()
    }
    spikes = {s: (float(np.abs(a).max()), float(np.abs(b).max())) for s, (a, b) in w.items()}
    thrust_more = mean_pw["thrust"][1] < mean_pw["thrust"][0] < 0.0
    anti_more = mean_pw["antithrust"][1] > mean_pw["antithrust"][0] > 0.0
    out["20"] = dict(
        ours="Mean w*_s over the power stroke (10-170 deg): thrust "
        f"{mean_pw['thrust'][0]:.2e} -> {mean_pw['thrust'][1]:.2e}, anti-thrust "
        f"{mean_pw['antithrust'][0]:.2e} -> {mean_pw['antithrust'][1]:.2e}. Closing part "
        "(w*_s < 0) integrated over the cycle outside +-10 deg of the dead centres [deg]: "
        f"thrust {closing['thrust'][0]:.3f} -> {closing['thrust'][1]:.3f}, anti-thrust "
        f"{closing['antithrust'][0]:.3f} -> {closing['antithrust'][1]:.3f}. At the dead "
        f"centres, where U -> 0, |w*_s| reaches thrust {spikes['thrust'][0]:.3f} -> "
        f"{spikes['thrust'][1]:.3f}, anti-thrust {spikes['antithrust'][0]:.3f} -> "
        f"{spikes['antithrust'][1]:.3f} (the offset moves the side change of the piston to "
        "where it is nearly at rest).",
        verdict=(
            ("agrees" if thrust_more else "differs")
            + " that the offset strengthens the squeeze (w*_s < 0) on the thrust side and "
            + ("agrees" if anti_more else "differs")
            + " that it strengthens the separation (w*_s > 0) on the anti-thrust side, in the "
            "power stroke; the dead-centre spikes are larger with offset"
            + ("" if spikes["thrust"][1] > spikes["thrust"][0] else " (not here)")
        ),
    )
    lines, worst = [], 0.0
    for b in (1, 2, 3):
        t, to = c[f"bearing{b}_friction_torque"], co[f"bearing{b}_friction_torque"]
        rel = float(np.abs(to - t).max() / np.abs(t).mean())
        worst = max(worst, rel)
        lines.append(
            f"bearing {b} {L[f'bearing{b}']:.4f} -> {Lo[f'bearing{b}']:.4f} J "
            f"({change(f'bearing{b}'):+.2f} %), torque differs by at most "
            f"{100 * rel:.1f} % of its mean"
        )
    out["21"] = dict(
        ours="; ".join(lines) + f"; all three {brg_b:.4f} -> {brg_o:.4f} J ({d_brg:+.2f} %).",
        verdict=(
            "agrees: bearing friction ~unchanged"
            if abs(d_brg) < 1.0
            else "differs: bearing friction changes by more than 1 %"
        ),
    )
    out["offset"] = dict(
        thrust=d_thrust, antithrust=d_anti, skirt=d_skirt, bearings=d_brg, ring=change("ring")
    )
    return out


# ---------------------------------------------------------------- report

PAPER_SAYS = {
    "8": "Computed flywheel-rim nodding velocity over the four-stroke cycle; it matches the "
    "laser-vibrometer measurement (Fig 7) well, the measured amplitude being a little larger, "
    "which the authors put down to the engine block's flexibility, absent from the model.",
    "10": "FFT of Fig 8 against engine order; it shares its spectral content with the "
    "measured spectrum (Fig 9), both showing the unbalanced single cylinder and the "
    "four-stroke (half-order) signature; above the third order the two differ because "
    "valve train, gears and pumps, and the big/small-end bearings as films, are not modelled.",
    "11": "Radial velocity of the main-bearing journal centre: the squeeze film dominates "
    "the bearing pressure at the dead centres, i.e. every 180 deg; after those peaks the "
    "surfaces separate and entrainment takes over.",
    "12": "Bearing friction coefficient over the cycle: squeeze-dominated, hence lower, "
    "just before the peak load; rising just after it as the surfaces part and more oil is "
    "entrained and sheared.",
    "13": "(a) Thrust-side skirt film and squeeze velocity: the largest squeeze velocity a "
    "few degrees after TDC in the power stroke; at the start of suction the separation is "
    "fastest and the thrust force almost vanishes, leaving a 60-80 um gap. (b) The friction "
    "coefficient is lowest past firing TDC (squeeze carries the load) and falls further at "
    "the start of suction; it stays low throughout, i.e. viscous shear, not asperities.",
    "15": "Ring-face reaction, asperity plus hydrodynamic: nearly constant (ring tension, "
    "crankcase pressure behind the ring) on the down-strokes (suction, power); larger on "
    "the up-strokes (compression, exhaust) where gas pressure acts behind the ring; near "
    "TDC the thin film puts a larger part of the load on the asperities.",
    "16": "Ring minimum film and friction: thick film and low friction mid-stroke; at every "
    "reversal the film thins, lubrication becomes mixed and friction rises, most at the "
    "firing TDC (compression to power).",
    "17": "Heat removed from the ring contact: convection by the oil dominates mid-stroke "
    "where the film is thick; at the dead centres, thin film and low entrainment, conduction "
    "into the solids becomes the more significant path.",
    "18": "Share of the friction energy of the modelled conjunctions (ring, skirt, main "
    "bearings) per cycle; other engine losses (valve train, big/small ends, pumps) are not "
    "in the model, so these shares are not the engine's.",
    "19": "Skirt friction, (a) thrust and (b) anti-thrust side, with and without crank "
    "offset toward the thrust side: hydrodynamic except near the dead centres; the largest "
    "friction is in the power stroke and falls with offset; over the cycle the offset cuts "
    "the skirt loss by 4.5 %: -10 % on the thrust side, +3 % on the anti-thrust side (offset "
    "value not stated).",
    "20": "Squeeze-roll ratio w*_s on the skirt with and without offset: the offset raises "
    "the squeeze action, closing (w*_s < 0, more load capacity) on the thrust side, "
    "separating (w*_s > 0, less capacity) on the anti-thrust side.",
    "21": "Main-bearing friction torque with and without offset: little change, because "
    "the bearing loads come from gas and inertia forces, next to which the piston friction "
    "that the offset changes is small.",
}

EXPLAIN = {
    "8": "The paper's trace comes from its elastic crankshaft, as ours does (the rigid trace "
    "is drawn beside it). Our crank's beam dimensions are assumed (A) and its throw is soft "
    "(static full-FE throw stiffness 5.2e8 N/m, experiments/elastic_bodies.py), so the "
    "flexibility raises the nodding several times over the rigid bodies'; the paper's crank "
    "FE model and its block mounting are not given.",
    "10": "Above the third order the paper's model and its measurement part (unmodelled "
    "valve train, gears, pumps); ours has the same omissions, and its content there is "
    "set by the assumed crank and rod modes (340-1573 Hz crank, 756/2449 Hz rod bending, "
    "orders 11-82 at 1800 rpm).",
    "11": "The bearing loads come from our assumed masses, balance weights, bearing span "
    "and clearance (presets.py, marked (A)); the journals' squeeze peaks follow the load "
    "reversals of that mechanism, which fall near but not only at the dead centres (the "
    "inertia and gas loads reverse at different angles in each bearing).",
    "12": "Where a bearing's load passes near zero, |torque| / (radius x load) is large "
    "although the torque itself is smooth (bearing 2 here, clipped and annotated on the "
    "figure); the paper does not say how it normalises there.",
    "13": "The coefficient is |F| / max(W, 10 N): where the thrust side is unloaded (shaded) "
    "it is the shear of an unloaded film divided by the floor, not a sign of poor "
    "lubrication. The skirt clearance (50 um) and straight profile are assumed (A); the gap "
    "at the start of suction is set by them.",
    "15": "The ring radial balance (tribology/ring.py, `ring_radial_balance`) caps the "
    "film's opening speed at a few mm/s, a regularisation that keeps the film state from "
    "going stiff; where the sliding wedge would lift the ring faster, the film opens at the "
    "cap (the straight ramps of Fig 16) and the hydrodynamic reaction exceeds the ring "
    "tension. The paper's down-stroke reaction is almost flat at the tension.",
    "16": "Our ring (face width, crown radius, tension, roughness all (A)) is in mixed "
    "lubrication only around firing TDC; at the other reversals the film thins but stays "
    "above 3 sigma, so friction does not rise much there. The paper reports mixed "
    "lubrication at every reversal.",
    "18": "Our shares depend on assumed bearing dimensions and clearances (A); the paper's "
    "bearing geometry is not given.",
    "19": "The paper does not state its offset; we use the offset of "
    "experiments/offset_whatif.py. Our anti-thrust side rises more than the paper's, so the "
    "skirt total falls less; skirt clearance, profile and the masses are assumed (A). The "
    "heat release is not recalibrated for the offset (as in offset_whatif.py).",
    "20": "w*_s is regularised where the piston stops (divided by sqrt(U^2 + (0.01 m/s)^2)), "
    "so its dead-centre spikes are bounded but dominate any cycle integral; the comparison "
    "is made in the power stroke, where the paper's argument (load capacity under the "
    "largest side force) applies.",
}


def _table(headers, rows) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def _git_commit() -> str:
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return sha + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _default_solver() -> str:
    """The ODE solver `je.simulate` uses when not told (the runs here leave it)."""
    import inspect

    name = inspect.signature(je.simulate).parameters["solver"].default
    return {"rodas4": "Rodas4 (Rosenbrock)", "kvaerno5": "Kvaerno5 (ESDIRK)"}.get(name, name)


def report(base, offset, elastic, engine, design, links, found, meta) -> str:
    L, Lo, Le = _losses(base), _losses(offset), _losses(elastic)
    volume = float(displacement_volume(engine.geometry))
    c = _channels(base)
    speed_rpm = float(engine.operating.speed) / RPM
    torque = float(engine.operating.load_torque)
    mode = "quick: 2-cycle transients from rest" if meta["quick"] else "full: periodic orbits"
    md = [
        f"# Reproduction of {PAPER}, result figures",
        "",
        "Generated by `experiments/reproduce_paper.py`; every number below is computed by "
        "that script from the simulation. Do not edit by hand.",
        "",
        f"- command: `{meta['command']}`",
        f"- mode: {mode}; solver {_default_solver()}, the package default; rtol = atol = "
        f"{meta['rtol']:g}, {meta['n_save']} output points per cycle",
        f"- wall time: {meta['wall']:.0f} s in all (simulations: in line "
        f"{meta['t_base']:.0f} s, offset {meta['t_offset']:.0f} s, elastic "
        f"{meta['t_elastic']:.0f} s, compiles included)",
        f"- machine: {meta['machine']}; jax {jax.__version__}; commit {meta['commit']}",
        f"- engine: `je.presets.ricardo_e6()` at its operating point {speed_rpm:.0f} rpm, "
        f"{torque:.0f} N m (the paper's); coupled model (piston secondary motion, ring film, "
        "crank in three main bearings, friction everywhere). Crank-offset design: "
        f"`je.with_params(engine, crank_offset={meta['offset_mm'] * 1e-3:g})` "
        f"({meta['offset_mm']:g} mm toward the thrust side). Elastic model (Figs 8 and 10): "
        "`je.presets.ricardo_e6(elastic_crank=True, elastic_rod=True)` (Craig-Bampton crank "
        "and rod of `jaxengine.physics.elastic`, as the paper's flexible crankshaft); the other "
        "figures use the rigid bodies.",
        f"- runs: in line: mean speed {np.mean(c['speed']) / RPM:.1f} rpm, brake torque "
        f"{L['load_work'] / CYCLE:.2f} N m, kinetic-energy change over the kept cycle "
        f"{L['kinetic_energy_change']:.3f} J, ok {bool(base.ok)}; offset: mean speed "
        f"{np.mean(np.asarray(offset.channels['speed'])) / RPM:.1f} rpm, ok {bool(offset.ok)}; "
        f"elastic: mean speed {np.mean(np.asarray(elastic.channels['speed'])) / RPM:.1f} rpm, "
        f"ok {bool(elastic.ok)}",
        "",
        "Crank angle: 0 = firing TDC, -360..-180 intake, -180..0 compression, 0..180 power, "
        "180..360 exhaust. Parameters the paper does not give are assumed and marked (A) in "
        "`jaxengine/design/presets.py`; where a difference below traces "
        "back to one, it is named.",
        "",
    ]
    if meta["quick"]:
        md += [
            "**Quick mode**: transients from rest, not the periodic state; the numbers "
            "differ from the committed full report by the settling still under way.",
            "",
        ]
    md += ["## Verdicts", ""]
    rows = []
    for stem, (figs, title) in FIGS.items():
        for fig in figs.split(", "):
            rows.append((f"Fig {fig}", title, f"[png]({links[stem]})", found[fig]["verdict"]))
    md += [_table(("paper", "shows", "ours", "verdict"), rows), ""]

    md += ["## Energy lost per cycle", ""]
    total_b = sum(L[k] for k in CONJUNCTIONS)
    rows = []
    for k in (*CONJUNCTIONS, "total"):
        b, o = L[k], Lo[k]
        rows.append(
            (
                k,
                f"{b:.4f}",
                f"{1e3 * b / volume / 1e5:.2f}",
                f"{100 * b / total_b:.1f}",
                f"{o:.4f}",
                f"{_pct(o, b):+.2f}",
                f"{Le[k]:.4f}",
                f"{_pct(Le[k], b):+.2f}",
            )
        )
    md += [
        f"FMEP = loss / displacement ({volume * 1e6:.0f} cm^3), in mbar; friction power at "
        f"{speed_rpm:.0f} rpm = loss x {speed_rpm / 120:.0f} cycles/s "
        f"({L['total'] * speed_rpm / 120:.0f} W in all, in line).",
        "",
        _table(
            (
                "conjunction",
                "in line [J/cycle]",
                "FMEP [mbar]",
                "share [%]",
                f"offset {meta['offset_mm']:g} mm [J/cycle]",
                "change [%]",
                "elastic crank + rod [J/cycle]",
                "change [%]",
            ),
            rows,
        ),
        "",
        f"Energy balance (in line): gas work {L['gas_work']:.3f} J, load work "
        f"{L['load_work']:.3f} J, friction {L['total']:.3f} J, squeeze-film normal work "
        f"{L.get('film_normal_work', float('nan')):.3f} J, kinetic-energy change "
        f"{L['kinetic_energy_change']:.3f} J.",
        "",
        "## Figures",
        "",
    ]
    for stem, (figs, title) in FIGS.items():
        md += [
            f"### Fig{'s' if ',' in figs else ''} {figs.replace(', ', ' and ')}: {title}",
            "",
            f"![{title}]({links[stem]})",
            "",
        ]
        for fig in figs.split(", "):
            tag = f"Fig {fig} " if "," in figs else ""
            md += [
                f"- **{tag}paper:** {PAPER_SAYS[fig]}",
                f"- **{tag}ours:** {found[fig]['ours']}",
                f"- **{tag}verdict:** {found[fig]['verdict']}.",
            ]
            if fig in EXPLAIN:
                md += [f"- **{tag}why:** {EXPLAIN[fig]}"]
        md += [""]
    md += [
        "## Not reproduced",
        "",
        "- Figs 7 and 9 are measurements (the rig's vibrometer), not results of the model.",
        "- Figs 1-6 and 14 are diagrams of the model, and Fig 4's edge pressures are drawn by "
        "`experiments/tribology_laws.py`.",
        "- The paper's crankshaft FE model (136 DOF) is not given; ours is the beam model of "
        "`jaxengine.physics.elastic.components` with assumed (A) dimensions, reduced to 6 "
        "Craig-Bampton modes (and the rod to stretch + 2 bending modes), so the nodding "
        "amplitudes above the third order are ours, not the paper's.",
        "",
    ]
    return "\n".join(md)


# ---------------------------------------------------------------- main


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2-cycle transients, coarse grid")
    parser.add_argument(
        "--out",
        default=None,
        help="folder for REPORT.md and paper/*.png (default experiments/results; "
        "out/reproduce_quick with --quick)",
    )
    parser.add_argument("--offset-mm", type=float, default=6.0, help="crank offset design")
    args = parser.parse_args(argv)
    commit = _git_commit()  # before this run rewrites the committed figures
    out = Path(args.out or ("out/reproduce_quick" if args.quick else "experiments/results"))
    settings = (
        dict(run=je.Transient(cycles=2), solver=je.Rodas4(rtol=1e-6, atol=1e-6))
        if args.quick
        else dict(run=je.Periodic(), solver=je.Rodas4(rtol=1e-7, atol=1e-7))
    )
    settings["output"] = je.Output(n_save=360 if args.quick else 720)
    engine = je.presets.ricardo_e6()
    design = je.with_params(engine, crank_offset=args.offset_mm * 1e-3)

    t = time.perf_counter()
    base = je.simulate(engine, **settings)
    t_base = time.perf_counter() - t
    print(f"in line: {t_base:.0f} s, friction {float(base.losses['total']):.4f} J", flush=True)
    t = time.perf_counter()
    offset = je.simulate(design, **settings)
    t_offset = time.perf_counter() - t
    print(f"offset: {t_offset:.0f} s, friction {float(offset.losses['total']):.4f} J", flush=True)
    t = time.perf_counter()
    elastic_engine = je.presets.ricardo_e6(elastic_crank=True, elastic_rod=True)
    elastic = je.simulate(elastic_engine, **settings)
    t_elastic = time.perf_counter() - t
    print(
        f"elastic: {t_elastic:.0f} s, friction {float(elastic.losses['total']):.4f} J", flush=True
    )

    links = draw(base, offset, elastic, engine, args.offset_mm, out / "paper", dpi=110)
    found = checks(base, offset, elastic, engine)
    meta = dict(
        quick=args.quick,
        command=shlex.join(
            ["python", "experiments/reproduce_paper.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        rtol=settings["solver"].rtol,
        n_save=settings["output"].n_save,
        t_base=t_base,
        t_offset=t_offset,
        t_elastic=t_elastic,
        offset_mm=args.offset_mm,
        machine=f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the end (shared machine)",
        commit=commit,
    )
    meta["wall"] = time.perf_counter() - _T0
    text = report(base, offset, elastic, engine, design, links, found, meta)
    (out / "REPORT.md").write_text(text)
    print(f"wrote {out / 'REPORT.md'} and {len(set(links.values()))} figures in {out / 'paper'}")
    print(f"wall time {meta['wall']:.0f} s")


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    main()
