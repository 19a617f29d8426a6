"""Tests of the main-bearing laws (jaxengine/tribology/journal.py).

References independent of the code: the seed's eqs 3-5 (corrected c^2), a brute-force 2D
quadrature of max(p, 0) on a dense grid, central finite differences in float64.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import simpson

import jaxengine  # noqa: F401  (float64)
from jaxengine.physics.tribology import journal as jb

ETA, OMEGA, R, L, C = 0.01, 188.5, 0.025, 0.02, 30e-6
SIGMA, E_PRIME, ESB, SOB = 0.5e-6, 1.4e11, 0.04, 0.001


def _bearing(ex, ey, vx, vy, clearance=C, omega=OMEGA):
    return jb.journal_bearing(ETA, omega, R, L, clearance, ex, ey, vx, vy, SIGMA, E_PRIME, ESB, SOB)


def test_pure_rotation_matches_seed_eqs_3_to_5():
    eps = np.array([0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99, 0.999])
    u_j = OMEGA * R
    radial, tangential = jb.short_bearing_force(ETA, OMEGA, R, L, C, eps)
    w_x = u_j * ETA * L**3 / C**2 * eps**2 / (1 - eps**2) ** 2  # eq 4 with c^2
    w_z = u_j * ETA * L**3 / (4 * C**2) * math.pi * eps / (1 - eps**2) ** 1.5  # eq 3
    petrov = 2 * math.pi * ETA * u_j * R * L / (C * np.sqrt(1 - eps**2))  # eq 5
    # 1e-10: closed forms on both sides; at eps = 0.999 the 1/s^5 antiderivative loses ~1e-13.
    np.testing.assert_allclose(radial, w_x, rtol=1e-10)
    np.testing.assert_allclose(tangential, w_z, rtol=1e-10)
    np.testing.assert_allclose(jb.petrov_friction(ETA, OMEGA, R, L, C, eps), petrov, rtol=1e-10)


def _brute_force(eps, epsdot, phidot, n_alpha=400_001, n_y=41):
    alpha = np.linspace(0.0, 2 * np.pi, n_alpha)
    y = np.linspace(-L / 2, L / 2, n_y)
    g = eps * (OMEGA - 2 * phidot) * np.sin(alpha) - 2 * epsdot * np.cos(alpha)
    p = 3 * ETA / (C**2 * (1 + eps * np.cos(alpha)) ** 3)[:, None] * (L**2 / 4 - y**2) * g[:, None]
    p = np.maximum(p, 0.0)
    py = simpson(p, x=y, axis=1)  # the y-profile is a parabola: Simpson is exact in y
    f_e = R * np.trapezoid(py * np.cos(alpha), alpha)
    f_t = R * np.trapezoid(py * np.sin(alpha), alpha)
    return -f_e, f_t


CASES = [
    (0.5, 0.0, 0.0),  # pure rotation
    (0.5, 50.0, 0.0),  # closing squeeze + rotation
    (0.3, -80.0, 30.0),  # separating, forward whirl
    (0.6, 100.0, OMEGA / 2),  # pure closing squeeze: arc [pi/2, 3pi/2]
    (0.4, -100.0, OMEGA / 2),  # pure separating squeeze: arc around alpha = 0
    (0.7, 0.0, 150.0),  # whirl faster than omega/2: arc [pi, 2pi]
    (0.8, 20.0, -50.0),  # reverse whirl
    (0.05, 500.0, 10.0),  # near-centred, squeeze dominated
]


@pytest.mark.parametrize("eps,epsdot,phidot", CASES)
def test_squeeze_and_whirl_match_brute_force(eps, epsdot, phidot):
    radial, tangential = jb.short_bearing_force(ETA, OMEGA, R, L, C, eps, epsdot, phidot)
    ref = _brute_force(eps, epsdot, phidot)
    scale = np.hypot(*ref)
    # 1e-4: the trapezoid rule on the kinked max(p, 0) with 4e5 nodes is good to ~1e-8.
    np.testing.assert_allclose([radial, tangential], ref, rtol=0, atol=1e-4 * scale)


def _central(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("eps,epsdot,phidot", CASES[:7])
def test_force_gradients_match_finite_differences(eps, epsdot, phidot):
    for idx in (0, 1):

        def f(e, ed, pd, idx=idx):
            return jb.short_bearing_force(ETA, OMEGA, R, L, C, e, ed, pd)[idx]

        grads = jax.grad(f, argnums=(0, 1, 2))(eps, epsdot, phidot)
        fd = (
            _central(lambda x: f(x, epsdot, phidot), eps, 1e-6),
            _central(lambda x: f(eps, x, phidot), epsdot, 1e-4),
            _central(lambda x: f(eps, epsdot, x), phidot, 1e-4),
        )
        scale = abs(f(eps, epsdot, phidot)) + 1.0
        # FD truncation ~h^2 f''' and rounding ~1e-16 f / h: both below 1e-6 of the scale.
        np.testing.assert_allclose(grads, fd, rtol=1e-6, atol=1e-6 * scale / 1e-3)


FIELDS = ("force_x", "force_y", "friction_torque", "power_loss", "asperity_load", "min_film")


@pytest.mark.parametrize(
    "state",
    [
        (12e-6, -20e-6, 3e-3, -5e-3),  # generic, eps = 0.78
        (0.0, -28.5e-6, 1e-3, 2e-3),  # mixed band, h_min = 1.5 um = 3 sigma
        (0.0, 0.0, 0.0, 0.0),  # centred and still
    ],
)
def test_cartesian_gradients_match_finite_differences(state):
    ex, ey, vx, vy = state

    def out(x, vy_, c, name):
        return getattr(_bearing(x, ey, vx, vy_, clearance=c), name)

    for name in FIELDS:
        g = jax.grad(out, argnums=(0, 1, 2))(ex, vy, C, name)
        assert np.all(np.isfinite(g)), name
        fd = (
            _central(lambda x, n=name: out(x, vy, C, n), ex, 1e-13),
            _central(lambda x, n=name: out(ex, x, C, n), vy, 1e-6),
            _central(lambda x, n=name: out(ex, vy, x, n), C, 1e-11),
        )
        scale = np.abs(fd).max() + 1e-30
        # 1e-6 of the largest component; the ex step (1e-13 m) is well below the 3e-11 m centre
        # regularisation so that e = 0 is resolved; truncation (h / 3e-11)^2 ~ 1e-5, rounding ~1e-16 F / 1e-13.
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * scale, err_msg=name)


def test_centred_moving_journal_is_finite_and_exact():
    # At e = 0 with v != 0 half-Sommerfeld has a cone of order eps |v| in e (the loaded arc
    # flips with the direction of e), so d F / d e does not exist there: ask for finite
    # gradients, and for the exact centred limit F = -pi K v / c (full film of a centred,
    # translating journal: linear in v) to the 1e-6 regularisation.
    v = (4e-3, -2e-3)
    res = _bearing(0.0, 0.0, *v)
    k = ETA * R * L**3 / (2 * C**2)
    np.testing.assert_allclose(
        [res.force_x, res.force_y], -math.pi * k * np.array(v) / C, rtol=1e-5
    )
    jac = jax.jacrev(lambda x: jnp.stack(_bearing(x[0], x[1], x[2], x[3])))(
        jnp.array([0.0, 0.0, *v])
    )
    assert np.all(np.isfinite(jac))
    # the velocity derivative is the centred squeeze damping -pi K / c
    np.testing.assert_allclose(jac[0, 2], -math.pi * k / C, rtol=1e-5)


@pytest.mark.parametrize("eps", [0.999, 0.99999, 1.0, 1.01])
def test_near_contact_values_and_gradients_are_finite(eps):
    vals = jb.short_bearing_force(ETA, OMEGA, R, L, C, eps, 5.0, 10.0)
    grads = jax.jacfwd(
        lambda e: jnp.stack(jb.short_bearing_force(ETA, OMEGA, R, L, C, e, 5.0, 10.0))
    )(eps)
    assert np.all(np.isfinite(vals)) and np.all(np.isfinite(grads))
    res = _bearing(0.0, -eps * C, 1e-3, -2e-3)
    jac = jax.jacrev(lambda x: jnp.stack(_bearing(0.0, x, 1e-3, -2e-3)))(-eps * C)
    assert all(np.all(np.isfinite(v)) for v in res) and np.all(np.isfinite(jac))
    # beyond eps = 1 the asperities carry the load and keep growing with penetration
    assert res.asperity_load > 0


def test_asperity_load_grows_past_contact():
    loads = [_bearing(0.0, -e * C, 0.0, 0.0).asperity_load for e in (0.9, 0.97, 1.0, 1.01)]
    assert np.all(np.diff(loads) > 0)


def test_vmap_equals_loop():
    key = jax.random.PRNGKey(0)
    k1, k2 = jax.random.split(key)
    e = jax.random.uniform(k1, (1000, 2), minval=-0.7 * C, maxval=0.7 * C)
    v = jax.random.normal(k2, (1000, 2)) * 3e-3
    batched = jax.jit(jax.vmap(_bearing))(e[:, 0], e[:, 1], v[:, 0], v[:, 1])
    single = jax.jit(_bearing)
    for i in range(0, 1000, 50):
        one = single(e[i, 0], e[i, 1], v[i, 0], v[i, 1])
        for a, b in zip(batched, one, strict=True):
            # same arithmetic per element: agreement to rounding
            np.testing.assert_allclose(a[i], b, rtol=1e-12, atol=1e-300)
