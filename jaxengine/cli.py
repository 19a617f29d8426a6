"""The `jaxengine` command: `jaxengine simulate [CONFIG.toml] [--set NAME=VALUE ...]`.

Engineers' units at this edge only (`--set crank_offset_mm=6`, tables in bar, rpm, N m);
everything behind it is SI. Bad input ends the run before anything is compiled or
written, with exit code 2 and one line `jaxengine: error: ...` on stderr. Outputs are
written into a hidden temporary sibling of the output folder and moved into place at the
end, so an interrupted or failed run leaves no half-written folder.

Each subcommand is one entry of `_COMMANDS`: a function adding its arguments and a
function running it.

Plugin commands: other packages add subcommands under the `jaxengine.commands`
entry-point group (optim registers `sweep`, `optimise` and `sensitivity`). Each entry
point is an `(add_arguments, run)` pair: `add_arguments(subparsers)` adds one argparse
subparser, `run(args, simulate_options) -> exit code` runs it (`simulate_options`: the
extra `jaxengine.simulate` keywords given to `main`). A plugin may use these names of
this module, and no others:

- `UsageError`: raise it for bad input; `main` prints its message as the one error line
  `jaxengine: error: ...` and exits with `EXIT_USAGE` (2).
- `say(message)`: one progress line `jaxengine: message` on stderr.
- `check_out_dir(out)`: refuse an `--out` path that cannot become a folder (UsageError),
  before any work is done.
- `engine_from_args(config, overrides)`: the engine a command runs: the TOML file (or the
  Ricardo E6 preset), SI overrides by design name, validated, heat release calibrated
  unless the file fixes it (UsageError naming the bad key, unit or value).
- `EXIT_USAGE`, `EXIT_IO`: the exit codes of bad input and of outputs not written.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

EXIT_USAGE = 2  # bad input of any kind (argparse's code for usage errors too)
EXIT_IO = 1  # the run succeeded but its outputs could not be written


class UsageError(Exception):
    """Bad command-line input; its message becomes the single error line."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one-line `UsageError`s."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        raise UsageError(message)


def say(message: str) -> None:
    """Print one progress line `jaxengine: message` on stderr (stdout keeps the results)."""
    print(f"jaxengine: {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------- simulate: arguments


def _cycles(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of cycles") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: allowed cycles >= 1")
    return n


def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate one engine and write its channels, losses and figures",
        description="Simulate the engine (default: the periodic steady state) and write "
        "DIR/result.npz, DIR/summary.json, DIR/engine.toml and PNG figures.",
    )
    p.add_argument(
        "config",
        nargs="?",
        metavar="CONFIG.toml",
        help="engine file (keys with units, e.g. bore_mm); default: the Ricardo E6 preset",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a design parameter in its TOML unit, e.g. crank_offset_mm=6 (repeatable)",
    )
    p.add_argument(
        "--cycles",
        type=_cycles,
        metavar="N",
        help="run a transient of N cycles from rest and keep the last "
        "(default: the periodic steady state)",
    )
    p.add_argument(
        "--model",
        choices=sorted(MODELS),
        default="coupled",
        help="coupled (default): piston secondary motion, ring film, crank in its main "
        "bearings, friction; foundation: rigid frictionless crank train",
    )
    p.add_argument(
        "--solver",
        choices=("rodas4", "ros34pw2", "kvaerno5"),  # the keys of `options.SOLVERS`
        default="rodas4",
        help="ODE solver: rodas4 (default, Rosenbrock), ros34pw2 (Rosenbrock-W: cheaper "
        "gradients) or kvaerno5 (ESDIRK + Newton)",
    )
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out/)")


MODELS = {
    "foundation": dict(secondary_motion=False, journal_motion=False, conjunctions=False),
    "coupled": dict(secondary_motion=True, journal_motion=True, conjunctions=True),
}
"""The `jaxengine.Model` fields that --model selects (the others at their defaults)."""

# ---------------------------------------------------------------- simulate: engine


def _fixes_heat_release(path: Path) -> bool:
    """Whether the TOML file sets `combustion.heat_release_j` (then it is not recalibrated)."""
    from .design.units import FIELDS

    doc = tomllib.loads(path.read_text(encoding="utf-8"))  # already parsed once by load
    return FIELDS[("combustion", "heat_release")].key in doc.get("combustion", {})


