"""Forward sensitivities carried by ROS34PW2 (jaxengine.sensitivity)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from jaxengine.rosw import Ros34PW2
from jaxengine.sensitivity import live_outputs, solve_with_sensitivities, state_norm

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


def _sensitivities(rtol):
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
    the same controller gives the same numbers to rounding (same step sequence)."""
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
            stepsize_controller=diffrax.PIDController(
                rtol=rtol, atol=rtol, pcoeff=0.3, icoeff=0.4, norm=lambda e: state_norm((e,))
            ),
            max_steps=10_000,
            adjoint=diffrax.ForwardMode(),
        )
        return sol.ys[-1]

    reference = jax.jacfwd(final_state)(X)  # (n, 3)
    ys, dys, _ = _sensitivities(rtol)
    np.testing.assert_allclose(ys[-1], final_state(X), rtol=1e-12)
    np.testing.assert_allclose(dys[:, -1].T, reference, rtol=1e-10, atol=1e-14)


def test_live_outputs_finds_the_leaves_that_move():
    def f(x):
        return {"moves": 2.0 * x, "fixed": jnp.ones(3), "count": jnp.int32(4), "too": x + 1}

    assert live_outputs(f, jnp.asarray(1.0)) == (False, False, True, True)
