"""`configure_cpu`: the process-wide JAX settings that make jaxengine fast on a CPU.

Importing jaxengine sets none of these; the command line and the experiment scripts call
`configure_cpu` because they own their process, and a library user calls it once, before
the first JAX computation, when they want the same speed.
"""

from __future__ import annotations

import os
import re

import jax

ENV_DEVICES = "JAXENGINE_CPU_DEVICES"  # the default of `configure_cpu(devices=...)`
_EMITTERS_FLAG = "xla_cpu_use_fusion_emitters"
_DEVICE_COUNT_FLAG = re.compile(r"--xla_force_host_platform_device_count=(\d+)")


def cores_available() -> int:
    """CPU cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def device_count(devices: int | str | None) -> int:
    """The CPU device count `devices` asks for: None reads `JAXENGINE_CPU_DEVICES` (default
    "auto"); "auto" is one per core this process may run on; else a whole number >= 1.

    Raises:
        ValueError: one line naming the value and what is allowed.
    """
    name = "devices"
    if devices is None:
        name, devices = ENV_DEVICES, os.environ.get(ENV_DEVICES, "auto").strip()
        devices = int(devices) if devices.isdigit() else devices
    if devices == "auto":
        return cores_available()
    if isinstance(devices, bool) or not isinstance(devices, int) or devices < 1:
        raise ValueError(f"{name}={devices!r}: allowed 'auto' or a whole number >= 1")
    return devices


def _users_count() -> int | None:
    """The CPU device count the user gave JAX (`JAX_NUM_CPU_DEVICES`, `jax_num_cpu_devices`
    or `--xla_force_host_platform_device_count` in `XLA_FLAGS`), or None."""
    if jax.config.jax_num_cpu_devices != -1:  # JAX reads JAX_NUM_CPU_DEVICES into it
        return int(jax.config.jax_num_cpu_devices)
    found = _DEVICE_COUNT_FLAG.findall(os.environ.get("XLA_FLAGS", ""))
    return int(found[-1]) if found else None


def _backend_started() -> bool:
    """Whether JAX's backends already run: `jax_num_cpu_devices` then refuses a new value
    (a RuntimeError); before, the probe sets it and puts it back."""
    current = jax.config.jax_num_cpu_devices
    try:
        jax.config.update("jax_num_cpu_devices", current + 2)
    except RuntimeError:
        return True
    jax.config.update("jax_num_cpu_devices", current)
    return False


def configure_cpu(devices: int | str | None = None, classic_emitters: bool = True) -> int:
    """Set up JAX's CPU backend for jaxengine: one device per core and XLA's classic emitters.

    Call it before the first JAX computation of the process: JAX reads both settings when
    its CPU client starts. Called later, it changes nothing (no setting, no environment
    variable) and returns the device count in force. A setting the user made first wins:
    a device count in `JAX_NUM_CPU_DEVICES`, `jax.config.jax_num_cpu_devices` or
    `XLA_FLAGS` (--xla_force_host_platform_device_count), and an emitter choice in
    `XLA_FLAGS`.

    Args:
        devices: CPU devices to create: "auto" (one per core this process may run on) or a
            whole number >= 1; None (the default) reads the environment variable
            `JAXENGINE_CPU_DEVICES` ("auto" when unset), so a command-line user chooses
            without code (`JAXENGINE_CPU_DEVICES=1` for one device per process under
            `jax.distributed`). `optim.sweep` deals a sweep's chunks over the devices, so
            each core runs one; a single simulation runs on the first.
        classic_emitters: add --xla_cpu_use_fusion_emitters=false to `XLA_FLAGS`: XLA's
            classic CPU emitters compile jaxengine's scalar-heavy vector fields faster
            than the fusion emitters and run them as fast (docs/performance.md). The
            variable is inherited by child processes.

    Returns:
        The number of CPU devices the process will have (or has, if JAX already started).

    Raises:
        ValueError: `devices` (or `JAXENGINE_CPU_DEVICES`) is not "auto" or a whole
            number >= 1; the message is one line naming it.
    """
    count = device_count(devices)
    if _backend_started():
        return len(jax.devices("cpu"))
    flags = os.environ.get("XLA_FLAGS", "")
    if classic_emitters and _EMITTERS_FLAG not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --{_EMITTERS_FLAG}=false".strip()
    users = _users_count()
    if users is not None:
        return users
    jax.config.update("jax_num_cpu_devices", count)
    return count
