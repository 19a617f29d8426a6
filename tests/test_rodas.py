"""Rodas4 (jaxengine/rodas.py) against closed-form solutions: order of accuracy, dense
output, stiff decay (L-stability / stiff accuracy), the active-column Jacobian, and
derivatives through the solve against finite differences."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxengine.numerics.solvers import rosenbrock as rodas
from jaxengine.numerics.solvers.rodas4 import Rodas4
from jaxengine.numerics.solvers.ros34pw2 import Ros34PW2

jax.config.update("jax_enable_x64", True)


def _riccati(t, y, args):
    """y' = -2 t y^2 (y(0) = 1: y = 1 / (1 + t^2)); z' = -z + y, driven; w' = 0 unused."""
    return jnp.stack([-2 * t * y[0] ** 2, -y[1] + jnp.cos(t), 0.0 * y[2]])


def _riccati_exact(t):
    # z' = -z + cos t, z(0) = 0: z = (cos t + sin t - e^-t) / 2
    return np.array([1 / (1 + t**2), 0.5 * (np.cos(t) + np.sin(t) - np.exp(-t)), 1.0])


def _solve(field, y0, t1, *, dt=None, rtol=None, ts=None, solver=None, args=None):
    controller = (
        diffrax.ConstantStepSize()
        if rtol is None
        else diffrax.PIDController(rtol=rtol, atol=rtol, pcoeff=0.3, icoeff=0.4)
    )
    saveat = diffrax.SaveAt(t1=True) if ts is None else diffrax.SaveAt(ts=ts)
    return diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        solver or Rodas4(),
        t0=0.0,
        t1=t1,
        dt0=dt if dt is not None else 1e-3,
        y0=y0,
        args=args,
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=100_000,
    )


Y0 = jnp.array([1.0, 0.0, 1.0])


