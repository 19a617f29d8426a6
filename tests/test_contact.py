"""Greenwood-Tripp integrals and conjunction friction against quadrature and closed forms."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from jaxengine.physics.tribology.contact import (
    asperity_area,
    asperity_load,
    conjunction_friction,
    greenwood_tripp_F,
)

LAMS = [-3.0, -1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 6.5, 9.0, 12.0, 20.0]


def f_ref(n, lam):
    """F_n by adaptive scipy quadrature in t = s - lam, split at the integrand's peak."""

    def f(t):
        return t**n * np.exp(-0.5 * (t + lam) ** 2) / math.sqrt(2 * math.pi)

    t_peak = 2 * n / (lam + math.sqrt(lam**2 + 4 * n))
    pts = [0.0, t_peak, t_peak + 12.0, t_peak + 60.0]
    return sum(
        quad(f, a, b, epsabs=0, epsrel=1e-13, limit=200)[0]
        for a, b in zip(pts[:-1], pts[1:], strict=True)
    )


@pytest.mark.parametrize("n", [2, 2.5])
def test_greenwood_tripp_matches_quadrature(n):
    got = np.asarray(jax.jit(lambda lam: greenwood_tripp_F(n, lam))(jnp.asarray(LAMS)))
    ref = np.array([f_ref(n, lam) for lam in LAMS])
    # Brief asks for 1e-8; measured <= 3e-12 (the closed form at lam = 6 loses 2e-12 to
    # cancellation, the quadrature stays near 1e-14).
    np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_known_values_and_derivative_identity():
    # F_2(0) = 1/2 exactly (half the second moment of a standard normal).
    np.testing.assert_allclose(float(greenwood_tripp_F(2, 0.0)), 0.5, rtol=1e-15)
    # F_{5/2}(0) = Gamma(7/2) 2^{5/4} / (2 sqrt(pi)) ... = 2^{1/4} Gamma(7/4) / sqrt(pi).
    np.testing.assert_allclose(
        float(greenwood_tripp_F(2.5, 0.0)),
        2**0.25 * math.gamma(1.75) / math.sqrt(math.pi),
        rtol=1e-12,
    )
    # dF_n / dlam = -n F_{n-1}, independent of the implementation.
    lam = jnp.asarray([-2.0, 0.3, 2.5, 7.0])
    for n in (2, 2.5):
        grad = jax.vmap(jax.grad(lambda x, n=n: greenwood_tripp_F(n, x)))(lam)
        ref = np.array([-n * f_ref(n - 1, float(x)) for x in lam])
        np.testing.assert_allclose(np.asarray(grad), ref, rtol=1e-10)  # quadrature accuracy
        fd = (greenwood_tripp_F(n, lam + 1e-6) - greenwood_tripp_F(n, lam - 1e-6)) / 2e-6
        np.testing.assert_allclose(np.asarray(grad), np.asarray(fd), rtol=1e-7)  # FD truncation


def test_finite_and_monotone_over_range():
    lam = jnp.linspace(-3.0, 40.0, 2000)
    for n in (2, 2.5):
        f = np.asarray(greenwood_tripp_F(n, lam))
        g = np.asarray(jax.vmap(jax.grad(lambda x, n=n: greenwood_tripp_F(n, x)))(lam))
        assert np.all(np.isfinite(f)) and np.all(np.isfinite(g))
        assert np.all(np.diff(f) <= 0.0) and np.all(f >= 0.0)
    # The switch between closed form and quadrature at lam = 6 is seamless.
    # (steps of 1e-12 move F by 1e-11 relative; the branch gap measured 2.4e-12.)
    np.testing.assert_allclose(
        float(greenwood_tripp_F(2, 6.0 - 1e-12)),
        float(greenwood_tripp_F(2, 6.0 + 1e-12)),
        rtol=1e-10,
    )


def test_asperity_load_and_area_formulas():
    lam, area, e_mod, esb, sob = 1.5, 2e-4, 1e11, 0.04, 0.001
    w = float(asperity_load(lam, area, e_mod, esb, sob))
    a = float(asperity_area(lam, area, esb))
    k = 16 * math.sqrt(2) / 15 * math.pi * esb**2 * math.sqrt(sob)
    np.testing.assert_allclose(w, k * e_mod * area * f_ref(2.5, lam), rtol=1e-10)
    np.testing.assert_allclose(a, math.pi**2 * esb**2 * area * f_ref(2, lam), rtol=1e-10)


