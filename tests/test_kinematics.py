"""Exact slider-crank kinematics against closed forms, brute-force numerics and FD."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from jaxengine.design.params import Geometry
from jaxengine.physics import kinematics as kin

R, L, BORE = 0.060, 0.240, 0.075
# Crank offsets 0..12 mm toward the thrust side and pin offsets +-2 mm (the brief's range).
OFFSETS = list(itertools.product([0.0, 4e-3, 8e-3, 12e-3], [-2e-3, 0.0, 2e-3]))


def geometry(crank_offset=0.0, pin_offset=0.0):
    return Geometry(
        bore=BORE, stroke=2 * R, conrod_length=L, crank_offset=crank_offset, pin_offset=pin_offset
    )


def y_numpy(phi, e):
    """Pin height written straight from the mechanism: crankpin + rod of length L."""
    xc, yc = -R * np.sin(phi), R * np.cos(phi)  # relative to the crank axis
    return yc + np.sqrt(L**2 - (e - xc) ** 2)


def dy_numpy(phi, e):
    """dy/dphi of `y_numpy` by the chain rule (independent of kin's sin(phi+beta) form)."""
    dx = e + R * np.sin(phi)
    return -R * np.sin(phi) - dx * R * np.cos(phi) / np.sqrt(L**2 - dx**2)


@pytest.mark.parametrize(("ec", "ep"), OFFSETS)
def test_dead_centres_and_stroke(ec, ep):
    g, e = geometry(ec, ep), ep - ec
    phi_t = brentq(dy_numpy, -0.5, 0.5, args=(e,), xtol=1e-15, rtol=4 * np.finfo(float).eps)
    phi_b = brentq(dy_numpy, 2.5, 3.8, args=(e,), xtol=1e-15, rtol=4 * np.finfo(float).eps)
    # Roots located to ~1e-15 rad: 1e-12 rad leaves room for roundoff in arcsin.
    np.testing.assert_allclose(kin.tdc_angle(g), phi_t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.bdc_angle(g), phi_b, rtol=0, atol=1e-12)
    # y is flat at the dead centres, so a 1e-15 rad root error is invisible: 1e-12 rel.
    stroke = y_numpy(phi_t, e) - y_numpy(phi_b, e)
    np.testing.assert_allclose(kin.exact_stroke(g), stroke, rtol=1e-12)
    np.testing.assert_allclose(kin.piston_position(phi_t, g), y_numpy(phi_t, e), rtol=1e-14)


@pytest.mark.parametrize(("ec", "ep"), [(0.0, 0.0), (12e-3, 0.0), (8e-3, -2e-3)])
def test_tdc_is_the_maximum(ec, ep):
    g, e = geometry(ec, ep), ep - ec
    phi = np.linspace(-np.pi, np.pi, 200_001)
    y = np.asarray(kin.piston_position(phi, g))
    y_tdc = float(kin.piston_position(kin.tdc_angle(g), g))
    assert y.max() <= y_tdc + 1e-16  # one ulp of 0.3 m is 5.6e-17: no sample above TDC
    res = minimize_scalar(
        lambda p: -y_numpy(p, e), bounds=(-0.5, 0.5), method="bounded", options={"xatol": 1e-12}
    )
    # A maximum of a smooth function is only located to ~sqrt(eps) in the argument.
    np.testing.assert_allclose(res.x, kin.tdc_angle(g), atol=1e-7)
    # ...but its value to ~eps.
    np.testing.assert_allclose(-res.fun, y_tdc, rtol=1e-14)


def test_rod_length_constraint_and_signs():
    g = geometry(12e-3, 2e-3)
    phi = jnp.linspace(-2 * np.pi, 2 * np.pi, 1001)
    for lateral in (0.0, 30e-6):
        xc, yc = kin.crankpin_position(phi, g)
        xp, yp = g.pin_offset + lateral, kin.piston_position(phi, g, lateral)
        # The rod is rigid: |pin - crankpin| = L to roundoff of 0.3 m coordinates.
        np.testing.assert_allclose(jnp.hypot(xp - xc, yp - yc), L, rtol=1e-14)
        beta = kin.conrod_angle(phi, g, lateral)
        np.testing.assert_allclose(jnp.sin(beta) * L, xp - xc, atol=1e-15)
    # At TDC crank and rod are collinear: beta = -phi_TDC (the offset pre-leans the rod).
    phi_t = kin.tdc_angle(g)
    np.testing.assert_allclose(kin.conrod_angle(phi_t, g), -phi_t, rtol=1e-14)
    # In line, power stroke: the rod leans toward +x (thrust side), the piston moves down.
    g0 = geometry()
    phi = kin.geometric_angle(jnp.linspace(0.05, 3.0, 50), g0)
    assert jnp.all(kin.conrod_angle(phi, g0) > 0)
    assert jnp.all(kin.piston_velocity(phi, 1.0, g0) < 0)


@pytest.mark.parametrize(("ec", "ep"), [(0.0, 0.0), (12e-3, -2e-3)])
def test_rates_against_central_differences(ec, ep):
    g = geometry(ec, ep)
    omega, alpha = 188.5, -350.0  # rad/s, rad/s^2: 1800 rpm and a firing-size acceleration
    phi0 = np.linspace(-3.0, 3.0, 37)
    dt = 2e-6  # s: a 4e-4 rad crank step balances truncation ~ dt^2 against eps y / dt^2

    def path(fn, t):
        return fn(phi0 + omega * t + 0.5 * alpha * t**2)

    for pos, vel, acc, scale in (
        (
            lambda p: kin.piston_position(p, g),
            kin.piston_velocity(phi0, omega, g),
            kin.piston_acceleration(phi0, omega, alpha, g),
            R,
        ),
        (
            lambda p: kin.conrod_angle(p, g),
            kin.conrod_angle_rate(phi0, omega, g),
            kin.conrod_angle_acceleration(phi0, omega, alpha, g),
            R / L,
        ),
    ):
        yp, y0, ym = path(pos, dt), path(pos, 0.0), path(pos, -dt)
        fd_vel = (yp - ym) / (2 * dt)
        fd_acc = (yp - 2 * y0 + ym) / dt**2
        # Truncation (omega dt)^2 / 6 ~ 3e-8 of the scale; roundoff in the second
        # difference ~ 1e-16 * 3 rad * R / dt^2 ~ 5e-5 m/s^2 out of ~2e3 m/s^2.
        np.testing.assert_allclose(vel, fd_vel, atol=1e-7 * scale * omega)
        np.testing.assert_allclose(acc, fd_acc, atol=1e-7 * scale * omega**2)
        # Autodiff of the position is a second independent check, exact to roundoff.
        d1 = jax.vmap(jax.grad(pos))(phi0)
        d2 = jax.vmap(jax.grad(jax.grad(pos)))(phi0)
        np.testing.assert_allclose(vel, d1 * omega, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(acc, d2 * omega**2 + d1 * alpha, rtol=1e-11, atol=1e-10)


def test_volume_compression_ratio_and_rate():
    cr = 8.5
    g = geometry(12e-3, 2e-3)
    theta_bdc = kin.bdc_angle(g) - kin.tdc_angle(g)
    v_min, v_max = kin.cylinder_volume(0.0, g, cr), kin.cylinder_volume(theta_bdc, g, cr)
    np.testing.assert_allclose(v_max / v_min, cr, rtol=1e-13)  # definition of CR: roundoff
    np.testing.assert_allclose(v_max - v_min, kin.displacement_volume(g), rtol=1e-13)
    theta = np.linspace(-2 * np.pi, 2 * np.pi, 73)
    h = 1e-5  # rad; central FD truncation h^2/6 ~ 2e-11 relative
    fd = (kin.cylinder_volume(theta + h, g, cr) - kin.cylinder_volume(theta - h, g, cr)) / (2 * h)
    scale = kin.piston_area(g) * R
    # Roundoff 1e-16 * 3.5e-4 m^3 / 1e-5 = 4e-15 against a scale of 2.7e-4: 1e-9 is ample.
    np.testing.assert_allclose(kin.cylinder_volume_rate(theta, g), fd, atol=1e-9 * scale)
    assert np.all(np.asarray(kin.cylinder_volume(theta, g, cr)) >= float(v_min) * (1 - 1e-14))


def test_jit_vmap_grad():
    offsets = jnp.linspace(0.0, 12e-3, 5)
    strokes = jax.jit(jax.vmap(lambda ec: kin.exact_stroke(geometry(ec, 0.0))))(offsets)
    e = -offsets
    closed = np.sqrt((L + R) ** 2 - e**2) - np.sqrt((L - R) ** 2 - e**2)
    np.testing.assert_allclose(strokes, closed, rtol=1e-14)  # same closed form: roundoff
    ds = jax.grad(lambda ec: kin.exact_stroke(geometry(ec, 1e-3)))(6e-3)
    h = 1e-6  # m; FD truncation h^2 S''' / 6 ~ 1e-12 of the slope here
    fd = (
        kin.exact_stroke(geometry(6e-3 + h, 1e-3)) - kin.exact_stroke(geometry(6e-3 - h, 1e-3))
    ) / (2 * h)
    np.testing.assert_allclose(ds, fd, rtol=1e-6)  # FD roundoff eps * 0.12 / 1e-6 ~ 1e-11
    dv = jax.grad(lambda ec: kin.cylinder_volume(1.0, geometry(ec, 0.0), 8.5))(3e-3)
    fdv = (
        kin.cylinder_volume(1.0, geometry(3e-3 + h), 8.5)
        - kin.cylinder_volume(1.0, geometry(3e-3 - h), 8.5)
    ) / (2 * h)
    np.testing.assert_allclose(dv, fdv, rtol=1e-6)  # as above
    _, tangent = jax.jvp(lambda p: kin.piston_position(p, geometry(4e-3)), (1.0,), (1.0,))
    np.testing.assert_allclose(tangent, kin.piston_position_derivative(1.0, geometry(4e-3)))
    assert math.isfinite(float(jax.grad(lambda p: kin.conrod_angle(p, geometry()))(0.0)))
