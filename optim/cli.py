"""`jaxengine sweep | optimise | sensitivity`: the optim commands, registered as plugins.

Each of `SWEEP`, `OPTIMISE`, `SENSITIVITY` is an (add_arguments, run) pair for the
`jaxengine.commands` entry-point group that `jaxengine.cli` reads. Values on the command
line are in TOML units with the unit in the key (`crank_offset_mm=0:12:13`); bad input
raises `UsageError` (exit code 2, one line) before anything is compiled.
"""

from __future__ import annotations

import os
import sys
import time
from decimal import Decimal, InvalidOperation
from pathlib import Path

import jaxengine as je
from jaxengine.cli import UsageError, check_out_dir, engine_from_args, say

from .problem import MODELS


def _common(p, what: str) -> None:
    p.add_argument("--out", default="out", metavar="DIR", help=f"output folder for {what}")
    p.add_argument(
        "--model",
        choices=sorted(MODELS),
        default="coupled",
        help="coupled: the tribo-dynamic periodic steady state (default); "
        "coupled-transient: 3 cycles from rest; ring: rigid crank train with the ring only",
    )


def _number(text: str, what: str) -> Decimal:
    try:
        x = Decimal(text.strip())
        if not x.is_finite():
            raise InvalidOperation
    except InvalidOperation:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    return x


def _split_config(items):
    """(config path or None, the NAME=... items)."""
    configs = [s for s in items if "=" not in s]
    if len(configs) > 1:
        raise UsageError(f"more than one CONFIG.toml given: {', '.join(configs)}")
    return (configs[0] if configs else None), [s for s in items if "=" in s]


def _base_engine(config):
    """The uncalibrated engine for checking input (no compilation)."""
    if config is None:
        return je.presets.ricardo_e6(calibrate=False)
    try:
        return je.load(config, calibrate=False)
    except je.ConfigError as exc:
        raise UsageError(str(exc)) from None


def _options(args, extra: dict) -> dict:
    return {**MODELS[args.model], **extra}


def _key_range(item: str, what: str, parts: int):
    """(design name, factor to SI, key, [numbers as written]) of KEY=A:B[:N]."""
    key, _, text = item.partition("=")
    try:
        name, factor = je.design_param_from_key(key.strip())
    except je.ConfigError as exc:
        raise UsageError(f"{what} {exc}") from None
    fields = text.split(":")
    if len(fields) != parts:
        form = "START:STOP:COUNT" if parts == 3 else "LOW:HIGH"
        raise UsageError(f"{what} {item!r}: write {key}={form}")
    return name, factor, key.strip(), fields


def _in_toml_units(names, x) -> str:
    """`crank_offset_mm=6, ...`: a design [SI] as the command line writes it."""
    return ", ".join(
        f"{je.design_key(n)}={v / je.design_param_unit(n)[1]:g}"
        for n, v in zip(names, x, strict=True)
    )


# ---------------------------------------------------------------- sweep


def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="simulate a grid (or Latin hypercube) of designs with vmap",
        description="Sweep design parameters over a grid, in TOML units "
        "(crank_offset_mm=0:12:13), and write DIR/sweep.npz and DIR/sweep.png.",
    )
    p.add_argument(
        "items",
        nargs="+",
        metavar="NAME=START:STOP:COUNT | CONFIG.toml",
        help="ranges in TOML units, and optionally one engine file",
    )
    p.add_argument("--lhs", type=int, metavar="N", help="N Latin-hypercube designs in the box")
    p.add_argument("--seed", type=int, default=0, help="Latin-hypercube seed")
    p.add_argument("--chunk", type=int, metavar="K", help="designs per vmapped call")
    p.add_argument("--resume", action="store_true", help="continue the sweep in DIR")
    p.add_argument("--of", default="total", help="loss shown in the figure (default total)")
    _common(p, "sweep.npz and sweep.png")


def _sweep_ranges(ranges) -> dict:
    """name -> (start, stop, count) [SI] of the NAME=START:STOP:COUNT items."""
    parsed = {}
    for item in ranges:
        name, factor, key, (a, b, n) = _key_range(item, "sweep", 3)
        lo, hi = float(_number(a, key)) * factor, float(_number(b, key)) * factor
        try:
            count = int(n)
        except ValueError:
            raise UsageError(f"sweep {key}: COUNT {n!r} is not a whole number") from None
        if name in parsed:
            raise UsageError(f"sweep: {key} given twice")
        if count < 1 or (count > 1 and not lo < hi):
            raise UsageError(f"sweep {item}: empty range; need START < STOP and COUNT >= 1")
        parsed[name] = (lo, hi, count)
    return parsed


