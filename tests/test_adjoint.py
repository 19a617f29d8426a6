"""The discrete adjoint of ROS34PW2 (`jaxengine.numerics.adjoint`) against reverse mode through
diffrax's loop and against central finite differences."""

import re

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.numerics import adjoint
from jaxengine.numerics.solvers import ros34pw2 as rosw

SPAN = 2.0
SAVE_TS = np.linspace(0.0, SPAN, 7)[:-1]


def field(t, y, args):
    """A stiff, non-autonomous, nonlinear test field (stiffness k ~ 50-500)."""
    k, w = args
    return jnp.array(
        [-k * (y[0] - jnp.cos(w * t)) + y[1], -y[1] * y[0] ** 2 + jnp.sin(t) - 10 * k * y[2], y[1]]
    )


def _loss(ys, y1):
    return jnp.sum(jnp.sin(ys) ** 2) + 3.0 * y1[0] + y1[1] - y1[2]


def loss_by_adjoint(y0, args, rtol):
    ctrl = diffrax.PIDController(rtol=rtol, atol=rtol)
    ys, y1, *_ = adjoint.solve_with_adjoint((y0, args), field, SPAN, SAVE_TS, ctrl, 20_000, None)
    return _loss(ys, y1)


def loss_by_diffrax(y0, args, rtol):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        rosw.Ros34PW2(frozen_jacobian=True),
        0.0,
        SPAN,
        1e-3,
        y0,
        args,
        saveat=diffrax.SaveAt(ts=SAVE_TS, t1=True),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol),
        max_steps=20_000,
    )
    return _loss(sol.ys[:-1], sol.ys[-1])


Y0 = jnp.array([1.0, 0.5, 0.1])
ARGS = (jnp.array(50.0), jnp.array(3.0))


@pytest.mark.parametrize("chunk", [3, 64])
def test_discrete_adjoint_equals_reverse_mode_through_diffrax(monkeypatch, chunk):
    """Same steps, same derivative (W, f_t, h held constant): equal to rounding, with the
    chunks (3: many, the last one padded; 64: one) and the save points' dense output."""
    monkeypatch.setattr(adjoint, "CHUNK", chunk)
    ours = jax.jit(jax.grad(loss_by_adjoint, argnums=(0, 1)), static_argnums=2)(Y0, ARGS, 1e-6)
    theirs = jax.jit(jax.grad(loss_by_diffrax, argnums=(0, 1)), static_argnums=2)(Y0, ARGS, 1e-6)
    assert loss_by_adjoint(Y0, ARGS, 1e-6) == pytest.approx(float(loss_by_diffrax(Y0, ARGS, 1e-6)))
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_discrete_adjoint_matches_central_differences():
    """At a tight tolerance the gradient is the exact one's: central differences of the
    loss w.r.t. the start state and both arguments (measured: within 1.2e-6)."""
    rtol = 1e-8
    grad_y0, (grad_k, grad_w) = jax.jit(
        jax.grad(loss_by_adjoint, argnums=(0, 1)), static_argnums=2
    )(Y0, ARGS, rtol)
    loss = jax.jit(loss_by_adjoint, static_argnums=2)

    def central(perturb, step):
        return (loss(*perturb(step), rtol) - loss(*perturb(-step), rtol)) / (2 * step)

    for i in range(3):
        e = jnp.zeros(3).at[i].set(1.0)
        fd = central(lambda s, e=e: (Y0 + s * e, ARGS), 1e-4)
        assert float(grad_y0[i]) == pytest.approx(float(fd), rel=1e-5)
    fd_k = central(lambda s: (Y0, (ARGS[0] + s, ARGS[1])), 1e-4)
    fd_w = central(lambda s: (Y0, (ARGS[0], ARGS[1] + s)), 1e-4)
    assert float(grad_k) == pytest.approx(float(fd_k), rel=1e-5)
    assert float(grad_w) == pytest.approx(float(fd_w), rel=1e-5)


def test_discrete_adjoint_is_rejected_for_other_solvers():
    engine = je.presets.ricardo_e6()
    discrete = "adjoint=DiscreteAdjoint(): allowed with solver=Ros34PW2(jacobian_age=1)"
    for solver in (je.Rodas4(), je.Ros34PW2(jacobian_age=2)):
        with pytest.raises(ValueError, match=re.escape(discrete)):
            je.simulate(engine, cycles=1, solver=solver, adjoint=je.DiscreteAdjoint())
    with pytest.raises(ValueError, match=re.escape(discrete)):  # periodic runs: implicit
        je.simulate(engine, solver=je.Ros34PW2(), adjoint=je.DiscreteAdjoint())
    with pytest.raises(ValueError, match="adjoint="):
        je.simulate(engine, cycles=1, solver="ros34pw2", adjoint="backsolve")


@pytest.mark.slow
def test_two_transient_cycles_by_discrete_adjoint(engine, foundation):
    """jax.grad of the mean speed of the second transient cycle of the foundation model:
    the adjoint runs back through both cycles (their link is `reset_energies`). Against
    the checkpointed reverse pass at rtol 1e-8 (their steps differ: the discrete
    adjoint's solve counts the crank angle from the cycle's start). Slow (~56 s on two
    cores); one cycle's adjoint against reverse mode and central differences is in the
    default run (above)."""
    settings = {**foundation, "cycles": 2, "solver": je.Ros34PW2(rtol=1e-8, atol=1e-8)}

    def mean_speed(x, how):
        e = je.with_params(engine, compression_ratio=x)
        result = je.simulate(e, adjoint=how, **settings)
        return jnp.mean(result.channels["speed"])

    ours = jax.grad(mean_speed)(8.5, je.DiscreteAdjoint())
    theirs = jax.grad(mean_speed)(8.5, je.CheckpointAdjoint())
    assert np.isfinite(float(ours)) and abs(float(ours)) > 0.0
    np.testing.assert_allclose(float(ours), float(theirs), rtol=1e-5)


@pytest.mark.slow
def test_engine_gradient_by_discrete_adjoint_matches_checkpointed_reverse_mode():
    """The coupled E6's one-cycle total friction: d/d crank offset by the discrete adjoint
    against diffrax's checkpointed reverse pass (both ROS34PW2 at rtol 1e-6; their crank
    angles differ by rounding, so their steps do too) and central differences."""
    engine = je.presets.ricardo_e6()

    def total(offset, how):
        eng = je.with_params(engine, crank_offset=offset)
        result = je.simulate(eng, cycles=1, solver=je.Ros34PW2(), adjoint=how, throw=False)
        return result.losses["total"]

    offset = je.get_param(engine, "crank_offset")
    discrete, checkpoint = je.DiscreteAdjoint(), je.CheckpointAdjoint()
    ours = jax.grad(lambda o: total(o, discrete))(offset)
    theirs = jax.grad(lambda o: total(o, checkpoint))(offset)
    step = 1e-4
    fd = (total(offset + step, discrete) - total(offset - step, discrete)) / (2 * step)
    assert float(ours) == pytest.approx(float(theirs), rel=2e-3)
    assert float(ours) == pytest.approx(float(fd), rel=2e-3)
