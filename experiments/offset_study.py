"""The seed's offset what-if taken further: friction losses and piston slap as continuous
functions of crank offset and gudgeon-pin offset, their gradients, and the optimum crank
offset at several speeds and loads, found by gradients and checked by brute force.

    python experiments/offset_study.py [--quick] [--out DIR] [--resume]

1. A vmapped sweep (`optim.sweep`) of crank offset over its box at every operating point
   (speed x load grid), and one of pin offset at the base point (1800 rpm, 40 N m):
   losses of every conjunction and the slap energy (`optim.problem.quantities`).
2. The optimum crank offset at every operating point by a bracketing secant iteration on
   dL/dx from `jax.grad` (vmapped over the operating points; no sweep values used),
   stopped when the step is below 1 % of the sweep's grid step or at a bound whose
   gradient points outward (a KKT point).
3. The check: each gradient optimum against the sweep's brute-force minimum (within one
   grid step), and the AD gradients against central differences of the sweep curve.

Without `--quick` the coupled tribo-dynamic model at its periodic steady state is used
(package default, rtol 1e-6) at 3 speeds x 2 loads, crank offset -10..+30 mm in 33 steps
of 1.25 mm (the friction still falls at +10 mm; the optima lie at +17..+26 mm) and pin
offset +-2 mm; `--quick` uses the ring-only one-cycle model at two speeds and one load with
9 offsets over +-10 mm (a couple of minutes on two cores; what CI runs). Both sweeps
and the iteration write to DIR as they go; `--resume` continues an interrupted run.
Writes DIR/offset_study.json and DIR/offset_losses.png, offset_optimum.png, pin_offset.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import jaxengine as je
from jaxengine.design.units import RPM
from optim.problem import MODELS, RING_ONLY, simulate_design
from optim.records import add_wall_time, reset_wall_times, write_json
from optim.sweep import grid, sweep

LOSSES = ("skirt_thrust", "skirt_antithrust", "ring", "bearing1", "bearing2", "bearing3")
BASE = (1800.0, 40.0)  # rpm, N m: the paper's operating point


def _settings(quick: bool) -> dict:
    if quick:
        return dict(
            options=dict(RING_ONLY),
            speeds_rpm=(1200.0, 2400.0),
            loads_nm=(40.0,),
            crank_mm=(-10.0, 10.0),
            crank_points=9,
            pin_points=5,
            pin_mm=2.0,
            chunk=9,
        )
    return dict(
        options=dict(MODELS["coupled"]),
        speeds_rpm=(1200.0, 1800.0, 2400.0),
        loads_nm=(20.0, 40.0),
        crank_mm=(-10.0, 30.0),
        crank_points=33,
        pin_points=9,
        pin_mm=2.0,
        chunk=17,
    )


def slope_program(options: dict):
    """jit(vmap(x, speed, load -> (total loss J, dL/dx J/m, ok))) over operating points,
    x the crank offset [m]."""

    def one(engine, x, speed, load):
        def loss(x):
            e = je.with_params(engine, crank_offset=x, speed=speed, load_torque=load)
            result = simulate_design(e, {**options, "throw": False})
            return result.losses["total"], result.ok

        (value, ok), slope = jax.value_and_grad(loss, has_aux=True)(x)
        return value, slope, ok

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def secant_step(x, g, lo, hi, bracket, step0):
    """One bracketing secant step per operating point toward dL/dx = 0 (numpy, in place
    on `bracket`, a dict of arrays a, ga (ga < 0) and b, gb (gb > 0), NaN when unknown).

    Returns the next x. Without a bracket the step extrapolates the secant of the last
    two iterates when the curvature is positive and otherwise doubles the last step
    downhill; a bracketed step that leaves the bracket is replaced by bisection."""
    a, ga, b, gb = bracket["a"], bracket["ga"], bracket["b"], bracket["gb"]
    xk, gk = x[-1], g[-1]
    neg, pos = gk < 0, gk > 0
    a[neg], ga[neg] = xk[neg], gk[neg]
    b[pos], gb[pos] = xk[pos], gk[pos]
    if len(x) > 1:
        curvature = (gk - g[-2]) / np.where(xk != x[-2], xk - x[-2], np.nan)
        last = np.abs(xk - x[-2])
    else:
        curvature = np.full_like(xk, np.nan)
        last = np.full_like(xk, step0 / 2)
    newton = xk - gk / curvature
    downhill = xk - np.sign(gk) * np.maximum(2.0 * last, step0)
    free = np.where(np.isfinite(newton) & (curvature > 0), newton, downhill)
    # never more than 4 initial steps at once before a bracket exists
    free = np.clip(free, xk - 4 * step0, xk + 4 * step0)
    bracketed = np.isfinite(a) & np.isfinite(b)
    inside = (free - a) * (free - b) < 0
    secant = a - ga * (b - a) / np.where(gb != ga, gb - ga, np.nan)
    secant = np.where(np.isfinite(secant), secant, 0.5 * (a + b))
    chosen = np.where(bracketed, np.where(inside, free, secant), free)
    return np.clip(chosen, lo, hi)


def gradient_optimum(engine, options, points, lo, hi, step0, tol, out: Path, resume: bool):
    """Bracketing secant iteration on the AD slope at every operating point at once.

    Returns a dict of per-point lists (iterates x [m], values L [J], slopes [J/m]) and
    the optimum; every iterate is written to out/optimum_iterates.json as it lands."""
    path = out / "optimum_iterates.json"
    state = json.loads(path.read_text()) if resume and path.is_file() else None
    speeds, loads = jnp.asarray(points[:, 0]), jnp.asarray(points[:, 1])
    program = slope_program(options)
    n = len(points)
    xs, values, slopes, oks, seconds = [], [], [], [], []
    if state is not None:
        xs, values, slopes, oks = ([np.asarray(r) for r in state[k]] for k in "xLgo")
        seconds = list(state.get("t", [None] * len(xs)))
    bracket = {k: np.full(n, np.nan) for k in ("a", "ga", "b", "gb")}
    for k in range(len(xs)):  # replay the bracket of the saved iterates
        secant_step(xs[: k + 1], slopes[: k + 1], lo, hi, bracket, step0)
    x = xs[-1] if xs else np.zeros(n)
    # a converged point keeps its x from then on, so a saved run's repeated x marks it
    done = (xs[-1] == xs[-2]) if len(xs) > 1 else np.zeros(n, dtype=bool)
    for it in range(len(xs), 12):
        if xs:
            x_new = secant_step(xs, slopes, lo, hi, bracket, step0)
            at_bound = ((x_new <= lo) & (slopes[-1] > 0)) | ((x_new >= hi) & (slopes[-1] < 0))
            # sticky: at a converged point the secant has no curvature (x repeated) and
            # would step off again
            done = done | (np.abs(x_new - xs[-1]) < tol) | (at_bound & (x_new == xs[-1]))
            if done.all():
                break
            x = np.where(done, xs[-1], x_new)
        t = time.perf_counter()
        value, slope, ok = (np.asarray(v) for v in program(engine, jnp.asarray(x), speeds, loads))
        xs.append(x), values.append(value), slopes.append(slope), oks.append(ok.astype(float))
        seconds.append(time.perf_counter() - t)
        write_json(
            path,
            {
                "x": [v.tolist() for v in xs],
                "L": [v.tolist() for v in values],
                "g": [v.tolist() for v in slopes],
                "o": [v.tolist() for v in oks],
                "t": seconds,  # wall time of each iteration [s], compile included
            },
        )
        add_wall_time(out, "gradient_optimum_s", seconds[-1])  # kept if the run is stopped
        print(
            f"iteration {it}: {seconds[-1]:.0f} s  x [mm] "
            + np.array2string(1e3 * x, precision=3)
            + "  dL/dx [J/m] "
            + np.array2string(slope, precision=4),
            flush=True,
        )
    xs, values, slopes = np.array(xs), np.array(values), np.array(slopes)
    return dict(x=xs, L=values, g=slopes, ok=np.array(oks) > 0.5, converged=done)


def _fig(rows=1, cols=1, size=(8.0, 4.5)):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def _curves(data, points, n_x):
    """Per operating point: offsets [m] (n_x,), quantities dict of (n_x,) arrays."""
    designs = data["designs"].reshape(len(points), n_x, -1)
    out = []
    for i in range(len(points)):
        sl = slice(i * n_x, (i + 1) * n_x)
        q = {k: np.asarray(v)[sl] for k, v in data.items() if k not in ("names", "designs")}
        out.append((designs[i, :, 2], q))
    return out


def _timed_sweep(engine, names, designs, chunk, out: Path, part: str, args, options) -> dict:
    """`optim.sweep.sweep` into out/<part>_sweep (resumable), its wall time recorded."""
    t = time.perf_counter()
    data = sweep(
        engine,
        names,
        designs,
        options=options,
        chunk=chunk,
        out=out / f"{part}_sweep",
        resume=args.resume,
        progress=True,
    )
    add_wall_time(out, f"{part}_sweep_s", time.perf_counter() - t)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="ring-only model, 2 points (CI)")
    ap.add_argument("--out", default="experiments/results/offset_study")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run")
    args = ap.parse_args(argv)
    cfg = _settings(args.quick)
    options = cfg["options"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.resume:
        reset_wall_times(out)
    engine = je.presets.ricardo_e6()

    lo, hi = (1e-3 * v for v in cfg["crank_mm"])
    n_x = cfg["crank_points"]
    step = (hi - lo) / (n_x - 1)
    ranges = {
        "speed": (cfg["speeds_rpm"][0] * RPM, cfg["speeds_rpm"][-1] * RPM, len(cfg["speeds_rpm"])),
        "load_torque": (cfg["loads_nm"][0], cfg["loads_nm"][-1], len(cfg["loads_nm"])),
        "crank_offset": (lo, hi, n_x),
    }
    designs = grid(engine, ranges)
    crank = _timed_sweep(engine, list(ranges), designs, cfg["chunk"], out, "crank", args, options)
    points = designs[::n_x, :2]

    pin_lo, pin_hi = -cfg["pin_mm"] * 1e-3, cfg["pin_mm"] * 1e-3
    base = je.with_params(engine, speed=BASE[0] * RPM, load_torque=BASE[1])
    pin_designs = grid(base, {"pin_offset": (pin_lo, pin_hi, cfg["pin_points"])})
    pin = _timed_sweep(
        base, ["pin_offset"], pin_designs, cfg["pin_points"], out, "pin", args, options
    )

    opt = gradient_optimum(engine, options, points, lo, hi, step, 0.01 * step, out, args.resume)
    t_report = time.perf_counter()

    curves = _curves(crank, points, n_x)
    rows = []
    for i, (x, q) in enumerate(curves):
        total = q["loss_total"]
        ok = q["ok"].astype(bool)
        j = int(np.argmin(np.where(ok, total, np.inf)))
        x_opt, l_opt = float(opt["x"][-1, i]), float(opt["L"][-1, i])
        zero = int(np.argmin(np.abs(x)))
        fd = np.gradient(total, x)  # central differences inside, one-sided at the ends
        rows.append(
            dict(
                speed_rpm=float(points[i, 0] / RPM),
                load_nm=float(points[i, 1]),
                gradient_optimum_mm=1e3 * x_opt,
                gradient_optimum_loss_J=l_opt,
                gradient_evaluations=int(opt["x"].shape[0]),
                converged=bool(opt["converged"][i]),
                sweep_optimum_mm=1e3 * float(x[j]),
                sweep_optimum_loss_J=float(total[j]),
                grid_step_mm=1e3 * step,
                agree_within_grid_step=bool(abs(x_opt - x[j]) <= step),
                loss_at_zero_offset_J=float(total[zero]),
                benefit_pct=100.0 * (l_opt / float(total[zero]) - 1.0),
                slope_at_zero_J_per_mm=1e-3 * float(opt["g"][0, i]),
                slope_at_zero_fd_J_per_mm=1e-3 * float(fd[zero]),
                all_ok=bool(ok.all()),
            )
        )
        print(
            f"{rows[-1]['speed_rpm']:.0f} rpm {rows[-1]['load_nm']:.0f} N m: gradient optimum "
            f"{1e3 * x_opt:+.3f} mm ({l_opt:.5g} J), sweep {1e3 * x[j]:+.1f} mm "
            f"({total[j]:.5g} J), step {1e3 * step:.2f} mm; vs zero offset "
            f"{rows[-1]['benefit_pct']:+.2f} %",
            flush=True,
        )

    figures = draw(curves, points, opt, pin, rows, out)
    report = dict(
        mode="quick (ring-only model, one cycle)" if args.quick else "full (coupled, periodic)",
        command="python experiments/offset_study.py" + (" --quick" if args.quick else ""),
        options={k: repr(v) for k, v in options.items()},
        crank_offset_box_mm=[1e3 * lo, 1e3 * hi],
        operating_points=rows,
        pin_offset_mm=(1e3 * pin["designs"][:, 0]).tolist(),
        pin_sweep={k: np.asarray(pin[k]).tolist() for k in pin if k.startswith(("loss_", "slap"))},
        wall_s=_total(add_wall_time(out, "report_s", time.perf_counter() - t_report)),
        figures=figures,
    )
    write_json(out / "offset_study.json", report)
    print(f"wrote {out / 'offset_study.json'} ({report['wall_s']['total_s']:.0f} s in all)")
    return 0


def _total(times: dict) -> dict:
    """The parts' wall times [s] (each summed over the runs that resumed it) and their sum;
    each part is recorded as it lands, so a stopped run's finished work is counted."""
    parts = {k: v for k, v in times.items() if k != "total_s"}
    return {**parts, "total_s": sum(parts.values())}


