"""TOML engine files and `--set` values: engineers' units in, SI `Engine` out.

A file has one section per `Engine` group (`[geometry]`, `[masses]`, ... `[operating]`)
and one key per leaf with its unit appended (`bore_mm = 75`, see `units.FIELDS`); the
optional `[crankshaft]` and `[connecting_rod]` make those bodies elastic (`body_toml`).
Keys a file leaves out come from a base engine. Everything is checked before anything is
compiled; every problem is a `ConfigError` whose message is one line naming the key, the
value and unit, and the allowed range.

`dump` writes every key, with decimals chosen so that `load(dump(e))` is `e` bit for bit.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import tomllib
from decimal import Decimal
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tomli_w

from . import body_toml, units
from .params import _ELASTIC_PATHS, _PARAM_PATHS, Engine
from .units import (
    FIELDS,
    GROUPS,
    ConfigError,
    Field,
    check_field,
    number_to_si,
    show_raw,
    to_si,
    to_toml,
)

__all__ = [
    "DESIGN_PARAM_UNITS",
    "ConfigError",
    "design_key",
    "design_param_from_key",
    "design_param_unit",
    "dump",
    "dumps",
    "load",
    "loads",
    "parse_set",
    "validate",
]

_CSV_KEY = "measured_pressure_csv"
_HEADER = """\
# jaxengine engine parameters, written by jaxengine.dump: every key, engineers' units
# in the key names (mm, um, deg, rpm, ...). Load it with jaxengine.load(path); a file may
# give only some keys, the rest come from the base engine (the Ricardo E6 preset).
# combustion.measured_pressure_bar = [] selects the Wiebe model; a list (or
# measured_pressure_csv = "trace.csv") is a measured trace over crank angle [-360, 360) deg.
# [crankshaft] and [connecting_rod]: elastic = true gives that body its beam model reduced
# by Craig-Bampton (dimensions assumed where the paper is silent); false keeps it rigid.

"""


def _design_field(name: str) -> Field:
    """The unit and range of a design parameter, as a Field named after it."""
    if name in _PARAM_PATHS:
        field = FIELDS[_PARAM_PATHS[name]]
    else:
        section, *path = _ELASTIC_PATHS[name]
        field = body_toml.field(section, tuple(path))
    return dataclasses.replace(field, name=name, group="")


DESIGN_PARAM_UNITS: dict[str, tuple[str, float]] = {
    name: (_design_field(name).unit.suffix, _design_field(name).unit.factor)
    for name in (*_PARAM_PATHS, *_ELASTIC_PATHS)
}
"""Design parameter name -> (unit suffix, factor to SI): `crank_offset -> ("mm", 1e-3)`.
The CLI key is `design_key(name)` (`crank_offset_mm`); dimensionless names stay bare."""


# ---------------------------------------------------------------- keys


def _hint(word: str, choices) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _key_problem(key: str, fields: list[Field]) -> str | None:
    """Why `key` is not one of `fields`' keys, if it names one of them with a bad unit."""
    stems = [f for f in fields if key == f.name or key.startswith(f.name + "_")]
    if not stems:
        return None
    field = max(stems, key=lambda f: len(f.name))
    if not field.unit.suffix:
        return f"{field.name} is dimensionless: write {field.key}"
    if key == field.name:
        return f"missing unit: write {field.key} ({field.unit.label})"
    unit = key[len(field.name) + 1 :]
    return f"wrong unit '{unit}': write {field.key} ({field.unit.label})"


def _resolve(section: str, key: str, prefix: str) -> Field:
    """The field a TOML key of `section` names, or a ConfigError saying why none."""
    fields = [f for (g, _), f in FIELDS.items() if g == section]
    for field in fields:
        if key == field.key:
            return field
    where = f"{prefix}{section}.{key}"
    problem = _key_problem(key, fields)
    if problem:
        raise ConfigError(f"{where}: {problem}", f"{section}.{key}")
    elsewhere = [f.group for f in FIELDS.values() if f.key == key]
    also = f"; {key} belongs in [{elsewhere[0]}]" if elsewhere else ""
    keys = [f.key for f in fields] + ([_CSV_KEY] if section == "combustion" else [])
    raise ConfigError(
        f"{where}: unknown key{_hint(key, keys)}{also}; keys of [{section}]: {', '.join(keys)}",
        f"{section}.{key}",
    )


