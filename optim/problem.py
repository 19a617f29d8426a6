"""The design problem: one simulation entry point, design variables, reported quantities.

Every simulation in `optim` goes through `simulate_design`, so the model (ring-only,
coupled) and its numerics are one setting: a dict of `jaxengine.simulate` keyword
arguments (`model=je.Model(...)`, `solver=je.Rodas4(...)`, `run=...` or `cycles=N`)
merged over `DEFAULT_OPTIONS`.

Quantities are SI: losses in J per cycle, FMEP in Pa, film ratios h/sigma (-), asperity
loads in N, slap energy in J. Quantities whose channels the chosen model does not produce
are simply absent (the ring-only model has no skirt or bearing channels).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je

from .objectives import CONJUNCTIONS

DEFAULT_OPTIONS: dict = dict(throw=False)
"""Over `je.simulate`'s defaults (the coupled tribo-dynamic model, its periodic steady
state, Rodas4 at 1e-6): a failed run returns `ok` False rather than raising."""

RING_ONLY: dict = dict(
    model=je.Model(secondary_motion=False, journal_motion=False, conjunctions=True),
    cycles=1,
)
"""A cheap model for development and tests: rigid crank train with the ring film only,
one transient cycle (`cycles`, so that dropping it gives the periodic run)."""

MODELS: dict[str, dict] = {
    "coupled": {},
    "coupled-transient": dict(cycles=3),
    "ring": RING_ONLY,
}
"""Named option sets of the CLI's `--model` (merged over `DEFAULT_OPTIONS`)."""

FRICTION_KEYS = CONJUNCTIONS + ("total",)

SLAP_CLOSED_FRACTION = 0.5
"""A skirt side counts as closed for the slap energy when its film is below this fraction
of the radial skirt clearance (the piston more than half way across to that side).
Not a film-ratio (asperity-contact) threshold: the E6's skirt keeps h/sigma > 17, so
contact never happens and an energy gated on it would be ~1e-21 J, all noise."""

SLAP_CLOSED_WIDTH = 0.05
"""Width of the smooth closed-side indicator, as a fraction of the radial clearance."""


def simulate_design(engine: je.Engine, options: dict | None = None) -> je.Result:
    """The one simulation of `optim`: `je.simulate(engine, **{**DEFAULT_OPTIONS, **options})`."""
    return je.simulate(engine, **{**DEFAULT_OPTIONS, **(options or {})})


# ---------------------------------------------------------------- design variables


def scale_of(name: str, engine: je.Engine) -> tuple[float, str]:
    """(SI size of one engineering unit, its label) in which variable `name` is shown and
    scaled: offsets in mm, clearances in um, ring tension (and any parameter without a
    length unit) relative to the preset value."""
    suffix, factor = je.design_param_unit(name)
    if suffix in ("mm", "um"):
        return factor, suffix
    ref = abs(float(je.get_param(engine, name)))
    return (ref if ref > 0 else factor), "rel"


def default_bounds(engine: je.Engine, name: str) -> tuple[float, float]:
    """Default search box [SI] of one design parameter around the engine's value.

    Offsets: +-10 mm; clearances: 0.4..2.5 x the value; ring tension: from 0.6 x (the
    sealing minimum, assumed) to 2 x; others: +-20 %. Each is then cut to the
    parameter's allowed range and geometric limits (see `check_bounds`).
    """
    x = float(je.get_param(engine, name))
    if name in ("crank_offset", "pin_offset"):
        lo, hi = x - 10e-3, x + 10e-3
    elif name in ("skirt_clearance", "bearing_clearance"):
        lo, hi = 0.4 * x, 2.5 * x
    elif name == "ring_tension":
        lo, hi = 0.6 * x, 2.0 * x
    else:
        lo, hi = sorted((0.8 * x, 1.2 * x))
    return _shrink_to_limits(engine, name, lo, hi)


def _valid(engine: je.Engine, name: str, value: float) -> str | None:
    try:
        je.validate(je.with_params(engine, **{name: value}))
    except je.ConfigError as exc:
        return str(exc)
    return None


def _shrink_to_limits(engine, name, lo, hi):
    """Bisect each end of [lo, hi] back toward the engine's value until it validates."""
    x = float(je.get_param(engine, name))
    out = []
    for end in (lo, hi):
        if _valid(engine, name, end) is None:
            out.append(end)
            continue
        good, bad = x, end
        for _ in range(60):
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if _valid(engine, name, mid) is None else (good, mid)
        out.append(good)
    return out[0], out[1]


def check_bounds(engine: je.Engine, name: str, lo: float, hi: float) -> None:
    """Raise ConfigError (one line: key, value in its unit, allowed range) unless
    lo < hi and both ends are allowed designs (range and geometric limits, with the other
    parameters at the engine's values)."""
    key = je.design_key(name)
    factor = je.design_param_unit(name)[1]
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise je.ConfigError(
            f"{key} = {lo / factor:g}:{hi / factor:g}: empty range; need low < high", key
        )
    for end in (lo, hi):
        problem = _valid(engine, name, end)
        if problem is not None:
            raise je.ConfigError(f"bound {key} = {end / factor:g}: {problem}", key)


