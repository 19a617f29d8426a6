"""In-cylinder gas pressure: single-zone polytropic + Wiebe model, or a measured trace.

The cycle crank angle ``theta`` [rad] is 0 at firing TDC; one four-stroke cycle is
``theta`` in ``[-2 pi, 2 pi)``: intake, compression, power, exhaust (see `kinematics`).

**Closed part**, ``theta`` in ``[IVC, EVO]``: the first law with a constant polytropic
index n standing in for gamma (heat loss folded into n),

    d(p V^n)/dtheta = (n - 1) V^(n-1) dQ/dtheta,
    Q = heat_release * x_b,  x_b = 1 - exp(-a u^(m+1)),  u = (theta - theta_s) / duration,

for ``u > 0`` (``x_b = 0`` before, ``theta_s = -ignition``), from ``p(IVC) = intake_pressure``.
It is integrated by cumulative Simpson quadrature (midpoint rule per grid interval, so
the cumulative sum needs no pairing) on the static table grid.

**Valve events** (assumed, A: the paper gives no valve timing): IVC = -180 deg and
EVO = +180 deg, the dead centres, so that the closed part is the textbook polytropic
cycle. The transitions lie outside the closed part, each a quintic (C^2) smooth step:
the intake pressure blends into the closed-part solution (continued polytropically)
over the ``IVC_WINDOW`` before IVC; blowdown blends the closed-part solution into the
exhaust pressure over the ``BLOWDOWN_WINDOW`` after EVO; exhaust turns to intake over
the ``EXCHANGE_WINDOW`` centred on the gas-exchange TDC (theta = +-360 deg). The
resulting p(theta) is C^2 (with Wiebe m >= 2) and 4 pi periodic.

**Evaluation**: `pressure_table` stores p and the analytic dp/dtheta at the nodes of a
uniform periodic grid; `cylinder_pressure` evaluates the cubic Hermite interpolant of
those, so the vector field that calls it is C^1 in theta. A measured trace
(`Combustion.measured_pressure`) replaces the model; its slopes are periodic central
differences. `load_pressure_trace` reads and resamples one (CSV or array).

Pressures in Pa, angles in rad, volumes in m^3, energies in J.
"""

from __future__ import annotations

import math
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..design.params import Combustion, Engine
from . import kinematics as kin

IVC = -math.pi
"""Intake valve closing, cycle angle [rad] (A: at BDC)."""
EVO = math.pi
"""Exhaust valve opening, cycle angle [rad] (A: at BDC)."""
IVC_WINDOW = math.radians(20.0)
"""Width of the intake -> closed blend, ending at IVC [rad] (A)."""
BLOWDOWN_WINDOW = math.radians(40.0)
"""Width of the blowdown, starting at EVO [rad] (A: typical blowdown duration)."""
EXCHANGE_WINDOW = math.radians(30.0)
"""Width of the exhaust -> intake change centred on gas-exchange TDC [rad] (A: overlap)."""
DEFAULT_POINTS = 2880
"""Default table size: 0.25 deg spacing (Hermite error 5e-10 of the peak, measured)."""


class PressureTable(eqx.Module):
    """Cylinder pressure and its slope at the nodes of a uniform periodic grid.

    Node k sits at theta_k = -2 pi + 4 pi k / N, k = 0..N-1.

    Attributes:
        p: pressure at the nodes, Pa, shape (N,).
        dp_dtheta: dp/dtheta at the nodes, Pa/rad, shape (N,).
    """

    p: jax.Array
    dp_dtheta: jax.Array

    @property
    def n_points(self) -> int:
        return self.p.shape[-1]

    @property
    def spacing(self) -> float:
        """Node spacing 4 pi / N [rad]."""
        return kin.CYCLE / self.n_points

    @property
    def theta(self) -> jax.Array:
        """Node angles [rad], shape (N,)."""
        return theta_grid(self.n_points)


def theta_grid(n_points: int) -> jax.Array:
    """Uniform periodic grid theta_k = -2 pi + 4 pi k / N over [-2 pi, 2 pi) [rad]."""
    return -0.5 * kin.CYCLE + kin.CYCLE * jnp.arange(n_points) / n_points


