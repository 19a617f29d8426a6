"""Compression ring - liner conjunction: 1D Reynolds with Swift-Stieber exit (seed eqs 6-7).

The ring face is a parabola h(x) = h_m + x^2 / (2R) (x axial, from the minimum film). In the
ring's frame the liner slides at U > 0 toward +x (the problem for U < 0 is its mirror image
x -> -x, so only |U| enters), the ring approaches the liner at dh_m/dt (< 0 when closing):

    d/dx(h^3 dp/dx) = 6 eta U dh/dx + 12 eta dh_m/dt,

fully flooded inlet p(-inf) = 0 and the Reynolds (Swift-Stieber) exit p = dp/dx = 0 at x_r.
Integrating once with dp/dx(x_r) = 0,

    h^3 dp/dx = 6 eta U (h - h_r) + 12 eta (dh_m/dt) (x - x_r).

With tan(xb) = x / a, a = sqrt(2 R h_m) (so h = h_m sec^2 xb), u = xb_r + pi/2 in [0, pi],
V = 2 (dh_m/dt) sqrt(2R / h_m) and (|U|, V) = rho (cos chi, sin chi), p(x_r) = 0 reads

    cos(chi) a(u) + sin(chi) b(u) = 0,
    a(u) = int_0^u sin^2 v sin(u - v) sin(u + v) dv,   b(u) = sin u int_0^u sin^3 v sin(v - u) dv,

(the seed's eq 7 multiplied by cos^2 xb_r and U), and the load per unit circumference is
W' = -int x dp/dx dx:

    W' = (12 eta R / h_m) [ |U| sin^2(u) / 4 - V m(u) ],   m(u) = int_0^u sin^2 v cos^2 v dv
                                                                   - cos u sin^3 u / 4.

This is the dimensional form: finite at U = 0. Pure sliding gives x_r = 0.4751 a and
W' = 2.448 eta U R / h_m; pure closing squeeze (U = 0) gives u = pi (film to x = +inf) and
W' = -3 pi eta R a (dh_m/dt) / h_m^2; pure separation gives W' = 0. The load is homogeneous of
degree one in (|U|, V) and C^2 in U at U = 0 (it changes like |U|^3 there).

a and b vanish like u^5 at the inlet end; they are evaluated as u^5 times Gauss-Legendre sums
of sinc products, which keeps full relative precision and makes u = 0 and u = pi simple roots.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...design import params
from .contact import (
    asperity_area,
    asperity_load,
    conjunction_friction,
    hermite_coefficients,
    smooth_floor,
    uniform_hermite,
)

# 24-point Gauss-Legendre on [0, 1]: the integrands are entire in s and u <= pi, so the rule is
# exact to ~1e-16 (checked against scipy quad in tests/test_ring.py).
_GL_S, _GL_W = np.polynomial.legendre.leggauss(24)
_GL_S, _GL_W = 0.5 * (_GL_S + 1.0), 0.5 * _GL_W  # NumPy: constants for both array modules

# Chebyshev fit of the rupture root u(chi) on chi in [-pi/2, pi/2] (max error 2.5e-4):
# only the Newton starting point, so three Newton steps reach machine precision.
_GUESS_CHEB = np.array([
    1.8304044570573690e00, -1.3832936796687341e00, -2.2366082062037285e-01,
    -1.8863187390042038e-01, -4.0167049004970687e-02, -5.1320332357488721e-03,
    1.5452446413423337e-03, 5.2407043919137902e-03, 2.4108709812029486e-03,
    1.1338321310243979e-03, 3.6833714163398085e-04,
])  # fmt: skip

_FILM_FLOOR = 0.05  # film floor of the ring laws as a fraction of sigma (as the skirt)


def ring_film(min_film, roughness):
    """The ring's minimum film h_m [m] floored smoothly at 0.05 sigma (`smooth_floor`).

    Every ring law takes its film through this: the solver may try any state, a film at or
    below zero included, and the laws must stay finite there, with finite derivatives
    (a NaN partial times the zero cotangent of a rejected step is a NaN gradient).
    Changes a film of a few floors or more by less than floor * exp(-(h - floor) / floor).
    """
    return smooth_floor(min_film, _FILM_FLOOR * roughness)


def rupture_coefficients(u, xp=jnp):
    """(a(u) / u^5, b(u) / u^5) of the rupture condition (module docstring), -.

    a / u^5 = int_0^1 s^2 (1 - s^2) S(us)^2 S(u(1-s)) S(u(1+s)) ds,
    b / u^5 = -sin(u) int_0^1 s^3 (1 - s) S(us)^3 S(u(1-s)) ds,   S(y) = sin(y) / y.

    `xp` is the array module: jax.numpy, or numpy to build the rupture table at import
    (complex u allowed there: the integrands are analytic, so a complex step differentiates).
    """
    u = xp.asarray(u)[..., None]
    s, w = _GL_S, _GL_W
    su, sm, sp = (xp.sinc(u * k / math.pi) for k in (s, 1.0 - s, 1.0 + s))
    a_hat = xp.sum(w * s**2 * (1.0 - s**2) * su**2 * sm * sp, axis=-1)
    b_hat = -xp.sin(u[..., 0]) * xp.sum(w * s**3 * (1.0 - s) * su**3 * sm, axis=-1)
    return a_hat, b_hat


def _rupture_residual(u, chi, xp=jnp):
    a_hat, b_hat = rupture_coefficients(u, xp)
    return xp.cos(chi) * a_hat + xp.sin(chi) * b_hat


def _rupture_table(n_nodes: int):
    """Rupture roots u and slopes du/dchi on n_nodes uniform chi in [-pi/2, pi/2] (NumPy).

    Newton from the Chebyshev guess, its slope by a complex step (exact to rounding); the
    slope of the root by the implicit function theorem, du/dchi = -f_chi / f_u."""
    chi = np.linspace(-0.5 * math.pi, 0.5 * math.pi, n_nodes)
    u = np.polynomial.chebyshev.chebval(chi / (0.5 * math.pi), _GUESS_CHEB)

    def f_u(u):
        return _rupture_residual(u + 1e-30j, chi, np).imag / 1e-30

    for _ in range(_RUPTURE_NEWTON_STEPS):
        u = u - _rupture_residual(u, chi, np) / f_u(u)
    a_hat, b_hat = rupture_coefficients(u, np)
    f_chi = -np.sin(chi) * a_hat + np.cos(chi) * b_hat
    return u, -f_chi / f_u(u)


# From the 2.5e-4 guess: 2.5e-4 -> ~1e-7 -> ~1e-14 -> rounding; two more for margin (the
# table is built once, at import, in ~0.1 s).
_RUPTURE_NEWTON_STEPS = 6
# Cubic Hermite on 4097 nodes (step 7.7e-4 rad): interpolation error ~1e-13 rad (O(step^4):
# 4e-11 at 801 nodes), checked against brentq roots in tests/test_ring.py.
_RUPTURE_NODES = 4097
_RUPTURE_STEP = math.pi / (_RUPTURE_NODES - 1)
_RUPTURE_TABLE = hermite_coefficients(*_rupture_table(_RUPTURE_NODES), _RUPTURE_STEP)  # NumPy


def rupture_angle(chi):
    """Rupture angle u = xb_r + pi/2 in [0, pi] for the kinematic angle chi = atan2(V, |U|).

    The root of cos(chi) a(u) + sin(chi) b(u) = 0, by cubic Hermite interpolation of a
    table of the roots and their exact slopes (`_rupture_table`, built at import by Newton
    to rounding): ~1e-13 rad, straight-line code of one gather (this sits inside the ring
    law, inside the Newton solve for the squeeze velocity, inside every solver stage: the
    Newton iterations it replaces were a third of the vector field's time). Differentiable in
    both modes; the derivative is the interpolant's, C^1. chi = -pi/2 (pure closing
    squeeze) gives u = pi, chi = 0 (pure sliding) u = pi/2 + atan(0.4751), chi = pi/2
    (pure separation) u = 0; the roots are simple on the whole range.

    Args:
        chi: rad, in [-pi/2, pi/2] (beyond it the end cubic extrapolates).

    Returns:
        u, rad, broadcast over chi.
    """
    # No clip of chi: its derivative stays exact at chi = +-pi/2, which U = 0 reaches.
    chi = jnp.asarray(chi, jnp.float64)
    return uniform_hermite(chi, -0.5 * math.pi, _RUPTURE_STEP, _RUPTURE_TABLE)


def _load_shape(u):
    """(sin^2(u) / 4, m(u)): the |U| and V coefficients of the load (module docstring), -."""
    sin_u, cos_u = jnp.sin(u), jnp.cos(u)
    integral = u / 8.0 - jnp.sin(4.0 * u) / 32.0
    return 0.25 * sin_u**2, integral - 0.25 * cos_u * sin_u**3


def _kinematic_angle(speed_abs, v):
    """chi = atan2(V, |U|), with the (0, 0) branch sanitised (double where)."""
    zero = (speed_abs == 0.0) & (v == 0.0)
    return jnp.arctan2(jnp.where(zero, 0.0, v), jnp.where(zero, 1.0, speed_abs))


def ring_hydro_load(
    viscosity, sliding_speed, squeeze_velocity, min_film, crown_radius, circumference
):
    """Hydrodynamic load of the ring film [N] (seed eqs 6-7, dimensional form).

    W = circumference (12 eta R / h_m) [ |U| sin^2(u) / 4 - V m(u) ],
    V = 2 (dh_m/dt) sqrt(2 R / h_m), u the rupture angle (`rupture_angle`).

    Args:
        viscosity: eta, Pa s.
        sliding_speed: U, sliding speed of ring over liner, m/s (either sign; W is even in U).
        squeeze_velocity: dh_m/dt, m/s (negative when closing).
        min_film: h_m > 0, m.
        crown_radius: R, m.
        circumference: ring circumference (pi * bore), m.

    Returns:
        W >= 0, N. Finite at U = 0: linear in -dh_m/dt when closing, 0 when separating.
    """
    load, _ = _hydro_load_and_angle(
        viscosity, sliding_speed, squeeze_velocity, min_film, crown_radius, circumference
    )
    return load


def _hydro_load_and_angle(
    viscosity, sliding_speed, squeeze_velocity, min_film, crown_radius, circumference
):
    speed_abs = jnp.abs(sliding_speed)
    v = 2.0 * squeeze_velocity * jnp.sqrt(2.0 * crown_radius / min_film)
    u = rupture_angle(_kinematic_angle(speed_abs, v))
    c_u, c_v = _load_shape(u)
    scale = 12.0 * viscosity * crown_radius * circumference / min_film
    return scale * (speed_abs * c_u - v * c_v), u


def _tension_term(squeeze_velocity, max_speed, damping):
    """Regularising tensile load [N]: damping * w * softplus((dh/dt - max_speed) / w)."""
    width = 0.05 * max_speed
    return damping * width * jax.nn.softplus((squeeze_velocity - max_speed) / width)


def _squeeze_residual(hdot, args):
    eta, speed, h, target, radius, circ, max_speed, damping, load_scale = args
    load = ring_hydro_load(eta, speed, hdot, h, radius, circ)
    return (load - _tension_term(hdot, max_speed, damping) - target) / load_scale


@jnp.vectorize
def _squeeze_scalar(eta, speed, h, target, radius, circ, max_speed, damping):
    scale = 12.0 * eta * radius * circ / h
    root = jnp.sqrt(2.0 * radius / h)
    squeeze_damping = scale * 0.25 * math.pi * root  # N s/m: pure-squeeze dW/d(-dh/dt)
    sliding_load = scale * jnp.abs(speed) * 0.2039  # N: pure-sliding load (2.448 / 12)
    load_scale = jnp.abs(target) + sliding_load + squeeze_damping * 1e-3 + 1e-30
    guess = jnp.clip(-(target - sliding_load) / squeeze_damping, -10.0 * max_speed, max_speed)
    args = (eta, speed, h, target, radius, circ, max_speed, damping, load_scale)
    return _newton_root(guess, args)


_NEWTON_RTOL, _NEWTON_ATOL, _NEWTON_MAX_STEPS = 1e-12, 1e-14, 64


@jax.custom_jvp
def _newton_root(guess, args):
    """The root of `_squeeze_residual(., args)` by Newton from `guess` (scalar), stopped
    when the step is below rtol |x| + atol or after 64 steps. Differentiated implicitly
    (`_newton_root_jvp`), never through the iterations."""

    def step(x):
        r, slope = jax.value_and_grad(_squeeze_residual)(x, args)
        return x - r / slope

    def not_done(state):
        k, x, dx = state
        return (k < _NEWTON_MAX_STEPS) & (jnp.abs(dx) > _NEWTON_RTOL * jnp.abs(x) + _NEWTON_ATOL)

    def body(state):
        k, x, _ = state
        x_new = step(x)
        return k + 1, x_new, x_new - x

    _, x, _ = jax.lax.while_loop(not_done, body, (0, guess, jnp.asarray(jnp.inf, guess.dtype)))
    return x


@_newton_root.defjvp
def _newton_root_jvp(primals, tangents):
    """Implicit function theorem: r(x(a), a) = 0 gives dx = -(dr/da . da) / (dr/dx)."""
    guess, args = primals
    _, dargs = tangents
    x = _newton_root(guess, args)
    slope = jax.grad(_squeeze_residual)(x, args)
    _, r_dot = jax.jvp(lambda a: _squeeze_residual(x, a), (args,), (dargs,))
    return x, -r_dot / slope


def ring_squeeze_velocity(
    viscosity,
    sliding_speed,
    min_film,
    required_hydro_load,
    crown_radius,
    circumference,
    *,
    max_separation_speed=1.0,
    separation_damping=1e3,
):
    """Squeeze velocity dh_m/dt [m/s] at which the film carries `required_hydro_load`.

    Solves W_hydro(dh_m/dt) - T(dh_m/dt) = required_hydro_load by Newton
    (`_newton_root`: a while loop, differentiated implicitly in both modes), where W_hydro is
    `ring_hydro_load` (positive, decreasing in dh_m/dt, -> 0 as dh_m/dt -> +inf) and

        T = k w softplus((dh_m/dt - v_max) / w),   w = v_max / 20,

    is a regularising tensile term: for dh_m/dt < v_max it is below k w e^-20 (~1e-8 k w),
    so the answer is exact there; a required load <= 0 (the asperities carry more than the
    ring pushes), for which no film solution exists, gives a finite separation speed
    ~ v_max + |load| / k instead of +inf. Large loads give large closing speeds, finite.

    Args:
        viscosity: eta, Pa s.
        sliding_speed: U, m/s (either sign).
        min_film: h_m > 0, m.
        required_hydro_load: load the film must carry, N (any sign).
        crown_radius: R, m.
        circumference: m.
        max_separation_speed: v_max, m/s (default 1 m/s, far above the ring's real speeds).
        separation_damping: k, N s/m.

    Returns:
        dh_m/dt, m/s.
    """
    return _squeeze_scalar(
        viscosity,
        sliding_speed,
        min_film,
        required_hydro_load,
        crown_radius,
        circumference,
        max_separation_speed,
        separation_damping,
    )


class RingResult(NamedTuple):
    """Loads and diagnostics of the ring conjunction (all broadcast over the inputs)."""

    hydro_load: jax.Array  # N, >= 0
    asperity_load: jax.Array  # N, >= 0, Greenwood-Tripp on the face area
    friction: jax.Array  # N, friction force on the ring along the sliding axis (opposes U)
    viscous_friction: jax.Array  # N, magnitude part, signed along U
    boundary_friction: jax.Array  # N, signed along U
    friction_coefficient: jax.Array  # -, |friction| / (hydro + asperity load)
    power_loss: jax.Array  # W, -friction * U >= 0
    rupture_angle: jax.Array  # rad, xb_r in [-pi/2, pi/2] downstream of the minimum film
    wetted_width: jax.Array  # m, lubricated face width, inlet edge to rupture (or exit edge)
    min_film: jax.Array  # m, the film used (floored at 0.05 sigma)


def _smooth_clip_angle(x, lo, hi, width):
    """Smooth clip of x to [lo, hi] with softplus corners of `width` (rad)."""
    x = hi - width * jax.nn.softplus((hi - x) / width)
    return lo + width * jax.nn.softplus((x - lo) / width)


def _wetted_face(h, u, crown_radius, face_width):
    """The rupture angle xb_r = u - pi/2 [rad] of `rupture_angle`'s u, the wetted width [m]
    of the parabolic face h = h_m (1 + tan^2 xb), x = a tan xb, a = sqrt(2 R h_m), from its
    inlet edge xb_1 = -atan(B / 2a) to xb_r (clipped smoothly to the far edge), and the
    Couette film [m] of that arc, h_eff = width / int dx/h
    = h_m (tan xb_2 - tan xb_1) / (xb_2 - xb_1)."""
    a = jnp.sqrt(2.0 * crown_radius * h)
    edge = jnp.arctan(0.5 * face_width / a)
    xb_r = u - 0.5 * math.pi
    xb_2 = _smooth_clip_angle(xb_r, -edge, edge, 1e-3)
    width = a * (jnp.tan(xb_2) + jnp.tan(edge))
    # h_eff -> h sec^2 xb_1 as the wetted arc closes (double where: both branches finite).
    arc = xb_2 + edge
    open_arc = arc > 1e-9
    ratio = width / (a * jnp.where(open_arc, arc, 1.0))
    return xb_r, width, h * jnp.where(open_arc, ratio, 1.0 / jnp.cos(edge) ** 2)


def ring_conjunction(
    viscosity,
    sliding_speed,
    min_film,
    squeeze_velocity,
    ring: params.Ring,
    surfaces: params.Surfaces,
    circumference,
    *,
    friction_mode="smooth",
    speed_scale=1e-2,
):
    """Ring - liner conjunction: hydrodynamic + asperity load, friction and power loss.

    Hydrodynamic load from `ring_hydro_load`; asperity load and area by Greenwood-Tripp on
    the face area A = B * circumference with lam = h_m / sigma; friction from
    `contact.conjunction_friction`: viscous shear over the wetted face (face edge on the
    inlet side to the rupture point, or to the far edge if the film reaches it), with the
    Couette film h_eff = width / int dx/h (exact for the parabola: int dx/h = (a / h_m)
    (xb_2 - xb_1)), plus boundary friction.

    Args:
        viscosity: eta, Pa s.
        sliding_speed: U, sliding speed of ring over liner, m/s.
        min_film: h_m, m (floored smoothly at 0.05 sigma).
        squeeze_velocity: dh_m/dt, m/s.
        ring: face_width, crown_radius, roughness, composite_modulus are used.
        surfaces: Greenwood-Tripp and friction parameters.
        circumference: pi * bore, m.
        friction_mode, speed_scale: passed to `conjunction_friction`.

    Returns:
        RingResult.
    """
    sigma = ring.roughness
    h = ring_film(min_film, sigma)
    hydro, u = _hydro_load_and_angle(
        viscosity, sliding_speed, squeeze_velocity, h, ring.crown_radius, circumference
    )
    lam = min_film / sigma
    area = ring.face_width * circumference
    w_a = asperity_load(
        lam, area, ring.composite_modulus, surfaces.eta_sigma_beta, surfaces.sigma_over_beta
    )
    a_a = asperity_area(lam, area, surfaces.eta_sigma_beta)

    xb_r, width, h_eff = _wetted_face(h, u, ring.crown_radius, ring.face_width)
    viscous, boundary = conjunction_friction(
        viscosity,
        sliding_speed,
        h_eff,
        width * circumference,
        a_a,
        w_a,
        surfaces.eyring_stress,
        surfaces.boundary_coefficient,
        mode=friction_mode,
        speed_scale=speed_scale,
        lam=lam,
    )
    friction = -(viscous + boundary)
    total = hydro + w_a
    coefficient = jnp.abs(friction) / jnp.sqrt(total**2 + 1e-12)
    return RingResult(
        hydro_load=hydro,
        asperity_load=w_a,
        friction=friction,
        viscous_friction=viscous,
        boundary_friction=boundary,
        friction_coefficient=coefficient,
        power_loss=-friction * sliding_speed,
        rupture_angle=xb_r,
        wetted_width=width,
        min_film=h,
    )


def ring_back_pressure(gas_pressure, crankcase_pressure, sliding_speed, switch_speed=0.05):
    """Pressure behind the ring [Pa]: the groove flank it sits on (seed Fig 14).

    On up-strokes (U > 0) the ring rests on the lower flank and the cylinder gas reaches its
    back; on down-strokes it rests on the upper flank and sees the crankcase. The change at
    the reversals is smooth, p = p_cc + (p_gas - p_cc) (1 + tanh(U / switch_speed)) / 2.

    Args:
        gas_pressure: cylinder pressure, Pa. crankcase_pressure: Pa.
        sliding_speed: piston (ring) axial velocity, m/s, + toward the head.
        switch_speed: width of the smooth switch, m/s.
    """
    upstroke = 0.5 * (1.0 + jnp.tanh(sliding_speed / switch_speed))
    return crankcase_pressure + (gas_pressure - crankcase_pressure) * upstroke


def ring_radial_balance(
    viscosity,
    sliding_speed,
    min_film,
    gas_pressure,
    ring: params.Ring,
    surfaces: params.Surfaces,
    bore,
    crankcase_pressure,
    *,
    switch_speed=0.05,
    max_separation_speed=5e-3,
    separation_damping=1e5,
):
    """Squeeze velocity dh_m/dt [m/s] from the ring's radial force balance (seed 2.2.3).

    W_hydro(dh_m/dt) + W_asperity(h_m) = (p_e + p_behind - p_cc) B pi D: the elastic
    (tension) pressure p_e and the back pressure of `ring_back_pressure` on the face B pi D,
    less the crankcase pressure that also acts on the face side; solved for dh_m/dt by
    `ring_squeeze_velocity`. Where the asperities alone carry more than the ring pushes, the
    ring lifts off at ~`max_separation_speed` + excess / `separation_damping` (a few mm/s,
    the order of a ring's real radial speeds; larger values make the film state stiff).
    The film law sees the floored film (`ring_film`), the asperity load the film itself,
    as in `ring_conjunction`.

    Returns:
        (dh_m/dt [m/s], applied load [N], asperity load [N]).
    """
    circumference = jnp.pi * bore
    face_area = ring.face_width * circumference
    p_behind = ring_back_pressure(gas_pressure, crankcase_pressure, sliding_speed, switch_speed)
    applied = (ring.elastic_pressure + p_behind - crankcase_pressure) * face_area
    w_asperity = asperity_load(
        min_film / ring.roughness,
        face_area,
        ring.composite_modulus,
        surfaces.eta_sigma_beta,
        surfaces.sigma_over_beta,
    )
    rate = ring_squeeze_velocity(
        viscosity,
        sliding_speed,
        ring_film(min_film, ring.roughness),
        applied - w_asperity,
        ring.crown_radius,
        circumference,
        max_separation_speed=max_separation_speed,
        separation_damping=separation_damping,
    )
    return rate, applied, w_asperity
