"""jaxengine: differentiable tribo-dynamics of a reciprocating engine on JAX.

Public names only; API.md is the promise they make.
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import presets, tribology  # noqa: E402
from .config import ConfigError, dump, load, validate  # noqa: E402
from .params import (  # noqa: E402
    DESIGN_PARAMS,
    ELASTIC_DESIGN_PARAMS,
    Engine,
    design_params,
    get_param,
    with_params,
)
from .results import Result, SimulationError, engine_order_spectrum  # noqa: E402
from .simulate import simulate  # noqa: E402

__all__ = [
    "DESIGN_PARAMS",
    "ELASTIC_DESIGN_PARAMS",
    "ConfigError",
    "Engine",
    "Result",
    "SimulationError",
    "design_params",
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