def smooth_step(t) -> tuple[jax.Array, jax.Array]:
    """Quintic smooth step S(t) = 6t^5 - 15t^4 + 10t^3 on [0, 1], 0 below, 1 above.

    C^2 across both ends. Returns (S, dS/dt).
    """
    t = jnp.clip(t, 0.0, 1.0)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t)), 30.0 * t**2 * (1.0 - t) ** 2


def _positive_power(u, k) -> jax.Array:
    """u^k for u > 0, else 0; the discarded branch is sanitised so d/dk stays finite."""
    pos = u > 0.0
    return jnp.where(pos, jnp.where(pos, u, 1.0) ** k, 0.0)


def heat_release_rate(theta, combustion: Combustion) -> jax.Array:
    """dQ/dtheta [J/rad] = Q a (m+1)/duration u^m exp(-a u^(m+1)) (0 before ignition)."""
    c = combustion
    u = (theta + c.ignition) / c.duration
    shape = c.wiebe_a * (c.wiebe_m + 1.0) / c.duration * _positive_power(u, c.wiebe_m)
    return c.heat_release * shape * jnp.exp(-c.wiebe_a * _positive_power(u, c.wiebe_m + 1.0))


def closed_pressure(engine: Engine, n_points: int) -> tuple[jax.Array, jax.Array]:
    """First-law pressure and dp/dtheta at the table nodes, as if the valves never opened.

    ``p V^n = p_ivc V_ivc^n + (n - 1) int_IVC^theta V^(n-1) dQ/dtheta``, the integral by
    cumulative Simpson (one midpoint per interval), and
    ``dp/dtheta = ((n - 1) dQ/dtheta - n p dV/dtheta) / V``. Used by the table only where
    the valves are closed or closing.
    """
    if n_points % 4:
        raise ValueError(f"n_points must be a multiple of 4 (IVC on a node), got {n_points}")
    geo, c = engine.geometry, engine.combustion
    n = c.polytropic_index
    h = kin.CYCLE / n_points
    fine = -0.5 * kin.CYCLE + 0.5 * h * jnp.arange(2 * n_points + 1)  # nodes and midpoints
    vol = kin.cylinder_volume(fine, geo, c.compression_ratio)
    f = vol ** (n - 1.0) * heat_release_rate(fine, c)
    segment = h / 6.0 * (f[:-2:2] + 4.0 * f[1::2] + f[2::2])
    cumulative = jnp.concatenate([jnp.zeros(1), jnp.cumsum(segment)[:-1]])
    i_ivc = n_points // 4
    v = vol[:-1:2]
    invariant = c.intake_pressure * v[i_ivc] ** n + (n - 1.0) * (cumulative - cumulative[i_ivc])
    p = invariant / v**n
    theta = fine[:-1:2]
    dv = kin.cylinder_volume_rate(theta, geo)
    dp = ((n - 1.0) * heat_release_rate(theta, c) - n * p * dv) / v
    return p, dp


def _open_pressure(theta, combustion: Combustion) -> tuple[jax.Array, jax.Array]:
    """Valve-open pressure: exhaust, then intake past the gas-exchange TDC [Pa, Pa/rad]."""
    past_exchange_tdc = jnp.where(theta > 0.0, theta - 2.0 * jnp.pi, theta + 2.0 * jnp.pi)
    s, ds = smooth_step((past_exchange_tdc + 0.5 * EXCHANGE_WINDOW) / EXCHANGE_WINDOW)
    jump = combustion.intake_pressure - combustion.exhaust_pressure
    return combustion.exhaust_pressure + jump * s, jump * ds / EXCHANGE_WINDOW


def _closed_weight(theta) -> tuple[jax.Array, jax.Array]:
    """Weight of the closed-part solution: 1 on [IVC, EVO], 0 with both valves' windows passed."""
    s_in, ds_in = smooth_step((theta - (IVC - IVC_WINDOW)) / IVC_WINDOW)
    s_bd, ds_bd = smooth_step((theta - EVO) / BLOWDOWN_WINDOW)
    weight = s_in * (1.0 - s_bd)
    return weight, ds_in / IVC_WINDOW * (1.0 - s_bd) - s_in * ds_bd / BLOWDOWN_WINDOW