def _sweep_designs(args, base, parsed: dict):
    """The (N, len(parsed)) designs [SI]: the grid, or `--lhs` Latin-hypercube points."""
    from .sweep import grid, latin_hypercube

    if args.chunk is not None and args.chunk < 1:
        raise UsageError(f"--chunk {args.chunk}: allowed --chunk >= 1")
    if args.lhs is not None and args.lhs < 1:
        raise UsageError(f"--lhs {args.lhs}: allowed --lhs >= 1")
    try:
        if args.lhs:
            box = {k: (lo, hi) for k, (lo, hi, _) in parsed.items()}
            return latin_hypercube(base, box, args.lhs, args.seed)
        return grid(base, parsed)
    except je.ConfigError as exc:
        raise UsageError(f"sweep {exc}") from None


def _report_sweep(data, names, designs, of: str, wall: float) -> None:
    """Failed members and the best design on stdout."""
    import numpy as np

    failed = np.flatnonzero(~data["ok"])
    print(f"sweep: {len(designs)} designs in {wall:.1f} s, {len(failed)} failed")
    for i in failed:
        print(f"  failed member {i}: {_in_toml_units(names, designs[i])}")
    ok = data["ok"]
    if ok.any():
        i = np.flatnonzero(ok)[np.argmin(data[of][ok])]
        print(f"best {of}: {data[of][i]:.6g} J/cycle at {_in_toml_units(names, designs[i])}")


def _run_sweep(args, extra: dict) -> int:
    from . import plots
    from .sweep import sweep

    out = Path(args.out).absolute()
    check_out_dir(out)
    config, ranges = _split_config(args.items)
    if not ranges:
        raise UsageError("sweep: give at least one range NAME=START:STOP:COUNT")
    base = _base_engine(config)
    parsed = _sweep_ranges(ranges)
    designs = _sweep_designs(args, base, parsed)
    names = list(parsed)
    engine = engine_from_args(config, {})
    say(f"sweeping {len(designs)} designs of {', '.join(map(je.design_key, names))} ...")
    start = time.perf_counter()
    data = sweep(
        engine,
        names,
        designs,
        options=_options(args, extra),
        chunk=args.chunk,
        out=out,
        resume=args.resume,
        progress=True,
    )
    wall = time.perf_counter() - start
    factors = [je.design_param_unit(n)[1] for n in names]
    of = f"loss_{args.of}"
    if of not in data:
        of = "loss_total" if "loss_total" in data else next(k for k in data if k.startswith("loss"))
    plots.sweep_figure(data, [je.design_key(n) for n in names], factors, out, of)
    _report_sweep(data, names, designs, of, wall)
    print(f"wrote {args.out}: sweep.npz, sweep.png")
    return 0


# ---------------------------------------------------------------- optimise


def _add_optimise(sub) -> None:
    p = sub.add_parser(
        "optimise",
        help="minimise friction over design parameters under film, asperity, slap limits",
        description="Gradient-based constrained optimisation (augmented Lagrangian, projected "
        "quasi-Newton steps with a line search, or Adam); writes DIR/history.csv every step, "
        "DIR/optimum.toml and figures.",
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="engine file")
    p.add_argument(
        "--vary",
        required=True,
        metavar="NAME[,NAME...]",
        help="design parameter names (je.design_params)",
    )
    p.add_argument("--steps", type=int, default=40, metavar="N", help="most steps (default 40)")
    p.add_argument("--resume", action="store_true", help="continue the run in DIR")
    _add_problem(p)
    p.add_argument("--tol", type=float, default=1e-3, help="projected-gradient tolerance")
    p.add_argument(
        "--method",
        choices=("quasi-newton", "adam"),
        default="quasi-newton",
        help="inner solver (default quasi-newton: monotone, with a line search)",
    )
    p.add_argument(
        "--lr",
        type=float,
        default=0.1,
        help="first step (quasi-newton) or Adam step, in unit-box variables (default 0.1)",
    )
    _common(p, "history.csv, optimum.toml and figures")