def test_fourth_order_on_a_nonlinear_nonautonomous_system():
    errors = []
    for n in (10, 20, 40, 80):
        y1 = _solve(_riccati, Y0, 2.0, dt=2.0 / n).ys[-1]
        errors.append(np.max(np.abs(np.asarray(y1) - _riccati_exact(2.0))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.7), orders
    assert errors[-1] < 1e-7


def test_dense_output_is_third_order_between_steps():
    ts = jnp.linspace(0.0, 2.0, 161)[1:-1]
    errors = []
    for n in (10, 20, 40):
        ys = _solve(_riccati, Y0, 2.0, dt=2.0 / n, ts=ts).ys
        exact = np.stack([_riccati_exact(float(t)) for t in ts])
        errors.append(np.max(np.abs(np.asarray(ys) - exact)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 2.8), orders


def _prothero_robinson(t, y, lam):
    """y' = lam (y - sin t) + cos t: y = sin t whatever the stiffness lam < 0."""
    return lam * (y - jnp.sin(t)) + jnp.cos(t)


def test_stiff_decay_with_steps_far_beyond_the_stiff_time_scale():
    # h |lam| = 1e5: an L-stable, stiffly accurate method tracks sin t; explicit ones blow up
    y1 = _solve(_prothero_robinson, jnp.array([1.0]), 2.0, dt=0.1, args=-1e6).ys[-1]
    assert abs(float(y1[0]) - np.sin(2.0)) < 1e-6


@pytest.mark.parametrize("lam", [-1.0, -1e4])
def test_adaptive_steps_meet_the_tolerance(lam):
    sol = _solve(_prothero_robinson, jnp.array([0.0]), 10.0, rtol=1e-8, args=lam)
    assert abs(float(sol.ys[-1][0]) - np.sin(10.0)) < 1e-8


def test_active_columns_give_the_full_jacobian_result():
    full = _solve(_riccati, Y0, 2.0, dt=0.1).ys[-1]
    active = _solve(_riccati, Y0, 2.0, dt=0.1, solver=Rodas4(active=(0, 1))).ys[-1]
    np.testing.assert_allclose(np.asarray(active), np.asarray(full), rtol=0, atol=1e-15)


def test_linearise_along_gives_jacobian_time_derivative_and_directional_derivatives():
    """`linearise_along` of a field with arguments against central differences in t, in
    each column of y, and along each of P directions (dy_p, dargs_p); the columns left
    out of `active` are zero, and without `along` it is `linearise`."""

    def field(t, y, args):
        lam, w = args
        return jnp.stack(
            [lam * y[0] ** 2 * jnp.sin(t) - y[1], jnp.exp(-w[0] * y[1]) + w[1] * t * y[0], 0 * y[2]]
        )

    t0, y0 = 0.7, jnp.array([0.4, -0.3, 2.0])
    args = (jnp.asarray(-1.3), jnp.array([0.8, 1.9]))
    dy = jnp.array([[0.3, -1.0, 0.5], [0.0, 0.2, 0.0]])
    dargs = (jnp.array([1.0, -0.5]), jnp.array([[0.1, 0.0], [-0.4, 2.0]]))
    f0, jac, f_t, directional = rodas.linearise_along(
        field, t0, y0, args, active=(0, 1), along=(dy, dargs)
    )
    h = 1e-6

    def central(dt, d_y, d_args):
        up = field(t0 + h * dt, y0 + h * d_y, jax.tree.map(lambda a, d: a + h * d, args, d_args))
        down = field(t0 - h * dt, y0 - h * d_y, jax.tree.map(lambda a, d: a - h * d, args, d_args))
        return (up - down) / (2 * h)

    no_args = jax.tree.map(jnp.zeros_like, args)
    np.testing.assert_allclose(f0, field(t0, y0, args), rtol=1e-15)
    np.testing.assert_allclose(f_t, central(1.0, 0 * y0, no_args), atol=1e-9)
    for j in (0, 1):
        np.testing.assert_allclose(jac[:, j], central(0.0, jnp.eye(3)[j], no_args), atol=1e-9)
    assert np.all(np.asarray(jac[:, 2]) == 0)
    for p in range(2):
        direction = central(0.0, dy[p], jax.tree.map(lambda d, p=p: d[p], dargs))
        np.testing.assert_allclose(directional[p], direction, atol=1e-9)
    plain = rodas.linearise(lambda t, y: field(t, y, args), t0, y0, active=(0, 1))
    for a, b in zip(plain, (f0, jac, f_t), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-15)


def assert_derivative_matches_finite_differences(solver, mode):
    """d y0(3) / d lam of y0' = lam y0^2 - y1, y1' = y0 - y1 / 2 through an adaptive
    solve at tolerance 1e-10, in reverse or forward mode, against a central difference."""

    def endpoint(lam):
        def field(t, y, a):
            return jnp.stack([lam * y[0] ** 2 - y[1], y[0] - 0.5 * y[1]])

        adjoint = (
            diffrax.RecursiveCheckpointAdjoint() if mode == "reverse" else diffrax.ForwardMode()
        )
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            solver,
            t0=0.0,
            t1=3.0,
            dt0=1e-2,
            y0=jnp.array([0.5, 0.2]),
            stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-10),
            adjoint=adjoint,
            max_steps=100_000,
        )
        return sol.ys[-1, 0]

    lam = -1.3
    derivative = jax.grad(endpoint)(lam) if mode == "reverse" else jax.jacfwd(endpoint)(lam)
    h = 1e-5
    fd = (endpoint(lam + h) - endpoint(lam - h)) / (2 * h)
    assert abs(float(derivative) / float(fd) - 1) < 1e-6


@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test_derivative_through_adaptive_solve_matches_finite_differences(mode):
    assert_derivative_matches_finite_differences(Rodas4(), mode)