@eqx.filter_jit
def model_pressure(engine: Engine, n_points: int = DEFAULT_POINTS) -> tuple[jax.Array, jax.Array]:
    """Single-zone model p and analytic dp/dtheta at the table nodes [Pa, Pa/rad].

    ``p = p_open + w (p_closed - p_open)`` with the closed-part weight w (smooth steps),
    ``dp/dtheta`` by the product rule.
    """
    theta = theta_grid(n_points)
    p_c, dp_c = closed_pressure(engine, n_points)
    p_o, dp_o = _open_pressure(theta, engine.combustion)
    w, dw = _closed_weight(theta)
    return p_o + w * (p_c - p_o), dp_o + w * (dp_c - dp_o) + dw * (p_c - p_o)


def periodic_slope(p) -> jax.Array:
    """Periodic central difference (p_{k+1} - p_{k-1}) / (2 h) over 4 pi [Pa/rad]."""
    h = kin.CYCLE / p.shape[-1]
    return (jnp.roll(p, -1, axis=-1) - jnp.roll(p, 1, axis=-1)) / (2.0 * h)


@eqx.filter_jit
def pressure_table(engine: Engine, n_points: int = DEFAULT_POINTS) -> PressureTable:
    """Pressure table of `engine`: its measured trace if it has one, else the Wiebe model.

    Args:
        engine: the engine; `combustion.measured_pressure` (Pa, N uniform points over
            [-360, 360) deg) takes precedence, with N from the trace.
        n_points: grid size of the model table (static; a multiple of 4).
    """
    measured = engine.combustion.measured_pressure
    if measured is not None:
        measured = jnp.asarray(measured, dtype=jnp.float64)
        return PressureTable(p=measured, dp_dtheta=periodic_slope(measured))
    p, dp = model_pressure(engine, n_points)
    return PressureTable(p=p, dp_dtheta=dp)


def _hermite(theta, table: PressureTable):
    """Interval data of the periodic Hermite interpolant at theta: (t, p0, p1, m0, m1)."""
    n, h = table.n_points, table.spacing
    s = (jnp.asarray(theta) + 2.0 * jnp.pi) / h
    k = jnp.floor(s)
    t = s - k
    k0 = jnp.mod(k, n).astype(jnp.int32)
    k1 = jnp.mod(k0 + 1, n)
    return t, table.p[k0], table.p[k1], h * table.dp_dtheta[k0], h * table.dp_dtheta[k1]


@jax.jit
def cylinder_pressure(theta, table: PressureTable) -> jax.Array:
    """Cylinder pressure [Pa] at any cycle angle theta [rad] (wrapped with period 4 pi).

    Cubic Hermite interpolation of the nodal p and dp/dtheta:
    ``p = (2t^3 - 3t^2 + 1) p_k + (t^3 - 2t^2 + t) h p'_k + (3t^2 - 2t^3) p_{k+1}
    + (t^3 - t^2) h p'_{k+1}``, t in [0, 1) the position inside interval k. C^1 in theta.
    """
    t, p0, p1, m0, m1 = _hermite(theta, table)
    t2, t3 = t * t, t * t * t
    return (
        (2 * t3 - 3 * t2 + 1) * p0
        + (t3 - 2 * t2 + t) * m0
        + (3 * t2 - 2 * t3) * p1
        + (t3 - t2) * m1
    )


@jax.jit
def cylinder_pressure_rate(theta, table: PressureTable) -> jax.Array:
    """dp/dtheta [Pa/rad] of the Hermite interpolant of `cylinder_pressure` (continuous)."""
    t, p0, p1, m0, m1 = _hermite(theta, table)
    t2 = t * t
    dp_dt = (6 * t2 - 6 * t) * (p0 - p1) + (3 * t2 - 4 * t + 1) * m0 + (3 * t2 - 2 * t) * m1
    return dp_dt / table.spacing


def pressure_at(theta, engine: Engine, n_points: int = DEFAULT_POINTS) -> jax.Array:
    """Convenience: `cylinder_pressure(theta, pressure_table(engine, n_points))` [Pa]."""
    return cylinder_pressure(theta, pressure_table(engine, n_points))


