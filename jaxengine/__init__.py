"""jaxengine: differentiable tribo-dynamics of a reciprocating engine on JAX.

Public names only; API.md is the promise they make.
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import presets, tribology  # noqa: E402
from .config import ConfigError, dump, load, validate  # noqa: E402
from .params import DESIGN_PARAMS, Engine, get_param, with_params  # noqa: E402
from .results import Result, SimulationError, engine_order_spectrum  # noqa: E402
from .simulate import simulate  # noqa: E402

__all__ = [
    "DESIGN_PARAMS",
    "ConfigError",
    "Engine",
    "Result",
    "SimulationError",
    "dump",
    "engine_order_spectrum",
    "get_param",
    "load",
    "presets",
    "simulate",
    "tribology",
    "validate",
    "with_params",
]
