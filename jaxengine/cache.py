"""JAX's persistent compilation cache for command-line runs.

A first `simulate` compiles for several seconds to tens of seconds; with the on-disk cache
a second `jaxengine simulate` in a new process loads the compiled programs instead (JAX
skips programs with host callbacks, which is why jaxengine traces diffrax's argument
checks without them: `jaxengine.numerics.diffrax_checks`). The time it saves is measured
by benchmarks/cache.py (docs/performance.md).
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

_MIN_COMPILE_TIME_S = 1.0  # cache only programs that took longer to compile than this


def cache_dir() -> Path:
    """Where compiled programs are kept: `$JAXENGINE_CACHE_DIR`, else
    `~/.cache/jaxengine/jax`."""
    override = os.environ.get("JAXENGINE_CACHE_DIR")
    return Path(override) if override else Path.home() / ".cache" / "jaxengine" / "jax"


def enable_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache, unless `JAXENGINE_NO_CACHE` is set.

    Returns:
        The cache folder, or None when the cache is disabled (or the folder cannot
        be created; the run then just compiles as usual).
    """
    if os.environ.get("JAXENGINE_NO_CACHE"):
        return None
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", _MIN_COMPILE_TIME_S)
    return folder
