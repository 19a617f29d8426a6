"""Thermal fixed point (seed eqs 13-15) against scipy brentq, the energy balance and FD."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxengine.physics.tribology.thermal import thermal_viscosity, vogel_viscosity

RING = dict(face_width=1.5e-3, density=850.0, specific_heat=2000.0, conductivity=0.14)


def _solve(u, h, t_in, length=1.0):
    return thermal_viscosity(
        u,
        h,
        RING["face_width"],
        t_in,
        RING["density"],
        RING["specific_heat"],
        RING["conductivity"],
        length=length,
    )


_solve_jit = jax.jit(_solve)


def brentq_rise(u, h, t_in):
    """Independent root of the seed's eq 13 balance with numpy Vogel, by bracketing."""
    b, rho, cp, k = RING["face_width"], RING["density"], RING["specific_heat"], RING["conductivity"]

    def g(dt):
        eta = 1e-3 * math.exp(-1.845 + 700.81 / (t_in + 0.5 * dt + 273.0 - 203.0))
        return eta * u**2 * b / h - (rho * abs(u) * cp * h * dt / 4 + k * dt * b / (2 * h))

    if u == 0.0:
        return 0.0
    return brentq(g, 0.0, 1e3, xtol=1e-14, rtol=1e-15)


def test_vogel_value():
    # Seed constants give mPa s: 9.75 mPa s at 100 C, 3 significant figures.
    np.testing.assert_allclose(float(vogel_viscosity(100.0)), 9.75e-3, rtol=5e-4)
    # Custom constants pass through: a = 0 and b = 0 give exactly 1 mPa s.
    np.testing.assert_allclose(float(vogel_viscosity(50.0, a=0.0, b=0.0)), 1e-3, rtol=1e-15)


CASES = [
    (10.0, 1e-6, 80.0),
    (-15.0, 0.1e-6, 80.0),
    (3.0, 100e-6, 60.0),
    (0.0, 1e-6, 80.0),
    (20.0, 0.2e-6, 120.0),
]


@pytest.mark.parametrize("case", CASES)
def test_matches_brentq_and_balances_energy(case):
    u, h, t_in = case
    res = _solve_jit(u, h, t_in, 0.235)
    ref = brentq_rise(u, h, t_in)
    dt = float(res.temperature_rise)
    # brentq to 1e-14 K and Newton to ~1e-14 relative: agree to 1e-10 relative.
    np.testing.assert_allclose(dt, ref, rtol=1e-10, atol=1e-12)
    assert dt >= 0.0
    gen, conv, cond = (
        float(res.heat_generated),
        float(res.heat_convection),
        float(res.heat_conduction),
    )
    np.testing.assert_allclose(gen, conv + cond, rtol=1e-10, atol=1e-12)  # residual < 1e-10
    np.testing.assert_allclose(float(res.effective_temperature), t_in + 0.5 * dt, rtol=1e-15)
    np.testing.assert_allclose(
        float(res.viscosity), float(vogel_viscosity(t_in + 0.5 * dt)), rtol=1e-14
    )
    if u == 0.0:
        assert dt == 0.0 and gen == 0.0


def _eta(x):
    return _solve(x[0], x[1], x[2]).viscosity


@pytest.mark.parametrize(
    "x0", [(10.0, 1e-6, 80.0), (-4.0, 0.1e-6, 90.0), (6.0, 100e-6, 80.0), (0.0, 2e-6, 80.0)]
)
def test_gradients_forward_and_reverse_vs_fd(x0):
    x0 = jnp.asarray(x0)
    rev = np.asarray(jax.jit(jax.grad(_eta))(x0))
    fwd = np.asarray(jax.jit(jax.jacfwd(_eta))(x0))
    steps = np.array([1e-4, 1e-5 * float(x0[1]), 1e-4])
    eta_jit = jax.jit(_eta)
    fd = np.array(
        [
            (float(eta_jit(x0.at[i].add(s))) - float(eta_jit(x0.at[i].add(-s)))) / (2 * s)
            for i, s in enumerate(steps)
        ]
    )
    scale = float(eta_jit(x0)) / np.array([1.0, float(x0[1]), 1.0])
    # Central FD with these steps: truncation ~1e-9 relative, round-off ~1e-10.
    assert np.all(np.abs(rev - fd) <= 1e-6 * np.abs(fd) + 1e-9 * scale), (rev, fd)
    assert np.all(np.abs(fwd - rev) <= 1e-12 * np.abs(rev) + 1e-15 * scale), (fwd, rev)


def test_vmap_and_second_derivative():
    u = jnp.linspace(-20.0, 20.0, 41)
    out = jax.jit(jax.vmap(lambda v: _solve(v, 0.5e-6, 80.0).temperature_rise))(u)
    assert np.all(np.isfinite(np.asarray(out))) and np.all(np.asarray(out) >= 0.0)
    np.testing.assert_allclose(np.asarray(out), np.asarray(out)[::-1], rtol=1e-12)  # even in U
    # Broadcasting in one call equals vmap.
    direct = _solve(u, 0.5e-6, 80.0).temperature_rise
    np.testing.assert_allclose(np.asarray(direct), np.asarray(out), rtol=1e-12)

    # The implicit derivative is itself differentiable (an implicit ODE solver's Jacobian of
    # a gradient needs it): d2 eta / dU2 against FD of the AD gradient.
    def d_eta(v):
        return jax.grad(lambda w: _solve(w, 1e-6, 80.0).viscosity)(v)

    fd = (d_eta(10.0 + 1e-4) - d_eta(10.0 - 1e-4)) / 2e-4
    np.testing.assert_allclose(
        float(jax.hessian(lambda w: _solve(w, 1e-6, 80.0).viscosity)(10.0)), float(fd), rtol=1e-6
    )
