"""jaxengine: differentiable tribo-dynamics of a reciprocating engine on JAX.

Public names only; API.md is the promise they make.
"""

import os

# XLA's new CPU fusion emitters (the default of the pinned jaxlib 0.10.2) compile this
# package's scalar-heavy vector fields 1.6-1.7x slower than the classic ones and run them
# no faster (docs/performance.md, "Compile time"). XLA reads XLA_FLAGS when JAX creates
# its CPU client, so this holds where jaxengine is imported before the first computation;
# a user's own setting of the flag wins.
_EMITTERS = "xla_cpu_use_fusion_emitters"
if _EMITTERS not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --{_EMITTERS}=false".strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from . import presets, tribology  # noqa: E402
from ._cache import enable_compilation_cache  # noqa: E402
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
from .simulate import orbit_start_size, simulate  # noqa: E402

__all__ = [
    "DESIGN_PARAMS",
    "ELASTIC_DESIGN_PARAMS",
    "ConfigError",
    "Engine",
    "Result",
    "SimulationError",
    "design_params",
    "dump",
    "enable_compilation_cache",
    "engine_order_spectrum",
    "get_param",
    "load",
    "orbit_start_size",
    "presets",
    "simulate",
    "tribology",
    "validate",
    "with_params",
]
