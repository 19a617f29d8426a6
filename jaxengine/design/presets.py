"""Built-in parameter sets. Every number: unit, and the paper as source or why it is assumed (A).

The paper is Perera, Theodossiades & Rahnejat 2010 (Proc. IMechE K 224), a Ricardo E6
single-cylinder engine at 1800 rpm and 40 N m. Where the paper is silent the value is a
typical one for an engine of this size, marked (A), with its reason.
"""

from __future__ import annotations

import math

from .bodies import ElasticCrank, ElasticRod
from .params import (
    Combustion,
    Engine,
    Geometry,
    Lubricant,
    MainBearings,
    Masses,
    Operating,
    Ring,
    Skirt,
    Surfaces,
)
from .units import MM, RPM, UM

_DEG = math.pi / 180.0


def composite_modulus(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """Composite modulus E' [Pa] with 2/E' = (1-nu1^2)/E1 + (1-nu2^2)/E2 (Greenwood-Tripp)."""
    return 2.0 / ((1.0 - nu1**2) / e1 + (1.0 - nu2**2) / e2)


# Material data [Pa, -]: handbook values, assumed (the paper names no grades).
_STEEL = (210e9, 0.30)
_CAST_IRON = (120e9, 0.26)
_ALUMINIUM = (70e9, 0.33)
_BRONZE = (110e9, 0.34)


def _balanced_crank_unbalance(
    conrod_mass: float,
    conrod_cg_from_big_end: float,
    conrod_length: float,
    reciprocating_mass: float,
    crank_radius: float,
    reciprocating_fraction: float = 0.5,
) -> float:
    """Crank unbalance [kg m] that balances the rotating conrod mass plus a fraction of
    the reciprocating mass (the usual single-cylinder practice; negative: counterweight)."""
    rod_rotating = conrod_mass * (1.0 - conrod_cg_from_big_end / conrod_length)
    rod_reciprocating = conrod_mass - rod_rotating
    recip = reciprocating_mass + rod_reciprocating
    return -(rod_rotating + reciprocating_fraction * recip) * crank_radius


# The E6 dimensions the mass model needs too [m].
_E6_CONROD_LENGTH = 240 * MM  # (A) crank ratio r/l = 0.25, typical of the E6 family
_E6_STROKE = 120 * MM  # paper


def _e6_geometry() -> Geometry:
    return Geometry(
        bore=75 * MM,  # paper
        stroke=_E6_STROKE,
        conrod_length=_E6_CONROD_LENGTH,
        crank_offset=0.0,  # paper's baseline engine is in line
        pin_offset=0.0,  # (A) paper gives none
    )


def _e6_masses() -> Masses:
    conrod_mass = 0.80  # kg (A) a steel rod of 240 mm centres for a 75 mm bore
    conrod_cg = _E6_CONROD_LENGTH / 3.0  # (A) mass centre a third of the way from the big end
    piston_mass, pin_mass = 0.45, 0.10  # kg (A) an aluminium piston of 75 mm bore, its pin
    return Masses(
        piston=piston_mass,
        pin=pin_mass,
        conrod=conrod_mass,
        piston_inertia=1.0e-3,  # kg m^2 (A) a 0.45 kg piston about its pin
        conrod_inertia=4.5e-3,  # kg m^2 (A) about the mass centre: ~ m l^2 / 12 of the rod
        conrod_cg_from_big_end=conrod_cg,
        piston_cg_below_pin=2 * MM,  # (A) crown mass above, skirt below: CG close to the pin
        crank_inertia=0.80,  # kg m^2 (A) heavy test-bed flywheel
        crank_mass=18.0,  # kg (A) crank + flywheel of that inertia (steel disc ~ 0.3 m radius)
        crank_tilt_inertia=0.42,  # kg m^2 (A) about half the polar value, a thin flywheel disc
        crank_unbalance=_balanced_crank_unbalance(
            conrod_mass, conrod_cg, _E6_CONROD_LENGTH, piston_mass + pin_mass, _E6_STROKE / 2
        ),  # (A) rotating + 50 % reciprocating balance
        flywheel_radius=0.20,  # m (A) rim where the vibrometer points
        flywheel_position=0.16,  # m (A) flywheel plane outboard of bearings 2 and 3
        crank_cg_position=0.10,  # m (A) mass centre toward the heavy flywheel
    )


def _e6_bearings() -> MainBearings:
    return MainBearings(
        radius=25 * MM,  # (A) main journal of a 75 mm-bore engine
        length=20 * MM,  # (A) 2r/L = 2.5 >= 2 as the short-bearing theory needs
        clearance=30 * UM,  # (A) c/r = 1.2e-3, the usual 1e-3 of the journal radius
        positions=(-0.07, 0.07, 0.11),  # m (A) one at the free end, two at the flywheel end
        roughness=0.5 * UM,  # (A) ground journal on a bronze shell
        composite_modulus=composite_modulus(*_STEEL, *_BRONZE),
        inlet_temperature=90.0,  # deg C (A) warm oil gallery
    )


def _e6_skirt() -> Skirt:
    return Skirt(
        clearance=50 * UM,  # (A) running clearance of an aluminium piston of 75 mm bore
        width=58 * MM,  # paper: a quarter of the perimeter
        length=20 * MM,  # paper
        top_above_pin=10 * MM,  # (A) film domain centred on the pin axis
        barrel_height=0.0,  # (A) straight skirt, as the paper's wedge film
        roughness=1.0 * UM,  # (A) a turned skirt
        composite_modulus=composite_modulus(*_ALUMINIUM, *_CAST_IRON),
    )


def _e6_ring() -> Ring:
    return Ring(
        face_width=1.5 * MM,  # (A) a top compression ring of 75 mm bore
        crown_radius=40 * MM,  # (A) a barrel-faced ring
        elastic_pressure=0.15e6,  # Pa (A) typical of a top compression ring
        roughness=0.4 * UM,  # (A) a lapped ring face on a honed liner
        composite_modulus=composite_modulus(*_STEEL, *_CAST_IRON),
        height_above_pin=35 * MM,  # (A) compression height of a 75 mm piston
    )


def _e6_surfaces() -> Surfaces:
    return Surfaces(
        eta_sigma_beta=0.04,  # (A) Greenwood-Tripp roughness parameters of a honed liner
        sigma_over_beta=0.001,  # (A) as eta_sigma_beta
        eyring_stress=2.0e6,  # Pa, paper
        boundary_coefficient=0.17,  # paper
    )


def _e6_lubricant() -> Lubricant:
    return Lubricant(
        vogel_a=-1.845,  # paper eq 15 (gives mPa s)
        vogel_b=700.81,  # K, paper eq 15
        vogel_c=203.0,  # K, paper eq 15
        density=850.0,  # kg/m^3 (A) a mineral engine oil
        specific_heat=2000.0,  # J/(kg K) (A) a mineral engine oil
        conductivity=0.14,  # W/(m K) (A) a mineral engine oil
        liner_temperature=80.0,  # deg C (A) a water-cooled liner
    )


def _e6_combustion() -> Combustion:
    return Combustion(
        compression_ratio=8.5,  # (A) a spark-ignition setting of the variable-ratio E6
        ignition=25 * _DEG,  # BTDC (A) spark advance of a part-load SI engine at 1800 rpm
        duration=60 * _DEG,  # (A) Wiebe burn of a typical SI engine
        wiebe_a=5.0,  # (A) Wiebe efficiency parameter: 99.3 % burnt at the end
        wiebe_m=2.0,  # (A) Wiebe form factor of a typical SI engine
        polytropic_index=1.32,  # (A) typical of SI compression/expansion with heat loss
        heat_release=1000.0,  # J, first guess: replaced by the calibration below
        intake_pressure=1.0e5,  # Pa (A) near wide-open throttle: 40 N m is ~9.5 bar BMEP
        exhaust_pressure=1.1e5,  # Pa (A) exhaust back-pressure
        crankcase_pressure=1.013e5,  # Pa (A) vented crankcase, atmospheric
    )


def ricardo_e6(
    calibrate: bool = True, elastic_crank: bool = False, elastic_rod: bool = False
) -> Engine:
    """The Ricardo E6 of the paper at 1800 rpm and 40 N m.

    Args:
        calibrate: set the Wiebe heat release by a root find so that the steady brake
            torque equals the load torque (see `gas.calibrate_heat_release`). With
            False the heat release is left at a first guess of 1.0 kJ per cycle.
        elastic_crank: an elastic crankshaft (`design.bodies.ElasticCrank()`: the beam
            model of `elastic.components` with its (A) dimensions, 6 free-free modes,
            2 % modal damping) instead of the rigid one.
        elastic_rod: an elastic connecting rod (`design.bodies.ElasticRod()`: the tapered
            beam of `elastic.components`, chord stretch + 2 pinned-pinned modes, 2 %
            damping) instead of the rigid one.
    """
    engine = Engine(
        geometry=_e6_geometry(),
        masses=_e6_masses(),
        bearings=_e6_bearings(),
        skirt=_e6_skirt(),
        ring=_e6_ring(),
        surfaces=_e6_surfaces(),
        lubricant=_e6_lubricant(),
        combustion=_e6_combustion(),
        operating=Operating(
            speed=1800 * RPM,  # paper
            load_torque=40.0,  # N m, paper
            governor_gain=8.0,  # N m s/rad (A) dynamometer loop time constant I/k = 0.1 s
        ),
        crankshaft=ElasticCrank() if elastic_crank else None,
        connecting_rod=ElasticRod() if elastic_rod else None,
    )
    if calibrate:
        from ..physics.gas import calibrate_heat_release

        engine = calibrate_heat_release(engine)
    return engine