# ---------------------------------------------------------------- values


def _value(raw, field: Field, prefix: str):
    """The SI value of a TOML value: a float, a tuple (positions), an array or None (trace)."""
    if field.length is None:
        return number_to_si(raw, field, prefix)
    what = f"a list of {field.length or 'at least 2'} numbers"
    n_ok = isinstance(raw, list) and (len(raw) == field.length or field.length == 0)
    if not n_ok:
        got = f"{len(raw)} numbers" if isinstance(raw, list) else type(raw).__name__
        raise ConfigError(
            f"{prefix}{field.path} = {show_raw(raw)}: {got}, expected {what}; "
            f"allowed each {field.allowed()}",
            field.path,
        )
    values = [number_to_si(x, field, prefix, what) for x in raw]
    if field.length == 0:  # the measured trace; [] selects the Wiebe model
        return jnp.asarray(np.array(values, dtype=np.float64)) if values else None
    return tuple(values)


def _csv_trace(raw, folder: Path | None, prefix: str):
    """The measured pressure trace [Pa] named by `measured_pressure_csv`."""
    key = f"combustion.{_CSV_KEY}"
    if not isinstance(raw, str):
        raise ConfigError(f"{prefix}{key} = {show_raw(raw)}: expected a file name in quotes", key)
    path = Path(raw) if folder is None or Path(raw).is_absolute() else folder / raw
    from ..physics.gas import load_pressure_trace  # lazy: gas imports the whole model

    try:
        return load_pressure_trace(path)
    except (OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{prefix}{key} = {raw!r}: {first}", key) from exc


SECTIONS = GROUPS + tuple(body_toml.BODIES)
"""Every TOML section: the Engine groups, then the elastic bodies."""


def _overrides(doc: dict, folder: Path | None, prefix: str) -> dict[tuple[str, str], object]:
    """(group, field) -> SI value for every key of a parsed TOML document's engine
    sections (the body sections are read by `body_toml`)."""
    out: dict[tuple[str, str], object] = {}
    for section, table in doc.items():
        if not isinstance(table, dict):
            home = [f.group for f in FIELDS.values() if f.key == section]
            fix = f"write it under [{home[0]}]" if home else f"sections: {', '.join(SECTIONS)}"
            raise ConfigError(f"{prefix}{section}: a key outside any section; {fix}", section)
        if section in body_toml.BODIES:
            continue
        if section not in GROUPS:
            raise ConfigError(
                f"{prefix}[{section}]: unknown section{_hint(section, SECTIONS)}; "
                f"sections: {', '.join(SECTIONS)}",
                section,
            )
        if section == "combustion" and _CSV_KEY in table:
            if "measured_pressure_bar" in table:
                raise ConfigError(
                    f"{prefix}combustion: give measured_pressure_bar or {_CSV_KEY}, not both",
                    f"combustion.{_CSV_KEY}",
                )
            out[("combustion", "measured_pressure")] = _csv_trace(table[_CSV_KEY], folder, prefix)
        for key, raw in table.items():
            if section == "combustion" and key == _CSV_KEY:
                continue
            field = _resolve(section, key, prefix)
            out[(field.group, field.name)] = _value(raw, field, prefix)
    return out


def _build(base: Engine, overrides: dict[tuple[str, str], object], bodies: dict) -> Engine:
    """`base` with the given leaves replaced (each group rebuilt through its converters)
    and the elastic bodies of `bodies` (section -> body or None) set."""
    groups = {}
    for group in GROUPS:
        old = getattr(base, group)
        kwargs = {f.name: getattr(old, f.name) for f in dataclasses.fields(old)}
        kwargs.update({name: v for (g, name), v in overrides.items() if g == group})
        groups[group] = type(old)(**kwargs)
    for section in body_toml.BODIES:
        groups[section] = bodies.get(section, getattr(base, section))
    return type(base)(**groups)


def validate(engine: Engine, prefix: str = "") -> None:
    """Check every leaf of `engine`, its elastic bodies' included, against its range and
    the assembly conditions (`units.validate`); silent on traced engines."""
    units.validate(engine, prefix=prefix)
    if not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(engine)):
        body_toml.validate(engine, prefix=prefix)


