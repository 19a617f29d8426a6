"""Single-zone gas model against the first-law ODE, quadrature, FD and round trips."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from jaxengine.design import presets
from jaxengine.design.params import with_params
from jaxengine.physics import gas
from jaxengine.physics import kinematics as kin

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def engine():
    return presets.ricardo_e6()  # calibrated: indicated work = 4 pi * 40 N m


@pytest.fixture(scope="module")
def table(engine):
    return gas.pressure_table(engine)


def volume_numpy(engine):
    """V(theta), dV/dtheta written out in NumPy from the mechanism (no kinematics calls)."""
    g, cr = engine.geometry, float(engine.combustion.compression_ratio)
    r, l = float(g.crank_radius), float(g.conrod_length)
    e = float(g.pin_offset - g.crank_offset)
    area = np.pi / 4 * float(g.bore) ** 2
    phi_t = -np.arcsin(e / (l + r))
    stroke = np.sqrt((l + r) ** 2 - e**2) - np.sqrt((l - r) ** 2 - e**2)
    v_c = area * stroke / (cr - 1)

    def v(theta):
        phi = theta + phi_t
        dx = e + r * np.sin(phi)
        y = r * np.cos(phi) + np.sqrt(l**2 - dx**2)
        return v_c + area * (np.sqrt((l + r) ** 2 - e**2) - y)

    def dv(theta):
        phi = theta + phi_t
        dx = e + r * np.sin(phi)
        return area * (r * np.sin(phi) + dx * r * np.cos(phi) / np.sqrt(l**2 - dx**2))

    return v, dv


def closed_nodes(n):
    """Node indices and angles inside the closed part [IVC, EVO]."""
    theta = np.asarray(gas.theta_grid(n))
    k = np.nonzero((theta >= gas.IVC - 1e-12) & (theta <= gas.EVO + 1e-12))[0]
    return k, theta[k]


def test_motored_is_polytropic(engine):
    motored = eqx.tree_at(lambda e: e.combustion.heat_release, engine, jnp.asarray(0.0))
    tab = gas.pressure_table(motored)
    c, n = motored.combustion, float(motored.combustion.polytropic_index)
    k, theta = closed_nodes(tab.n_points)
    pv = tab.p[k] * kin.cylinder_volume(theta, motored.geometry, c.compression_ratio) ** n
    pv_ivc = (
        c.intake_pressure * kin.cylinder_volume(gas.IVC, motored.geometry, c.compression_ratio) ** n
    )
    np.testing.assert_allclose(pv, pv_ivc, rtol=1e-10)  # exact law: only roundoff remains
    np.testing.assert_allclose(tab.p[tab.n_points // 4], c.intake_pressure, rtol=1e-14)


def wiebe_rate_numpy(theta, c):
    """dQ/dtheta written out in NumPy (independent of gas.heat_release_rate)."""
    a, m, dur = float(c.wiebe_a), float(c.wiebe_m), float(c.duration)
    u = np.maximum((theta + float(c.ignition)) / dur, 0.0)
    return float(c.heat_release) * a * (m + 1) / dur * u**m * np.exp(-a * u ** (m + 1))


def test_combustion_matches_first_law_ode(engine, table):
    c = engine.combustion
    n = float(c.polytropic_index)
    v, dv = volume_numpy(engine)

    def rhs(theta, p):
        return ((n - 1) * wiebe_rate_numpy(theta, c) - n * p * dv(theta)) / v(theta)

    k, theta = closed_nodes(table.n_points)
    sol = solve_ivp(
        rhs,
        (gas.IVC, gas.EVO),
        [float(c.intake_pressure)],
        method="DOP853",
        t_eval=theta,
        rtol=1e-12,
        atol=1e-6,  # atol in Pa: 1e-11 of the peak
    )
    assert sol.success
    # Simpson (O(h^4), h = 0.25 deg) against an ODE solved to 1e-12: measured 5e-11.
    np.testing.assert_allclose(table.p[k], sol.y[0], rtol=1e-9)
    dp = np.array([rhs(t, p) for t, p in zip(theta, sol.y[0], strict=True)])
    np.testing.assert_allclose(table.dp_dtheta[k], dp, atol=1e-8 * np.abs(dp).max())


def test_grid_convergence(engine):
    coarse, fine, finest = (np.asarray(gas.pressure_table(engine, n).p) for n in (1440, 2880, 5760))
    e1 = np.abs(coarse - fine[::2]).max()
    e2 = np.abs(fine - finest[::2]).max()
    # Simpson is 4th order: halving h must cut the change ~16x (measured 16.0).
    assert e2 < e1 / 12, (e1, e2)
    assert e2 < 1e-9 * finest.max()  # measured 2.8e-11 of the peak at 0.125 deg


def test_hermite_is_c1_periodic_and_matches_autodiff(table):
    h = table.spacing
    nodes = table.theta[::37]
    for f in (gas.cylinder_pressure, gas.cylinder_pressure_rate):
        left, right = f(nodes - 1e-10, table), f(nodes + 1e-10, table)
        scale = jnp.abs(f(table.theta, table)).max()
        # Continuous at nodes: a jump would show at O(1); the slope over 2e-10 rad is tiny.
        np.testing.assert_allclose(left, right, atol=1e-6 * scale)
    np.testing.assert_allclose(gas.cylinder_pressure(table.theta, table), table.p, rtol=1e-14)
    rng = np.random.default_rng(0)
    theta = rng.uniform(-2 * np.pi, 2 * np.pi, 200)
    for shift in (4 * np.pi, -8 * np.pi):
        # Periodic wrap; 1e-9 relative allows for the rounding of theta + 4 pi k.
        np.testing.assert_allclose(
            gas.cylinder_pressure(theta + shift, table),
            gas.cylinder_pressure(theta, table),
            rtol=1e-9,
        )
    rate = gas.cylinder_pressure_rate(theta, table)
    grad = jax.vmap(jax.grad(gas.cylinder_pressure), (0, None))(theta, table)
    np.testing.assert_allclose(grad, rate, rtol=1e-10, atol=1e-6)  # same polynomial: roundoff
    d = 1e-3 * h  # FD inside one interval: error ~ d^2 p''' of a cubic, far below 1e-6
    fd = (gas.cylinder_pressure(theta + d, table) - gas.cylinder_pressure(theta - d, table)) / (
        2 * d
    )
    np.testing.assert_allclose(fd, rate, atol=1e-6 * jnp.abs(table.dp_dtheta).max())
    # Across the wrap node theta = +-2 pi.
    np.testing.assert_allclose(
        gas.cylinder_pressure_rate(2 * np.pi - 1e-9, table),
        gas.cylinder_pressure_rate(-2 * np.pi + 1e-9, table),
        atol=1e-3,
    )


def test_nodal_slopes_are_consistent(engine):
    """A wrong nodal dp/dtheta makes Hermite O(h) wrong; right ones give O(h^4)."""
    coarse = gas.pressure_table(engine, 1440)
    exact = gas.pressure_table(engine, 5760)
    p_interp = gas.cylinder_pressure(exact.theta, coarse)
    err = jnp.abs(p_interp - exact.p).max() / exact.p.max()
    # 0.5 deg nodes: measured 7.8e-9 of the peak (16x less per halving). A nodal slope
    # off by 1e-4 of max|p'| (8.4e6 Pa/rad) adds ~0.15 h * 840 Pa ~ 2.4e-7 of the peak.
    assert err < 5e-8, err


def test_valve_events_and_levels(engine, table):
    c = engine.combustion
    at = lambda deg: gas.cylinder_pressure(deg * DEG, table)  # noqa: E731
    np.testing.assert_allclose(at(-180.0), c.intake_pressure, rtol=1e-14)
    np.testing.assert_allclose(at(-270.0), c.intake_pressure, rtol=1e-14)  # mid intake
    np.testing.assert_allclose(at(300.0), c.exhaust_pressure, rtol=1e-14)  # mid exhaust
    assert jnp.all(table.p > 0.5 * c.intake_pressure)


def test_calibration_hits_target(engine):
    target = 4 * np.pi * float(engine.operating.load_torque)
    np.testing.assert_allclose(gas.indicated_work(engine), target, rtol=1e-10)
    shifted = gas.calibrate_heat_release(engine, friction_work=60.0)
    np.testing.assert_allclose(gas.indicated_work(shifted), target + 60.0, rtol=1e-10)
    assert float(shifted.combustion.heat_release) > float(engine.combustion.heat_release)


def test_calibrated_peak_is_plausible(engine, table):
    theta = jnp.linspace(-30 * DEG, 60 * DEG, 9001)
    p = gas.cylinder_pressure(theta, table)
    i = int(jnp.argmax(p))
    peak_bar, peak_deg = float(p[i]) / 1e5, float(theta[i]) / DEG
    print(f"peak {peak_bar:.2f} bar at {peak_deg:.2f} deg ATDC")
    assert 40.0 < peak_bar < 70.0 and 10.0 < peak_deg < 20.0  # spark-ignition WOT range


def test_indicated_work_against_quad(engine, table):
    p, dp, h = np.asarray(table.p), np.asarray(table.dp_dtheta), table.spacing
    n = table.n_points

    def p_numpy(theta):  # Hermite interpolant written out again
        s = (theta + 2 * np.pi) / h
        k = int(np.floor(s)) % n
        t = s - np.floor(s)
        k1 = (k + 1) % n
        return (
            (2 * t**3 - 3 * t**2 + 1) * p[k]
            + (t**3 - 2 * t**2 + t) * h * dp[k]
            + (3 * t**2 - 2 * t**3) * p[k1]
            + (t**3 - t**2) * h * dp[k1]
        )

    _, dv = volume_numpy(engine)
    edges = np.linspace(-2 * np.pi, 2 * np.pi, 49)
    total = sum(
        quad(lambda t: p_numpy(t) * dv(t), a, b, limit=400, epsabs=1e-11, epsrel=1e-13)[0]
        for a, b in zip(edges[:-1], edges[1:], strict=True)
    )
    # Simpson per interval on the cubic x smooth integrand: O(h^5) each, ~1e-12 J overall.
    np.testing.assert_allclose(gas.indicated_work(engine), total, rtol=1e-9)


def test_measured_trace_round_trip(engine, table, tmp_path):
    path = tmp_path / "trace.csv"
    gas.save_pressure_trace(path, table)
    assert path.read_text().splitlines()[0] == "crank_angle_deg,pressure_bar"
    same = gas.with_measured_pressure(engine, path, table.n_points)
    np.testing.assert_allclose(same.combustion.measured_pressure, table.p, rtol=1e-14)
    assert gas.calibrate_heat_release(same) is same  # measured engines are left alone
    # Non-uniform, shuffled, in Pa, wrapped angles, resampled onto a finer grid.
    rng = np.random.default_rng(1)
    deg = np.sort(rng.uniform(-360, 360, 2000))
    deg = deg[np.concatenate([[True], np.diff(deg) > 0.05])]
    data = np.column_stack([deg + 720.0 * (deg < -300), gas.pressure_at(deg * DEG, engine)])
    rng.shuffle(data)
    measured = gas.with_measured_pressure(engine, data, 4000)
    theta = gas.theta_grid(4000)
    ref = gas.cylinder_pressure(theta, table)
    err = np.abs(np.asarray(measured.combustion.measured_pressure) - ref).max() / ref.max()
    assert err < 2e-4, err  # ~0.36 deg mean spacing, 3rd-order slopes: measured 2e-5
    w_meas, w_model = gas.indicated_work(measured), gas.indicated_work(engine)
    np.testing.assert_allclose(w_meas, w_model, rtol=1e-4)  # same error budget, integrated
    with pytest.raises(ValueError, match="header"):
        bad = tmp_path / "bad.csv"
        bad.write_text("angle,p\n0,1\n")
        gas.load_pressure_trace(bad)


def test_gradients_against_fd(engine):
    def work(cr, ec, m):
        e = with_params(engine, compression_ratio=cr, crank_offset=ec)
        m = jnp.asarray(m, dtype=jnp.float64)  # an array leaf: a float would be static in jit
        return gas.indicated_work(eqx.tree_at(lambda e: e.combustion.wiebe_m, e, m))

    x = (8.5, 6e-3, 2.0)
    grad = jax.jit(jax.grad(work, argnums=(0, 1, 2)))(*x)
    # Steps ~1e-5 .. 1e-3 of the values (wiebe_m checks the sanitised u^m at u <= 0).
    for i, h in enumerate((1e-4, 1e-5, 1e-5)):
        xp, xm = list(x), list(x)
        xp[i] += h
        xm[i] -= h
        fd = (work(*xp) - work(*xm)) / (2 * h)
        # FD truncation h^2 W'''/6 and roundoff 1e-13 W / h are both < 1e-7 relative.
        np.testing.assert_allclose(grad[i], fd, rtol=1e-6, err_msg=f"argument {i}")
    vmapped = jax.vmap(lambda ec: work(8.5, ec, 2.0))(jnp.array([0.0, 6e-3, 12e-3]))
    np.testing.assert_allclose(vmapped[1], work(*x), rtol=1e-13)  # batched = unbatched


def calibrated_heat(engine, ec):
    e = gas.calibrate_heat_release(with_params(engine, crank_offset=ec))
    return e.combustion.heat_release


def test_calibration_forward_derivative(engine):
    _, tangent = jax.jvp(lambda ec: calibrated_heat(engine, ec), (6e-3,), (1.0,))
    h = 1e-5  # m; FD errors as in test_gradients_against_fd
    fd = (calibrated_heat(engine, 6e-3 + h) - calibrated_heat(engine, 6e-3 - h)) / (2 * h)
    np.testing.assert_allclose(tangent, fd, rtol=1e-6)


@pytest.mark.slow
def test_calibration_reverse_derivative(engine):
    grad = jax.grad(lambda ec: calibrated_heat(engine, ec))(6e-3)
    h = 1e-5
    fd = (calibrated_heat(engine, 6e-3 + h) - calibrated_heat(engine, 6e-3 - h)) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6)  # as above; ~6 s of compile
