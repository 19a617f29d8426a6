"""jaxengine: differentiable tribo-dynamics of a reciprocating engine on JAX.

Public names only. Importing jaxengine turns on JAX's float64 mode (`jax_enable_x64`): the
films it resolves are ~1e-7 m on bodies ~0.1 m, and its presets and parameter trees are
built in float64. It sets nothing else: no `XLA_FLAGS`, no device count
(`configure_cpu` does, when asked).
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import tribology
from .cache import enable_compilation_cache
from .design import presets
from .design.params import (
    DESIGN_PARAMS,
    ELASTIC_DESIGN_PARAMS,
    Engine,
    design_params,
    get_param,
    with_params,
)
from .design.toml import (
    ConfigError,
    design_key,
    design_param_from_key,
    design_param_unit,
    dump,
    load,
    validate,
)
from .devices import configure_cpu
from .options import (
    CheckpointAdjoint,
    DiscreteAdjoint,
    ForwardModeTangents,
    Kvaerno5,
    Model,
    Output,
    Periodic,
    Rodas4,
    Ros34PW2,
    SensitivityTangents,
    Transient,
)
from .physics.kinematics import displacement_volume
from .result import Result, SimulationError, engine_order_spectrum
from .simulate import orbit_start_size, simulate

__all__ = [
    "CheckpointAdjoint",
    "DESIGN_PARAMS",
    "DiscreteAdjoint",
    "ELASTIC_DESIGN_PARAMS",
    "ForwardModeTangents",
    "Kvaerno5",
    "Model",
    "Output",
    "Periodic",
    "Rodas4",
    "Ros34PW2",
    "SensitivityTangents",
    "Transient",
    "ConfigError",
    "Engine",
    "Result",
    "SimulationError",
    "configure_cpu",
    "design_key",
    "design_param_from_key",
    "design_param_unit",
    "design_params",
    "displacement_volume",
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
