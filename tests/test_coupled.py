"""The coupled tribo-dynamic model (piston secondary motion, ring film, crank in its main
bearings, friction) — `je.simulate`'s default — on its periodic orbit: conservation and
the seed's qualitative results. One periodic solve (~2 minutes with compile) serves all."""

import numpy as np
import pytest

import jaxengine as je
from jaxengine.result import energy_balance_residual


@pytest.fixture(scope="module")
def coupled():
    engine = je.presets.ricardo_e6()
    return engine, je.simulate(engine)  # the defaults: coupled model, periodic orbit


@pytest.mark.slow
def test_energy_balance_with_friction(coupled):
    """gas - load - friction - squeeze-film work - dT - dV closes per cycle (issue: 0.2 %)."""
    _, result = coupled
    L = {k: float(v) for k, v in {**result.losses, **result.energy}.items()}
    residual = float(energy_balance_residual(result))
    # the accumulators integrate the same powers the dynamics feel, at rtol 1e-6 on the
    # scaled state: far inside the 0.2 % the issue asks for (measured ~1e-8)
    assert abs(residual) < 2e-3 * L["gas_work"], L
    assert abs(residual) < 1e-6 * L["gas_work"], L
    for name in ("ring", "skirt_thrust", "skirt_antithrust", "bearing1", "bearing2", "bearing3"):
        assert L[name] > 0.0, name  # every conjunction dissipates


@pytest.mark.slow
def test_channels_finite_and_films_open(coupled):
    _, result = coupled
    for name, values in result.channels.items():
        assert np.all(np.isfinite(np.asarray(values))), name
    c = result.channels
    assert np.all(np.asarray(c["ring_film"]) > 0.0)
    assert np.all(np.asarray(c["bearing1_eccentricity"]) < 1.0)


@pytest.mark.slow
def test_ring_film_smallest_and_friction_largest_at_firing_tdc(coupled):
    """Seed Fig 16: the ring film collapses and its friction peaks at firing TDC."""
    _, result = coupled
    theta = np.asarray(result.channels["crank_angle"])
    film = np.asarray(result.channels["ring_film"])
    friction = np.abs(np.asarray(result.channels["ring_friction"]))
    # within a few degrees of firing TDC (output grid 1 deg)
    assert abs(theta[np.argmin(film)]) <= 5.0
    assert abs(theta[np.argmax(friction)]) <= 5.0


@pytest.mark.slow
def test_thrust_film_opens_at_start_of_suction(coupled):
    """Seed Fig 13a: the thrust-side skirt film opens widely at the start of the intake
    stroke (seed: to 60-80 um) and the thrust-side friction coefficient is lowest just
    after firing TDC."""
    _, result = coupled
    c = {k: np.asarray(v) for k, v in result.channels.items()}
    theta = c["crank_angle"]
    early_intake = (theta >= -360) & (theta <= -300)
    film = c["skirt_thrust_film"][early_intake]
    assert film[-1] > 1.5 * film[0]  # opening through the early intake stroke
    # At the dead centre itself U = 0 and every coefficient is trivially 0; the seed's claim
    # is about the power stroke just after it: over 2..90 deg ATDC the minimum comes early.
    power = (theta >= 2.0) & (theta < 90.0)
    coefficient = c["skirt_thrust_friction_coefficient"][power]
    assert theta[power][np.argmin(coefficient)] < 30.0


@pytest.mark.slow
def test_nodding_has_four_stroke_half_orders(coupled):
    """Seed Figs 8, 10: the flywheel nodding velocity carries half-order content (a
    four-stroke cycle repeats every two revolutions)."""
    _, result = coupled
    orders, amplitude = je.engine_order_spectrum(result.channels["flywheel_nodding_velocity"])
    orders, amplitude = np.asarray(orders), np.asarray(amplitude)
    first = amplitude[np.isclose(orders, 1.0)][0]
    for half in (0.5, 1.5, 2.5):
        assert amplitude[np.isclose(orders, half)][0] > 0.05 * first, half


@pytest.mark.slow
def test_periodic_orbit_converged_in_few_cycles(coupled):
    _, result = coupled
    assert bool(result.ok)
    assert float(result.stats["periodicity_residual"]) <= 1e-4
    assert int(result.stats["periodic_iterations"]) <= 8
