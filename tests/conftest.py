"""Session fixtures: the few simulations the test suite shares (each compiles once).

Every simulation here uses one settings dict, so the periodic program is compiled once
per session and reused by every fixture and test that runs the foundation model.
"""

import jax
import pytest

import jaxengine as je

jax.config.update("jax_enable_x64", True)

# The foundation model (rigid crank train, no tribological coupling), named explicitly so
# the tests keep meaning the same thing when the defaults change. rtol = atol = 1e-10 on
# the order-one scaled state: tight enough for the finite-difference gradient checks
# (solver noise ~1e-10 relative), still ~0.3 s a periodic cycle of this 1-DOF model.
# 360 output points (2 deg) resolve the gas-pressure peak and every engine order < 90.
FOUNDATION = dict(
    secondary_motion=False,
    journal_motion=False,
    conjunctions=False,
    n_save=360,
    rtol=1e-10,
    atol=1e-10,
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