def engine_from_args(config_path: str | None, overrides: dict | None = None):
    """The engine a command runs: file or preset, overrides applied, checked, calibrated.

    Args:
        config_path: a TOML engine file (keys with units); None: the Ricardo E6 preset.
        overrides: design parameter name -> SI value (`{"crank_offset": 6e-3}`).

    Returns:
        The `Engine`, its heat release calibrated to the brake load unless the file
        sets `combustion.heat_release_j`.

    Raises:
        UsageError: any bad key, unit, value or combination (the ConfigError's message).
    """
    from .design import params, presets, toml
    from .physics import gas

    try:
        if config_path is None:
            engine, fixed = presets.ricardo_e6(calibrate=False), False
        else:
            path = Path(config_path)
            engine = toml.load(path, calibrate=False)
            fixed = _fixes_heat_release(path)
        engine = params.with_params(engine, **(overrides or {}))  # ParamNameError: ConfigError
        toml.validate(engine)
        return engine if fixed else gas.calibrate_heat_release(engine)
    except toml.ConfigError as exc:
        raise UsageError(str(exc)) from None


def check_out_dir(out: Path) -> None:
    """Refuse an output path that cannot become a folder, before any work is done.

    Raises:
        UsageError: `out` exists and is no folder, or its nearest existing parent is not
            a writable folder.
    """
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    existing = out
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: cannot write in {existing}")


# ---------------------------------------------------------------- simulate: run and report


def simulate_options_of(args) -> dict:
    """The `jaxengine.simulate` options of the simulate command's arguments: run
    (`Periodic()`, or `Transient(cycles=N)` for --cycles N), model and solver."""
    from . import options

    return {
        "run": options.Periodic() if args.cycles is None else options.Transient(cycles=args.cycles),
        "model": options.Model(**MODELS[args.model]),
        "solver": options.SOLVERS[args.solver](),
    }


def _simulate(engine, options: dict):
    """Run `simulate` with `options`, reporting progress on stderr."""
    from . import simulate
    from .options import Transient

    start = time.perf_counter()
    if not isinstance(options["run"], Transient):
        say(
            "simulating the periodic steady state (shooting on one cycle; "
            "the first run on this machine compiles for a while) ..."
        )
        result = simulate(engine, **options)
    else:
        say(f"simulating {options['run'].cycles} cycle(s) from rest ...")

        def progress(k: int, n: int) -> None:
            say(f"cycle {k}/{n} done, {time.perf_counter() - start:.1f} s")

        result = simulate(engine, progress=progress, **options)
    say(f"simulation done in {time.perf_counter() - start:.1f} s")
    return result


def summary_rows(result, engine) -> list[tuple[str, str, str]]:
    """(quantity, value, unit) rows of the stdout summary, in engineers' units."""
    import numpy as np

    from .design.units import BAR, RPM
    from .physics.kinematics import CYCLE, displacement_volume

    ch = result.channels
    losses = {k: float(v) for k, v in result.losses.items()}  # friction and its total
    energy = {k: float(v) for k, v in result.energy.items()}
    rows = []
    if "speed" in ch:
        mean = 1.0 / np.mean(1.0 / np.asarray(ch["speed"]))  # time mean on an angle grid
        rows.append(("mean crank speed", f"{mean / RPM:.1f}", "rpm"))
    if "load_work" in energy:
        rows.append(("brake torque (mean)", f"{energy['load_work'] / CYCLE:.2f}", "N m"))
    if "gas_pressure" in ch:
        p = np.asarray(ch["gas_pressure"])
        k = int(np.argmax(p))
        angle = float(np.asarray(ch["crank_angle"])[k])
        rows.append(("peak cylinder pressure", f"{p[k] / BAR:.2f}", f"bar at {angle:.1f} deg"))
    for key in (
        "gas_work",
        "load_work",
        "kinetic_energy_change",
        "film_normal_work",
        "elastic_damping_work",
    ):
        if key in energy:
            rows.append((key.replace("_", " "), f"{energy[key]:.3f}", "J/cycle"))
    friction = [k for k in losses if k != "total"]
    volume = float(displacement_volume(engine.geometry))
    for key in friction + (["total"] if friction else []):
        fmep = losses[key] / volume / BAR
        rows.append(
            (f"friction loss: {key}", f"{losses[key]:.4f}", f"J/cycle  (FMEP {fmep:.4f} bar)")
        )
    return rows