def _add_problem(p) -> None:
    """The optimise arguments that make its problem: box, constraints, objective, points."""
    p.add_argument(
        "--bound",
        action="append",
        default=[],
        metavar="NAME_UNIT=LOW:HIGH",
        help="search box in TOML units, e.g. crank_offset_mm=-5:5 (repeatable)",
    )
    p.add_argument(
        "--film-min",
        action="append",
        default=[],
        metavar="CONJUNCTION=RATIO",
        help="minimum film ratio h/sigma, e.g. bearing1=3 (repeatable)",
    )
    p.add_argument(
        "--asperity-max",
        action="append",
        default=[],
        metavar="CONJUNCTION=N",
        help="maximum peak asperity load in N, e.g. ring=600 (repeatable)",
    )
    p.add_argument("--no-slap", action="store_true", help="drop the piston-slap constraint")
    p.add_argument("--objective", default="total", help="loss(es) to minimise, comma separated")
    p.add_argument("--fmep", action="store_true", help="minimise FMEP instead of energy per cycle")
    p.add_argument(
        "--point",
        action="append",
        default=[],
        metavar="RPM:NM[:WEIGHT]",
        help="duty-cycle operating point (speed rpm, load N m, weight); repeatable",
    )


def _pairs(items, flag, lo_ok):
    from .objectives import CONJUNCTIONS

    out = {}
    for item in items:
        name, eq, text = item.partition("=")
        if not eq or name not in CONJUNCTIONS:
            raise UsageError(
                f"{flag} {item!r}: write CONJUNCTION=VALUE, CONJUNCTION one of {', '.join(CONJUNCTIONS)}"
            )
        v = float(_number(text, f"{flag} {name}"))
        if not lo_ok(v):
            raise UsageError(f"{flag} {name}={text}: allowed value > 0")
        out[name] = v
    return out


def _points(items, base) -> list:
    """((speed rad/s, load torque N m), weight) of each --point RPM:NM[:WEIGHT]."""
    rpm = je.design_param_unit("speed")[1]
    points = []
    for item in items:
        fields = item.split(":")
        if len(fields) not in (2, 3):
            raise UsageError(f"--point {item!r}: write RPM:NM or RPM:NM:WEIGHT")
        speed = float(_number(fields[0], "--point speed_rpm")) * rpm
        load = float(_number(fields[1], "--point load_torque_nm"))
        w = float(_number(fields[2], "--point weight")) if len(fields) == 3 else 1.0
        try:
            je.validate(je.with_params(base, speed=speed, load_torque=load))
        except je.ConfigError as exc:
            raise UsageError(f"--point {item}: {exc}") from None
        if not w > 0:
            raise UsageError(f"--point weight = {w:g}: allowed weight > 0")
        points.append(((speed, load), w))
    return points


