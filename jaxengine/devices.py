"""`configure_cpu`: the process-wide JAX settings that make jaxengine fast on a CPU.

Importing jaxengine sets none of these; the command line and the experiment scripts call
`configure_cpu` because they own their process, and a library user calls it once, before
the first JAX computation, when they want the same speed.
"""

from __future__ import annotations

import os

import jax

_EMITTERS_FLAG = "xla_cpu_use_fusion_emitters"
_DEVICE_COUNT_FLAG = "xla_force_host_platform_device_count"


def cores_available() -> int:
    """CPU cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _device_count(devices: int | str) -> int:
    if devices == "auto":
        return cores_available()
    if isinstance(devices, bool) or not isinstance(devices, int) or devices < 1:
        raise ValueError(f"devices={devices!r}: allowed 'auto' or a whole number >= 1")
    return devices


def configure_cpu(devices: int | str = "auto", classic_emitters: bool = True) -> int:
    """Set up JAX's CPU backend for jaxengine: one device per core and XLA's classic emitters.

    Call it before the first JAX computation of the process (JAX reads both settings when
    its CPU client starts); afterwards it changes nothing and returns the device count in
    force. A setting the user made first wins: a device count in `XLA_FLAGS`
    (--xla_force_host_platform_device_count) or `JAX_NUM_CPU_DEVICES`, and an emitter
    choice in `XLA_FLAGS`.

    Args:
        devices: CPU devices to create: "auto" (one per core this process may run on) or a
            whole number >= 1. `optim.sweep` deals a sweep's chunks over them, so each core
            runs one; a single simulation runs on the first.
        classic_emitters: add --xla_cpu_use_fusion_emitters=false to `XLA_FLAGS`: XLA's
            classic CPU emitters compile jaxengine's scalar-heavy vector fields faster
            than the fusion emitters and run them as fast (docs/performance.md). The
            variable is inherited by child processes.

    Returns:
        The number of CPU devices the process will have (or has, if JAX already started).
    """
    count = _device_count(devices)
    flags = os.environ.get("XLA_FLAGS", "")
    if classic_emitters and _EMITTERS_FLAG not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --{_EMITTERS_FLAG}=false".strip()
    user_count = _DEVICE_COUNT_FLAG in flags or "JAX_NUM_CPU_DEVICES" in os.environ
    if count > 1 and not user_count and jax.config.jax_num_cpu_devices == -1:
        try:
            jax.config.update("jax_num_cpu_devices", count)
        except RuntimeError:  # the backend is already running: its count stays
            pass
    if jax.config.jax_num_cpu_devices != -1:
        return int(jax.config.jax_num_cpu_devices)
    return count
