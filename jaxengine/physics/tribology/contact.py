"""Mixed lubrication: Greenwood-Tripp asperity contact and conjunction friction (seed eqs 8-10).

The Stribeck film parameter is lam = h / sigma (sigma the composite RMS roughness). The
Greenwood-Tripp statistical integral

    F_n(lam) = 1/sqrt(2 pi) * int_lam^inf (s - lam)^n exp(-s^2 / 2) ds

gives the asperity load (n = 5/2) and the real area of asperity contact (n = 2). Both are
evaluated exactly here, not by the usual power-law fits.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfc

_SQRT2 = math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)

# Trapezoid rule in v = log(t / t_peak) on [-12, 4.5]. The integrand is analytic in v and
# decays like exp((n + 1) v) below and super-exponentially above, so the uniform trapezoid
# rule converges geometrically; 331 nodes (step 0.05) reach ~1e-12 relative for n >= 1
# and lam in [-15, 40] (checked against scipy.integrate.quad in tests/test_contact.py). Below
# lam ~ -20 the peak gets narrower than the step in v; such films are not physical.


@functools.cache
def _nodes() -> tuple[np.ndarray, np.ndarray]:
    """(v, w): the rule's nodes and weights, as NumPy constants built on first use.

    The nodes are those of a compiled `jnp.linspace`, the rounding every reference result
    of the model was computed with (np.linspace and an eager jnp.linspace round up to 212
    of the 331 differently, by up to 2.7e-15, which moves adaptive step sequences and so
    results at the solver's tolerance). A compiled program runs even while a caller is
    being traced; built here rather than at import, so that importing the package starts
    no JAX backend (`jaxengine.configure_cpu` must be able to come first)."""
    linspace = jax.jit(lambda a, b: jnp.linspace(a, b, 331)).lower(-12.0, 4.5).compile()
    v = np.asarray(linspace(-12.0, 4.5))
    w = np.full(v.shape, v[1] - v[0])
    w[[0, -1]] *= 0.5
    return v, w


def _gaussian_tail(lam):
    """Q(lam) = P(s > lam) for a standard normal s, and its density phi(lam)."""
    q = 0.5 * erfc(lam / _SQRT2)
    phi = _INV_SQRT_2PI * jnp.exp(-0.5 * lam**2)
    return q, phi


def _f_quadrature(n, lam):
    """F_n(lam) by the exp-substitution trapezoid rule, any n >= 0 (broadcasting)."""
    n, lam = jnp.broadcast_arrays(jnp.asarray(n, jnp.float64), jnp.asarray(lam, jnp.float64))
    # Peak of t^n exp(-(t + lam)^2 / 2): t^2 + lam t - n = 0. Centring the grid there makes
    # one fixed grid fit every lam. The peak only places nodes, so no gradient flows through it.
    m = jnp.maximum(n, 0.5)
    t_peak = jax.lax.stop_gradient(2.0 * m / (lam + jnp.sqrt(lam**2 + 4.0 * m)))
    v, w = _nodes()
    log_t = jnp.log(t_peak)[..., None] + v
    t = jnp.exp(log_t)
    # One exponent for t^(n+1) exp(-(t + lam)^2 / 2): no overflow for very negative lam.
    expo = (n[..., None] + 1.0) * log_t - 0.5 * (t + lam[..., None]) ** 2
    return _INV_SQRT_2PI * jnp.sum(w * jnp.exp(expo), axis=-1)


def _log_f_quadrature_numpy(n: float, lam: np.ndarray) -> np.ndarray:
    """log F_n by the same trapezoid rule as `_f_quadrature`, in NumPy and in log space
    (no underflow at large lam); builds the tables."""
    m = max(n, 0.5)
    t_peak = 2.0 * m / (lam + np.sqrt(lam**2 + 4.0 * m))
    v, w = _nodes()
    log_t = np.log(t_peak)[:, None] + v[None, :]
    expo = (n + 1.0) * log_t - 0.5 * (np.exp(log_t) + lam[:, None]) ** 2
    expo = expo + np.log(w)[None, :]
    top = expo.max(axis=-1)
    return np.log(_INV_SQRT_2PI) + top + np.log(np.sum(np.exp(expo - top[:, None]), axis=-1))


# Tables of g_n(lam) = log F_n(lam) + lam^2 / 2 (smooth and slowly varying over the whole
# range: F_n ~ phi(lam) lam^-(n+1) above, |lam|^n below) and of its exact slope
# g_n' = lam - n F_{n-1} / F_n, evaluated by cubic Hermite interpolation. Step 0.005 puts
# the interpolation error near 1e-12 relative (checked against quadrature in
# tests/test_contact.py): exact to double precision in practice, and ~100x cheaper than the
# 331-node quadrature in the conjunctions' hot path.
_TABLE_LO, _TABLE_HI, _TABLE_STEP = -12.0, 40.0, 0.005
_TABLE_LAM = np.linspace(_TABLE_LO, _TABLE_HI, round((_TABLE_HI - _TABLE_LO) / _TABLE_STEP) + 1)


def _build_table(n: float):
    """(Hermite coefficients of g_n on the table (NumPy), g_n' at its first node)."""
    log_f = _log_f_quadrature_numpy(n, _TABLE_LAM)
    log_lower = _log_f_quadrature_numpy(n - 1.0, _TABLE_LAM)
    g = log_f + 0.5 * _TABLE_LAM**2
    slope = _TABLE_LAM - n * np.exp(log_lower - log_f)
    return hermite_coefficients(g, slope, _TABLE_STEP), float(slope[0])


def hermite_coefficients(values, slopes, step: float) -> np.ndarray:
    """Power-basis coefficients (a, b, c, d) of the cubic Hermite interpolant of nodal
    `values` and `slopes` (d value / dx) on a uniform grid of spacing `step`, one row per
    interval: p = a + t (b + t (c + t d)), t in [0, 1] across it (NumPy, (nodes - 1, 4))."""
    values, slopes = np.asarray(values, np.float64), np.asarray(slopes, np.float64) * step
    v0, v1, s0, s1 = values[:-1], values[1:], slopes[:-1], slopes[1:]
    return np.stack([v0, s0, 3 * (v1 - v0) - 2 * s0 - s1, 2 * (v0 - v1) + s0 + s1], axis=1)


_TABULATED = (2.0, 2.5)
"""The orders n whose F_n comes from a Hermite table (`_table`)."""


@functools.cache
def _table(n: float):
    """`_build_table(n)`, built on first use (it needs `_nodes`)."""
    return _build_table(n)


def uniform_hermite(x, lo, step, coefficients):
    """Cubic Hermite interpolant at x on the uniform grid lo + k step from its
    `hermite_coefficients` (a constant array): one gather of the interval's row and Horner's
    rule. C^1; beyond the grid the end cubics extrapolate. Error O(step^4) times the
    fourth derivative."""
    s = (x - lo) / step
    i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, coefficients.shape[0] - 1)
    t = s - i
    a, b, c, d = jnp.moveaxis(jnp.asarray(coefficients)[i], -1, 0)
    return a + t * (b + t * (c + t * d))


def _f_table(n: float, lam):
    """F_n(lam) from the Hermite table of g_n (lam beyond the table: g_n extrapolated
    linearly below, F underflows to 0 above)."""
    coefficients, first_slope = _table(n)
    g = uniform_hermite(jnp.clip(lam, _TABLE_LO, _TABLE_HI), _TABLE_LO, _TABLE_STEP, coefficients)
    below = jnp.minimum(lam - _TABLE_LO, 0.0)  # linear extrapolation of g below the table
    g = g + below * first_slope
    return jnp.exp(g - 0.5 * lam**2)


def greenwood_tripp_F(n, lam):
    """Greenwood-Tripp statistical integral F_n(lam), exact (no curve fit).

    F_n(lam) = 1/sqrt(2 pi) int_lam^inf (s - lam)^n exp(-s^2/2) ds, for a Gaussian asperity
    height distribution. Closed forms for n = 0, 1 with Q(lam) = erfc(lam/sqrt 2)/2 and
    phi(lam) = exp(-lam^2/2)/sqrt(2 pi):

        F_0 = Q,   F_1 = phi - lam Q,   F_2 = (1 + lam^2) Q - lam phi (lam <= 6).

    n = 2 and 5/2 (5/2 is a parabolic-cylinder function with no elementary form) come from
    tables of the exact integral (the quadrature below, ~1e-12 relative) interpolated by
    cubic Hermite with the exact slope dF_n/dlam = -n F_{n-1}: ~1e-12 relative for lam in
    [-12, 40]. Other n by a fixed 331-node trapezoid rule in log(t), t = s - lam, accurate
    to ~1e-12 relative for lam in [-15, 40] (beyond 40 it underflows to 0).

    Args:
        n: exponent, -; a Python number (0, 1, 2, 2.5 take the fast paths) or an array >= 0.
        lam: film parameter h / sigma, -; any real (negative: film thinner than sigma).

    Returns:
        F_n(lam), -, broadcast over the arguments; smooth, positive, decreasing in lam.
    """
    lam = jnp.asarray(lam, jnp.float64)
    if isinstance(n, int | float) and n in (0, 1):
        q, phi = _gaussian_tail(lam)
        return q if n == 0 else phi - lam * q
    if isinstance(n, int | float) and n == 2:
        # Closed form up to lam = 6; beyond, it loses digits to cancellation
        # ((1 + lam^2) Q ~ lam phi) and the table takes over (double where: both finite).
        q, phi = _gaussian_tail(lam)
        far = lam > 6.0
        return jnp.where(
            far, _f_table(2.0, jnp.where(far, lam, 7.0)), (1.0 + lam**2) * q - lam * phi
        )
    if isinstance(n, int | float) and float(n) in _TABULATED:
        return _f_table(float(n), lam)
    return _f_quadrature(n, lam)


def asperity_load(lam, nominal_area, composite_modulus, eta_sigma_beta, sigma_over_beta):
    """Greenwood-Tripp asperity load [N].

    W_a = (16 sqrt(2) / 15) pi (eta sigma beta)^2 sqrt(sigma / beta) E' A F_{5/2}(lam).

    Args:
        lam: film parameter h / sigma, -.
        nominal_area: apparent contact area A, m^2.
        composite_modulus: composite modulus E', Pa.
        eta_sigma_beta: roughness parameter eta sigma beta, -.
        sigma_over_beta: sigma / beta, -.

    Returns:
        Asperity load, N (>= 0).
    """
    k = (16.0 * _SQRT2 / 15.0) * math.pi * eta_sigma_beta**2 * jnp.sqrt(sigma_over_beta)
    return k * composite_modulus * nominal_area * greenwood_tripp_F(2.5, lam)


def asperity_area(lam, nominal_area, eta_sigma_beta):
    """Greenwood-Tripp real area of asperity contact [m^2].

    A_a = pi^2 (eta sigma beta)^2 A F_2(lam).

    Args:
        lam: film parameter h / sigma, -.
        nominal_area: apparent contact area A, m^2.
        eta_sigma_beta: roughness parameter eta sigma beta, -.

    Returns:
        Asperity contact area, m^2 (>= 0).
    """
    return math.pi**2 * eta_sigma_beta**2 * nominal_area * greenwood_tripp_F(2, lam)


def conjunction_friction(
    viscosity,
    sliding_speed,
    film,
    wetted_area,
    asperity_area,
    asperity_load,
    eyring_stress,
    boundary_coefficient,
    *,
    mode="smooth",
    speed_scale=1e-2,
    lam=None,
):
    """Viscous and boundary friction of a lubricated conjunction (seed eqs 8-10, Fig 6).

    Both forces are signed along `sliding_speed` U (the velocity of one surface relative to
    the other); the body moving with +U relative to its counterface feels -(viscous + boundary).

    mode="smooth" (default), odd and smooth in U:

        viscous  = tau0 asinh(eta U / (h tau0)) * max(A - A_a, 0)
        boundary = (tau0 A_a + varsigma W_a) tanh(U / speed_scale)

    The Eyring law tends to Newtonian shear eta U / h for eta U / h << tau0. The viscous
    shear acts on the area not in asperity contact, A - A_a: on the asperity tips the shear
    is the boundary term tau0 A_a, so counting A_a twice would double count it. A_a / A is
    below 2 % for lam > -1 with eta sigma beta = 0.04, so the choice is minor; the floor at 0
    is only reached for lam < -7 (non-physical interpenetration).
    The asperity terms vanish continuously as lam grows, through F_2 and F_{5/2}.

    mode="seed" reproduces the seed's Fig 6 flowchart with its hard switches:
    lam > 3: viscous = eta U A / h (Newtonian), boundary = 0; otherwise
    boundary = (tau0 A_a + varsigma W_a) sign(U) (eq 8), and viscous = eta U A / h if
    |eta U / h| <= tau0, else tau0 A sign(U) (eq 10 with the pressure slope gamma_s taken
    as 0: the shear stress saturates at the Eyring stress). It needs `lam`.

    Args:
        viscosity: dynamic viscosity eta, Pa s.
        sliding_speed: sliding speed U, m/s (signed).
        film: film thickness h, m (> 0; floor it before calling).
        wetted_area: lubricated (nominal) area A, m^2.
        asperity_area: asperity contact area A_a, m^2.
        asperity_load: asperity load W_a, N.
        eyring_stress: Eyring / limiting shear stress tau0, Pa.
        boundary_coefficient: pressure coefficient of boundary shear varsigma, -.
        mode: "smooth" or "seed" (static).
        speed_scale: speed over which boundary friction reverses in smooth mode, m/s.
        lam: film parameter h / sigma, -; used (and required) only by mode="seed".

    Returns:
        (viscous, boundary): friction forces, N, signed along U.
    """
    eta, u, h = viscosity, sliding_speed, film
    tau0, a, a_a, w_a = eyring_stress, wetted_area, asperity_area, asperity_load
    newton_stress = eta * u / h
    boundary_mag = tau0 * a_a + boundary_coefficient * w_a
    if mode == "smooth":
        viscous = tau0 * jnp.arcsinh(newton_stress / tau0) * jnp.maximum(a - a_a, 0.0)
        boundary = boundary_mag * jnp.tanh(u / speed_scale)
        return viscous, boundary
    if mode == "seed":
        if lam is None:
            raise ValueError("conjunction_friction(mode='seed') needs lam = film / roughness")
        full_film = lam > 3.0
        limited = jnp.abs(newton_stress) > tau0
        newtonian = newton_stress * a
        eyring = tau0 * jnp.sign(u) * a
        viscous = jnp.where(full_film | ~limited, newtonian, eyring)
        boundary = jnp.where(full_film, 0.0, boundary_mag * jnp.sign(u))
        return viscous, boundary
    raise ValueError(f"conjunction_friction: mode must be 'smooth' or 'seed', got {mode!r}")


def smooth_floor(h, floor):
    """Smooth lower bound: floor + floor * softplus((h - floor) / floor) [m].

    Equals h to within floor * exp(-(h - floor) / floor) above a few floors, never below floor.
    """
    return floor + floor * jnp.logaddexp(0.0, (h - floor) / floor)
