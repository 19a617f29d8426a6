"""Session fixtures: the few simulations the test suite shares (each compiles once).

Every simulation here uses one settings dict, so the periodic program is compiled once
per session and reused by every fixture and test that runs the foundation model.
"""

import gc
import os

import jax
import pytest

import jaxengine as je

jax.config.update("jax_enable_x64", True)
# The test runner owns its processes, as the CLI does: XLA's classic CPU emitters (they
# compile the model's programs ~1.6x faster) and one CPU device per core, set before the
# first JAX computation of each worker.
je.configure_cpu()

# The foundation model (rigid crank train, no tribological coupling), named explicitly so
# the tests keep meaning the same thing when the defaults change. rtol = atol = 1e-10 on
# the order-one scaled state: tight enough for the finite-difference gradient checks
# (solver noise ~1e-10 relative), still ~0.3 s a periodic cycle of this 1-DOF model.
# 360 output points (2 deg) resolve the gas-pressure peak and every engine order < 90.
FOUNDATION = dict(
    model=je.Model(secondary_motion=False, journal_motion=False, conjunctions=False),
    solver=je.Rodas4(rtol=1e-10, atol=1e-10),
    output=je.Output(n_save=360),
)


@pytest.fixture(scope="session")
def foundation():
    """Keyword arguments of `je.simulate` for the foundation model (a fresh copy)."""
    return dict(FOUNDATION)


@pytest.fixture(scope="session")
def engine():
    """The calibrated Ricardo E6 preset (gas work = 4 pi x load torque)."""
    return je.presets.ricardo_e6()


@pytest.fixture(scope="session")
def periodic(engine, foundation):
    """Periodic steady state of the foundation model."""
    return je.simulate(engine, **foundation)


@pytest.fixture(scope="session")
def transient2(engine, foundation):
    """Two cycles from the initial state (set speed, at rest otherwise), the last kept."""
    return je.simulate(engine, cycles=2, **foundation)


def _resident_mib():
    """(resident, peak resident) memory of this process in MiB, from /proc (Linux)."""
    fields = {}
    with open("/proc/self/status") as status:
        for line in status:
            key, _, value = line.partition(":")
            fields[key] = value
    return tuple(int(fields[k].split()[0]) // 1024 for k in ("VmRSS", "VmHWM"))


@pytest.fixture(autouse=True)
def _release_compiled_programs(request):
    """After a slow test, drop every compiled program it left in jax's caches.

    A pytest-xdist worker otherwise keeps all the executables of the tests it ran, and with
    them their JIT code's memory mappings: the slow suite's big programs (periodic
    gradients, vmapped Jacobians) hold thousands each, a worker that keeps them all runs
    toward the kernel's vm.max_map_count (65530), and in CI one more XLA
    compilation aborted the worker with memory to spare. Releasing took a worker from
    22947 mappings to 3179 (resident memory stays: the allocator keeps it). Set
    JAXENGINE_TEST_RSS_LOG=path to append each slow test's resident memory (MiB: before,
    after, after release, peak) to that file.
    """
    log = os.environ.get("JAXENGINE_TEST_RSS_LOG")
    before = _resident_mib()[0] if log else None
    yield
    if request.node.get_closest_marker("slow") is None:
        return
    after = _resident_mib()[0] if log else None
    jax.clear_caches()
    gc.collect()
    if log:
        released, peak = _resident_mib()
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(log, "a") as out:
            out.write(f"{worker} {request.node.nodeid} {before} {after} {released} {peak}\n")