def _table(rows, title: str) -> str:
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    lines = [title] + [f"  {q:<{width}}  {v:>{vwidth}}  {u}" for q, v, u in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------- simulate: outputs


def _write(result, engine, folder: Path) -> list[Path]:
    """Everything a run writes, into `folder` (which exists and is empty)."""
    from . import plotting
    from .design import toml

    result.save(str(folder))
    toml.dump(engine, folder / "engine.toml")
    return plotting.write_figures(result, engine, folder)


def _publish(tmp: Path, out: Path) -> None:
    """Move the finished files of `tmp` into `out` (one rename when `out` is new)."""
    from .plotting import FIGURES

    if not out.exists():
        os.replace(tmp, out)
        return
    made = {f.name for f in tmp.iterdir()}
    for name in FIGURES:  # figures of an earlier run whose channels this run lacks
        stale = out / f"{name}.png"
        if stale.name not in made and stale.is_file():
            stale.unlink()
    for f in tmp.iterdir():
        os.replace(f, out / f.name)


def write_outputs(result, engine, out: Path) -> list[Path]:
    """Write a run's files to `out` atomically enough: via a temporary sibling folder.

    Returns:
        The paths of the files as they lie in `out`.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)  # mkdtemp's 0700 would become the output folder's mode
        names = [p.name for p in _write(result, engine, tmp)]
        _publish(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in ["result.npz", "summary.json", "engine.toml", *names]]


def _run_simulate(args, options: dict) -> int:
    import equinox as eqx

    from .design.toml import ConfigError, parse_set
    from .result import SimulationError

    out = Path(args.out).absolute()
    check_out_dir(out)
    try:
        overrides = parse_set(args.set)
    except ConfigError as exc:
        text = str(exc)
        raise UsageError(text if text.startswith("--set") else f"--set {text}") from None
    engine = engine_from_args(args.config, overrides)
    try:
        result = _simulate(engine, {**simulate_options_of(args), **options})
    except (SimulationError, ConfigError, eqx.EquinoxRuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"simulation failed: {first}") from None
    title = f"jaxengine simulate: {args.config or 'Ricardo E6 preset'}" + (
        f" (last of {args.cycles} cycles)" if args.cycles else " (periodic steady state)"
    )
    print(_table(summary_rows(result, engine), title), flush=True)
    try:
        paths = write_outputs(result, engine, out)
    except OSError as exc:
        say(f"error: cannot write {args.out}: {exc.strerror or exc}")
        return EXIT_IO
    figures = sum(p.suffix == ".png" for p in paths)
    print(f"wrote {args.out}: result.npz, summary.json, engine.toml and {figures} figures")
    return 0


# ---------------------------------------------------------------- parser and entry point

_COMMANDS: dict[str, tuple[Callable, Callable]] = {
    "simulate": (_add_simulate, _run_simulate),
}


def build_parser() -> argparse.ArgumentParser:
    """The `jaxengine` argument parser (one subparser per entry of `_COMMANDS`)."""
    parser = _Parser(
        prog="jaxengine",
        description="Differentiable piston-conrod-crank tribo-dynamics (JAX).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _COMMANDS.update(_plugin_commands())
    for add, _ in _COMMANDS.values():
        add(sub)
    return parser


def _plugin_commands() -> dict[str, tuple[Callable, Callable]]:
    """Commands other packages register under the `jaxengine.commands` entry-point group
    (optim's sweep, optimise, sensitivity), each an (add_arguments, run) pair; jaxengine
    itself never imports them."""
    from importlib.metadata import entry_points

    return {
        ep.name: ep.load()
        for ep in entry_points(group="jaxengine.commands")
        if ep.name != "simulate"  # a plugin cannot replace the built-in command
    }


def main(argv: list[str] | None = None, *, simulate_options: dict | None = None) -> int:
    """Run the `jaxengine` command line.

    Args:
        argv: the arguments after the program name (default `sys.argv[1:]`).
        simulate_options: `jaxengine.simulate` options for embedding and tests, e.g.
            `{"model": je.Model(...), "output": je.Output(n_save=360)}`; each replaces
            the one the command's arguments give (the command line itself takes none).

    Returns:
        The exit code: 0 on success, 2 on bad input, 1 when outputs cannot be written.
    """
    try:
        args = build_parser().parse_args(argv)
        from .cache import enable_compilation_cache
        from .devices import configure_cpu

        try:
            configure_cpu()  # the command owns its process: one CPU device per core
        except ValueError as exc:  # a bad JAXENGINE_CPU_DEVICES
            raise UsageError(str(exc)) from None
        enable_compilation_cache()
        _, run = _COMMANDS[args.command]
        return run(args, dict(simulate_options or {}))
    except UsageError as exc:
        print(f"jaxengine: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as exc:  # --help, --version
        return exc.code if isinstance(exc.code, int) else 0
    except KeyboardInterrupt:
        print("jaxengine: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
