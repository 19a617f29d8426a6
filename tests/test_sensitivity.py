"""Forward sensitivities carried by ROS34PW2 (jaxengine.numerics.sensitivity)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from jaxengine.numerics.sensitivity import live_outputs, solve_with_sensitivities
from jaxengine.numerics.solvers.ros34pw2 import Ros34PW2

SPAN = 2.0
SAVE_TS = jnp.linspace(0.0, SPAN, 5, endpoint=False)


def relaxation(t, y, args):
    """A stiff linear test problem: y0' = -a y0, y1' = -k (y1 - sin(w t)) (k = 1e3)."""
    a, k, w = args["a"], args["k"], args["w"]
    return jnp.stack([-a * y[0], -k * (y[1] - jnp.sin(w * t))])


def build(x):
    """(start state, arguments) from the inputs x = (y0_0, a, w); k fixed."""
    return jnp.stack([x[0], 0.0]), {"a": x[1], "k": jnp.asarray(1e3), "w": x[2]}


X = jnp.array([1.5, 0.8, 3.0])


def _sensitivities(rtol, tangent_weight=1.0):
    return solve_with_sensitivities(
        relaxation,
        build,
        X,
        jnp.eye(3),
        span=SPAN,
        save_ts=SAVE_TS,
        controller=diffrax.PIDController(rtol=rtol, atol=rtol, pcoeff=0.3, icoeff=0.4),
        max_steps=10_000,
        active=None,
        tangent_weight=tangent_weight,
    )


def test_sensitivities_match_the_closed_form():
    """y0 = c e^{-a t}: d/dc = e^{-a t}, d/da = -t c e^{-a t}; y1 (k large) follows
    sin(w t) with the lag of a first-order filter, y1 = k (k sin - w cos) / (k^2 + w^2)
    + transient, whose w-derivative is checked by central differences of the closed form."""
    ys, dys, sol = _sensitivities(1e-9)
    assert sol.result == diffrax.RESULTS.successful
    t = np.append(np.asarray(SAVE_TS), SPAN)
    c, a, w, k = 1.5, 0.8, 3.0, 1e3

    def y1(t, w):
        steady = k * (k * np.sin(w * t) - w * np.cos(w * t)) / (k**2 + w**2)
        return steady + k * w / (k**2 + w**2) * np.exp(-k * t)

    np.testing.assert_allclose(ys[:, 0], c * np.exp(-a * t), rtol=1e-8)
    np.testing.assert_allclose(ys[:, 1], y1(t, w), atol=1e-9)
    np.testing.assert_allclose(dys[0, :, 0], np.exp(-a * t), rtol=1e-8)
    np.testing.assert_allclose(dys[1, :, 0], -t * c * np.exp(-a * t), rtol=1e-7, atol=1e-12)
    dw = (y1(t, w + 1e-6) - y1(t, w - 1e-6)) / 2e-6
    np.testing.assert_allclose(dys[2, :, 1], dw, atol=1e-7)
    np.testing.assert_allclose(dys[0, :, 1], 0.0, atol=1e-12)


def test_sensitivities_equal_forward_mode_through_ros34pw2():
    """The carried tangents are the derivative of ROS34PW2's own steps with the Jacobian
    held constant: `jax.jacfwd` through diffrax with `Ros34PW2(frozen_jacobian=True)` and
    the same controller gives the same numbers to rounding (same step sequence, the
    tangents' error left out of the step control)."""
    rtol = 1e-5

    def final_state(x):
        y0, args = build(x)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(relaxation),
            Ros34PW2(frozen_jacobian=True),
            t0=0.0,
            t1=SPAN,
            dt0=1e-3,
            y0=y0,
            args=args,
            saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol, pcoeff=0.3, icoeff=0.4),
            max_steps=10_000,
            adjoint=diffrax.ForwardMode(),
        )
        return sol.ys[-1]

    reference = jax.jacfwd(final_state)(X)  # (n, 3)
    ys, dys, _ = _sensitivities(rtol, tangent_weight=0.0)
    np.testing.assert_allclose(ys[-1], final_state(X), rtol=1e-12)
    np.testing.assert_allclose(dys[:, -1].T, reference, rtol=1e-10, atol=1e-14)


def test_tangent_error_control_keeps_the_tangents_of_a_state_below_atol():
    """y' = -k(t) y with k rising from 1 to 1e4 over ~0.1 around t = 1, from y0 = 1e-9
    (below atol): the state's error is always within tolerance, so watching y alone takes
    15 long steps through the rise, and the W-method's tangent (Jacobian from each step's
    start) comes out 13 off (measured) where the exact d y / d y0 = exp(-int k) is below 1.
    With the tangents' error controlled it is within 1e-5 (6e-6 measured, 132 steps)."""
    rise, at, width = 1e4, 1.0, 0.02

    def decay(t, y, args):
        return -(1.0 + args * jax.nn.sigmoid((t - at) / width)) * y

    def integral_of_k(t):
        log_sigmoid = np.logaddexp(0, (t - at) / width) - np.logaddexp(0, -at / width)
        return t + rise * width * log_sigmoid

    save_ts = jnp.linspace(0.0, 1.2, 13)
    t = np.append(np.asarray(save_ts), 1.3)

    def tangent_error(tangent_weight):
        _, dys, sol = solve_with_sensitivities(
            decay,
            lambda x: (x[:1], x[1]),
            jnp.array([1e-9, rise]),
            jnp.eye(2)[:1],
            span=1.3,
            save_ts=save_ts,
            controller=diffrax.PIDController(rtol=1e-6, atol=1e-6, pcoeff=0.3, icoeff=0.4),
            max_steps=100_000,
            active=None,
            tangent_weight=tangent_weight,
        )
        assert sol.result == diffrax.RESULTS.successful
        return np.max(np.abs(dys[0, :, 0] - np.exp(-integral_of_k(t))))

    assert tangent_error(1.0) < 1e-5
    assert tangent_error(0.0) > 1.0


def test_live_outputs_finds_the_leaves_that_move():
    def f(x):
        return {"moves": 2.0 * x, "fixed": jnp.ones(3), "count": jnp.int32(4), "too": x + 1}

    assert live_outputs(f, jnp.asarray(1.0)) == (False, False, True, True)