def cycle_work(table: PressureTable, geometry) -> jax.Array:
    """Closed integral of p dV over one cycle [J] for the interpolated pressure of `table`.

    Simpson per grid interval with the Hermite midpoint
    ``p_{k+1/2} = (p_k + p_{k+1})/2 + h (p'_k - p'_{k+1})/8`` and the exact dV/dtheta: it
    integrates the interpolant times dV/dtheta with O(h^5) error per interval.
    """
    n, h = table.n_points, table.spacing
    theta = theta_grid(n)
    p, dp = table.p, table.dp_dtheta
    p1, dp1 = jnp.roll(p, -1), jnp.roll(dp, -1)
    p_mid = 0.5 * (p + p1) + h * (dp - dp1) / 8.0
    dv = kin.cylinder_volume_rate(theta, geometry)
    dv1 = jnp.roll(dv, -1)
    dv_mid = kin.cylinder_volume_rate(theta + 0.5 * h, geometry)
    return jnp.sum(h / 6.0 * (p * dv + 4.0 * p_mid * dv_mid + p1 * dv1))


@eqx.filter_jit
def indicated_work(engine: Engine, n_points: int = DEFAULT_POINTS) -> jax.Array:
    """Gross indicated work per cycle [J]: the closed integral of p dV (see `cycle_work`).

    A constant crankcase pressure under the piston does no net work per cycle.
    """
    return cycle_work(pressure_table(engine, n_points), engine.geometry)


def _set_heat_release(engine: Engine, value) -> Engine:
    return eqx.tree_at(lambda e: e.combustion.heat_release, engine, value)


@eqx.filter_jit
def _solve_heat_release(engine: Engine, friction_work, n_points: int) -> jax.Array:
    target = kin.CYCLE * engine.operating.load_torque + friction_work

    def work_of(q):
        return indicated_work(_set_heat_release(engine, q), n_points)

    q = engine.combustion.heat_release

    # Newton steps with the exact dW/dQ by forward mode. W is affine in Q (the first-law
    # invariant is linear in Q and the open-part pressure does not depend on it), so the
    # first step is exact and the second only removes roundoff; differentiating the
    # unrolled steps then gives the implicit-function derivative exactly.
    def newton(_, q):
        work, slope = jax.jvp(work_of, (q,), (jnp.ones_like(q),))
        return q + (target - work) / slope

    return jax.lax.fori_loop(0, 2, newton, q)


def calibrate_heat_release(
    engine: Engine, friction_work=0.0, n_points: int = DEFAULT_POINTS
) -> Engine:
    """Engine with `combustion.heat_release` set so the steady brake torque is the load torque.

    Solves ``indicated_work(engine) = 4 pi load_torque + friction_work`` (4 pi rad per
    four-stroke cycle) by Newton's method with the slope from forward mode; the work is
    affine in the heat release, so one step is exact (two are taken) and the result is
    differentiable (jit, grad, vmap). Engines with a measured trace are returned unchanged.

    Args:
        engine: the engine; its current heat release is the initial guess.
        friction_work: friction energy per cycle the gas must also supply, J.
        n_points: table size used for the indicated work (static).
    """
    if engine.combustion.measured_pressure is not None:
        return engine
    friction_work = jnp.asarray(friction_work, dtype=jnp.float64)
    return _set_heat_release(engine, _solve_heat_release(engine, friction_work, n_points))


# ---------------------------------------------------------------- measured traces

_PRESSURE_UNITS = {"pressure_bar": 1e5, "pressure_pa": 1.0}


def _read_trace_csv(path) -> np.ndarray:
    """(angle deg, pressure Pa) rows of a `crank_angle_deg,pressure_bar|pressure_pa` CSV."""
    with open(path) as f:
        header = [h.strip().lower() for h in f.readline().split(",")]
    if len(header) != 2 or header[0] != "crank_angle_deg" or header[1] not in _PRESSURE_UNITS:
        raise ValueError(
            f"{path}: header must be 'crank_angle_deg,pressure_bar' (or pressure_pa), "
            f"got {','.join(header)!r}"
        )
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
    return data * np.array([1.0, _PRESSURE_UNITS[header[1]]])