def _spec(args, base):
    """The optimisation problem of the arguments (`objectives.Spec`)."""
    from . import objectives as obj

    points = _points(args.point, base)
    try:
        return obj.Spec(
            objective=tuple(s.strip() for s in args.objective.split(",")),
            measure="fmep" if args.fmep else "energy",
            points=tuple(p for p, _ in points) or None,
            weights=tuple(w for _, w in points) or None,
            film_limits=_pairs(args.film_min, "--film-min", lambda v: v > 0),
            asperity_limits=_pairs(args.asperity_max, "--asperity-max", lambda v: v > 0),
            slap=not args.no_slap,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_optimise_args(args) -> None:
    if args.steps < 1:
        raise UsageError(f"--steps {args.steps}: allowed --steps >= 1")
    if not args.tol > 0:
        raise UsageError(f"--tol {args.tol:g}: allowed --tol > 0")
    if not 0 < args.lr <= 1:
        raise UsageError(f"--lr {args.lr:g}: allowed 0 < --lr <= 1 (unit-box variables)")


def _bounds(items) -> dict:
    """name -> (low, high) [SI] of the --bound NAME_UNIT=LOW:HIGH items."""
    bounds = {}
    for item in items:
        name, factor, key, (a, b) = _key_range(item, "--bound", 2)
        bounds[name] = (float(_number(a, key)) * factor, float(_number(b, key)) * factor)
    return bounds


def _print_step(k, n, row) -> None:
    """One optimiser step on stderr (optimise's `progress`)."""
    print(
        f"step {k}/{n}: objective {row['objective']:.6g}  max g {row['max_violation']:+.3g}  "
        f"|grad| {row['grad_norm']:.3g}  ({row['simulations']} simulations)",
        file=sys.stderr,
        flush=True,
    )


def _report_optimise(res, engine, args) -> None:
    """The optimum: optimum.toml and the figures into the output folder, a summary on stdout."""
    from . import plots

    out = Path(args.out).absolute()
    best = je.with_params(engine, **res.x)
    tmp = out / f".optimum.toml.{os.getpid()}.tmp"
    je.dump(best, tmp)
    os.replace(tmp, out / "optimum.toml")
    plots.history_figures(res.history, out)
    for s in res.skipped:
        say(f"constraint {s} skipped: the model has no channel for it")
    status = {
        "converged": "converged",
        "steps": f"stopped after {res.steps} steps",
        "line search": f"stopped after {res.steps} steps: no descent left within the noise",
    }[res.stop]
    print(f"optimise: {status}; {'feasible' if res.feasible else 'NO feasible design found'}")
    first = res.history[0]["objective"]
    print(
        f"  objective {res.objective:.6g} (start {first:.6g}, {100 * (res.objective / first - 1):+.2f} %)"
    )
    for n, x in res.x.items():
        print(f"  {je.design_key(n)} = {x / je.design_param_unit(n)[1]:.6g}")
    print(
        f"wrote {args.out}: history.csv, state.npz, optimum.toml, optimise_history.png, design_trajectory.png"
    )


def _run_optimise(args, extra: dict) -> int:
    import numpy as np

    from .optimise import Variables, optimise

    out = Path(args.out).absolute()
    check_out_dir(out)
    _check_optimise_args(args)
    names = [n.strip() for n in args.vary.split(",") if n.strip()]
    base = _base_engine(args.config)
    bounds = _bounds(args.bound)
    spec = _spec(args, base)
    try:
        Variables.make(base, names, bounds)  # every name and bound, before compiling
    except je.ConfigError as exc:
        raise UsageError(str(exc)) from None
    engine = engine_from_args(args.config, {})
    if args.resume and not (out / "state.npz").is_file():
        say(f"--resume: no state in {args.out}; starting afresh")
    say(f"optimising {', '.join(map(je.design_key, names))} (the first step compiles) ...")
    try:
        res = optimise(
            engine,
            names,
            spec,
            options=_options(args, extra),
            bounds=bounds,
            steps=args.steps,
            tol=args.tol,
            method=args.method,
            learning_rate=args.lr,
            out=out,
            resume=args.resume,
            progress=_print_step,
        )
    except je.ConfigError as exc:
        raise UsageError(str(exc)) from None
    except je.SimulationError as exc:
        raise UsageError(f"simulation failed: {str(exc).splitlines()[0]}") from None
    _report_optimise(res, engine, args)
    return 0 if np.isfinite(res.objective) else 1


# ---------------------------------------------------------------- sensitivity


def _add_sensitivity(sub) -> None:
    p = sub.add_parser(
        "sensitivity",
        help="normalised sensitivities of every loss and constraint quantity",
        description="d ln q / d ln p of losses, film ratios, asperity loads and slap energy "
        "to every design parameter from one reverse-mode pass; DIR/sensitivity.csv, "
        "DIR/tornado.png.",
    )
    p.add_argument("config", nargs="?", metavar="CONFIG.toml", help="engine file")
    p.add_argument("--of", default="total", metavar="LOSS", help="loss of the tornado chart")
    _common(p, "sensitivity.csv and tornado.png")


def _run_sensitivity(args, extra: dict) -> int:
    from . import plots
    from .objectives import CONJUNCTIONS
    from .sensitivity import column_labels, sensitivity_table, write_csv

    out = Path(args.out).absolute()
    check_out_dir(out)
    if args.of not in CONJUNCTIONS + ("total",):
        raise UsageError(f"--of {args.of!r}: allowed {', '.join(CONJUNCTIONS + ('total',))}")
    _base_engine(args.config)
    engine = engine_from_args(args.config, {})
    say("sensitivities: one simulation and its reverse pass (compiles first) ...")
    try:
        names, values, _, _, S = sensitivity_table(engine, options=_options(args, extra))
    except je.SimulationError as exc:
        raise UsageError(f"simulation failed: {str(exc).splitlines()[0]}") from None
    key = f"loss_{args.of}"
    if key not in names:
        raise UsageError(f"--of {args.of}: the {args.model} model has no {args.of} loss")
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "sensitivity.csv", engine, names, values, S)
    labels = column_labels(engine)
    plots.tornado(labels, S[names.index(key)], args.of, out)
    row = S[names.index(key)]
    print(f"sensitivity of {key} = {values[names.index(key)]:.6g} J/cycle (d ln q / d ln p):")
    for i in sorted(range(len(row)), key=lambda i: -abs(row[i])):
        print(f"  {labels[i]:<28} {row[i]:+.4g}")
    print(f"wrote {args.out}: sensitivity.csv, tornado.png")
    return 0


SWEEP = (_add_sweep, _run_sweep)
OPTIMISE = (_add_optimise, _run_optimise)
SENSITIVITY = (_add_sensitivity, _run_sensitivity)