def draw(curves, points, opt, pin, rows, out: Path) -> list[str]:
    """offset_losses.png and pin_offset.png (base point: every conjunction's loss change
    and the slap energy against crank or pin offset) and offset_optimum.png (total
    friction at every operating point with both optima, and the AD slopes against central
    differences of the sweep). Returns the file names."""
    i_base = int(np.argmin(np.abs(points[:, 0] / RPM - BASE[0]) + np.abs(points[:, 1] - BASE[1])))
    x, q = curves[i_base]
    names = [_losses_figure(1e3 * x, q, "crank offset", out, "offset_losses")]
    fig, ax = _fig(1, 2, (11.0, 4.2))
    for i, (x, q) in enumerate(curves):
        label = f"{points[i, 0] / RPM:.0f} rpm, {points[i, 1]:.0f} N m"
        color = ax[0, 0].plot(1e3 * x, q["loss_total"], label=label)[0].get_color()
        r = rows[i]
        marker = dict(color=color, mfc="none")
        ax[0, 0].plot(r["gradient_optimum_mm"], r["gradient_optimum_loss_J"], "o", ms=9, **marker)
        ax[0, 0].plot(r["sweep_optimum_mm"], r["sweep_optimum_loss_J"], "x", color=color, ms=7)
        ax[0, 1].plot(1e3 * x, 1e-3 * np.gradient(q["loss_total"], x), color=color)
        ax[0, 1].plot(1e3 * opt["x"][:, i], 1e-3 * opt["g"][:, i], "o", ms=6, **marker)
    ax[0, 0].set(
        xlabel="crank offset [mm]",
        ylabel="total friction loss [J/cycle]",
        title="Total friction (o: gradient optimum, x: sweep minimum)",
    )
    ax[0, 0].legend(fontsize=8)
    ax[0, 1].axhline(0, color="0.6", lw=0.8)
    ax[0, 1].set(
        xlabel="crank offset [mm]",
        ylabel="dL/dx [J/cycle per mm]",
        title="Slope: central differences of the sweep (lines), jax.grad (o)",
    )
    names.append(_save(fig, out, "offset_optimum"))
    q = {k: np.asarray(v) for k, v in pin.items() if k not in ("names",)}
    names.append(
        _losses_figure(1e3 * q["designs"][:, 0], q, "gudgeon-pin offset", out, "pin_offset")
    )
    return names