def assert_vmapped_gradient_equals_single_gradients(solver):
    """Under vmap the members that finish first keep taking zero-length steps (masked);
    those must stay finite or their NaN reaches the batch's cotangents (0 * inf)."""
    ts = jnp.linspace(0.0, 2.0, 9)

    def loss(lam):
        ys = _solve(
            _prothero_robinson, jnp.array([1.0]), 2.0, rtol=1e-8, ts=ts, args=lam, solver=solver
        ).ys
        return jnp.sum(ys[:, 0] ** 2)

    lams = jnp.array([-1.0, -1e3])  # very different stiffness: different step counts
    batched = jax.vmap(jax.grad(loss))(lams)
    single = jnp.stack([jax.grad(loss)(lam) for lam in lams])
    assert np.all(np.isfinite(np.asarray(batched)))
    # the batched program is other machine code than the single one: its roundings, and so
    # the stiff member's steps at rtol 1e-8, may differ (its gradient moved by 4e-7 of
    # itself for Rodas4, 3e-8 for ROS34PW2, on one CPU); a leaked masked step is O(1)
    np.testing.assert_allclose(batched, single, rtol=1e-6)


def test_vmapped_gradient_with_members_of_different_step_counts_is_finite():
    assert_vmapped_gradient_equals_single_gradients(Rodas4())


@pytest.mark.parametrize("solver", [Rodas4(), Ros34PW2()], ids=["rodas4", "ros34pw2"])
def test_a_solve_traces_the_step_once(solver):
    traces = []

    def counted(t, y, args):
        traces.append(t)
        return _riccati(t, y, args)

    # diffrax's term check traces the field once, then the step twice: the step's second
    # trace is found in jit's cache (`rodas.traced_once`), so the Jacobian's and the
    # stages' traces are the only two more (five without it)
    y1 = jax.jit(lambda y0: _solve(counted, y0, 1.0, rtol=1e-6, solver=solver).ys[-1])(Y0)
    assert len(traces) == 3
    np.testing.assert_allclose(np.asarray(y1), _riccati_exact(1.0), rtol=1e-5)


def test_leading_block_factors_solve_the_whole_iteration_matrix():
    """I - hg J with J's trailing columns zero (the energy accumulators'): the factors of
    its leading block and the coupling rows solve the whole system, as a dense solve does,
    for one and several right-hand sides, under vmap (the XLA-loop factorisation), and
    their derivative in hg matches central differences."""
    rng = np.random.default_rng(3)
    n, k = 7, 5
    jac = np.zeros((n, n))
    jac[:, :k] = rng.standard_normal((n, k))
    jac = jnp.asarray(jac)
    b = jnp.asarray(rng.standard_normal((n, 3)))
    assert rodas.leading_size(tuple(range(k)), n) == k
    assert rodas.leading_size((0, 2, 3), n) == n  # not a leading block: the whole matrix
    assert rodas.leading_size(None, n) == n

    def blocked(hg, b):
        return rodas.lu_solve(rodas.iteration_matrix_lu(hg, jac, k), b)

    def dense(hg, b):
        return jnp.linalg.solve(jnp.eye(n) - hg * jac, b)

    np.testing.assert_allclose(blocked(0.3, b), dense(0.3, b), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(blocked(0.3, b[:, 0]), dense(0.3, b[:, 0]), rtol=1e-12, atol=1e-12)
    hgs = jnp.array([0.1, 0.3, 0.7])
    np.testing.assert_allclose(
        jax.vmap(blocked, in_axes=(0, None))(hgs, b[:, 0]),
        jax.vmap(dense, in_axes=(0, None))(hgs, b[:, 0]),
        rtol=1e-12,
        atol=1e-12,
    )

    def loss(hg):
        return jnp.sum(blocked(hg, b) ** 2)

    step = 1e-6
    central = (loss(0.3 + step) - loss(0.3 - step)) / (2 * step)
    np.testing.assert_allclose(jax.grad(loss)(0.3), central, rtol=1e-7)
