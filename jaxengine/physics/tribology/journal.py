"""Main journal bearings: short bearing, half-Sommerfeld, with squeeze and whirl (seed eqs 2-5).

Film h = c (1 + eps cos alpha), alpha measured from the line of maximum film in the sense of
positive omega (so the minimum film is at alpha = pi). The short-bearing Reynolds equation
h^3 p_yy = 6 eta (omega - 2 phidot) dh/dalpha + 12 eta dh/dt gives

    p = 3 eta / (c^2 (1 + eps cos a)^3) (L^2/4 - y^2) g(a),
    g(a) = eps (omega - 2 phidot) sin a - 2 epsdot cos a = R sin(a - a0),
    a0 = atan2(2 epsdot, eps (omega - 2 phidot))

(the seed prints r_j c for c^2). Half-Sommerfeld keeps p > 0, i.e. the arc a0 < a < a0 + pi
(a0 = 0 for pure rotation, pi/2 for pure closing squeeze). With K = eta r L^3 / (2 c^2)
(the y integral is L^3/6), the force on the journal is

    F = K int_arc g(a) (cos a e_r + sin a e_t) / (1 + eps cos a)^3 da,

e_r the unit vector from bushing to journal centre and e_t = z x e_r. The arc integrals are
closed forms: int sin a cos a / w^3 = -cos^2 a / (2 w^2) and, with the Sommerfeld angle psi
(tan(psi/2) = sqrt((1-eps)/(1+eps)) tan(a/2), written in Kepler's continuous form
psi = a - 2 atan2(beta sin a, 1 + beta cos a), beta = eps / (1 + sqrt(1 - eps^2))),

    int sin^2 a / w^3 = (psi/2 - sin 2psi / 4) / s^3,
    int cos^2 a / w^3 = ((1/2 + eps^2) psi + sin 2psi / 4 - 2 eps sin psi) / s^5,  s^2 = 1 - eps^2.

Pure rotation gives the seed's eqs 3-4 with u_j = omega r: W_x = eta u_j L^3 eps^2 /
(c^2 (1 - eps^2)^2) toward the centre and W_z = eta u_j L^3 pi eps / (4 c^2 (1 - eps^2)^(3/2)).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .contact import asperity_area, asperity_load, conjunction_friction

_MAX_ECCENTRICITY = 1.0 - 1e-6  # film-force eccentricity cap: h_min = 1e-6 c (30 pm at c = 30 um)
_CAP_WIDTH = 1e-7  # softplus corner: leaves eps < 1 - 1e-5 unchanged to ~e^-90
_CENTRE_SCALE = 1e-6  # regularised norm |e| = sqrt(ex^2 + ey^2 + (1e-6 c)^2)


def cap_eccentricity(eps, max_eps=_MAX_ECCENTRICITY, width=_CAP_WIDTH):
    """Smooth min(eps, max_eps): max_eps - width softplus((max_eps - eps) / width), -."""
    return max_eps - width * jax.nn.softplus((max_eps - eps) / width)


def _sommerfeld_angle(alpha, eps, s):
    """Continuous Sommerfeld angle psi(alpha), psi(alpha + 2 pi) = psi(alpha) + 2 pi, rad."""
    beta = eps / (1.0 + s)
    return alpha - 2.0 * jnp.arctan2(beta * jnp.sin(alpha), 1.0 + beta * jnp.cos(alpha))


def _antiderivatives(alpha, eps, s):
    """(int sin cos / w^3, int sin^2 / w^3, int cos^2 / w^3) at alpha, w = 1 + eps cos alpha."""
    cos_a = jnp.cos(alpha)
    sc = -0.5 * cos_a**2 / (1.0 + eps * cos_a) ** 2
    psi = _sommerfeld_angle(alpha, eps, s)
    sin2 = 0.25 * jnp.sin(2.0 * psi)
    s2 = (0.5 * psi - sin2) / s**3
    c2 = ((0.5 + eps**2) * psi + sin2 - 2.0 * eps * jnp.sin(psi)) / s**5
    return sc, s2, c2


def arc_integrals(eps, a, b):
    """int max(g, 0) (cos, sin)(alpha) / (1 + eps cos alpha)^3 d alpha over [0, 2 pi], -.

    g = a sin(alpha) - b cos(alpha) (a = eps (omega - 2 phidot), b = 2 epsdot, rad/s); the
    integrals are taken in closed form over the loaded arc [a0, a0 + pi], a0 = atan2(b, a).

    Returns:
        (I_cos, I_sin), rad/s.
    """
    s = jnp.sqrt((1.0 - eps) * (1.0 + eps))
    # a = b = 0 (no motion): g = 0, the arc is arbitrary; the double where keeps atan2's
    # gradient finite (the force is linear in (a, b) there at eps = 0, so this is exact).
    still = a**2 + b**2 < 1e-200
    a0 = jnp.arctan2(jnp.where(still, 0.0, b), jnp.where(still, 1.0, a))
    sc0, s20, c20 = _antiderivatives(a0, eps, s)
    sc1, s21, c21 = _antiderivatives(a0 + math.pi, eps, s)
    d_sc, d_s2, d_c2 = sc1 - sc0, s21 - s20, c21 - c20
    return a * d_sc - b * d_c2, a * d_s2 - b * d_sc


def short_bearing_force(
    viscosity,
    omega,
    radius,
    length,
    clearance,
    eccentricity_ratio,
    eccentricity_ratio_rate=0.0,
    attitude_rate=0.0,
):
    """Short-bearing, half-Sommerfeld film force on the journal [N] (seed eqs 2-4, Kirk-Gunter).

    radial = -K I_cos, tangential = K I_sin, K = eta r L^3 / (2 c^2), with the arc integrals
    of `arc_integrals` for a = eps (omega - 2 phidot), b = 2 epsdot. eps is capped smoothly
    at 1 - 1e-6 (`cap_eccentricity`): finite, smooth values and gradients for any eps >= 0.

    Args:
        viscosity: eta, Pa s.
        omega: journal angular speed relative to the bushing, rad/s.
        radius: journal radius r, m.
        length: bearing length L, m.
        clearance: radial clearance c, m.
        eccentricity_ratio: eps = e / c, -.
        eccentricity_ratio_rate: d eps / dt, 1/s.
        attitude_rate: d phi / dt of the line of centres, rad/s (same sense as omega).

    Returns:
        (radial, tangential), N: radial along the line of centres, positive toward the
        bushing centre; tangential along z x e_r (the sense of positive omega: for
        omega > 0 it is the direction of rotation).
    """
    eps = cap_eccentricity(eccentricity_ratio)
    k = viscosity * radius * length**3 / (2.0 * clearance**2)
    i_cos, i_sin = arc_integrals(
        eps, eps * (omega - 2.0 * attitude_rate), 2.0 * eccentricity_ratio_rate
    )
    return -k * i_cos, k * i_sin


def petrov_friction(viscosity, omega, radius, length, clearance, eccentricity_ratio):
    """Petrov friction force magnitude [N] (seed eq 5): 2 pi eta u_j r L / (c sqrt(1 - eps^2)).

    u_j = |omega| r: the Couette shear eta u_j / h integrated over the full film 2 pi r L
    (int_0^2pi d alpha / (1 + eps cos alpha) = 2 pi / sqrt(1 - eps^2)); torque = force * r.
    eps is capped smoothly at 1 - 1e-6.
    """
    return jnp.abs(_petrov_signed(viscosity, omega, radius, length, clearance, eccentricity_ratio))


def _petrov_signed(viscosity, omega, radius, length, clearance, eccentricity_ratio):
    """Petrov force [N] signed with omega (smooth through omega = 0)."""
    eps = cap_eccentricity(eccentricity_ratio)
    return (
        2.0
        * math.pi
        * viscosity
        * omega
        * radius**2
        * length
        / (clearance * jnp.sqrt((1.0 - eps) * (1.0 + eps)))
    )


class JournalResult(NamedTuple):
    """Loads and diagnostics of one main bearing (all broadcast over the inputs)."""

    force_x: jax.Array  # N, film + asperity force on the journal, bushing frame
    force_y: jax.Array  # N
    friction_torque: jax.Array  # N m, on the journal (opposes omega)
    eccentricity_ratio: jax.Array  # -, |e| / c (regularised, >= 1e-6)
    radial_velocity: jax.Array  # m/s, d|e|/dt (positive moving away from the centre)
    min_film: jax.Array  # m, c - |e| (negative if interpenetrating)
    friction_coefficient: jax.Array  # -, |friction force| / |total load|
    asperity_load: jax.Array  # N, >= 0, Greenwood-Tripp, along the line of centres
    power_loss: jax.Array  # W, -friction_torque * omega >= 0


def journal_asperity_area(radius, length, clearance, eccentricity_ratio, roughness):
    """Nominal area for the Greenwood-Tripp load of the journal [m^2] (assumed definition).

    The band around the minimum film where h < h_min + sigma: with
    h ~ h_min + c eps theta^2 / 2 it spans 2 theta_s, theta_s = sqrt(2 sigma / (c eps)), so
    A_band = 2 theta_s r L; smoothly capped at the full surface 2 pi r L
    (A = A_band A_full / sqrt(A_band^2 + A_full^2)).
    """
    band = 2.0 * radius * length * jnp.sqrt(2.0 * roughness / (clearance * eccentricity_ratio))
    full = 2.0 * math.pi * radius * length
    return band * full / jnp.sqrt(band**2 + full**2)


def _centre_frame(ex, ey, vx, vy, clearance):
    """The journal centre's regularised distance |e|_r = sqrt(|e|^2 + (1e-6 c)^2) [m], its
    direction n = e / |e|_r (x, y) [-], eps = |e|_r / c [-], and the centre velocity's
    components along n and along z x n [m/s]."""
    norm = jnp.sqrt(ex**2 + ey**2 + (_CENTRE_SCALE * clearance) ** 2)
    nx, ny = ex / norm, ey / norm
    eps = norm / clearance
    v_r = vx * nx + vy * ny
    v_t = -vx * ny + vy * nx
    return norm, nx, ny, eps, v_r, v_t


def _friction_torque(viscosity, omega, bearing, eps, contact, mode, speed_scale):
    """Friction torque on the journal [N m], opposing its rotation: Petrov's film shear
    (seed eq 5) plus the boundary friction tau0 A_a + varsigma W_a of `conjunction_friction`.
    `bearing` is (radius, length, clearance) [m], `contact` (lam [-], A_a [m^2], W_a [N],
    tau0 [Pa], varsigma [-])."""
    radius, length, clearance = bearing
    lam, a_a, w_a, eyring_stress, boundary_coefficient = contact
    u_j = omega * radius
    viscous = _petrov_signed(viscosity, omega, radius, length, clearance, eps)
    # Only the boundary part is taken: the film's viscous shear is Petrov's (seed eq 5).
    _, boundary = conjunction_friction(
        viscosity,
        u_j,
        clearance,
        0.0,
        a_a,
        w_a,
        eyring_stress,
        boundary_coefficient,
        mode=mode,
        speed_scale=speed_scale,
        lam=lam,
    )
    return -(viscous + boundary) * radius


def journal_bearing(
    viscosity,
    omega,
    radius,
    length,
    clearance,
    ex,
    ey,
    vx,
    vy,
    roughness,
    composite_modulus,
    eta_sigma_beta,
    sigma_over_beta,
    *,
    eyring_stress=2.0e6,
    boundary_coefficient=0.17,
    friction_mode="smooth",
    speed_scale=1e-2,
    load_floor=1e-3,
):
    """Main bearing in Cartesian form: film + asperity force, friction torque, diagnostics.

    The journal centre sits at e = (ex, ey) from the bushing centre. With the regularised
    norm |e|_r = sqrt(|e|^2 + (1e-6 c)^2), n = e / |e|_r, eps = |e|_r / c, epsdot = v.n / c,
    eps phidot = v.(z x n) / c, the film force is

        F = F_r n + F_t (z x n) - (pi K / c) (1 - |n|^2) v,

    (F_r = -radial, F_t = tangential of `short_bearing_force`); the last term restores the
    exact centred-journal limit F = -pi K v / c where n -> 0, so F is smooth at e = 0 and
    exact to O(1e-6) there. The asperity load W_a (Greenwood-Tripp, lam = (c - |e|_r) / sigma
    on `journal_asperity_area`) pushes along -n. Friction: Petrov (eq 5) plus the boundary
    friction tau0 A_a + varsigma W_a of `conjunction_friction`, both opposing rotation.

    Args:
        viscosity: Pa s. omega: shaft speed relative to the bushing, rad/s.
        radius, length, clearance: m.
        ex, ey: journal centre displacement, m. vx, vy: its velocity, m/s.
        roughness: composite RMS roughness sigma, m. composite_modulus: E', Pa.
        eta_sigma_beta, sigma_over_beta: Greenwood-Tripp parameters, -.
        eyring_stress: tau0, Pa (boundary shear strength). boundary_coefficient: varsigma, -.
        friction_mode, speed_scale: passed to `conjunction_friction`.
        load_floor: N, regularises the friction coefficient at zero load.

    Returns:
        JournalResult.
    """
    c = clearance
    norm, nx, ny, eps, v_r, v_t = _centre_frame(ex, ey, vx, vy, c)
    k = viscosity * radius * length**3 / (2.0 * c**2)
    i_cos, i_sin = arc_integrals(cap_eccentricity(eps), eps * omega - 2.0 * v_t / c, 2.0 * v_r / c)
    isotropic = math.pi * k / c * (1.0 - nx**2 - ny**2)

    h_min = c - norm
    lam = h_min / roughness
    area = journal_asperity_area(radius, length, c, eps, roughness)
    w_a = asperity_load(lam, area, composite_modulus, eta_sigma_beta, sigma_over_beta)
    a_a = asperity_area(lam, area, eta_sigma_beta)

    f_r = k * i_cos - w_a
    f_t = k * i_sin
    force_x = f_r * nx - f_t * ny - isotropic * vx
    force_y = f_r * ny + f_t * nx - isotropic * vy

    bearing, contact = (radius, length, c), (lam, a_a, w_a, eyring_stress, boundary_coefficient)
    torque = _friction_torque(viscosity, omega, bearing, eps, contact, friction_mode, speed_scale)
    load = jnp.sqrt(force_x**2 + force_y**2 + load_floor**2)
    return JournalResult(
        force_x=force_x,
        force_y=force_y,
        friction_torque=torque,
        eccentricity_ratio=eps,
        radial_velocity=v_r,
        min_film=h_min,
        friction_coefficient=jnp.abs(torque) / radius / load,
        asperity_load=w_a,
        power_loss=-torque * omega,
    )
