"""Normalised sensitivities of total friction to every design parameter across the
speed-load map, as heat maps.

    python experiments/sensitivity_map.py [--quick] [--out DIR] [--resume]

At every operating point (speed x load grid) one reverse-mode pass (`optim.pipeline`,
`jax.jacrev` of the total friction loss, vmapped over the loads of one speed) gives
dL/dp for all of `je.DESIGN_PARAMS`; the map shows S = (p / L) dL/dp, the percentage
change of the loss per percent change of the parameter (for a parameter whose preset
value is zero, the crank and pin offsets, S = (1 mm / L) dL/dp: the relative change per
millimetre, labelled so). Speed and load torque are the map's axes, not design
variables, and are left out.

Without `--quick` the coupled tribo-dynamic model at its periodic steady state (package
default) on 3 speeds x 3 loads; `--quick` uses the ring-only one-cycle model on 2 x 2
points (a couple of minutes on two cores; what CI runs). Each speed's row is written to
DIR/sensitivity_map.npz as it lands; `--resume` continues an interrupted run. Writes
DIR/sensitivity_map.json, DIR/sensitivity_map.png (one heat map per parameter) and
DIR/sensitivity_ranking.png (the parameters ranked by their largest |S| over the map).

`--check` (after a run) compares the saved gradient at the middle point of the map with
central differences of the same model at a tight tolerance (`CHECK_RTOL`), each parameter
stepped by 1 % of its preset value (the offsets and the skirt length by `FD_STEP_SI`) and by
a third of that, extrapolated to step zero (`richardson`); it writes DIR/fd_check.json
row by row (`--resume` keeps the rows done): four simulations a parameter.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure

import jaxengine as je
from jaxengine.design.units import RPM
from optim.pipeline import Pipeline
from optim.problem import MODELS, RING_ONLY, scale_of
from optim.records import write_npz
from optim.sensitivity import column_labels


def _settings(quick: bool) -> dict:
    if quick:
        # at CHECK_RTOL, not RING_ONLY's 1e-6: there the weak offsets' gradients are noise at
        # 1e-3..1e-2 (a rounding-level change of the ring law moved the crank offset's 0.6 %)
        quick_options = dict(RING_ONLY, solver=je.Rodas4(rtol=CHECK_RTOL, atol=CHECK_RTOL))
        return dict(options=quick_options, speeds_rpm=(1200.0, 2400.0), loads_nm=(20.0, 40.0))
    return dict(
        options=dict(MODELS["coupled"]),
        speeds_rpm=(1200.0, 1800.0, 2400.0),
        loads_nm=(20.0, 40.0, 60.0),
    )


OPERATING = ("speed", "load_torque")
COLUMNS = [je.DESIGN_PARAMS.index(n) for n in je.DESIGN_PARAMS if n not in OPERATING]
"""The design parameters of the map: `je.DESIGN_PARAMS` without the operating point."""


def normalisers(engine: je.Engine) -> np.ndarray:
    """The p of each column of S: the preset value, or one display unit where it is 0."""
    names = [je.DESIGN_PARAMS[j] for j in COLUMNS]
    values = [float(je.get_param(engine, n)) for n in names]
    return np.array(
        [v if v != 0 else scale_of(n, engine)[0] for n, v in zip(names, values, strict=True)]
    )


def compute(engine, options, speeds, loads, path: Path, resume: bool) -> dict:
    """loss (S, L) [J], gradient (S, L, P) [J per SI unit] over `COLUMNS`, ok (S, L), one
    speed a call (its loads vmapped)."""
    n_s, n_l, n_p = len(speeds), len(loads), len(COLUMNS)
    data = dict(
        loss=np.full((n_s, n_l), np.nan),
        gradient=np.full((n_s, n_l, n_p), np.nan),
        ok=np.zeros((n_s, n_l)),
        done=np.zeros(n_s, dtype=bool),
        wall_s=np.zeros(n_s),
    )
    if resume and path.is_file():
        with np.load(path) as saved:
            if np.array_equal(saved["speeds"], speeds) and np.array_equal(saved["loads"], loads):
                data = {k: saved[k].copy() for k in data}
    for i, speed in enumerate(speeds):
        if data["done"][i]:
            continue
        t = time.perf_counter()
        # one Pipeline a speed; all share one compiled program (same shapes)
        pipe = Pipeline(engine, options, points=np.stack([np.full(n_l, speed), loads], axis=1))
        q, jac, ok = pipe.jacobian(pipe.p0, keys=("loss_total",))
        data["loss"][i] = q["loss_total"]
        data["gradient"][i] = jac["loss_total"][:, COLUMNS]
        data["ok"][i] = ok
        data["done"][i] = True
        data["wall_s"][i] = time.perf_counter() - t
        write_npz(path, speeds=speeds, loads=loads, **data)
        print(
            f"{speed / RPM:.0f} rpm: {data['wall_s'][i]:.0f} s, losses {q['loss_total']} J",
            flush=True,
        )
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="ring-only model, 2 x 2 points (CI)")
    ap.add_argument("--out", default="experiments/results/sensitivity_map")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted run")
    ap.add_argument(
        "--check",
        action="store_true",
        help="central differences at the map's middle point against the saved gradient",
    )
    args = ap.parse_args(argv)
    cfg = _settings(args.quick)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    engine = je.presets.ricardo_e6()
    speeds = np.array(cfg["speeds_rpm"]) * RPM
    loads = np.array(cfg["loads_nm"])
    if args.check:
        return fd_check(engine, cfg["options"], speeds, loads, out, args.resume)
    t0 = time.perf_counter()
    data = compute(engine, cfg["options"], speeds, loads, out / "sensitivity_map.npz", args.resume)
    if not np.all(data["ok"] > 0.5):
        raise je.SimulationError(f"failed simulations at {np.argwhere(data['ok'] < 0.5).tolist()}")
    S = data["gradient"] * normalisers(engine) / data["loss"][..., None]
    labels = [column_labels(engine)[j] for j in COLUMNS]
    figures = [draw_maps(S, labels, cfg, out), draw_ranking(S, labels, out)]
    report = dict(
        mode="quick (ring-only model, one cycle)" if args.quick else "full (coupled, periodic)",
        command="python experiments/sensitivity_map.py" + (" --quick" if args.quick else ""),
        speeds_rpm=list(cfg["speeds_rpm"]),
        loads_nm=list(cfg["loads_nm"]),
        loss_J=data["loss"].tolist(),
        columns=labels,
        S=S.tolist(),
        wall_s_per_speed=data["wall_s"].tolist(),
        wall_s_this_run=time.perf_counter() - t0,
        figures=figures,
    )
    (out / "sensitivity_map.json").write_text(json.dumps(report, indent=2))
    ranked = np.argsort(-np.max(np.abs(S), axis=(0, 1)))
    for j in ranked:
        print(f"{labels[j]:>28}: S from {S[..., j].min():+.4f} to {S[..., j].max():+.4f}")
    return 0


FD_STEP = 1e-2
"""Larger central-difference step of `--check`, relative to each parameter's preset value;
the smaller is a third of it, and the two are extrapolated (`richardson`)."""

FD_STEP_SI = {"crank_offset": 0.3e-3, "pin_offset": 2e-6, "skirt_length": 20e-6}
"""Absolute larger steps [m] where 1 % does not suit. The offsets (preset 0): the crank
offset's loss is smooth on the millimetre scale (0.1 and 0.3 mm steps agree to 4e-4); the
pin offset's is not: at 1800 rpm / 40 N m the loss goes 12.70 -> 12.73, 12.80, 16.1, 26.9 J
at +2, 5, 20, 50 um (the skirt edges start to touch), so only a micrometre step sees the
derivative at zero. The skirt length: a 1 % step (0.2 mm) is 3 % off the 0.1 % one."""

CHECK_RTOL = 1e-8
"""rtol = atol of `--check`'s simulations (the periodic orbit to 100x that, the package's
ratio). At the map's 1e-6 the orbit's integration noise is ~4e-5 J in a difference: at
1800 rpm / 40 N m it put a 1 % conrod-length difference 3 % off the gradient (0.5496 J/m
against 0.5659), while at rtol 1e-9 (orbit to 1e-7) the 1 % and 0.3 % steps give 0.56425
and 0.56578, extrapolated 0.565929: the gradient's 0.565926 to 5e-6."""