def _periodic_hermite_resample(angle, p, target, period) -> np.ndarray:
    """Periodic cubic Hermite through (angle, p) with three-point parabolic slopes.

    Second-order slopes on any spacing, ``m_i = (h1 d0 + h0 d1) / (h0 + h1)``; the
    interpolant is C^1, local and third-order accurate.
    """
    a = np.concatenate([angle[-1:] - period, angle, angle[:1] + period])
    q = np.concatenate([p[-1:], p, p[:1]])
    d = np.diff(q) / np.diff(a)
    h = np.diff(a)
    m = (h[1:] * d[:-1] + h[:-1] * d[1:]) / (h[:-1] + h[1:])
    a, q = a[1:], q[1:]  # nodes 0..M-1 and the wrapped node M (= node 0 + period)
    m = np.concatenate([m, m[:1]])
    k = np.clip(np.searchsorted(a, target, side="right") - 1, 0, len(angle) - 1)
    dx = a[k + 1] - a[k]
    t = (target - a[k]) / dx
    t2, t3 = t * t, t * t * t
    return (
        (2 * t3 - 3 * t2 + 1) * q[k]
        + (t3 - 2 * t2 + t) * dx * m[k]
        + (3 * t2 - 2 * t3) * q[k + 1]
        + (t3 - t2) * dx * m[k + 1]
    )


def load_pressure_trace(source, n_points: int = DEFAULT_POINTS) -> jax.Array:
    """Measured cylinder pressure resampled for `Combustion.measured_pressure` [Pa].

    Args:
        source: a CSV path with header ``crank_angle_deg,pressure_bar`` (or
            ``pressure_pa``), crank angle 0 = firing TDC; or an array of shape (M, 2) of
            (crank angle deg, pressure Pa). Any spacing, any order; angles are wrapped
            into [-360, 360) (the trace is one 720 deg period), repeated angles averaged.
        n_points: size of the uniform output grid over [-360, 360) deg.

    Returns:
        Pressure [Pa], shape (n_points,), at theta_k = -360 + 720 k / n_points deg,
        by periodic cubic Hermite resampling (see `_periodic_hermite_resample`).

    Raises:
        ValueError: on a bad header or shape, fewer than 4 distinct angles, or
            non-finite / non-positive pressure.
    """
    if isinstance(source, str | os.PathLike):
        data = _read_trace_csv(source)
    else:
        data = np.asarray(source, dtype=np.float64)
        if data.ndim != 2 or data.shape[1] != 2:
            raise ValueError(f"pressure trace must have shape (M, 2), got {data.shape}")
    angle = np.mod(data[:, 0] + 360.0, 720.0) - 360.0
    p = data[:, 1]
    if not np.all(np.isfinite(data)) or np.any(p <= 0.0):
        raise ValueError("pressure trace must be finite with positive (absolute) pressure")
    angle, inverse, counts = np.unique(angle, return_inverse=True, return_counts=True)
    p = np.bincount(inverse, weights=p) / counts
    if len(angle) < 4:
        raise ValueError(f"pressure trace needs at least 4 distinct angles, got {len(angle)}")
    target = -360.0 + 720.0 * np.arange(n_points) / n_points
    return jnp.asarray(_periodic_hermite_resample(angle, p, target, 720.0))


def with_measured_pressure(engine: Engine, source, n_points: int = DEFAULT_POINTS) -> Engine:
    """Engine whose gas load is the measured trace `source` (see `load_pressure_trace`)."""
    trace = load_pressure_trace(source, n_points)
    return eqx.tree_at(
        lambda e: e.combustion.measured_pressure, engine, trace, is_leaf=lambda x: x is None
    )


def save_pressure_trace(path, table: PressureTable) -> None:
    """Write `table`'s nodal pressure as CSV ``crank_angle_deg,pressure_bar`` (0 = firing TDC)."""
    deg = np.degrees(np.asarray(table.theta))
    bar = np.asarray(table.p) / 1e5
    np.savetxt(
        path,
        np.column_stack([deg, bar]),
        delimiter=",",
        header="crank_angle_deg,pressure_bar",
        comments="",
        fmt="%.17g",
    )
