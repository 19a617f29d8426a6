"""The cycle programs carry no host callbacks, so JAX's persistent compilation cache keeps
them and a new process loads them instead of compiling (jaxengine/numerics/diffrax_checks.py).

Independent checks: the lowered program's text (a host callback is a custom call whose
target names it), equinox's own setting restored after a solve, and a second process
reading the cache filled by a first (JAX's cache log says which programs it loaded).
"""

import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import numpy as np
import pytest
from equinox import _errors as equinox_errors

import jaxengine as je
from jaxengine.numerics import diffrax_checks as _diffrax


def _foundation_loss(engine, foundation, x):
    design = je.with_params(engine, crank_offset=x)
    return je.simulate(design, run=je.Transient(cycles=1), **foundation).energy["gas_work"]


def test_cycle_program_has_no_host_callbacks(engine, foundation):
    # The transient cycle saves on the n_save grid (diffrax checks saveat.ts there) and
    # its gradient runs the discrete solve backwards: neither may call back to the host.
    def loss(x):
        return _foundation_loss(engine, foundation, x)

    for f in (loss, jax.grad(loss)):
        text = jax.jit(f).lower(0.0).as_text()
        assert "stablehlo.while" in text  # the solve is in the program
        assert "callback" not in text


def test_equinox_keeps_its_mode_where_we_set_it():
    # diffrax_checks writes equinox's private module global `equinox._errors.EQX_ON_ERROR`
    # (the one upstream name jaxengine relies on): it must still exist and still decide
    # how a check is traced. If this fails, equinox has moved it: update the adapter.
    assert _diffrax._equinox_errors is not None, "equinox._errors is gone"
    assert getattr(_diffrax._equinox_errors, "EQX_ON_ERROR", None) == "raise", (
        "equinox._errors.EQX_ON_ERROR is gone or no longer defaults to 'raise'"
    )

    def lowered(message):  # equinox caches a check's trace by its message, so one each
        return jax.jit(lambda x: eqx.error_if(x, x < 0, message)).lower(1.0).as_text()

    assert "callback" in lowered("negative, raised")
    with _diffrax.checks_as_nans():
        text = lowered("negative, as nan")
    assert "callback" not in text, "EQX_ON_ERROR='nan' no longer traces checks without callbacks"


def test_a_users_check_still_raises(engine):
    # Outside jaxengine's solves equinox keeps the user's mode (the default: raise).
    assert equinox_errors.EQX_ON_ERROR == "raise"
    f = jax.jit(lambda x: eqx.error_if(x, x < 0, "negative"))
    with pytest.raises(Exception, match="negative"):
        jax.block_until_ready(f(-1.0))
    with _diffrax.checks_as_nans():
        assert equinox_errors.EQX_ON_ERROR == "nan"
    assert equinox_errors.EQX_ON_ERROR == "raise"


def test_checks_as_nans_leaves_another_mode(monkeypatch):
    monkeypatch.setattr(equinox_errors, "EQX_ON_ERROR", "breakpoint")
    with _diffrax.checks_as_nans():
        assert equinox_errors.EQX_ON_ERROR == "breakpoint"


def test_a_throwing_solve_is_refused():
    with pytest.raises(ValueError, match="throw"):
        _diffrax.diffeqsolve()


_SECOND_PROCESS = textwrap.dedent(
    """
    import logging, sys
    loaded = []
    class Log(logging.Handler):
        def emit(self, record):
            if "cache hit" in record.getMessage():
                loaded.append(record.getMessage().split("'")[1])
    log = logging.getLogger("jax._src.compiler")
    log.setLevel(logging.DEBUG)
    log.addHandler(Log())
    import jax
    jax.config.update("jax_enable_x64", True)
    from jaxengine.cache import enable_compilation_cache
    import jaxengine as je
    enable_compilation_cache()
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # small programs too
    model = je.Model(secondary_motion=False, journal_motion=False, conjunctions=False)
    r = je.simulate(
        je.presets.ricardo_e6(), run=je.Transient(cycles=1), model=model,
        output=je.Output(n_save=90),
    )
    print(repr(float(r.energy["gas_work"])), " ".join(sorted(loaded)))
    """
)


def test_second_process_loads_the_cycle_program(tmp_path):
    # Two processes, one cache folder: the first compiles and writes, the second loads
    # the cycle program (and returns the same loss, bitwise).
    env = {**os.environ, "JAXENGINE_CACHE_DIR": str(tmp_path)}
    env.pop("JAXENGINE_NO_CACHE", None)
    runs = [
        subprocess.run(
            [sys.executable, "-c", _SECOND_PROCESS],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        ).stdout.split()
        for _ in range(2)
    ]
    assert "jit_transient_cycle" not in runs[0][1:]
    assert "jit_transient_cycle" in runs[1][1:]
    np.testing.assert_equal(float(runs[1][0]), float(runs[0][0]))