def richardson(fd_h, fd_h3):
    """Central differences at steps h and h/3 extrapolated to step 0: their error is
    c h^2 + O(h^4), so (9 fd(h/3) - fd(h)) / 8 is exact to O(h^4)."""
    return (9.0 * fd_h3 - fd_h) / 8.0


def fd_check(engine, options, speeds, loads, out: Path, resume: bool = False) -> int:
    """Central differences of the total friction at the map's middle point for every
    column, at two steps and extrapolated (`richardson`), against the gradient saved by
    the full run. Written to out/fd_check.json row by row; `resume` keeps the rows there."""
    with np.load(out / "sensitivity_map.npz") as npz:
        saved = {key: npz[key] for key in ("done", "gradient")}
    i, k = len(speeds) // 2, len(loads) // 2
    if not saved["done"][i]:
        raise SystemExit(f"{out / 'sensitivity_map.npz'}: row {i} not computed; run the map first")
    report = dict(
        command="python experiments/sensitivity_map.py --check",
        speed_rpm=float(speeds[i] / RPM),
        load_nm=float(loads[k]),
        rtol=CHECK_RTOL,
        relative_step=FD_STEP,
        absolute_steps_m=FD_STEP_SI,
        rows=[],
    )
    path = out / "fd_check.json"
    if resume and path.is_file():
        done = json.loads(path.read_text())
        same = all(
            done.get(key) == report[key] for key in ("rtol", "relative_step", "absolute_steps_m")
        )
        report["rows"] = done["rows"] if same else []
    tight = dict(options, solver=je.Rodas4(rtol=CHECK_RTOL, atol=CHECK_RTOL))
    pipe = Pipeline(engine, tight, points=np.array([[speeds[i], loads[k]]]))
    steps = [
        FD_STEP_SI.get(je.DESIGN_PARAMS[j], FD_STEP * p)
        for j, p in zip(COLUMNS, normalisers(engine), strict=True)
    ]
    for col, (j, h) in enumerate(zip(COLUMNS, steps, strict=True)):
        if col < len(report["rows"]):
            continue
        t = time.perf_counter()
        name = je.DESIGN_PARAMS[j]
        fd_h = float(pipe.central_difference(name, h)[0])
        fd_h3 = float(pipe.central_difference(name, h / 3.0)[0])
        fd, ad = richardson(fd_h, fd_h3), float(saved["gradient"][i, k, col])
        row = dict(
            name=name,
            step_si=float(h),
            fd_step=fd_h,
            fd_third_step=fd_h3,
            fd=fd,
            ad=ad,
            relative_difference=float(abs(ad - fd) / abs(fd)) if fd else abs(ad),
            seconds=time.perf_counter() - t,
        )
        report["rows"].append(row)
        path.write_text(json.dumps(report, indent=2))
        print(
            f"{row['name']:>20}: AD {ad:+.6e}  FD {fd_h:+.6e} (h), {fd_h3:+.6e} (h/3), "
            f"extrapolated {fd:+.6e}  rel. diff. {row['relative_difference']:.1e}",
            flush=True,
        )
    return 0


