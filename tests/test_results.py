"""Engine-order spectrum and the energy-balance helper, against closed forms."""

import numpy as np

from jaxengine.result import energy_balance_residual, engine_order_spectrum


def test_engine_order_spectrum_of_known_orders():
    """A signal of 0.5, 1.5 and 3rd engine order components over one 720 deg cycle comes
    back at exactly those orders with its amplitudes (an FFT over whole cycles is exact for
    components periodic in the window)."""
    n = 720
    crank = np.arange(n) * 4 * np.pi / n  # crank rotation over one cycle, rad
    signal = (
        2.0 + 0.3 * np.cos(0.5 * crank) + 1.2 * np.sin(1.5 * crank + 0.4) + 0.7 * np.cos(3 * crank)
    )
    orders, amplitude = (np.asarray(a) for a in engine_order_spectrum(signal, cycles=1))
    np.testing.assert_allclose(orders[1], 0.5)  # half-order resolution
    expected = {0.5: 0.3, 1.5: 1.2, 3.0: 0.7}
    for order, amp in expected.items():
        k = int(round(order * 2))
        np.testing.assert_allclose(orders[k], order)
        np.testing.assert_allclose(amplitude[k], amp, rtol=1e-12, atol=1e-12)
    others = np.delete(amplitude, [1, 3, 6])
    assert np.max(others) < 1e-12  # the mean is removed, nothing leaks


def test_two_cycles_halve_the_order_step():
    n = 1440
    crank = np.arange(n) * 8 * np.pi / n
    orders, amplitude = (np.asarray(a) for a in engine_order_spectrum(np.cos(0.25 * crank), 2))
    np.testing.assert_allclose(orders[1], 0.25)
    np.testing.assert_allclose(amplitude[1], 1.0, rtol=1e-12)


def test_energy_balance_residual():
    losses = dict(
        gas_work=500.0,
        load_work=480.0,
        total=12.0,
        film_normal_work=0.5,
        kinetic_energy_change=7.0,
        potential_energy_change=0.25,
    )
    np.testing.assert_allclose(float(energy_balance_residual(losses)), 0.25)
    del losses["film_normal_work"]  # the foundation model has no films
    np.testing.assert_allclose(float(energy_balance_residual(losses)), 0.75)
