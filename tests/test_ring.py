"""Tests of the compression-ring law (jaxengine/tribology/ring.py).

Reference: a finite-difference solution of the 1D Reynolds equation with the exit point
found by a numerical root (scipy), the published pure-sliding numbers, central FD.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import solve_banded
from scipy.optimize import brentq

import jaxengine  # noqa: F401  (float64)
from jaxengine.design import presets
from jaxengine.physics.tribology import ring as rg

ETA, RAD, H, CIRC = 0.01, 0.04, 1e-6, math.pi * 0.075
A = math.sqrt(2 * RAD * H)
LOAD = jax.jit(rg.ring_hydro_load)  # compiled once for the many FD / loop evaluations
SQUEEZE = jax.jit(rg.ring_squeeze_velocity)


def _fd_pressure(u_speed, hdot, xb_r, n=4000):
    """p on a uniform grid in xb from -pi/2 to xb_r, p = 0 at both ends (conservative FD of
    d/dxb(sec^4 p') = (a^2 / h^3) sec^2 (6 eta U a tan / R + 12 eta hdot))."""
    xb = np.linspace(-np.pi / 2, xb_r, n + 1)
    d = xb[1] - xb[0]
    mid = 0.5 * (xb[1:] + xb[:-1])
    k = 1.0 / np.cos(mid) ** 4
    rhs = (
        A**2 / H**3 / np.cos(xb) ** 2 * (6 * ETA * u_speed * A * np.tan(xb) / RAD + 12 * ETA * hdot)
    )
    m = n - 1
    ab = np.zeros((3, m))
    ab[0, 1:] = k[1:-1] / d**2
    ab[1, :] = -(k[:-1] + k[1:]) / d**2
    ab[2, :-1] = k[1:-1] / d**2
    p = np.zeros(n + 1)
    p[1:-1] = solve_banded((1, 1), ab, rhs[1:-1])
    return xb, p


def _fd_solution(u_speed, hdot):
    def exit_slope(xb_r):
        xb, p = _fd_pressure(u_speed, hdot, xb_r)
        return (3 * p[-1] - 4 * p[-2] + p[-3]) / (2 * (xb[1] - xb[0]))

    if u_speed == 0.0:  # pure closing squeeze: film to both ends
        xb_r = np.pi / 2
    else:
        xb_r = brentq(exit_slope, -1.2, 1.5, xtol=1e-12)
    xb, p = _fd_pressure(u_speed, hdot, xb_r)
    load = np.trapezoid(p * A / np.cos(xb) ** 2, xb) * CIRC
    return xb_r, load


@pytest.mark.parametrize(
    "u_speed,hdot", [(10.0, 0.0), (10.0, -2e-3), (10.0, 3e-3), (0.5, -1e-3), (0.0, -1e-3)]
)
def test_matches_finite_difference_reynolds(u_speed, hdot):
    xb_ref, w_ref = _fd_solution(u_speed, hdot)
    w, u = rg._hydro_load_and_angle(ETA, u_speed, hdot, H, RAD, CIRC)
    # 1e-4: second-order FD with 4000 cells in xb has ~1e-6 error; the exit root to 1e-12.
    np.testing.assert_allclose(w, w_ref, rtol=1e-4)
    np.testing.assert_allclose(u - np.pi / 2, xb_ref, atol=1e-4)


def test_pure_sliding_published_numbers():
    u = rg.rupture_angle(0.0)
    x_r = math.tan(float(u) - math.pi / 2)
    w = rg.ring_hydro_load(ETA, 7.0, 0.0, H, RAD, CIRC) / (ETA * 7.0 * RAD / H * CIRC)
    assert abs(x_r - 0.4751) < 1e-4  # published to 4 digits: 0.47513
    assert abs(w / 2.448 - 1) < 1e-3  # published to 4 digits: 2.4475


def test_rupture_coefficients_match_quadrature():
    for u in (1e-3, 0.5, 2.0, 3.1):
        a = quad(lambda v, u=u: np.sin(v) ** 2 * np.sin(u - v) * np.sin(u + v), 0, u, epsrel=1e-13)[
            0
        ]
        b = np.sin(u) * quad(lambda v, u=u: np.sin(v) ** 3 * np.sin(v - u), 0, u, epsrel=1e-13)[0]
        a_hat, b_hat = rg.rupture_coefficients(u)
        # 1e-12: 24-point Gauss-Legendre on an entire integrand is exact to rounding
        np.testing.assert_allclose([a_hat * u**5, b_hat * u**5], [a, b], rtol=1e-12)


def test_rupture_root_on_whole_range():
    chi = jnp.linspace(-math.pi / 2, math.pi / 2, 4001)
    u = rg.rupture_angle(chi)
    res = rg._rupture_residual(u, chi)
    # residual scale ~0.1 and slope ~0.1-1: the table's ~1e-13 rad error
    assert np.abs(res).max() < 1e-14
    assert np.all(np.diff(u) < 0) and u[0] == pytest.approx(math.pi) and abs(u[-1]) < 1e-12


def test_rupture_table_matches_independent_roots_and_slopes():
    """The interpolated root against brentq on the residual (off the table's nodes), and
    its derivative against central differences of the brentq roots."""
    rng = np.random.default_rng(0)
    chis = np.concatenate([rng.uniform(-math.pi / 2, math.pi / 2, 60), [-1.5707, 0.0, 1.5707]])

    def root(c):
        return brentq(
            lambda u: float(rg._rupture_residual(u, c, np)), 1e-9, math.pi - 1e-9, xtol=1e-15
        )

    err = max(abs(root(c) - float(rg.rupture_angle(c))) for c in chis)
    assert err < 1e-12
    slope = jax.vmap(jax.grad(rg.rupture_angle))(jnp.asarray(chis[::6]))
    step = 1e-5
    fd = [(root(c + step) - root(c - step)) / (2 * step) for c in chis[::6]]
    np.testing.assert_allclose(slope, fd, rtol=1e-8)


def test_zero_speed_finite_continuous_symmetric():
    closing, opening = -1e-3, 1e-3
    w0 = rg.ring_hydro_load(ETA, 0.0, closing, H, RAD, CIRC)
    exact = -3 * math.pi * ETA * RAD * A * closing / H**2 * CIRC
    np.testing.assert_allclose(w0, exact, rtol=1e-12)
    # separation carries nothing (rounding of sin^2(u) at the root u ~ 1e-16)
    assert abs(rg.ring_hydro_load(ETA, 0.0, opening, H, RAD, CIRC)) < 1e-12 * w0
    for du in (1e-3, 1e-5):
        for hd in (closing, opening):
            wp = rg.ring_hydro_load(ETA, du, hd, H, RAD, CIRC)
            wm = rg.ring_hydro_load(ETA, -du, hd, H, RAD, CIRC)
            assert wp == wm  # mirror symmetry is exact (|U|)
            # continuity: W changes like |U|^3 at U = 0 (1e-3 m/s -> ~1e-9 relative)
            assert abs(wp - rg.ring_hydro_load(ETA, 0.0, hd, H, RAD, CIRC)) < 1e-6 * w0


def test_squeeze_velocity_inverts_load():
    for u_speed in (0.0, 0.3, -5.0, 15.0):
        for load in (5.0, 60.0, 800.0, 3000.0):
            hd = SQUEEZE(ETA, u_speed, H, load, RAD, CIRC)
            # Newton to 1e-12 relative on the regularised balance
            w = LOAD(ETA, u_speed, hd, H, RAD, CIRC)
            tension = rg._tension_term(hd, 1.0, 1e3)
            np.testing.assert_allclose(w - tension, load, rtol=1e-10)
            # the regulariser's tail, k w softplus((hd - 1) / w) <= 50 e^-18 N below 0.1 m/s
            assert hd > 0.1 or tension < 8e-7
    # no film solution: finite separation speeds, increasing with the tension
    hd = rg.ring_squeeze_velocity(ETA, 3.0, H, jnp.array([0.0, -10.0, -1000.0]), RAD, CIRC)
    assert np.all(np.isfinite(hd)) and np.all(np.diff(hd) > 0)


def _central(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


POINTS = [
    (10.0, -2e-3, 1e-6),
    (2.0, 1e-3, 2e-6),
    (0.0, -1e-3, 1e-6),
    (1e-3, -1e-3, 1e-6),
    (-4.0, 5e-4, 0.5e-6),
]


@pytest.mark.parametrize("u_speed,hdot,h", POINTS)
def test_load_gradients_match_finite_differences(u_speed, hdot, h):
    args = [ETA, u_speed, hdot, h, RAD, CIRC]
    steps = [1e-7, 1e-4, 1e-7, 1e-11, 1e-6, 1e-5]
    grads = jax.grad(rg.ring_hydro_load, argnums=tuple(range(6)))(*args)
    fwd = jax.jacfwd(rg.ring_hydro_load, argnums=tuple(range(6)))(*args)
    for i, (g, gf, step) in enumerate(zip(grads, fwd, steps, strict=True)):

        def f(x, i=i):
            a = list(args)
            a[i] = x
            return LOAD(*a)

        fd = _central(f, args[i], step)
        scale = abs(f(args[i])) / max(abs(args[i]), step) + 1e-30
        # 1e-6 relative (to the load over the argument's size): FD steps ~1e-4 of each scale
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * scale, err_msg=str(i))
        np.testing.assert_allclose(gf, g, rtol=1e-12, atol=1e-12 * scale)  # jvp == vjp


def _conjunction(x, ring, surfaces):
    r = rg.ring_conjunction(ETA, x[0], x[1], x[2], ring, surfaces, CIRC)
    return jnp.stack([r.hydro_load, r.asperity_load, r.friction, r.power_loss])


# compiled once for all the parametrised points (the Engine groups are traced arguments)
_CONJ = jax.jit(_conjunction)
_CONJ_REV = jax.jit(jax.jacrev(_conjunction))
_CONJ_FWD = jax.jit(jax.jacfwd(_conjunction))


@pytest.mark.parametrize("u_speed,h", [(5.0, 1e-6), (0.0, 0.6e-6), (0.2, 0.4e-6), (-1.0, 1.2e-6)])
def test_conjunction_gradients_in_mixed_band(u_speed, h):
    engine = presets.ricardo_e6(calibrate=False)

    def f(x):
        return _CONJ(x, engine.ring, engine.surfaces)

    x0 = jnp.array([u_speed, h, -1e-3])
    jac = _CONJ_REV(x0, engine.ring, engine.surfaces)
    jac_f = _CONJ_FWD(x0, engine.ring, engine.surfaces)
    steps = np.array([1e-5, 1e-12, 1e-7])
    fd = np.stack(
        [(f(x0.at[i].add(s)) - f(x0.at[i].add(-s))) / (2 * s) for i, s in enumerate(steps)], 1
    )
    scale = np.abs(fd).max(axis=1, keepdims=True) + 1e-30  # power loss is 0 at U = 0
    # 1e-5 of each output's largest sensitivity: the boundary-friction tanh at U = 0 is the
    # sharpest feature (speed scale 1e-2 m/s vs the 1e-5 step)
    np.testing.assert_allclose(jac / scale, fd / scale, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(jac_f / scale, jac / scale, rtol=1e-10, atol=1e-12)
    squeeze_grad = jax.grad(lambda w: SQUEEZE(ETA, u_speed, h, w, RAD, CIRC))(100.0)
    fd_sq = _central(lambda w: SQUEEZE(ETA, u_speed, h, w, RAD, CIRC), 100.0, 1e-3)
    np.testing.assert_allclose(squeeze_grad, fd_sq, rtol=1e-6)


def test_vmap_equals_loop():
    key = jax.random.split(jax.random.PRNGKey(1), 3)
    u = jax.random.normal(key[0], (1000,)) * 5
    hd = jax.random.normal(key[1], (1000,)) * 2e-3
    h = jax.random.uniform(key[2], (1000,), minval=0.3e-6, maxval=5e-6)
    load = jax.jit(jax.vmap(lambda a, b, c: rg.ring_hydro_load(ETA, a, b, c, RAD, CIRC)))
    batched = load(u, hd, h)
    single = jax.jit(lambda a, b, c: rg.ring_hydro_load(ETA, a, b, c, RAD, CIRC))
    loop = np.array([single(u[i], hd[i], h[i]) for i in range(0, 1000, 25)])
    # Newton stops per element at the same tolerance; values agree to ~1e-13
    np.testing.assert_allclose(batched[::25], loop, rtol=1e-11)
    np.testing.assert_allclose(rg.ring_hydro_load(ETA, u, hd, h, RAD, CIRC), batched, rtol=1e-11)


def test_back_pressure_follows_the_groove_flank():
    """Gas pressure behind the ring on up-strokes, crankcase on down-strokes, the mean at
    the reversal (seed Fig 14)."""
    from jaxengine.physics.tribology import ring_back_pressure

    p_gas, p_cc = 40e5, 1e5
    np.testing.assert_allclose(ring_back_pressure(p_gas, p_cc, 5.0), p_gas, rtol=1e-12)
    np.testing.assert_allclose(ring_back_pressure(p_gas, p_cc, -5.0), p_cc, rtol=1e-12)
    np.testing.assert_allclose(ring_back_pressure(p_gas, p_cc, 0.0), 0.5 * (p_gas + p_cc))


def test_radial_balance_carries_tension_and_gas_load():
    """On an up-stroke with a thick film (no asperity load), the squeeze velocity from the
    balance makes the hydrodynamic load equal (p_e + p_gas - p_cc) B pi D."""
    import jaxengine as je
    from jaxengine.physics.tribology import ring_hydro_load, ring_radial_balance

    engine = je.presets.ricardo_e6()
    ring, bore = engine.ring, engine.geometry.bore
    p_gas, p_cc, eta, u, h = 20e5, 1.013e5, 8e-3, 6.0, 4e-6
    rate, applied, w_asp = ring_radial_balance(eta, u, h, p_gas, ring, engine.surfaces, bore, p_cc)
    expected = (float(ring.elastic_pressure) + p_gas - p_cc) * float(ring.face_width) * np.pi * bore
    np.testing.assert_allclose(applied, expected, rtol=1e-12)
    assert float(w_asp) < 1e-6 * float(applied)  # lambda = 10: asperities carry nothing
    load = ring_hydro_load(eta, u, rate, h, ring.crown_radius, np.pi * bore)
    # the root find converges to 1e-12; the regularising tension term is ~0 when closing
    np.testing.assert_allclose(load, applied, rtol=1e-8)


@pytest.mark.parametrize("h", [-2e-6, 0.0, 1e-9])
def test_ring_laws_are_finite_with_finite_gradients_at_films_the_solver_may_try(h):
    """A loose solver step may try a ring film at or below zero. The ring's radial balance,
    conjunction and the thermal law fed by `ring_film` stay finite there, with finite
    derivatives in both modes: one NaN partial times the zero cotangent of a rejected step
    makes the whole cycle's reverse-mode gradient NaN (seen at rtol 1e-2)."""
    import jaxengine as je
    from jaxengine.physics.tribology import (
        ring_conjunction,
        ring_film,
        ring_radial_balance,
        thermal_viscosity,
    )

    engine = je.presets.ricardo_e6()
    ring, lub, bore = engine.ring, engine.lubricant, engine.geometry.bore

    def laws(x):
        u, film = x
        eta = thermal_viscosity(
            u, ring_film(film, ring.roughness), ring.face_width, lub.liner_temperature,
            lub.density, lub.specific_heat, lub.conductivity,
        ).viscosity  # fmt: skip
        rate, _, _ = ring_radial_balance(eta, u, film, 30e5, ring, engine.surfaces, bore, 1e5)
        res = ring_conjunction(eta, u, film, rate, ring, engine.surfaces, np.pi * bore)
        return jnp.stack([eta, rate, res.hydro_load, res.friction, res.power_loss])

    x = jnp.array([3.0, h])
    assert np.all(np.isfinite(laws(x)))
    assert np.all(np.isfinite(jax.jacrev(laws)(x)))
    assert np.all(np.isfinite(jax.jacfwd(laws)(x)))
    floor = rg._FILM_FLOOR * float(ring.roughness)
    assert float(ring_film(h, ring.roughness)) >= floor
    np.testing.assert_allclose(ring_film(20 * floor, ring.roughness), 20 * floor, rtol=1e-8)
