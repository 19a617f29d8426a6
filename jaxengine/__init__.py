"""jaxengine: differentiable tribo-dynamics of a reciprocating engine on JAX.

Public names only; see API.md for the promise they make.
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import presets  # noqa: E402
from .params import DESIGN_PARAMS, Engine, get_param, with_params  # noqa: E402

__all__ = ["DESIGN_PARAMS", "Engine", "get_param", "presets", "with_params"]
