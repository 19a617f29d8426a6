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


def _cpu_devices_wanted() -> int:
    """CPU devices to create: `JAXENGINE_CPU_DEVICES` ("auto", the default: one per core
    this process may run on; or a whole number >= 1)."""
    setting = os.environ.get("JAXENGINE_CPU_DEVICES", "auto").strip().lower()
    if setting == "auto":
        return (
            len(os.sched_getaffinity(0))
            if hasattr(os, "sched_getaffinity")
            else os.cpu_count() or 1
        )
    if not setting.isdigit() or int(setting) < 1:
        raise ValueError(
            f"JAXENGINE_CPU_DEVICES={setting!r}: allowed are 'auto' or a whole number >= 1"
        )
    return int(setting)


# One CPU device per core, so that `optim.sweep` runs a chunk on every core side by side
# (docs/performance.md, "One CPU device per core by default (session 30)"); a single
# design runs as before on device 0. JAX fixes the count when its CPU client starts: a
# user's own setting (XLA_FLAGS' forced device count, JAX_NUM_CPU_DEVICES) wins, and
# where JAX has already computed something before this import the count stays as it is.
_CPU_DEVICES = _cpu_devices_wanted()
if (
    _CPU_DEVICES > 1
    and "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", "")
    and jax.config.jax_num_cpu_devices == -1
):
    try:
        jax.config.update("jax_num_cpu_devices", _CPU_DEVICES)
    except RuntimeError:  # the backend is already running
        pass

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
