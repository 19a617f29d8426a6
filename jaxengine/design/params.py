"""Engine parameters: an immutable equinox tree of float64 JAX arrays, SI units.

Physics parameters only; numerics (solver, tolerances, grids) are arguments of
`jaxengine.simulate`, never fields here. Each group is one `eqx.Module`; every
physical number is an array leaf so that `jax.grad` sees it.

Angles are in radians, temperatures in degrees Celsius (the Vogel law is written
in Celsius), everything else SI.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .bodies import ElasticCrank, ElasticRod
from .units import ParamNameError

jax.config.update("jax_enable_x64", True)


def _f64(x):
    return jnp.asarray(x, dtype=jnp.float64)


def _leaf():
    return eqx.field(converter=_f64)


class Geometry(eqx.Module):
    """Slider-crank geometry [m].

    Attributes:
        bore: cylinder bore diameter, m.
        stroke: nominal stroke, twice the crank radius, m (the piston travel with an
            offset is `kinematics.exact_stroke`).
        conrod_length: big-end to small-end centre distance, m.
        crank_offset: lateral offset of the crank axis from the bore axis, positive
            toward the major thrust side (+x), m.
        pin_offset: lateral offset of the gudgeon pin from the piston axis, positive
            toward +x, m.
    """

    bore: jax.Array = _leaf()
    stroke: jax.Array = _leaf()
    conrod_length: jax.Array = _leaf()
    crank_offset: jax.Array = _leaf()
    pin_offset: jax.Array = _leaf()

    @property
    def crank_radius(self) -> jax.Array:
        return 0.5 * self.stroke


class Masses(eqx.Module):
    """Masses [kg], inertias [kg m^2] and mass-centre positions [m] of the moving parts.

    Attributes:
        piston: piston mass without pin, kg.
        pin: gudgeon pin mass, kg.
        conrod: connecting rod mass, kg.
        piston_inertia: piston (with pin) inertia about the pin axis, kg m^2.
        conrod_inertia: conrod inertia about its mass centre, kg m^2.
        conrod_cg_from_big_end: distance from big-end centre to the conrod mass
            centre along the rod, m.
        piston_cg_below_pin: distance of the piston mass centre below the pin axis
            along the bore axis (negative: above), m.
        crank_inertia: polar inertia of crankshaft + flywheel about the crank axis, kg m^2.
        crank_mass: mass of crankshaft + flywheel carried by the main bearings, kg.
        crank_tilt_inertia: transverse inertia of crankshaft + flywheel about an axis
            through its mass centre normal to the crank axis, kg m^2.
        crank_unbalance: rotating unbalance of the crank (mass times radius of its
            mass centre from the axis, in the direction of the crankpin; negative when
            counterweighted beyond balance), kg m.
        flywheel_radius: radius of the flywheel rim where nodding is measured, m.
        flywheel_position: axial position of the flywheel plane from the crank throw
            plane, m (along +z toward the flywheel end).
        crank_cg_position: axial position of the crank + flywheel mass centre from the
            crank throw plane, m.
    """

    piston: jax.Array = _leaf()
    pin: jax.Array = _leaf()
    conrod: jax.Array = _leaf()
    piston_inertia: jax.Array = _leaf()
    conrod_inertia: jax.Array = _leaf()
    conrod_cg_from_big_end: jax.Array = _leaf()
    piston_cg_below_pin: jax.Array = _leaf()
    crank_inertia: jax.Array = _leaf()
    crank_mass: jax.Array = _leaf()
    crank_tilt_inertia: jax.Array = _leaf()
    crank_unbalance: jax.Array = _leaf()
    flywheel_radius: jax.Array = _leaf()
    flywheel_position: jax.Array = _leaf()
    crank_cg_position: jax.Array = _leaf()


class MainBearings(eqx.Module):
    """Three plain main journal bearings (1: free end; 2, 3: flywheel end).

    Attributes:
        radius: journal radius, m.
        length: bearing length, m.
        clearance: radial clearance, m.
        positions: axial positions of bearings 1..3 from the crank throw plane, m, shape (3,).
        roughness: composite RMS roughness of journal and shell, m.
        composite_modulus: composite elastic modulus E' of the pair, Pa.
        inlet_temperature: oil feed temperature, deg C.
    """

    radius: jax.Array = _leaf()
    length: jax.Array = _leaf()
    clearance: jax.Array = _leaf()
    positions: jax.Array = _leaf()
    roughness: jax.Array = _leaf()
    composite_modulus: jax.Array = _leaf()
    inlet_temperature: jax.Array = _leaf()


class Skirt(eqx.Module):
    """Piston skirt - liner conjunction (seed section 2.2.4).

    Attributes:
        clearance: nominal radial clearance, m.
        width: circumferential width of the film domain (a quarter perimeter), m.
        length: axial length of the skirt film, m.
        top_above_pin: axial distance of the skirt's top edge above the pin axis, m.
        barrel_height: barrel (crown) drop of the profile at the skirt edges, m (0 = straight).
        roughness: composite RMS roughness of skirt and liner, m.
        composite_modulus: composite modulus E' (aluminium skirt on cast iron), Pa.
    """

    clearance: jax.Array = _leaf()
    width: jax.Array = _leaf()
    length: jax.Array = _leaf()
    top_above_pin: jax.Array = _leaf()
    barrel_height: jax.Array = _leaf()
    roughness: jax.Array = _leaf()
    composite_modulus: jax.Array = _leaf()


class Ring(eqx.Module):
    """Compression ring - liner conjunction (seed section 2.2.3).

    Attributes:
        face_width: axial width of the ring face, m.
        crown_radius: radius of the parabolic face profile, m.
        elastic_pressure: ring elastic (tension) pressure on its face, Pa; the ring's
            tension force is elastic_pressure * face_width * pi * bore.
        roughness: composite RMS roughness of ring and liner, m.
        composite_modulus: composite modulus E' (steel ring on cast iron), Pa.
        height_above_pin: axial position of the ring above the pin axis, m.
    """

    face_width: jax.Array = _leaf()
    crown_radius: jax.Array = _leaf()
    elastic_pressure: jax.Array = _leaf()
    roughness: jax.Array = _leaf()
    composite_modulus: jax.Array = _leaf()
    height_above_pin: jax.Array = _leaf()


class Surfaces(eqx.Module):
    """Greenwood-Tripp asperity statistics and boundary-friction law (seed eq 8).

    Attributes:
        eta_sigma_beta: roughness parameter eta*sigma*beta, -.
        sigma_over_beta: asperity slope measure sigma/beta, -.
        eyring_stress: Eyring (limiting) shear stress tau_0, Pa.
        boundary_coefficient: pressure coefficient of boundary shear strength, -.
    """

    eta_sigma_beta: jax.Array = _leaf()
    sigma_over_beta: jax.Array = _leaf()
    eyring_stress: jax.Array = _leaf()
    boundary_coefficient: jax.Array = _leaf()


class Lubricant(eqx.Module):
    """Lubricant properties; Vogel law ln(eta / mPa s) = a + b / (T + 273 - c) (seed eq 15).

    Attributes:
        vogel_a, vogel_b, vogel_c: Vogel constants (-, K, K), giving eta in mPa s.
        density: kg/m^3.
        specific_heat: J/(kg K).
        conductivity: W/(m K).
        liner_temperature: oil inlet temperature at the liner, deg C.
    """

    vogel_a: jax.Array = _leaf()
    vogel_b: jax.Array = _leaf()
    vogel_c: jax.Array = _leaf()
    density: jax.Array = _leaf()
    specific_heat: jax.Array = _leaf()
    conductivity: jax.Array = _leaf()
    liner_temperature: jax.Array = _leaf()


class Combustion(eqx.Module):
    """Single-zone cylinder pressure model (polytropic + Wiebe), or a measured trace.

    Attributes:
        compression_ratio: geometric compression ratio, -.
        ignition: start of heat release before firing TDC, rad (positive = BTDC).
        duration: combustion duration, rad.
        wiebe_a: Wiebe efficiency parameter, -.
        wiebe_m: Wiebe form factor, -.
        polytropic_index: polytropic exponent n of compression and expansion, -.
        heat_release: heat released to the gas per cycle, J (calibrated to the load).
        intake_pressure: manifold pressure during the intake stroke, Pa.
        exhaust_pressure: pressure during the exhaust stroke, Pa.
        crankcase_pressure: pressure below the piston and behind the ring on
            down-strokes, Pa.
        measured_pressure: optional measured trace, Pa, on a uniform grid of N points
            over crank angle [-360, 360) deg (0 = firing TDC); None uses the Wiebe model.
    """

    compression_ratio: jax.Array = _leaf()
    ignition: jax.Array = _leaf()
    duration: jax.Array = _leaf()
    wiebe_a: jax.Array = _leaf()
    wiebe_m: jax.Array = _leaf()
    polytropic_index: jax.Array = _leaf()
    heat_release: jax.Array = _leaf()
    intake_pressure: jax.Array = _leaf()
    exhaust_pressure: jax.Array = _leaf()
    crankcase_pressure: jax.Array = _leaf()
    measured_pressure: jax.Array | None = None


class Operating(eqx.Module):
    """Operating point and crank drive.

    Attributes:
        speed: mean crank speed held by the dynamometer, rad/s.
        load_torque: dynamometer load torque at the set speed, N m.
        governor_gain: dynamometer speed-governor gain, N m per rad/s: the absorbed
            torque is load_torque + governor_gain * (omega - speed).
    """

    speed: jax.Array = _leaf()
    load_torque: jax.Array = _leaf()
    governor_gain: jax.Array = _leaf()


class Engine(eqx.Module):
    """The whole engine: one pytree of parameter groups (SI units).

    `crankshaft` makes the crank elastic (`design.bodies.ElasticCrank`: its beam
    geometry and the modes kept), `connecting_rod` the rod (`design.bodies.ElasticRod`);
    None keeps a body rigid. Their rigid-body properties stay those of `masses` either
    way."""

    geometry: Geometry
    masses: Masses
    bearings: MainBearings
    skirt: Skirt
    ring: Ring
    surfaces: Surfaces
    lubricant: Lubricant
    combustion: Combustion
    operating: Operating
    crankshaft: ElasticCrank | None = None  # None: the rigid crank of `masses`
    connecting_rod: ElasticRod | None = None  # None: the rigid rod of `masses`


# name -> (path of attributes in the Engine tree). `stroke` etc. are direct leaves.
_PARAM_PATHS: dict[str, tuple[str, str]] = {
    "crank_offset": ("geometry", "crank_offset"),
    "pin_offset": ("geometry", "pin_offset"),
    "skirt_clearance": ("skirt", "clearance"),
    "bearing_clearance": ("bearings", "clearance"),
    "ring_tension": ("ring", "elastic_pressure"),
    "speed": ("operating", "speed"),
    "load_torque": ("operating", "load_torque"),
    "bore": ("geometry", "bore"),
    "stroke": ("geometry", "stroke"),
    "conrod_length": ("geometry", "conrod_length"),
    "compression_ratio": ("combustion", "compression_ratio"),
    "bearing_radius": ("bearings", "radius"),
    "bearing_length": ("bearings", "length"),
    "ring_crown_radius": ("ring", "crown_radius"),
    "ring_face_width": ("ring", "face_width"),
    "skirt_length": ("skirt", "length"),
}

DESIGN_PARAMS: tuple[str, ...] = tuple(_PARAM_PATHS)
"""Names accepted by `get_param` / `with_params` for every engine (SI units: m, Pa,
rad/s, N m, -)."""

_ELASTIC_PATHS: dict[str, tuple[str, str, str]] = {
    "crank_web_thickness": ("crankshaft", "geometry", "web_thickness"),
    "crank_web_width": ("crankshaft", "geometry", "web_width"),
    "crank_pin_radius": ("crankshaft", "geometry", "pin_radius"),
    "rod_width": ("connecting_rod", "geometry", "width"),
    "rod_big_end_depth": ("connecting_rod", "geometry", "big_end_depth"),
    "rod_small_end_depth": ("connecting_rod", "geometry", "small_end_depth"),
}

ELASTIC_DESIGN_PARAMS: tuple[str, ...] = tuple(_ELASTIC_PATHS)
"""Beam dimensions of the elastic bodies (m), design parameters of an engine that has the
body (`design_params`): crank web thickness and width, crankpin radius; rod shank width
and its depths next to the big and small ends."""


def design_params(engine: Engine) -> tuple[str, ...]:
    """The design parameters of `engine`: `DESIGN_PARAMS`, then the `ELASTIC_DESIGN_PARAMS`
    of the elastic bodies it has (a static property of the engine's structure)."""
    extra = tuple(n for n, path in _ELASTIC_PATHS.items() if getattr(engine, path[0]) is not None)
    return DESIGN_PARAMS + extra


def _check_name(name: str, engine: Engine) -> tuple[str, ...]:
    if name in _PARAM_PATHS:
        return _PARAM_PATHS[name]
    if name in _ELASTIC_PATHS:
        path = _ELASTIC_PATHS[name]
        if getattr(engine, path[0]) is None:
            raise ParamNameError(
                f"design parameter {name!r} needs an elastic {path[0]} (presets.ricardo_e6("
                f"elastic_{'crank' if path[0] == 'crankshaft' else 'rod'}=True), or the "
                f"TOML section [{path[0]}])",
                name,
            )
        return path
    import difflib

    known = DESIGN_PARAMS + ELASTIC_DESIGN_PARAMS
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ParamNameError(
        f"unknown design parameter {name!r}{hint}; known: {', '.join(known)}", name
    )


def _at(obj, path):
    for attr in path:
        obj = getattr(obj, attr)
    return obj


def get_param(engine: Engine, name: str) -> jax.Array:
    """Value of design parameter `name` (SI units)."""
    return _at(engine, _check_name(name, engine))


def with_params(engine: Engine, **values) -> Engine:
    """Functional update of design parameters by name; differentiable and vmap-able.

    Example: `with_params(engine, crank_offset=6e-3, ring_tension=0.2e6)`.
    """
    for name, value in values.items():
        path = _check_name(name, engine)
        engine = eqx.tree_at(
            lambda e, path=path: _at(e, path),
            engine,
            jnp.asarray(value, dtype=jnp.float64),
        )
    return engine