def check_names(names, engine: je.Engine | None = None) -> list[str]:
    """The names, checked against `je.design_params(engine)` (all design parameters when
    no engine is given; ConfigError with a did-you-mean, or naming the elastic body a
    beam dimension needs)."""
    import difflib

    known = je.DESIGN_PARAMS + je.ELASTIC_DESIGN_PARAMS
    usable = known if engine is None else je.design_params(engine)
    names = list(names)
    if not names:
        raise je.ConfigError("no design parameter given; known: " + ", ".join(usable))
    for n in names:
        if n not in known:
            close = difflib.get_close_matches(n, known, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise je.ConfigError(
                f"{n!r}: unknown design parameter{hint}; known: {', '.join(usable)}", n
            )
        if n not in usable:
            je.get_param(engine, n)  # raises ParamNameError, a ConfigError naming n
    if len(set(names)) != len(names):
        raise je.ConfigError(f"design parameter given twice in {','.join(names)}")
    return names


# ---------------------------------------------------------------- quantities


def quantities(result: je.Result, engine: je.Engine) -> dict[str, jax.Array]:
    """Scalar outcomes of one simulation (SI) that objectives and constraints use.

    Returns a dict with, when the model produces them: `loss_<k>` (J/cycle) and
    `fmep_<k>` (Pa) for k in ring, skirt_*, bearing1..3, total; `film_ratio_<c>` the
    cycle minimum of h/sigma per conjunction c (ring, skirt_thrust, skirt_antithrust,
    bearing1..3); `asperity_<c>` the cycle peak of the asperity load [N] (ring, skirt
    sides); `slap_energy` [J]: the peak kinetic energy 0.5 m v^2 of the piston's lateral
    closing speed v (squeeze velocity of a closing skirt side) weighted by a smooth
    indicator that the side there is closed (film below `SLAP_CLOSED_FRACTION` of the
    radial clearance, smoothed over `SLAP_CLOSED_WIDTH` of it); and `ok`.
    """
    ch, losses = result.channels, result.losses
    volume = je.displacement_volume(engine.geometry)
    out: dict[str, jax.Array] = {}
    for k in FRICTION_KEYS:
        if k in losses:
            out[f"loss_{k}"] = losses[k]
            out[f"fmep_{k}"] = losses[k] / volume
    if "ring_film" in ch:
        out["film_ratio_ring"] = jnp.min(ch["ring_film"]) / engine.ring.roughness
        out["asperity_ring"] = jnp.max(ch["ring_load_asperity"])
    slap = []
    for side in ("thrust", "antithrust"):
        film = f"skirt_{side}_film"
        if film in ch:
            lam = ch[film] / engine.skirt.roughness
            out[f"film_ratio_skirt_{side}"] = jnp.min(lam)
            out[f"asperity_skirt_{side}"] = jnp.max(ch[f"skirt_{side}_asperity_load"])
            closing = jnp.maximum(-ch[f"skirt_{side}_squeeze_velocity"], 0.0)
            clearance = engine.skirt.clearance
            closed = jax.nn.sigmoid(
                (SLAP_CLOSED_FRACTION * clearance - ch[film]) / (SLAP_CLOSED_WIDTH * clearance)
            )
            mass = engine.masses.piston + engine.masses.pin
            slap.append(jnp.max(0.5 * mass * closing**2 * closed))
    if slap:
        out["slap_energy"] = jnp.maximum(*slap) if len(slap) == 2 else slap[0]
    for i in (1, 2, 3):
        film = f"bearing{i}_min_film"
        if film in ch:
            out[f"film_ratio_bearing{i}"] = jnp.min(ch[film]) / engine.bearings.roughness
    out["ok"] = jnp.asarray(result.ok, dtype=jnp.float64)
    return out


def engine_at(engine: je.Engine, values: dict) -> je.Engine:
    """`je.with_params(engine, **values)`, skipping nothing (values SI)."""
    return je.with_params(engine, **values) if values else engine


def point_quantities(engine, values: dict, options: dict | None, points=None):
    """`quantities` of `engine` with design `values` (SI dict), at each operating point.

    Args:
        points: None (the engine's own operating point: each quantity a scalar) or a
            (P, 2) array of (speed rad/s, load torque N m) evaluated with `vmap` (each
            quantity shape (P,)).
    """
    return point_quantities_from(engine, values, options, points)[0]


def point_quantities_from(engine, values: dict, options: dict | None, points=None, starts=None):
    """(`point_quantities`, (the runs' `Result.orbit_start`, cycles of their orbit
    searches)) with periodic orbit searches started from `starts` (None: from rest; else
    one `je.simulate` start per point, with a leading axis P when `points` is given; NaN
    entries search from rest). Both are None for transient runs."""
    design = engine_at(engine, values)

    def one(e, start):
        result = simulate_design(e, with_start(options, start))
        search = result.orbit_start, result.stats.get("periodic_iterations")
        return quantities(result, e), search

    if points is None:
        return one(design, starts)
    points = jnp.asarray(points, dtype=jnp.float64)
    return jax.vmap(
        lambda sp, lt, st: one(je.with_params(design, speed=sp, load_torque=lt), st),
        in_axes=(0, 0, None if starts is None else 0),
    )(points[:, 0], points[:, 1], starts)


def with_start(options: dict | None, start) -> dict:
    """`options` with the periodic run's orbit search started from `start` (None: as
    they are): `run=dataclasses.replace(run, start=start)` of their `je.Periodic`."""
    options = dict(options or {})
    if start is not None:
        run = options.get("run") or je.Periodic()
        options["run"] = dataclasses.replace(run, start=start)
    return options


def is_periodic(options: dict | None) -> bool:
    """Whether `simulate_design` with these options runs the periodic steady state."""
    options = options or {}
    return options.get("cycles") is None and not isinstance(options.get("run"), je.Transient)


def as_numpy(tree):
    """A tree of arrays as float64 numpy (host) values."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x, dtype=np.float64), tree)
