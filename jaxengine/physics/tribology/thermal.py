"""Thermal effects in a lubricated conjunction: Vogel viscosity and the film heat balance.

Seed eqs 13-15. Per unit length of contact, viscous heating equals
convection by the flow plus conduction across the film (linear temperature profile):

    eta(theta_e) U^2 B / h = rho |U| C_p h dT / 4 + k dT B / (2 h),
    theta_e = theta_in + 0.5 dT,

and the viscosity follows the Vogel law at theta_e. The fixed point is solved by Newton's
method inside `jax.lax.custom_root`, so derivatives come from the implicit function theorem
(forward and reverse mode alike), not from differentiating the iterations.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

_KELVIN = 273.0  # the seed writes Theta_e = theta_e + 273
_NEWTON_MAX_ITER = 100
_NEWTON_RTOL = 1e-14


def vogel_viscosity(temperature_c, *, a=-1.845, b=700.81, c=203.0):
    """Dynamic viscosity from the Vogel law (seed eq 15) [Pa s].

    ln(eta / mPa s) = a + b / (theta + 273 - c); the seed's constants give mPa s, hence the
    factor 1e-3. With the defaults (the seed's, = params.Lubricant vogel_a/b/c),
    eta(100 C) = 9.75 mPa s. The law has a pole at theta = c - 273 (-70 C by default).

    Args:
        temperature_c: oil temperature, deg C.
        a: Vogel constant, -.
        b: Vogel constant, K.
        c: Vogel constant, K.

    Returns:
        Viscosity, Pa s.
    """
    return 1e-3 * jnp.exp(a + b / (temperature_c + _KELVIN - c))


class ThermalResult(NamedTuple):
    """Thermal state of a conjunction (heat flows over the whole `length`, W)."""

    viscosity: jax.Array  # Pa s, at the effective temperature
    temperature_rise: jax.Array  # K, dT across the conjunction (>= 0)
    effective_temperature: jax.Array  # deg C, theta_in + 0.5 dT
    heat_convection: jax.Array  # W, rho |U| C_p h dT / 4 * length
    heat_conduction: jax.Array  # W, k dT B / (2 h) * length
    heat_generated: jax.Array  # W, eta U^2 B / h * length


def _newton_from_zero(residual, slope, shape):
    """Elementwise Newton iteration for an increasing concave residual, started at dT = 0.

    For a concave increasing g the tangent lies above the graph, so from a point with
    g <= 0 every Newton iterate stays below the root and increases monotonically: dT never
    leaves [0, root], which keeps the Vogel law away from its pole.
    """

    def cond(carry):
        i, _, step = carry
        return (i < _NEWTON_MAX_ITER) & (step > 0.0)

    def body(carry):
        i, x, _ = carry
        dx = -residual(x) / slope(x)
        x_new = jnp.maximum(x + dx, 0.0)
        step = jnp.max(jnp.abs(x_new - x) - _NEWTON_RTOL * (1.0 + jnp.abs(x_new)), initial=0.0)
        return i + 1, x_new, step

    x0 = jnp.zeros(shape)
    _, x, _ = jax.lax.while_loop(cond, body, (0, x0, jnp.asarray(1.0)))
    return x


def _temperature_rise(t_in, shear, removal, va, vb, vc):
    """The root dT >= 0 [K] of g(dT) = dT - eta(theta_in + dT/2) shear / removal, with the
    Vogel eta(theta) [Pa s] of constants va, vb, vc, shear = U^2 B / h [W/m per Pa s] and
    removal = D [W/(m K)] (`thermal_viscosity`): Newton from 0, its derivative by the
    implicit function theorem (`jax.lax.custom_root`)."""

    def eta_at(dt):
        return vogel_viscosity(t_in + 0.5 * dt, a=va, b=vb, c=vc)

    def residual(dt):
        return dt - eta_at(dt) * shear / removal

    def slope(dt):
        # d eta / d theta = -b eta / (theta + 273 - c)^2, and d theta / d dT = 1/2.
        theta_k = t_in + 0.5 * dt + _KELVIN - vc
        return 1.0 + 0.5 * vb * eta_at(dt) / theta_k**2 * shear / removal

    def solve(f, x0):
        del f, x0
        return _newton_from_zero(residual, slope, shear.shape)

    def tangent_solve(g, y):
        # g is the (diagonal, elementwise) linearised residual: its diagonal is g(ones).
        return y / g(jnp.ones_like(y))

    return jax.lax.custom_root(residual, jnp.zeros(shear.shape), solve, tangent_solve)


def thermal_viscosity(
    sliding_speed,
    film,
    face_width,
    inlet_temperature,
    density,
    specific_heat,
    conductivity,
    *,
    vogel_a=-1.845,
    vogel_b=700.81,
    vogel_c=203.0,
    length=1.0,
):
    """Effective viscosity and heat flows from the conjunction heat balance (seed eqs 13-15).

    Solves g(dT) = dT - eta(theta_in + dT/2) U^2 B / (h D) = 0 with
    D = rho |U| C_p h / 4 + k B / (2 h), for the temperature rise dT >= 0. g is increasing
    and concave (the Vogel eta is convex and decreasing), so the root is unique and Newton
    from dT = 0 converges monotonically. At U = 0 the rise is exactly 0.

    Args:
        sliding_speed: sliding speed U, m/s (signed; only |U| matters).
        film: film thickness h, m (> 0).
        face_width: contact width B along the sliding direction, m.
        inlet_temperature: oil inlet temperature theta_in, deg C.
        density: oil density rho, kg/m^3.
        specific_heat: oil specific heat C_p, J/(kg K).
        conductivity: oil thermal conductivity k, W/(m K).
        vogel_a, vogel_b, vogel_c: Vogel constants (-, K, K), as params.Lubricant.
        length: contact length normal to sliding (ring circumference), m.

    Returns:
        ThermalResult, broadcast over the arguments.
    """
    args = jnp.broadcast_arrays(
        *(
            jnp.asarray(x, jnp.float64)
            for x in (
                sliding_speed,
                film,
                face_width,
                inlet_temperature,
                density,
                specific_heat,
                conductivity,
                vogel_a,
                vogel_b,
                vogel_c,
            )
        )
    )
    u, h, bw, t_in, rho, cp, k, va, vb, vc = args
    u_abs = jnp.abs(u)
    removal = rho * u_abs * cp * h / 4.0 + k * bw / (2.0 * h)  # W/(m K)
    shear = u**2 * bw / h  # W/m per Pa s

    dt = _temperature_rise(t_in, shear, removal, va, vb, vc)
    eta = vogel_viscosity(t_in + 0.5 * dt, a=va, b=vb, c=vc)
    return ThermalResult(
        viscosity=eta,
        temperature_rise=dt,
        effective_temperature=t_in + 0.5 * dt,
        heat_convection=rho * u_abs * cp * h * dt / 4.0 * length,
        heat_conduction=k * dt * bw / (2.0 * h) * length,
        heat_generated=eta * shear * length,
    )