def draw_maps(S, labels, cfg, out: Path) -> str:
    """One speed-load heat map of S per design parameter (own diverging colour scale)."""
    n_p = S.shape[-1]
    cols = 4
    rows = -(-n_p // cols)
    fig = Figure(figsize=(3.4 * cols, 2.7 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    speeds, loads = cfg["speeds_rpm"], cfg["loads_nm"]
    for j, ax in enumerate(axes.flat):
        if j >= n_p:
            ax.set_axis_off()
            continue
        values = S[..., j].T  # rows: loads, columns: speeds
        bound = max(float(np.max(np.abs(values))), 1e-300)
        image = ax.imshow(
            values,
            origin="lower",
            aspect="auto",
            cmap="RdBu_r",
            norm=TwoSlopeNorm(0.0, -bound, bound),
        )
        for (r, c), v in np.ndenumerate(values):
            ax.text(c, r, f"{v:.2g}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(speeds)), [f"{s:.0f}" for s in speeds])
        ax.set_yticks(range(len(loads)), [f"{v:.0f}" for v in loads])
        ax.set(xlabel="speed [rpm]", ylabel="load [N m]", title=labels[j])
        ax.title.set_fontsize(9)
        fig.colorbar(image, ax=ax, shrink=0.85)
    fig.suptitle("d ln(total friction) / d ln p across the speed-load map")
    fig.savefig(out / "sensitivity_map.png", dpi=100)
    return "sensitivity_map.png"


def draw_ranking(S, labels, out: Path) -> str:
    """Parameters ranked by their largest |S| over the map, with its range as a bar."""
    order = np.argsort(np.max(np.abs(S), axis=(0, 1)))
    lo, hi = S.min(axis=(0, 1))[order], S.max(axis=(0, 1))[order]
    fig = Figure(figsize=(8.0, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    y = np.arange(len(order))
    ax.barh(y, hi - lo, left=lo, color="C0", alpha=0.7)
    ax.plot(lo, y, "|", color="k"), ax.plot(hi, y, "|", color="k")
    ax.axvline(0, color="0.5", lw=0.8)
    ax.set_xscale("symlog", linthresh=1e-3)
    reach = 1.5 * float(np.max(np.abs(S)))  # symmetric, so no bar is clipped
    ax.set_xlim(-reach, reach)
    ax.set_yticks(y, [labels[j] for j in order], fontsize=8)
    ax.set(
        xlabel="S = d ln(total friction) / d ln p  (range over the speed-load map)",
        title="Sensitivity of total friction, every design parameter",
    )
    fig.savefig(out / "sensitivity_ranking.png", dpi=110)
    return "sensitivity_ranking.png"


if __name__ == "__main__":
    je.configure_cpu()  # the script owns its process: one CPU device per core
    je.enable_compilation_cache()  # as the CLI does: a rerun loads the compiled programs
    raise SystemExit(main())
