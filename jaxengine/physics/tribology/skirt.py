"""Piston skirt - liner conjunction: long-bearing 1D Reynolds with wedge and squeeze (seed 2.2.4).

Axes: x lateral (+ toward the major thrust side), z along the bore axis measured from the
pin axis, positive toward the crown (= the engine's +y). Tilt t is a small rotation that
moves points above the pin toward +x (x = x_p + z t). The skirt film spans
z in [top_above_pin - L, top_above_pin]; on `side` s = +1 (thrust, liner at +x) and
s = -1 (anti-thrust):

    h(z) = c - s (x_p + z t) + b ((z - z_mid) / (L / 2))^2,
    dh/dt = -s (x_p' + z t'),

b the barrel drop. In the piston's frame the skirt is still and the liner slides along z
with U = -(piston axial velocity); the film shape moves with the skirt, so the long-bearing
(no circumferential flow) Reynolds equation per unit width is

    d/dz(h^3 / (12 eta) dp/dz) = (U / 2) dh/dz + dh/dt,   p(z1) = p(z2) = 0.

Integrating once, with S(z) = int_z1^z dh/dt dz,

    p(z) = 12 eta [ (U/2) int 1/h^2 + int S/h^3 + C int 1/h^3 ],

C fixed by p(z2) = 0. The integrals are cumulative composite-Simpson sums on a static grid
(nodes and segment midpoints), two of them: int [(U/2)/h^2 + S/h^3] and int 1/h^3.
Sub-ambient pressure is then clipped (half-Sommerfeld-type cavitation, as the seed), with
a smooth max of width `pressure_smoothing`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...design import params
from .contact import greenwood_tripp_F, smooth_floor

_FILM_FLOOR = 0.05  # film floor as a fraction of sigma: the asperities carry a closed film


# An unloaded side still shears its film (Couette friction of a few N): below ~10 N of load
# the friction coefficient has no meaning, so the load is floored smoothly there [N].
_COEFFICIENT_LOAD_FLOOR = 10.0


class SkirtResult(NamedTuple):
    """Loads and diagnostics of one side of the skirt (all broadcast over the inputs)."""

    force_x: jax.Array  # N, lateral force on the piston along +x
    moment: jax.Array  # N m, about the pin, positive in the +tilt sense
    hydro_load: jax.Array  # N, >= 0, hydrodynamic load magnitude
    asperity_load: jax.Array  # N, >= 0, Greenwood-Tripp load magnitude
    friction: jax.Array  # N, axial friction force on the piston along +y
    min_film: jax.Array  # m, minimum geometric film (negative if interpenetrating)
    friction_coefficient: jax.Array  # -, |friction| / load, the load floored smoothly at 10 N
    squeeze_velocity: jax.Array  # m/s, d h_min / dt, negative when closing
    squeeze_roll: jax.Array  # -, squeeze_velocity / |U|, regularised at U = 0
    power_loss: jax.Array  # W, friction power -friction * piston velocity


def skirt_film(z, side, lateral, tilt, clearance, barrel_height, z_mid, half_length):
    """Geometric skirt film h(z) [m] (may be negative where the skirt interpenetrates).

    h = c - side (x_p + z t) + b ((z - z_mid) / (L/2))^2.
    """
    return (
        clearance - side * (lateral + z * tilt) + barrel_height * ((z - z_mid) / half_length) ** 2
    )


def smooth_positive(p, width):
    """Smooth max(p, 0): (p + sqrt(p^2 + width^2)) / 2, and its derivative in p."""
    root = jnp.sqrt(p**2 + width**2)
    return 0.5 * (p + root), 0.5 * (1.0 + p / root)


@functools.cache
def _cumulative_simpson_matrix(points: int) -> np.ndarray:
    """(points, points) matrix M of the cumulative rule of `_cumulative_simpson` on a grid
    of nodes and midpoints (points = 2n + 1, spacing 1/2): out = f @ M."""
    n = (points - 1) // 2
    m = np.zeros((points, points))
    for j in range(1, n + 1):  # node j: Simpson's rule on each segment before it
        m[:, 2 * j] = m[:, 2 * j - 2]
        m[2 * j - 2 : 2 * j + 1, 2 * j] += np.array([1.0, 4.0, 1.0]) / 6.0
    for s in range(n):  # midpoint of segment s: node s + (5 f0 + 8 fm - f1) / 24
        m[:, 2 * s + 1] = m[:, 2 * s]
        m[2 * s : 2 * s + 3, 2 * s + 1] += np.array([5.0, 8.0, -1.0]) / 24.0
    return m


def _cumulative_simpson(f, dz):
    """Cumulative integral of samples f on nodes+midpoints (2n+1 points, spacing dz/2).

    Node values by Simpson per segment; midpoint values by the quadratic-interpolation
    half-segment rule dz/24 (5 f0 + 8 fm - f1). Returns the same shape as f (last axis).
    One product with a constant matrix (`_cumulative_simpson_matrix`), not strided
    slices and a cumulative sum, whose loop fusions would be most of the skirt law's cost
    in a vmapped sweep's Jacobian (docs/performance.md).
    """
    return (f @ _cumulative_simpson_matrix(f.shape[-1])) * dz


def _simpson(f, dz):
    """Composite Simpson integral of samples on nodes+midpoints (last axis)."""
    # the cumulative rule's last column: the weights (1, 4, 2, 4, ..., 4, 1) / 6
    return (f @ _cumulative_simpson_matrix(f.shape[-1])[:, -1]) * dz


def skirt_pressure(
    side,
    viscosity,
    piston_velocity,
    lateral,
    tilt,
    lateral_velocity,
    tilt_rate,
    skirt: params.Skirt,
    n_grid=64,
    film_floor=None,
):
    """Unclipped long-bearing Reynolds pressure on the skirt grid.

    Args:
        side: +1 thrust side, -1 anti-thrust side.
        viscosity: eta, Pa s.
        piston_velocity: piston axial velocity along +y, m/s (the liner's velocity relative
            to the piston is U = -piston_velocity).
        lateral: piston lateral offset x_p, m. tilt: piston tilt t, rad.
        lateral_velocity: dx_p/dt, m/s. tilt_rate: dt/dt, rad/s.
        skirt: skirt geometry.
        n_grid: number of Simpson segments (static); the grid has 2 n_grid + 1 points.
        film_floor: smooth floor of the film in the Reynolds equation, m (None: 0.05 sigma).

    Returns:
        (z [m], h geometric [m], h floored [m], p [Pa], dp/dz [Pa/m]), last axis the grid.
    """
    length = skirt.length
    z1 = skirt.top_above_pin - length
    dz = length / n_grid
    s_grid = jnp.linspace(0.0, 1.0, 2 * n_grid + 1)
    expand = [
        jnp.asarray(a, jnp.float64)[..., None]
        for a in (
            side,
            viscosity,
            piston_velocity,
            lateral,
            tilt,
            lateral_velocity,
            tilt_rate,
            z1,
            length,
            skirt.clearance,
            skirt.barrel_height,
            skirt.roughness,
        )
    ]
    side, eta, v_p, x_p, t, xd, td, z1e, le, c, b, sigma = expand
    z = z1e + le * s_grid
    floor = _FILM_FLOOR * sigma if film_floor is None else film_floor
    h_geo = skirt_film(z, side, x_p, t, c, b, z1e + 0.5 * le, 0.5 * le)
    h = smooth_floor(h_geo, floor)
    u = -v_p
    squeeze_int = -side * (xd * (z - z1e) + 0.5 * td * (z**2 - z1e**2))  # int_z1^z dh/dt
    dz_e = jnp.asarray(dz)[..., None]
    inv_h3 = 1.0 / h**3
    known = 0.5 * u / h**2 + squeeze_int * inv_h3  # dp/dz / (12 eta) without C's term
    # the rule is linear: both integrals from one product with its matrix (2/3 of the
    # arithmetic of three separate integrals, and one kernel instead of three)
    both = _cumulative_simpson(jnp.stack([known, inv_h3], axis=-2), dz_e[..., None])
    i_known, i3 = both[..., 0, :], both[..., 1, :]
    const = -i_known[..., -1:] / i3[..., -1:]
    p = 12.0 * eta * (i_known + const * i3)
    dpdz = 12.0 * eta * (known + const * inv_h3)
    return z, h_geo, h, p, dpdz


def skirt_side(
    side,
    viscosity,
    piston_velocity,
    lateral,
    tilt,
    lateral_velocity,
    tilt_rate,
    skirt: params.Skirt,
    surfaces: params.Surfaces,
    n_grid=64,
    *,
    pressure_smoothing=100.0,
    speed_scale=1e-2,
):
    """Forces, moment, friction and diagnostics of one side of the piston skirt.

    Hydrodynamic pressure from `skirt_pressure`, clipped smoothly at ambient; Greenwood-
    Tripp asperity pressure p_a(z) = K E' F_{5/2}(h/sigma) on the geometric film (K as in
    contact.asperity_load). On side s the film pushes the piston away from the liner:

        force_x = -s W int (p + p_a) dz,   moment = -s W int z (p + p_a) dz.

    Friction (`_skirt_friction`): local Newtonian shear, Couette plus Poiseuille,
    tau_N = eta U / h - (h/2) dp+/dz (p+ the clipped pressure: no pressure gradient in the
    cavitated zone), Eyring-limited, plus boundary friction.

    The film is floored smoothly at 0.05 sigma in the Reynolds equation so the solution
    stays finite as the film closes; the asperity load, evaluated on the raw film, then
    carries the contact.

    Args:
        side: +1 thrust (+x), -1 anti-thrust.
        viscosity: eta, Pa s.
        piston_velocity: piston axial velocity along +y, m/s.
        lateral: x_p, m. tilt: rad. lateral_velocity: m/s. tilt_rate: rad/s.
        skirt: params.Skirt. surfaces: params.Surfaces.
        n_grid: Simpson segments along the skirt (static).
        pressure_smoothing: width of the smooth clip at ambient, Pa (100 Pa: 1e-4 of a
            typical 1 MPa peak, so the clip is sharp but differentiable everywhere).
        speed_scale: speed over which boundary friction and the squeeze-roll ratio are
            regularised at U = 0, m/s.

    Returns:
        SkirtResult.
    """
    motion = (lateral, tilt, lateral_velocity, tilt_rate)
    z, h_geo, h, p, dpdz = skirt_pressure(side, viscosity, piston_velocity, *motion, skirt, n_grid)
    dz = skirt.length / n_grid
    side_e = jnp.asarray(side, jnp.float64)
    eta = jnp.asarray(viscosity, jnp.float64)[..., None]
    u = -jnp.asarray(piston_velocity, jnp.float64)

    p_pos, dclip = smooth_positive(p, pressure_smoothing)
    p_asp, area_frac = _asperity_pressure(h_geo, skirt, surfaces)

    w_e = jnp.asarray(skirt.width)
    hydro = w_e * _simpson(p_pos, dz)
    asperity = w_e * _simpson(p_asp, dz)
    moment_total = w_e * _simpson(z * (p_pos + p_asp), dz)

    tau_n = eta * u[..., None] / h - 0.5 * h * dpdz * dclip
    friction = _skirt_friction(tau_n, u, p_asp, area_frac, w_e, dz, surfaces, speed_scale)

    min_film, squeeze = _min_film(side_e, lateral, tilt, lateral_velocity, tilt_rate, skirt)
    load = hydro + asperity
    return SkirtResult(
        force_x=-side_e * load,
        moment=-side_e * moment_total,
        hydro_load=hydro,
        asperity_load=asperity,
        friction=friction,
        min_film=min_film,
        friction_coefficient=jnp.abs(friction) / jnp.sqrt(load**2 + _COEFFICIENT_LOAD_FLOOR**2),
        squeeze_velocity=squeeze,
        squeeze_roll=squeeze / jnp.sqrt(u**2 + speed_scale**2),
        power_loss=friction * u,
    )


def _asperity_pressure(h_geo, skirt: params.Skirt, surfaces: params.Surfaces):
    """Greenwood-Tripp asperity pressure p_a = K E' F_{5/2}(h / sigma) [Pa] and real-area
    fraction A_a / A = pi^2 (eta sigma beta)^2 F_2(h / sigma) [-] on the geometric film
    h_geo [m] (K as in `contact.asperity_load`)."""
    esb, sob = surfaces.eta_sigma_beta, surfaces.sigma_over_beta
    lam = h_geo / jnp.asarray(skirt.roughness)[..., None]
    k_load = (16.0 * math.sqrt(2.0) / 15.0) * math.pi * esb**2 * jnp.sqrt(sob)
    k_load = k_load * skirt.composite_modulus
    p_asp = jnp.asarray(k_load)[..., None] * greenwood_tripp_F(2.5, lam)
    area_frac = jnp.asarray(math.pi**2 * esb**2)[..., None] * greenwood_tripp_F(2, lam)
    return p_asp, area_frac


def _skirt_friction(tau_n, u, p_asp, area_frac, width, dz, surfaces: params.Surfaces, speed_scale):
    """Skirt friction [N] along the sliding velocity u [m/s].

    The Eyring-limited shear tau0 asinh(tau_N / tau0) of the local Newtonian shear tau_N
    [Pa] over the whole width and length less the asperity area fraction (the seed's skirt
    stays flooded: the oil film is sheared over the whole face even where its pressure is
    ambient), plus boundary friction (tau0 A_a + varsigma W_a) tanh(u / speed_scale), as
    `contact.conjunction_friction`; each integrated over the length (Simpson, segments of
    dz [m]) times the width [m]."""
    tau0_e = jnp.asarray(surfaces.eyring_stress)[..., None]
    tau_v = tau0_e * jnp.arcsinh(tau_n / tau0_e)
    viscous = width * _simpson(tau_v * jnp.maximum(1.0 - area_frac, 0.0), dz)
    boundary = tau0_e * area_frac + surfaces.boundary_coefficient * p_asp
    boundary_mag = width * _simpson(boundary, dz)
    return viscous + boundary_mag * jnp.tanh(u / speed_scale)


def _min_film(side, lateral, tilt, lateral_velocity, tilt_rate, skirt: params.Skirt):
    """Minimum geometric film over the skirt [m] and its rate d h_min / dt [m/s].

    h is a quadratic in z (linear without barrel); the minimum is at an end or, with a
    barrel, at the vertex when it lies inside. By the envelope theorem d h_min/dt is dh/dt
    at the minimising z.
    """
    length, b, c = skirt.length, skirt.barrel_height, skirt.clearance
    z1 = skirt.top_above_pin - length
    z2 = skirt.top_above_pin
    z_mid, half = z1 + 0.5 * length, 0.5 * length
    # d h / d z = -side t + 2 b (z - z_mid) / half^2 = 0; double where for b = 0.
    has_vertex = b > 0.0
    b_safe = jnp.where(has_vertex, b, 1.0)
    z_v = jnp.where(has_vertex, z_mid + side * tilt * half**2 / (2.0 * b_safe), z1)
    z_v = jnp.clip(z_v, z1, z2)
    candidates = jnp.stack(jnp.broadcast_arrays(z1, z2, z_v), axis=-1)
    side_e, x_e, t_e = (jnp.asarray(a, jnp.float64)[..., None] for a in (side, lateral, tilt))
    h = skirt_film(candidates, side_e, x_e, t_e, c, b, z_mid, half)
    idx = jnp.argmin(h, axis=-1)
    z_star = jnp.take_along_axis(candidates, idx[..., None], axis=-1)[..., 0]
    h_min = jnp.min(h, axis=-1)
    squeeze = -jnp.asarray(side, jnp.float64) * (
        jnp.asarray(lateral_velocity) + z_star * jnp.asarray(tilt_rate)
    )
    return h_min, squeeze