# ---------------------------------------------------------------- load / dump


def _read(source) -> tuple[str, str, Path | None]:
    """(text, message prefix, folder for relative paths) of a path or TOML text."""
    if isinstance(source, str) and ("\n" in source or "=" in source):
        try:
            is_file = Path(source).is_file()
        except OSError:  # too long to be a file name
            is_file = False
        if not is_file:
            return source, "", None
    path = Path(os.fspath(source))
    try:
        return path.read_text(encoding="utf-8"), f"{path}: ", path.parent
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({type(exc).__name__})", str(path)) from None


def _from_text(text: str, base, calibrate: bool, prefix: str, folder: Path | None) -> Engine:
    """Parse, convert, check and (maybe) calibrate; `prefix` starts every message."""
    try:
        doc = tomllib.loads(text, parse_float=Decimal)  # Decimal keeps every written digit
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{prefix}TOML syntax error: {exc}") from None
    overrides = _overrides(doc, folder, prefix)
    if base is None:
        from .presets import ricardo_e6

        base = ricardo_e6(calibrate=False)
    bodies = {
        section: body_toml.from_table(section, doc[section], getattr(base, section), prefix)
        for section in body_toml.BODIES
        if section in doc
    }
    engine = _build(base, overrides, bodies)
    validate(engine, prefix=prefix)
    given_heat = ("combustion", "heat_release") in overrides
    if calibrate and not given_heat:
        from ..physics.gas import calibrate_heat_release  # lazy: compiles the cycle model

        engine = calibrate_heat_release(engine)
    return engine


def load(
    source: str | os.PathLike, base: Engine | None = None, *, calibrate: bool = True
) -> Engine:
    """Read an engine from a TOML file (or TOML text), engineers' units to SI.

    Args:
        source: a path, or TOML text (a str containing a newline or '=' that is not
            the name of an existing file).
        base: the engine that supplies every key the file leaves out; default the
            Ricardo E6 preset, uncalibrated.
        calibrate: when the file gives no `combustion.heat_release_j`, set the heat
            release with `gas.calibrate_heat_release` so that the steady brake torque
            equals the load torque (an engine with a measured trace is left alone).

    Returns:
        The engine (SI units), checked by `validate`.

    Raises:
        ConfigError: one line naming the file, key, value, unit and allowed range.
    """
    text, prefix, folder = _read(source)
    return _from_text(text, base, calibrate, prefix, folder)


def loads(text: str, base: Engine | None = None, *, calibrate: bool = True) -> Engine:
    """An engine from TOML text (relative CSV paths are taken from the working folder);
    see `load`."""
    return _from_text(text, base, calibrate, "", None)


def _concrete(engine: Engine, field: Field) -> np.ndarray | None:
    value = getattr(getattr(engine, field.group), field.name)
    if value is None:
        return None
    try:
        v = np.asarray(value, dtype=np.float64)
    except Exception as exc:  # a tracer
        raise ConfigError(
            f"dump needs concrete values; {field.path} is {type(value).__name__}"
        ) from exc
    want = 1 if field.length is not None else 0
    if v.ndim != want or (field.length and v.shape[0] != field.length):
        raise ConfigError(f"dump writes one engine; {field.path} has shape {v.shape}", field.path)
    return v


