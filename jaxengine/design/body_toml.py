"""TOML sections of the elastic bodies: `[crankshaft]` and `[connecting_rod]`.

A section makes the body elastic (`design.bodies.ElasticCrank` / `ElasticRod`); keys it
leaves out come from the base engine's body, or from the defaults when the base body is
rigid. `elastic = false` makes the body rigid. Keys carry their unit as the engine
sections' do (`web_thickness_mm = 18`); the dimensions the multibody model sets itself
(the crank radius, the bearing positions, the rod length) have no key. `dumps` writes
every key of an elastic body, and `elastic = false` for a rigid one, so `load(dump(e))`
is `e` whatever the base.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .bodies import ElasticCrank, ElasticRod
from .params import _at
from .units import UNITS, ConfigError, Field, check_field, number_to_si, to_toml

BODIES = {"crankshaft": ElasticCrank, "connecting_rod": ElasticRod}
"""TOML section -> the elastic body it builds (the Engine attribute of the same name)."""

_MATERIAL = [
    (("geometry", "material", "young"), "young_modulus", "gpa", dict(lo=1.0, hi=2000.0)),
    (("geometry", "material", "shear"), "shear_modulus", "gpa", dict(lo=1.0, hi=2000.0)),
    (("geometry", "material", "density"), "density", "kg_per_m3", dict(lo=100.0, hi=3e4)),
]
_COMMON = [
    (("damping_ratio",), "damping_ratio", "", dict(lo=0.0, hi=1.0, hi_open=True)),
    (("stiffness_scale",), "stiffness_scale", "", dict(lo=0.0, lo_open=True, hi=1e12)),
]
_POS = dict(lo=0.0, lo_open=True)

_NUMBERS = {
    "crankshaft": _COMMON
    + [
        (("geometry", name), name, unit, dict(_POS, hi=hi))
        for name, unit, hi in (
            ("journal_radius", "mm", 500.0),
            ("pin_radius", "mm", 500.0),
            ("pin_length", "mm", 1000.0),
            ("web_thickness", "mm", 500.0),
            ("web_width", "mm", 1000.0),
            ("counterweight_radius", "mm", 1000.0),
            ("counterweight_mass", "kg", 1000.0),
            ("flywheel_mass", "kg", 1e4),
            ("flywheel_polar_inertia", "kg_m2", 1e4),
            ("flywheel_diametral_inertia", "kg_m2", 1e4),
        )
    ]
    + [(("geometry", "flywheel_position"), "flywheel_position", "mm", dict(lo=-5e3, hi=5e3))]
    + _MATERIAL,
    "connecting_rod": _COMMON
    + [
        (("geometry", name), name, unit, dict(_POS, hi=hi, **extra))
        for name, unit, hi, extra in (
            ("width", "mm", 500.0, {}),
            ("big_end_depth", "mm", 500.0, {}),
            ("small_end_depth", "mm", 500.0, {}),
            ("big_end_mass", "kg", 100.0, {}),
            ("big_end_inertia", "kg_m2", 10.0, dict(length=3)),
            ("small_end_mass", "kg", 100.0, {}),
            ("small_end_inertia", "kg_m2", 10.0, dict(length=3)),
        )
    ]
    + _MATERIAL,
}
"""Section -> (attribute path in the body, key stem, unit suffix, range) of each number."""

_COUNTS = {
    "crankshaft": [
        (("modes",), "modes", 1, 30),
        (("fixed_interface_modes",), "fixed_interface_modes", 1, 100),
        (("geometry", "elements_per_segment"), "elements_per_segment", 1, 50),
    ],
    "connecting_rod": [
        (("modes",), "modes", 0, 20),
        (("geometry", "n_elements"), "n_elements", 2, 200),
    ],
}
"""Section -> (attribute path, key, lo, hi) of each whole-number (static) setting."""


def _fields(section: str) -> list[tuple[tuple[str, ...], Field]]:
    out = []
    for path, name, unit, kw in _NUMBERS[section]:
        out.append((path, Field(section, name, UNITS[unit], **kw)))
    return out


def _replace(obj, path, value):
    """`obj` with the attribute at `path` replaced (each level rebuilt by its __init__)."""
    if len(path) == 1:
        return dataclasses.replace(obj, **{path[0]: value})
    inner = _replace(getattr(obj, path[0]), path[1:], value)
    return dataclasses.replace(obj, **{path[0]: inner})


def field(section: str, path: tuple[str, ...]) -> Field:
    """The Field (unit, range) of the number at `path` in a body section."""
    return dict(_fields(section))[path]


def keys(section: str) -> list[str]:
    """Every TOML key of a body section."""
    return (
        ["elastic"] + [f.key for _, f in _fields(section)] + [k for _, k, _, _ in _COUNTS[section]]
    )


def _count(raw, section: str, key: str, lo: int, hi: int, prefix: str) -> int:
    where = f"{prefix}{section}.{key}"
    if isinstance(raw, bool) or not isinstance(raw, int):
        raise ConfigError(f"{where} = {raw!s}: expected a whole number, {lo} <= {key} <= {hi}")
    if not lo <= raw <= hi:
        raise ConfigError(f"{where} = {raw}: out of range; allowed {lo} <= {key} <= {hi}")
    return raw


def from_table(section: str, table: dict, base, prefix: str = ""):
    """The body a TOML section describes (None: rigid), from `base`'s body or defaults."""
    elastic = table.get("elastic", True)
    if not isinstance(elastic, bool):
        raise ConfigError(f"{prefix}{section}.elastic = {elastic!s}: expected true or false")
    if not elastic:
        extra = [k for k in table if k != "elastic"]
        if extra:
            raise ConfigError(
                f"{prefix}{section}: elastic = false takes no other keys (got {extra[0]})"
            )
        return None
    body = base if base is not None else BODIES[section]()
    by_key = {f.key: (path, f) for path, f in _fields(section)}
    counts = {key: (path, lo, hi) for path, key, lo, hi in _COUNTS[section]}
    for key, raw in table.items():
        if key == "elastic":
            continue
        if key in by_key:
            path, field = by_key[key]
            if field.length:
                if not isinstance(raw, list) or len(raw) != field.length:
                    raise ConfigError(
                        f"{prefix}{field.path}: expected a list of {field.length} numbers, "
                        f"each {field.allowed()}"
                    )
                value = jnp.asarray([number_to_si(x, field, prefix) for x in raw])
            else:
                value = jnp.asarray(number_to_si(raw, field, prefix))
            check_field(field, value, prefix)
            body = _replace(body, path, value)
        elif key in counts:
            path, lo, hi = counts[key]
            body = _replace(body, path, _count(raw, section, key, lo, hi, prefix))
        else:
            import difflib

            close = difflib.get_close_matches(key, keys(section), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(
                f"{prefix}{section}.{key}: unknown key{hint}; keys of [{section}]: "
                f"{', '.join(keys(section))}",
                f"{section}.{key}",
            )
    return body


def to_table(section: str, body) -> dict:
    """Every key of an elastic body (`elastic = false` alone for a rigid one)."""
    if body is None:
        return {"elastic": False}
    out: dict = {"elastic": True}
    for path, field in _fields(section):
        v = np.asarray(_at(body, path), dtype=np.float64)
        if v.ndim:
            out[field.key] = [to_toml(float(x), field.unit) for x in v]
        else:
            out[field.key] = to_toml(float(v), field.unit)
    for path, key, _, _ in _COUNTS[section]:
        out[key] = int(_at(body, path))
    return out


def validate(engine, prefix: str = "") -> None:
    """Check the numbers of the engine's elastic bodies against their ranges."""
    for section in BODIES:
        body = getattr(engine, section)
        if body is None:
            continue
        for path, field in _fields(section):
            check_field(field, _at(body, path), prefix)
