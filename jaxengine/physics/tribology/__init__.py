"""Tribological conjunction laws: pure, broadcasting, jit/grad/vmap-able functions (SI)."""

from .contact import asperity_area, asperity_load, conjunction_friction, greenwood_tripp_F
from .journal import JournalResult, journal_bearing, petrov_friction, short_bearing_force
from .ring import (
    RingResult,
    ring_back_pressure,
    ring_conjunction,
    ring_film,
    ring_hydro_load,
    ring_radial_balance,
    ring_squeeze_velocity,
)
from .skirt import SkirtResult, skirt_side
from .thermal import ThermalResult, thermal_viscosity, vogel_viscosity

__all__ = [
    "JournalResult",
    "RingResult",
    "SkirtResult",
    "ThermalResult",
    "asperity_area",
    "asperity_load",
    "conjunction_friction",
    "greenwood_tripp_F",
    "journal_bearing",
    "petrov_friction",
    "ring_back_pressure",
    "ring_conjunction",
    "ring_film",
    "ring_hydro_load",
    "ring_radial_balance",
    "ring_squeeze_velocity",
    "short_bearing_force",
    "skirt_side",
    "thermal_viscosity",
    "vogel_viscosity",
]