def dumps(engine: Engine) -> str:
    """The complete TOML text of `engine` (every key; `loads` gives it back exactly)."""
    doc: dict[str, dict] = {group: {} for group in GROUPS}
    for field in FIELDS.values():
        v = _concrete(engine, field)
        if v is None:
            doc[field.group][field.key] = []
        elif v.ndim:
            doc[field.group][field.key] = [to_toml(float(x), field.unit) for x in v]
        else:
            doc[field.group][field.key] = to_toml(float(v), field.unit)
    for section in body_toml.BODIES:
        doc[section] = body_toml.to_table(section, getattr(engine, section))
    return _HEADER + tomli_w.dumps(doc)


def dump(engine: Engine, path: str | os.PathLike) -> None:
    """Write `engine` to a TOML file that `load` reads back bit for bit.

    Args:
        engine: a concrete, unbatched engine.
        path: the file to write (its folder must exist).
    """
    text = dumps(engine)  # build it all first: nothing half-written on error
    Path(path).write_text(text, encoding="utf-8")


# ---------------------------------------------------------------- --set NAME=VALUE


def design_key(name: str) -> str:
    """The CLI / sweep key of a design parameter: `crank_offset` -> `crank_offset_mm`."""
    suffix = DESIGN_PARAM_UNITS[name][0]
    return f"{name}_{suffix}" if suffix else name


def design_param_unit(name: str) -> tuple[str, float]:
    """(TOML unit suffix, SI size of one such unit) of a design parameter:
    `crank_offset` -> `("mm", 1e-3)`, `speed` -> `("rpm", 2 pi / 60)`; a dimensionless
    parameter has suffix "" and factor 1. A value in TOML units is `si / factor`.

    Raises:
        ConfigError: `name` is not a design parameter (`DESIGN_PARAMS` or
            `ELASTIC_DESIGN_PARAMS`).
    """
    if name not in DESIGN_PARAM_UNITS:
        known = ", ".join(DESIGN_PARAM_UNITS)
        raise ConfigError(
            f"{name!r}: unknown design parameter{_hint(name, DESIGN_PARAM_UNITS)}; known: {known}",
            name,
        )
    return DESIGN_PARAM_UNITS[name]


def design_param_from_key(key: str) -> tuple[str, float]:
    """(design parameter name, factor to SI) of a CLI key such as `crank_offset_mm`.

    Raises:
        ConfigError: unknown name (with a did-you-mean), missing or wrong unit.
    """
    keys = {design_key(name): name for name in DESIGN_PARAM_UNITS}
    if key in keys:
        name = keys[key]
        return name, DESIGN_PARAM_UNITS[name][1]
    problem = _key_problem(key, [_design_field(n) for n in DESIGN_PARAM_UNITS])
    if problem:
        raise ConfigError(f"{key}: {problem}", key)
    raise ConfigError(
        f"{key}: unknown design parameter{_hint(key, keys)}; known: {', '.join(keys)}", key
    )


def parse_set(items: list[str]) -> dict[str, float]:
    """Parse CLI `NAME=VALUE` items (`crank_offset_mm=6`) to SI values by design name.

    Args:
        items: strings `KEY=VALUE` with KEY a design parameter and its unit
            (`design_key`); a later item overrides an earlier one.

    Returns:
        `{design parameter name: SI value}`, e.g. `{"crank_offset": 0.006}`.

    Raises:
        ConfigError: missing '=', unknown name, non-number or out-of-range value.
    """
    out: dict[str, float] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(
                f"--set {item!r}: missing '='; write NAME=VALUE, e.g. crank_offset_mm=6"
            )
        key, text = (s.strip() for s in item.split("=", 1))
        name, _ = design_param_from_key(key)
        field = _design_field(name)
        try:
            raw = Decimal(text)
            if not raw.is_finite():
                raise ArithmeticError
        except ArithmeticError:
            raise ConfigError(
                f"{key} = {text!r}: not a number; allowed {field.allowed()}", key
            ) from None
        si = to_si(raw, field.unit)
        check_field(field, si)
        out[name] = si
    return out
