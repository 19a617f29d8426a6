"""Units at the edge: the TOML key, SI factor and allowed range of every `Engine` leaf.

Inside the code everything is SI (angles in rad, temperatures in deg C, see `params`);
TOML files and the CLI speak engineers' units with the unit in the key (`bore_mm`,
`clearance_um`, `speed_rpm`). A dimensionless field keeps its bare name
(`compression_ratio`).

A TOML number `x` becomes the float nearest to the exact product `x * factor`, with
`factor` the float constant of `UNITS` (the same rounding as `75 * 1e-3` in the
presets); `to_toml` writes the shortest decimal that converts back to the very same
float, so a dump and a load round-trip bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction

import jax
import numpy as np

RPM = 2.0 * math.pi / 60.0
"""One revolution per minute in rad/s."""
BAR = 1e5
"""One bar in Pa."""
MM = 1e-3
"""One millimetre in m."""
UM = 1e-6
"""One micrometre in m."""


class ConfigError(ValueError):
    """Bad configuration or input value; the message is one line naming the key,
    the value with its unit and the allowed range.

    Attributes:
        key: the offending key (`geometry.bore_mm`, `crank_offset_mm`), or None.
    """

    def __init__(self, message: str, key: str | None = None):
        super().__init__(" ".join(str(message).split()))
        self.key = key


class ParamNameError(ConfigError, KeyError):
    """A design parameter name that is unknown, or names a beam dimension of a body the
    engine has rigid. A `ConfigError` (one-line message for the CLI and optim) and a
    `KeyError` (a name lookup that failed), so callers catching either see it."""

    __str__ = ValueError.__str__  # KeyError's would quote the message


@dataclass(frozen=True)
class Unit:
    """A unit as written in a key suffix.

    Attributes:
        suffix: the key suffix (`mm`); empty for dimensionless.
        factor: multiply a value in this unit by it to get the SI (code) value.
        label: how the unit is printed in messages (`mm`, `kg m^2`).
    """

    suffix: str
    factor: float
    label: str


UNITS: dict[str, Unit] = {
    u.suffix: u
    for u in (
        Unit("", 1.0, ""),
        Unit("mm", MM, "mm"),
        Unit("um", UM, "um"),
        Unit("kg", 1.0, "kg"),
        Unit("kg_m2", 1.0, "kg m^2"),
        Unit("kg_m", 1.0, "kg m"),
        Unit("deg", math.pi / 180.0, "deg"),
        Unit("deg_btdc", math.pi / 180.0, "deg BTDC"),
        Unit("c", 1.0, "degC"),  # temperatures stay in Celsius inside (Vogel law)
        Unit("k", 1.0, "K"),
        Unit("bar", BAR, "bar"),
        Unit("mpa", 1e6, "MPa"),
        Unit("gpa", 1e9, "GPa"),
        Unit("pa", 1.0, "Pa"),
        Unit("rpm", RPM, "rpm"),
        Unit("nm", 1.0, "N m"),
        Unit("nm_s_per_rad", 1.0, "N m s/rad"),
        Unit("j", 1.0, "J"),
        Unit("w_per_m_k", 1.0, "W/(m K)"),
        Unit("j_per_kg_k", 1.0, "J/(kg K)"),
        Unit("kg_per_m3", 1.0, "kg/m^3"),
    )
}


@dataclass(frozen=True)
class Field:
    """One `Engine` leaf as it appears at the edge.

    Attributes:
        group: the Engine group (`geometry`), also the TOML section.
        name: the field name in the group (`bore`).
        unit: the TOML unit.
        lo, hi: allowed range in TOML units (`None`: unbounded).
        lo_open, hi_open: whether the bound itself is excluded.
        length: number of entries for list-valued fields (None: scalar; 0: any length).
    """

    group: str
    name: str
    unit: Unit
    lo: float | None
    hi: float | None
    lo_open: bool = False
    hi_open: bool = False
    length: int | None = None

    @property
    def key(self) -> str:
        """The TOML key, unit appended (`bore_mm`)."""
        return f"{self.name}_{self.unit.suffix}" if self.unit.suffix else self.name

    @property
    def path(self) -> str:
        """`group.key`, as error messages name it."""
        return f"{self.group}.{self.key}" if self.group else self.key

    def allowed(self) -> str:
        """The range as text: `0 < bore_mm <= 1000 mm`."""
        parts = []
        if self.lo is not None:
            parts.append(f"{self.lo:g} {'<' if self.lo_open else '<='} ")
        parts.append(self.key)
        if self.hi is not None:
            parts.append(f" {'<' if self.hi_open else '<='} {self.hi:g}")
        return "".join(parts) + (f" {self.unit.label}" if self.unit.label else "")


_POS = {"lo": 0.0, "lo_open": True}  # strictly positive
# Per Engine group: (leaf, unit suffix in `UNITS`, range in that unit). The ranges are
# physical plausibility, generous.
_ROWS: dict[str, list[tuple[str, str, dict]]] = {
    "geometry": [
        ("bore", "mm", dict(_POS, hi=1000.0)),
        ("stroke", "mm", dict(_POS, hi=2000.0)),
        ("conrod_length", "mm", dict(_POS, hi=5000.0)),
        ("crank_offset", "mm", dict(lo=-500.0, hi=500.0)),
        ("pin_offset", "mm", dict(lo=-500.0, hi=500.0)),
    ],
    "masses": [
        ("piston", "kg", dict(_POS, hi=1000.0)),
        ("pin", "kg", dict(lo=0.0, hi=100.0)),
        ("conrod", "kg", dict(_POS, hi=1000.0)),
        ("piston_inertia", "kg_m2", dict(_POS, hi=100.0)),
        ("conrod_inertia", "kg_m2", dict(_POS, hi=100.0)),
        ("conrod_cg_from_big_end", "mm", dict(lo=0.0, hi=5000.0)),
        ("piston_cg_below_pin", "mm", dict(lo=-1000.0, hi=1000.0)),
        ("crank_inertia", "kg_m2", dict(_POS, hi=1e4)),
        ("crank_mass", "kg", dict(_POS, hi=1e4)),
        ("crank_tilt_inertia", "kg_m2", dict(_POS, hi=1e4)),
        ("crank_unbalance", "kg_m", dict(lo=-100.0, hi=100.0)),
        ("flywheel_radius", "mm", dict(_POS, hi=5000.0)),
        ("flywheel_position", "mm", dict(lo=-5000.0, hi=5000.0)),
        ("crank_cg_position", "mm", dict(lo=-5000.0, hi=5000.0)),
    ],
    "bearings": [
        ("radius", "mm", dict(_POS, hi=1000.0)),
        ("length", "mm", dict(_POS, hi=1000.0)),
        ("clearance", "um", dict(lo=1.0, hi=1000.0)),
        ("positions", "mm", dict(lo=-5000.0, hi=5000.0, length=3)),
        ("roughness", "um", dict(_POS, hi=100.0)),
        ("composite_modulus", "gpa", dict(_POS, hi=2000.0)),
        ("inlet_temperature", "c", dict(lo=-30.0, hi=200.0)),
    ],
    "skirt": [
        ("clearance", "um", dict(lo=1.0, hi=1000.0)),
        ("width", "mm", dict(_POS, hi=2000.0)),
        ("length", "mm", dict(_POS, hi=1000.0)),
        ("top_above_pin", "mm", dict(lo=-1000.0, hi=1000.0)),
        ("barrel_height", "um", dict(lo=0.0, hi=1000.0)),
        ("roughness", "um", dict(_POS, hi=100.0)),
        ("composite_modulus", "gpa", dict(_POS, hi=2000.0)),
    ],
    "ring": [
        ("face_width", "mm", dict(_POS, hi=100.0)),
        ("crown_radius", "mm", dict(_POS, hi=1e4)),
        ("elastic_pressure", "mpa", dict(lo=0.0, hi=10.0)),
        ("roughness", "um", dict(_POS, hi=100.0)),
        ("composite_modulus", "gpa", dict(_POS, hi=2000.0)),
        ("height_above_pin", "mm", dict(lo=-1000.0, hi=1000.0)),
    ],
    "surfaces": [
        ("eta_sigma_beta", "", dict(_POS, hi=10.0)),
        ("sigma_over_beta", "", dict(_POS, hi=1.0)),
        ("eyring_stress", "mpa", dict(_POS, hi=1000.0)),
        ("boundary_coefficient", "", dict(lo=0.0, hi=1.0)),
    ],
    "lubricant": [
        ("vogel_a", "", dict(lo=-100.0, hi=100.0)),
        ("vogel_b", "k", dict(_POS, hi=1e5)),
        ("vogel_c", "k", dict(lo=0.0, hi=500.0)),
        ("density", "kg_per_m3", dict(_POS, hi=1e4)),
        ("specific_heat", "j_per_kg_k", dict(_POS, hi=1e5)),
        ("conductivity", "w_per_m_k", dict(_POS, hi=100.0)),
        ("liner_temperature", "c", dict(lo=-30.0, hi=200.0)),
    ],
    "combustion": [
        ("compression_ratio", "", dict(lo=4.0, hi=25.0)),
        ("ignition", "deg_btdc", dict(lo=-90.0, hi=90.0)),
        ("duration", "deg", dict(_POS, hi=360.0)),
        ("wiebe_a", "", dict(_POS, hi=50.0)),
        ("wiebe_m", "", dict(lo=0.0, hi=20.0)),
        ("polytropic_index", "", dict(lo=1.0, hi=2.0, lo_open=True)),
        ("heat_release", "j", dict(lo=0.0, hi=1e6)),
        ("intake_pressure", "bar", dict(_POS, hi=20.0)),
        ("exhaust_pressure", "bar", dict(_POS, hi=20.0)),
        ("crankcase_pressure", "bar", dict(_POS, hi=20.0)),
        ("measured_pressure", "bar", dict(_POS, hi=1000.0, length=0)),
    ],
    "operating": [
        ("speed", "rpm", dict(lo=100.0, hi=10000.0)),
        ("load_torque", "nm", dict(lo=0.0, hi=1e4)),
        ("governor_gain", "nm_s_per_rad", dict(_POS, hi=1e6)),
    ],
}


FIELDS: dict[tuple[str, str], Field] = {
    (g, name): Field(g, name, UNITS[suffix], **kw)
    for g, items in _ROWS.items()
    for name, suffix, kw in items
}
"""(group, field) -> its TOML key, unit and range, for every leaf of `params.Engine`."""

GROUPS: tuple[str, ...] = tuple(dict.fromkeys(g for g, _ in FIELDS))
"""The Engine groups in order; also the TOML sections."""


def to_si(x: int | float | Decimal | str, unit: Unit) -> float:
    """A number in `unit` to SI: the float nearest to the exact product `x * factor`.

    Args:
        x: the value as written (Decimal or str keep every written digit).
        unit: its unit.
    """
    if isinstance(x, float) and not math.isfinite(x):
        return x
    if isinstance(x, Decimal) and not x.is_finite():
        return float(x)
    exact = Fraction(x if not isinstance(x, str) else Decimal(x)) * Fraction(unit.factor)
    return float(exact)  # int / int true division: correctly rounded


def show_raw(raw) -> str:
    """A TOML value as the user wrote it, shortened for a one-line message."""
    if isinstance(raw, bool):
        return "true" if raw else "false"
    text = repr(raw) if isinstance(raw, str) else str(raw)
    return text if len(text) <= 40 else text[:37] + "..."


def number_to_si(raw, field: Field, prefix: str = "", what: str = "a number") -> float:
    """One TOML number (int, Decimal or float) in the field's unit to SI; bools, strings
    and lists raise a one-line `ConfigError` naming the key and its allowed range."""
    if isinstance(raw, bool) or not isinstance(raw, int | Decimal | float):
        kind = "true/false" if isinstance(raw, bool) else type(raw).__name__
        raise ConfigError(
            f"{prefix}{field.path} = {show_raw(raw)}: wrong type ({kind}), expected {what}; "
            f"allowed {field.allowed()}",
            field.path,
        )
    return to_si(raw, field.unit)


def _candidates(num: int, den: int, exp10: int) -> list[int]:
    """Mantissas k of the two decimals k * 10**exp10 bracketing num/den, nearest first."""
    if exp10 >= 0:
        num_k, den_k = num, den * 10**exp10
    else:
        num_k, den_k = num * 10**-exp10, den
    k = num_k // den_k
    return [k, k + 1] if 2 * (num_k - k * den_k) <= den_k else [k + 1, k]


def _times_factor(k: int, exp10: int, factor: tuple[int, int]) -> float:
    """Correctly rounded float of k * 10**exp10 * factor (int true division)."""
    fn, fd = factor
    try:
        if exp10 >= 0:
            return (k * 10**exp10 * fn) / fd
        return (k * fn) / (fd * 10**-exp10)
    except OverflowError:
        return math.copysign(math.inf, k)


def _plain(mantissa: int, exp10: int) -> Decimal:
    """`mantissa * 10**exp10` as an exact Decimal, in positional notation where short."""
    d = Decimal(f"{mantissa}e{exp10}").normalize()
    plain = format(d, "f")
    return Decimal(plain) if len(plain) <= 20 else d


def to_toml(si: float, unit: Unit) -> Decimal:
    """The shortest decimal in `unit` that `to_si` maps back to exactly `si`.

    Args:
        si: the SI value (a Python float).
        unit: the unit to write it in.
    """
    si = float(si)
    if not math.isfinite(si):
        return Decimal(repr(si))
    if si == 0.0:
        return Decimal("0")
    sn, sd = si.as_integer_ratio()
    factor = unit.factor.as_integer_ratio()
    num, den = sn * factor[1], sd * factor[0]  # q = si / factor, exactly
    top = math.floor(math.log10(abs(si)) - math.log10(unit.factor))  # may be off by one
    for digits in range(1, 40):
        exp10 = top - digits + 1
        for k in _candidates(num, den, exp10):
            if _times_factor(k, exp10, factor) == si:
                return _plain(k, exp10)
    raise AssertionError(f"no decimal in {unit.suffix!r} round-trips {si!r}")  # unreachable


# ---------------------------------------------------------------- range checks


def _show(x: float, unit: Unit) -> str:
    """A value in `unit` for a message: `130 mm`."""
    text = f"{x / unit.factor:.6g}"
    return f"{text} {unit.label}" if unit.label else text


def _bound_si(bound: float, unit: Unit) -> float:
    # Compare in SI against the bound as `to_si` converts it, so a value typed exactly
    # at a bound in TOML (clearance_um = 1) is inside.
    return to_si(Decimal(repr(bound)), unit)


def check_field(field: Field, value, prefix: str = "") -> None:
    """Raise ConfigError unless every entry of `value` (SI) is within `field`'s range.

    Args:
        field: the field.
        value: its SI value (scalar or array; batched leaves are checked entry-wise).
        prefix: prepended to the message (a file name and ': ').
    """
    v = np.asarray(value, dtype=np.float64)
    if field.length and (v.ndim == 0 or v.shape[-1] != field.length):
        raise ConfigError(
            f"{prefix}{field.path} has shape {v.shape}: needs a list of {field.length} "
            f"numbers, each {field.allowed()}",
            field.path,
        )
    if field.length == 0 and (v.ndim != 1 or v.size < 2):
        raise ConfigError(
            f"{prefix}{field.path} has shape {v.shape}: needs a list of at least 2 numbers, "
            f"each {field.allowed()}",
            field.path,
        )
    bad = ~np.isfinite(v)
    if field.lo is not None:
        lo = _bound_si(field.lo, field.unit)
        bad |= (v <= lo) if field.lo_open else (v < lo)
    if field.hi is not None:
        hi = _bound_si(field.hi, field.unit)
        bad |= (v >= hi) if field.hi_open else (v > hi)
    if np.any(bad):
        x = float(v[bad].flat[0])
        raise ConfigError(
            f"{prefix}{field.path} = {_show(x, field.unit)}: out of range; "
            f"allowed {field.allowed()}",
            field.path,
        )


def _fail(values: dict, group: str, name: str, bad, reason: str, allowed: str, prefix: str = ""):
    """Raise for the first entry where `bad` holds (no-op when none)."""
    bad = np.asarray(bad)
    if np.any(bad):
        field = FIELDS[(group, name)]
        v = np.broadcast_to(values[(group, name)], bad.shape)
        x = float(np.asarray(v)[bad].flat[0])
        raise ConfigError(
            f"{prefix}{field.path} = {_show(x, field.unit)}: {reason}; allowed {allowed}",
            field.path,
        )


def _rules(v: dict):
    """Yield `(group, name, bad, reason, allowed)` for each assembly condition (SI values)."""
    mm, um = UNITS["mm"], UNITS["um"]
    geo = lambda name: v[("geometry", name)]  # noqa: E731
    r, rod, bore = 0.5 * geo("stroke"), geo("conrod_length"), geo("bore")
    low = lambda x, unit: _show(float(np.min(x)), unit)  # noqa: E731
    yield (
        "geometry",
        "conrod_length",
        rod <= r,
        "conrod shorter than the crank radius",
        (f"conrod_length > stroke/2 = {_show(float(np.max(r)), mm)}"),
    )
    offset = np.abs(geo("crank_offset") - geo("pin_offset"))
    blame = "crank_offset" if np.any(geo("crank_offset") != 0) else "pin_offset"
    yield (
        "geometry",
        blame,
        offset >= rod - r,
        ("offset so large the mechanism locks (conrod shorter than crank radius plus offset)"),
        f"|crank_offset - pin_offset| < conrod_length - stroke/2 = {low(rod - r, mm)}",
    )
    yield (
        "geometry",
        "pin_offset",
        np.abs(geo("pin_offset")) >= 0.5 * bore,
        ("gudgeon pin outside the piston"),
        f"|pin_offset| < bore/2 = {low(0.5 * bore, mm)}",
    )
    yield (
        "masses",
        "conrod_cg_from_big_end",
        v[("masses", "conrod_cg_from_big_end")] > rod,
        ("conrod mass centre beyond the small end"),
        f"conrod_cg_from_big_end <= conrod_length = {low(rod, mm)}",
    )
    radius = v[("bearings", "radius")]
    yield (
        "bearings",
        "clearance",
        v[("bearings", "clearance")] >= radius,
        ("clearance not smaller than the journal radius"),
        f"clearance < radius = {low(radius, um)}",
    )
    pos = v[("bearings", "positions")]
    yield (
        "bearings",
        "positions",
        np.ptp(pos, axis=-1, keepdims=True) + 0 * pos <= 0,
        ("all three bearings at one axial position"),
        "at least two distinct positions",
    )
    half_round = 0.5 * np.pi * bore
    yield (
        "skirt",
        "width",
        v[("skirt", "width")] > half_round,
        ("skirt wider than half the bore circumference"),
        f"width <= pi*bore/2 = {low(half_round, mm)}",
    )
    oil = np.minimum(v[("lubricant", "liner_temperature")], v[("bearings", "inlet_temperature")])
    yield (
        "lubricant",
        "vogel_c",
        v[("lubricant", "vogel_c")] >= oil + 273.0,
        ("Vogel law singular at the oil temperatures"),
        f"vogel_c < 273 + min(liner, bearing inlet temperature) = {np.min(oil) + 273.0:g} K",
    )


def validate(engine, prefix: str = "") -> None:
    """Check every leaf of `engine` against its range and the assembly conditions.

    Skips silently when any leaf is a JAX tracer (inside jit / vmap / grad), so it can
    sit at the top of traced functions; concrete batched leaves are checked entry-wise.

    Args:
        engine: a `params.Engine`.
        prefix: prepended to error messages (the file name and ': ').

    Raises:
        ConfigError: naming the TOML key, the value in its unit and the allowed range.
    """
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(engine)):
        return
    values = {}
    for (group, name), field in FIELDS.items():
        value = getattr(getattr(engine, group), name)
        if value is None:
            continue
        check_field(field, value, prefix)
        values[(group, name)] = np.asarray(value, dtype=np.float64)
    for rule in _rules(values):
        _fail(values, *rule, prefix=prefix)
