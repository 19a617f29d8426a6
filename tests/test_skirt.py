"""Piston skirt film: the quadrature Reynolds solution against independent references."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import solve_banded

from jaxengine.design import presets
from jaxengine.physics.forces import SKIRT_GRID
from jaxengine.physics.tribology.skirt import (
    _cumulative_simpson,
    _simpson,
    skirt_pressure,
    skirt_side,
)

ETA = 0.01  # Pa s, a warm engine oil
# One compilation per grid size and skirt structure for the whole module.
_side = jax.jit(skirt_side, static_argnames=("n_grid",))


@pytest.fixture(scope="module")
def engine():
    return presets.ricardo_e6(calibrate=False)


def _with(skirt, **kw):
    fields = {f.name: getattr(skirt, f.name) for f in dataclasses.fields(skirt)}
    return type(skirt)(**{**fields, **kw})


def _fd_grid(skirt, side, x, t, n):
    """Geometry on a fine grid, with the same smooth floor as the code (0.05 sigma)."""
    length = float(skirt.length)
    z1 = float(skirt.top_above_pin) - length
    z = np.linspace(z1, z1 + length, n)
    zm, half = z1 + 0.5 * length, 0.5 * length

    def film(zz):
        hg = float(skirt.clearance) - side * (x + zz * t)
        hg = hg + float(skirt.barrel_height) * ((zz - zm) / half) ** 2
        fl = 0.05 * float(skirt.roughness)
        return fl + fl * np.logaddexp(0.0, (hg - fl) / fl)

    return z, film


def fd_reynolds(skirt, side, eta, vp, x, t, xd, td, n=8001, lcp=False):
    """Conservative finite differences of d/dz(h^3/(12 eta) p' - U h / 2) = dh/dt, p = 0 at
    both ends; with lcp=True, the Reynolds cavitation condition p >= 0 by a primal-dual
    active-set solve of the linear complementarity problem (exact for this M-matrix)."""
    z, film = _fd_grid(skirt, side, x, t, n)
    d = z[1] - z[0]
    hh = film(0.5 * (z[1:] + z[:-1]))
    a = hh**3 / (12.0 * eta)
    u = -vp
    ht = -side * (xd + z * td)
    m = n - 2
    # K p = g with K = -D(a D) (positive definite M-matrix).
    diag, off = (a[:-1] + a[1:]), -a[1:-1]
    g = -(d * d * ht[1:-1] + d * (u / 2.0) * (hh[1:] - hh[:-1]))
    banded = np.zeros((3, m))
    banded[0, 1:], banded[1], banded[2, :-1] = off, diag, off
    p_in = solve_banded((1, 1), banded, g)
    if lcp:
        free = np.ones(m, bool)
        for _ in range(200):
            idx = np.flatnonzero(free)
            # The free block of a tridiagonal matrix is tridiagonal, decoupled where a
            # constrained node sits between two free ones.
            link = np.where(np.diff(idx) == 1, off[idx[:-1]], 0.0)
            sub = np.zeros((3, idx.size))
            sub[0, 1:], sub[1], sub[2, :-1] = link, diag[idx], link
            p_in = np.zeros(m)
            p_in[idx] = solve_banded((1, 1), sub, g[idx])
            mult = diag * p_in - g
            mult[:-1] += off * p_in[1:]
            mult[1:] += off * p_in[:-1]
            new_free = (p_in - mult) > 0.0
            if np.array_equal(new_free, free):
                break
            free = new_free
        assert np.all(p_in >= -1e-9 * np.abs(p_in).max()), "LCP solve failed"
    p = np.zeros(n)
    p[1:-1] = p_in
    return z, p


def fd_loads(skirt, z, p):
    width = float(skirt.width)
    pp = np.maximum(p, 0.0)
    return width * np.trapezoid(pp, z), width * np.trapezoid(z * pp, z)


# (side, piston velocity, x_p, tilt, x_p', tilt') with minimum films of 10-50 um.
CASES = [
    (1.0, -5.0, 30e-6, 1e-3, 0.0, 0.0),  # pure wedge, thrust side
    (1.0, 8.0, 10e-6, -1e-3, 0.02, 1.5),  # wedge + closing squeeze
    (-1.0, 5.0, -25e-6, -1.2e-3, 0.01, -3.0),  # anti-thrust
    (1.0, 0.0, 20e-6, 5e-4, 0.03, 2.0),  # pure squeeze, closing
]


@pytest.mark.parametrize("barrel", [0.0, 10e-6])
@pytest.mark.parametrize("case", CASES)
def test_clipped_quadrature_matches_fd(engine, case, barrel):
    skirt = _with(engine.skirt, barrel_height=barrel)
    side, vp, x, t, xd, td = case
    res = _side(side, ETA, vp, x, t, xd, td, skirt, engine.surfaces, n_grid=64)
    z, p = fd_reynolds(skirt, side, ETA, vp, x, t, xd, td)
    load, moment = fd_loads(skirt, z, p)
    assert load > 10.0  # every case carries load: the comparison is not 0 = 0
    # 64 Simpson segments resolve a film whose peak width h_min / slope >= 1 mm to ~1e-3
    # (measured 1e-4..7e-4); the 8001-point FD reference is second order, ~1e-6.
    np.testing.assert_allclose(float(res.hydro_load), load, rtol=2e-3, err_msg=str(case))
    np.testing.assert_allclose(
        -side * float(res.moment),
        moment,
        rtol=5e-3,
        atol=2e-3 * load * float(skirt.length),
        err_msg=str(case),
    )
    np.testing.assert_allclose(float(res.force_x), -side * load, rtol=2e-3)


def test_clip_versus_reynolds_cavitation(engine):
    """Half-Sommerfeld clip vs the Reynolds (LCP) cavitation: report, and bound, the gap."""
    skirt = _with(engine.skirt, barrel_height=10e-6)
    side, vp, x, t, xd, td = 1.0, -5.0, 35e-6, 0.0, 0.0, 0.0  # convergent-divergent barrel
    z, p_clip = fd_reynolds(skirt, side, ETA, vp, x, t, xd, td)
    _, p_lcp = fd_reynolds(skirt, side, ETA, vp, x, t, xd, td, lcp=True)
    w_clip, _ = fd_loads(skirt, z, p_clip)
    w_lcp, _ = fd_loads(skirt, z, p_lcp)
    gap = w_lcp / w_clip - 1.0
    print(f"clip load {w_clip:.2f} N, Reynolds-cavitation load {w_lcp:.2f} N, gap {gap:+.3%}")
    # Measured +10.3 %: the clip ignores the flow continuity at rupture, which raises the
    # pressure (Reynolds load is always >= clipped load for this M-matrix problem).
    assert 0.0 < gap < 0.6
    res = _side(side, ETA, vp, x, t, xd, td, skirt, engine.surfaces)
    np.testing.assert_allclose(float(res.hydro_load), w_clip, rtol=2e-3)


def test_parallel_squeeze_closed_form(engine):
    """Parallel film h closing at h' < 0: p = 6 eta (-h') (z - z1)(z2 - z) / h^3,
    load = eta W L^3 (-h') / h^3 (any sliding speed: a parallel film has no wedge)."""
    skirt = engine.skirt
    h0, hdot = 20e-6, -0.01
    x = float(skirt.clearance) - h0
    for vp in (0.0, 7.0):
        res = _side(1.0, ETA, vp, x, 0.0, -hdot, 0.0, skirt, engine.surfaces)
        w, length = float(skirt.width), float(skirt.length)
        expected = ETA * w * length**3 * (-hdot) / h0**3
        # Simpson is exact for the quadratic pressure; the residue is the smooth clip's
        # 50 Pa at the two ends (~1e-5 of the 46 kPa peak).
        np.testing.assert_allclose(float(res.hydro_load), expected, rtol=1e-4)
        z1 = float(skirt.top_above_pin) - length
        moment = expected * (z1 + 0.5 * length)  # symmetric pressure: centre of the skirt
        np.testing.assert_allclose(float(res.moment), -moment, atol=1e-4 * expected * length)
        np.testing.assert_allclose(float(res.squeeze_velocity), hdot, rtol=1e-12)


def test_wedge_closed_form(engine):
    """Inclined slider (film converging in the direction of U, no squeeze):
    W / width = 6 eta U L^2 / (K^2 h_o^2) [ln(1 + K) - 2K / (2 + K)], K = h_i / h_o - 1."""
    skirt = engine.skirt
    length, c = float(skirt.length), float(skirt.clearance)
    z1, z2 = float(skirt.top_above_pin) - length, float(skirt.top_above_pin)
    h_in, h_out = 40e-6, 10e-6  # U > 0 (piston moving down) drags oil from z1 to z2
    t = (h_in - h_out) / length
    x = c - h_in - z1 * t
    vp = -6.0
    res = _side(1.0, ETA, vp, x, t, 0.0, 0.0, skirt, engine.surfaces, n_grid=128)
    k = h_in / h_out - 1.0
    expected = (
        6
        * ETA
        * (-vp)
        * length**2
        / (k**2 * h_out**2)
        * (np.log1p(k) - 2 * k / (2 + k))
        * float(skirt.width)
    )
    # 128 segments over a 4:1 film: measured 3e-5.
    np.testing.assert_allclose(float(res.hydro_load), expected, rtol=2e-4)
    # Reverse the sliding: the film diverges along U, all of it cavitates (only the
    # smooth clip's sub-newton residue stays).
    rev = _side(1.0, ETA, -vp, x, t, 0.0, 0.0, skirt, engine.surfaces)
    assert float(rev.hydro_load) < 1e-6 * expected
    del z2


def test_couette_friction_and_signs(engine):
    """Parallel film, pure sliding: friction = eta U W L / h on the piston along the liner's
    relative motion U = -v_p (the piston moving up feels friction down)."""
    skirt = engine.skirt
    h0 = 30e-6
    x = float(skirt.clearance) - h0
    vp = 4.0
    res = _side(1.0, ETA, vp, x, 0.0, 0.0, 0.0, skirt, engine.surfaces)
    expected = -ETA * vp * float(skirt.width) * float(skirt.length) / h0
    # eta U / h = 1.3 kPa << tau0 = 2 MPa: the Eyring correction is (x^2/6) ~ 1e-7.
    np.testing.assert_allclose(float(res.friction), expected, rtol=1e-6)
    np.testing.assert_allclose(float(res.power_loss), -expected * vp, rtol=1e-6)
    assert float(res.power_loss) > 0.0


def test_mirror_symmetry(engine):
    """Anti-thrust side with mirrored kinematics is the thrust side mirrored."""
    skirt = _with(engine.skirt, barrel_height=8e-6)
    kin = (3.0, 15e-6, 8e-4, -0.02, 1.0)
    a = _side(1.0, ETA, kin[0], *kin[1:3], *kin[3:], skirt, engine.surfaces)
    mirrored = (kin[0], -kin[1], -kin[2], -kin[3], -kin[4])
    b = _side(-1.0, ETA, *mirrored, skirt, engine.surfaces)
    for name, sign in (
        ("force_x", -1),
        ("moment", -1),
        ("hydro_load", 1),
        ("friction", 1),
        ("min_film", 1),
        ("squeeze_velocity", 1),
        ("power_loss", 1),
    ):
        np.testing.assert_allclose(
            float(getattr(b, name)),
            sign * float(getattr(a, name)),
            rtol=1e-12,
            atol=1e-300,
            err_msg=name,
        )


STATE = (1.0, ETA, 6.0, 25e-6, -8e-4, 0.015, 0.5)  # loaded: wedge + closing squeeze


def test_gradients_vs_fd(engine):
    """d(force_x, moment, friction)/d(eta, v_p, x_p, tilt, x_p', tilt'), both AD modes."""
    x0 = jnp.asarray(STATE[1:])

    def f(v):
        r = skirt_side(STATE[0], *v, engine.skirt, engine.surfaces)
        return jnp.stack([r.force_x, r.moment, r.friction])

    f_jit = jax.jit(f)
    rev = np.asarray(jax.jit(jax.jacrev(f))(x0))
    fwd = np.asarray(jax.jit(jax.jacfwd(f))(x0))
    steps = 1e-5 * np.abs(np.asarray(x0))  # relative step: truncation ~1e-10, round-off ~1e-11
    fd = np.stack(
        [
            (np.asarray(f_jit(x0.at[i].add(h))) - np.asarray(f_jit(x0.at[i].add(-h)))) / (2 * h)
            for i, h in enumerate(steps)
        ],
        axis=1,
    )
    scale = np.abs(np.asarray(f_jit(x0)))[:, None] / np.abs(np.asarray(x0))[None, :]
    assert np.all(np.abs(np.asarray(f_jit(x0))) > 0.1)  # a loaded, sheared state
    # 1e-6: FD truncation (1e-10 of the curvature scale) plus the sharp smooth clip near
    # the rupture point; the AD modes agree to round-off.
    err = np.abs(rev - fd) / (1e-6 * np.abs(fd) + 1e-7 * scale)
    assert np.all(err <= 1.0), (rev, fd)
    err_modes = np.abs(fwd - rev) / (1e-11 * np.abs(rev) + 1e-12 * scale)
    assert np.all(err_modes <= 1.0), (fwd, rev)


def test_closed_film_and_stationary_piston_are_finite(engine):
    skirt, surf = engine.skirt, engine.surfaces

    def total(x, vp):
        r = skirt_side(1.0, ETA, vp, x, 1e-3, -0.01, 1.0, skirt, surf)
        return r.force_x + r.moment + r.friction + r.squeeze_roll + r.friction_coefficient

    vg = jax.jit(jax.value_and_grad(total, argnums=(0, 1)))
    for x in (49e-6, 55e-6, 70e-6):  # film at the top edge closes, then interpenetrates
        for vp in (0.0, 5.0):
            val, grads = vg(x, vp)
            assert np.isfinite(float(val)) and all(np.isfinite(float(g)) for g in grads)
    closed = _side(1.0, ETA, 2.0, 58e-6, 0.0, 0.0, 0.0, skirt, surf)
    # 8 um interpenetration over the whole skirt: the asperities carry almost all the load.
    assert float(closed.asperity_load) > 100 * float(closed.hydro_load)


def test_vmap_over_1000_points(engine):
    n = 1000
    rng = np.random.default_rng(0)
    vp = rng.uniform(-12.0, 12.0, n)
    x = rng.uniform(-40e-6, 52e-6, n)
    t = rng.uniform(-1.5e-3, 1.5e-3, n)
    xd = rng.uniform(-0.05, 0.05, n)
    td = rng.uniform(-5.0, 5.0, n)
    side = np.where(rng.uniform(size=n) > 0.5, 1.0, -1.0)
    f = jax.jit(
        jax.vmap(
            lambda s, v, a, b, c, d: skirt_side(
                s, ETA, v, a, b, c, d, engine.skirt, engine.surfaces, n_grid=32
            )
        )
    )
    res = f(side, vp, x, t, xd, td)
    for name, val in res._asdict().items():
        assert np.all(np.isfinite(np.asarray(val))), name
    assert np.all(np.asarray(res.hydro_load) >= 0.0)
    assert np.all(np.asarray(res.asperity_load) >= 0.0)
    single = _side(
        side[7], ETA, vp[7], x[7], t[7], xd[7], td[7], engine.skirt, engine.surfaces, n_grid=32
    )
    # vmapped reductions may sum in another order: round-off only.
    np.testing.assert_allclose(float(res.force_x[7]), float(single.force_x), rtol=1e-9)


def test_pressure_profile_shape(engine):
    """Pressure is zero at both ends and the grid spans the skirt."""
    z, _, _, p, _ = skirt_pressure(*STATE, engine.skirt, n_grid=16)
    assert np.asarray(z).shape == (33,)
    np.testing.assert_allclose(float(z[0]), float(engine.skirt.top_above_pin - engine.skirt.length))
    np.testing.assert_allclose([float(p[0]), float(p[-1])], [0.0, 0.0], atol=1e-6)
    assert float(jnp.max(p)) > 1e4


def test_model_grid_is_converged_on_engine_states(engine):
    """The vector field's grid (model.SKIRT_GRID) against 2048 segments, both sides, at
    states spanning a coupled E6 cycle (piston speed to 11 m/s, lateral -13..32 um, tilt
    -14..24 urad, their rates): force and moment within 1e-5 of their peaks, friction
    (first order in the grid: the pressure clip is a step on the grid's scale) within 1e-3."""
    states = jnp.asarray(
        list(
            itertools.product(
                [-11.0, -4.0, 0.5, 6.0, 11.0],
                [-1.3e-5, 1.0e-5, 3.2e-5],
                [-1.4e-5, 2.4e-5],
                [-7e-3, 1.4e-2],
                [1.5e-2],
            )
        )
    )
    for side in (1.0, -1.0):
        out = []
        for n in (SKIRT_GRID, 2048):
            r = jax.vmap(
                lambda s, side=side, n=n: _side(side, ETA, *s, engine.skirt, engine.surfaces, n)
            )(states)
            out.append(np.stack([np.asarray(r.force_x), np.asarray(r.moment), r.friction]))
        coarse, fine = out
        error = np.abs(coarse - fine).max(axis=1) / np.abs(fine).max(axis=1)
        assert np.all(error < [1e-5, 1e-5, 1e-3]), (side, error)


def test_cumulative_rule_is_exact_for_low_degree_polynomials():
    """The cumulative rule on nodes + midpoints: Simpson at the nodes integrates cubics
    exactly, the half-segment rule at the midpoints quadratics; the total is Simpson's."""
    n, dz = 8, 0.25
    z = jnp.linspace(0.0, n * dz, 2 * n + 1)
    cubic = _cumulative_simpson(4.0 * z**3, dz)
    np.testing.assert_allclose(cubic[::2], z[::2] ** 4, rtol=1e-14, atol=1e-14)
    quadratic = _cumulative_simpson(3.0 * z**2 - 1.0, dz)
    np.testing.assert_allclose(quadratic, z**3 - z, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(_simpson(4.0 * z**3, dz), (n * dz) ** 4, rtol=1e-14)