def _losses_figure(mm, q, what: str, out: Path, stem: str) -> str:
    """Loss change of every conjunction [%] and slap energy [uJ] against an offset [mm]."""
    zero = int(np.argmin(np.abs(mm)))
    fig, ax = _fig(1, 2, (11.0, 4.2))
    for k in LOSSES + ("total",):
        if f"loss_{k}" in q:
            v = q[f"loss_{k}"]
            width = 2.2 if k == "total" else 1.3
            ax[0, 0].plot(mm, 100 * (v / v[zero] - 1), label=k.replace("_", " "), lw=width)
    ax[0, 0].axhline(0, color="0.6", lw=0.8)
    ax[0, 0].set(
        xlabel=f"{what} [mm] (+: toward thrust side)",
        ylabel="loss change vs zero offset [%]",
        title=f"Friction losses against {what}, {BASE[0]:.0f} rpm, {BASE[1]:.0f} N m",
    )
    ax[0, 0].legend(fontsize=8)
    if "slap_energy" in q:
        ax[0, 1].plot(mm, 1e6 * q["slap_energy"], color="C3")
        ax[0, 1].set(
            xlabel=f"{what} [mm]",
            ylabel="slap energy [uJ]",
            title="Piston-slap severity (lateral KE of a closing skirt side)",
        )
    else:
        ax[0, 1].text(0.5, 0.5, "no skirt in this model", ha="center", transform=ax[0, 1].transAxes)
        ax[0, 1].set_axis_off()
    return _save(fig, out, stem)


def _save(fig, out: Path, stem: str) -> str:
    name = f"{stem}.png"
    fig.savefig(out / name, dpi=110)
    return name


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    raise SystemExit(main())
