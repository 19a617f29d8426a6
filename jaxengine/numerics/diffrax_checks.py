"""`diffrax.diffeqsolve` without host callbacks in the compiled program.

diffrax checks `saveat.ts` (increasing, inside [t0, t1]) with `eqx.error_if`. The save
times are traced (`diffeqsolve` is an `eqx.filter_jit`), so with equinox's default
`EQX_ON_ERROR=raise` each check is a host callback in every program that saves on a grid.
A program with a host callback is not stored by JAX's persistent compilation cache
(jax 0.10.2: "Not writing persistent cache entry ... because it uses host callbacks"),
and XLA's CPU backend returns from it only when it is done. With the checks traced as
NaN substitutions instead (`EQX_ON_ERROR=nan`, equinox's own option for this) both go:
a new process loads the cycle programs from the cache instead of compiling them again
(benchmarks/cache.py measures it).

jaxengine builds its save grids inside [t0, t1] and increasing by construction and reads
diffrax's result codes itself (`throw=False`), so for its solves the checks never fire
and NaNs in place of an exception lose nothing. The switch applies only while jaxengine
traces its own solves; a user's `EQX_ON_ERROR` other than the default `raise`
(`breakpoint`, `off`, `nan`) is left as it is. equinox reads the setting from the module
global `equinox._errors.EQX_ON_ERROR` when a check is traced: a private name, read and
written only here. If a later equinox moves it, nothing breaks (the checks stay callbacks,
the cache then misses) and tests/test_cache.py::test_equinox_keeps_its_mode_where_we_set_it
fails to say so.
"""

from __future__ import annotations

import contextlib

import diffrax

try:  # private, see the module docstring
    from equinox import _errors as _equinox_errors
except ImportError:  # pragma: no cover - a future equinox
    _equinox_errors = None


@contextlib.contextmanager
def checks_as_nans():
    """Trace equinox's run-time checks (`eqx.error_if`) as NaN substitutions, not host
    callbacks, for the duration of the block, unless the user chose another mode than
    the default `raise`. Not thread-safe: a trace in another thread meanwhile gets the
    same mode."""
    previous = getattr(_equinox_errors, "EQX_ON_ERROR", None)
    if previous != "raise":
        yield
        return
    _equinox_errors.EQX_ON_ERROR = "nan"
    try:
        yield
    finally:
        _equinox_errors.EQX_ON_ERROR = previous


def diffeqsolve(*args, **kwargs) -> diffrax.Solution:
    """`diffrax.diffeqsolve(*args, **kwargs)`, its argument checks traced without host
    callbacks (`checks_as_nans`). Call it with `throw=False` and read `Solution.result`."""
    if kwargs.get("throw", True):
        raise ValueError("throw: jaxengine's solves read the result code; pass throw=False")
    with checks_as_nans():
        return diffrax.diffeqsolve(*args, **kwargs)