SURF = dict(eyring_stress=2e6, boundary_coefficient=0.17)


def _terms(lam, u, sigma=0.4e-6, area=1e-4, eta=0.01, e_mod=1.4e11):
    h = lam * sigma
    w_a = asperity_load(lam, area, e_mod, 0.04, 0.001)
    a_a = asperity_area(lam, area, 0.04)
    return (eta, u, h, area, a_a, w_a, SURF["eyring_stress"], SURF["boundary_coefficient"])


def test_smooth_and_seed_agree_away_from_switches():
    # Away from lam = 3 and |tau| = tau0: full film (lam >= 5, boundary < 1e-4 of viscous)
    # and mixed (lam <= 2, tau <= 0.2 tau0, |U| >> speed_scale) regimes.
    for lam, u in [(5.0, 3.0), (8.0, -10.0), (2.0, 0.5), (1.0, -0.1), (0.5, 0.05)]:
        args = _terms(lam, u)
        vs, bs = conjunction_friction(*args)
        vd, bd = conjunction_friction(*args, mode="seed", lam=lam)
        x = abs(args[0] * u / args[2]) / SURF["eyring_stress"]
        assert x < 0.3
        # Viscous: Eyring asinh(x)/x = 1 - x^2/6, and the A - A_a area (A_a/A < 0.8 %).
        a_frac = float(args[4]) / args[3]
        np.testing.assert_allclose(float(vs), float(vd), rtol=x**2 / 6 + a_frac + 1e-12)
        total_s, total_d = float(vs + bs), float(vd + bd)
        # Total within 1 %: boundary friction at lam >= 5 is below 1e-4 of the total, and
        # tanh(U / 1 cm/s) = 1 to 1e-4 for |U| >= 5 cm/s.
        np.testing.assert_allclose(total_s, total_d, rtol=1e-2, err_msg=str((lam, u)))


def test_seed_switch_points_are_discontinuous_smooth_is_not():
    lo, hi = 3.0 - 1e-9, 3.0 + 1e-9
    seed = [
        float(sum(conjunction_friction(*_terms(lam, 1.0), mode="seed", lam=lam)))
        for lam in (lo, hi)
    ]
    smooth = [float(sum(conjunction_friction(*_terms(lam, 1.0)))) for lam in (lo, hi)]
    assert abs(seed[0] - seed[1]) > 1e-3 * seed[1]  # the seed's jump in boundary friction
    np.testing.assert_allclose(smooth[0], smooth[1], rtol=1e-8)


def test_friction_is_odd_and_smooth_in_speed():
    def total(u):
        return sum(conjunction_friction(*_terms(1.2, u)))

    for u in (0.0, 1e-3, 0.3):
        np.testing.assert_allclose(float(total(-u)), -float(total(u)), atol=1e-14)
    g = jax.grad(total)
    assert np.isfinite(float(g(0.0)))
    fd = (total(1e-7) - total(-1e-7)) / 2e-7
    np.testing.assert_allclose(float(g(0.0)), float(fd), rtol=1e-6)  # FD step << speed_scale

    # Gradient w.r.t. film (through Eyring and Greenwood-Tripp) vs central FD.
    def by_lam(lam):
        return sum(conjunction_friction(*_terms(lam, 2.0)))

    for lam in (0.7, 2.5, 4.0):
        fd = (by_lam(lam + 1e-5) - by_lam(lam - 1e-5)) / 2e-5
        np.testing.assert_allclose(float(jax.grad(by_lam)(lam)), float(fd), rtol=1e-6)
        np.testing.assert_allclose(float(jax.jacfwd(by_lam)(lam)), float(fd), rtol=1e-6)


def test_eyring_limit_caps_high_shear():
    eta, u, h = 0.01, 10.0, 1e-8  # Newtonian shear 1e7 Pa = 5 tau0
    v, _ = conjunction_friction(eta, u, h, 1.0, 0.0, 0.0, 2e6, 0.17)
    np.testing.assert_allclose(float(v), 2e6 * math.asinh(5.0), rtol=1e-12)
    vd, _ = conjunction_friction(eta, u, h, 1.0, 0.0, 0.0, 2e6, 0.17, mode="seed", lam=0.5)
    np.testing.assert_allclose(float(vd), 2e6, rtol=1e-12)  # the seed's saturated branch
    with pytest.raises(ValueError):
        conjunction_friction(eta, u, h, 1.0, 0.0, 0.0, 2e6, 0.17, mode="seed")
