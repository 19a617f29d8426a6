"""`je.simulate` on the foundation model (rigid crank train, no tribological coupling).

Answers written down independently: the energy balance (first law of the mechanism),
the polytropic invariant p V^n of a motored cycle, the calibrated brake torque, the
dynamometer's closed-form mean speed, central finite differences of the gradient, and
vmap against separate calls. The session fixtures in conftest.py share one compile.
"""

import dataclasses
import json
import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.numerics.cycle import Numerics
from jaxengine.numerics.periodic import default_tangent_tol_ratio, tangent_numerics
from jaxengine.physics import kinematics
from jaxengine.physics.multibody import Mechanism

CYCLE = 4.0 * math.pi


def balance_residual(energy):
    """(gas work - load work - kinetic and potential energy change) / gas work."""
    lhs = energy["gas_work"] - energy["load_work"]
    rhs = energy["kinetic_energy_change"] + energy["potential_energy_change"]
    return float(abs(lhs - rhs) / energy["gas_work"])


def test_periodic_energy_balance(periodic):
    assert bool(periodic.ok), periodic.failure
    # Without friction the gas work goes into the load and the mechanism's energy. The
    # two sides are accumulated in the same ODE at rtol 1e-10 on a 500 J scale; what is
    # left is the closed-loop energy error of the solver (measured 1.5e-10). 1e-4 is the
    # specification (a missing inertia or gas-force term would show at >1e-2).
    assert balance_residual(periodic.energy) < 1e-4
    # On the periodic orbit the mechanism's energy returns: the change is the periodicity
    # residual times ~2 T ~ 3e4 J; the residual is at most the shooting tolerance 1e-9,
    # so < 1e-4 J (measured 1.1e-7 J at a residual of 3.9e-12).
    assert abs(float(periodic.energy["kinetic_energy_change"])) < 1e-4


def test_transient_energy_balance(transient2):
    assert bool(transient2.ok), transient2.failure
    # From rest the flywheel speeds up: the kinetic-energy change is a real term here
    # (~18 J). Same solver-error argument and specification as the periodic balance
    # (measured 1.2e-9).
    assert float(transient2.energy["kinetic_energy_change"]) > 1.0
    assert balance_residual(transient2.energy) < 1e-4


def test_motored_cycle_is_polytropic(engine, foundation):
    zero = jnp.zeros_like(engine.combustion.heat_release)
    motored = eqx.tree_at(lambda e: e.combustion.heat_release, engine, zero)
    result = je.simulate(motored, **foundation)
    assert bool(result.ok), result.failure
    theta_deg = np.asarray(result.channels["crank_angle"])
    closed = np.abs(theta_deg) <= 170.0  # IVC/EVO at -+180 deg; blends lie outside
    theta = np.radians(theta_deg[closed])
    c = engine.combustion
    volume = kinematics.cylinder_volume(theta, engine.geometry, c.compression_ratio)
    invariant = np.asarray(result.channels["gas_pressure"])[closed] * volume**c.polytropic_index
    # With no heat release the first law gives p V^n = p_IVC V_IVC^n exactly; the table's
    # cumulative Simpson sum adds zeros, the 2 deg output grid lands on table nodes where
    # the Hermite interpolant is exact. What remains is roundoff (measured ~1e-15):
    # 1e-6 is the specification.
    np.testing.assert_allclose(invariant, invariant[0], rtol=1e-6)
    np.testing.assert_allclose(
        invariant[0], c.intake_pressure * np.max(volume) ** c.polytropic_index, rtol=1e-2
    )  # ~p_IVC V_BDC^n (the grid stops 10 deg short of BDC: V within 1 %)
    # Motored, the cycle's net work is negative (pumping loop): the dynamometer drives.
    assert float(result.energy["gas_work"]) < 0


def test_steady_brake_torque(engine, periodic):
    torque = float(periodic.energy["load_work"]) / CYCLE
    # The preset's heat release is calibrated so the table's p dV integral is 4 pi x
    # 40 N m; the simulation integrates the same gas force through the dynamics. They
    # differ by quadrature (Simpson on 0.25 deg vs the ODE, measured 1e-8 relative) and
    # the periodicity residual. 1e-3 is the specification.
    np.testing.assert_allclose(torque, float(engine.operating.load_torque), rtol=1e-3)


def test_dynamometer_mean_speed(engine, periodic):
    """Closed form: load work = 4 pi T_load + k_gov (integral of omega - omega_set) dphi,
    and the channel mean over the uniform crank-angle grid is that integral / 4 pi."""
    op = engine.operating
    mean = float(jnp.mean(periodic.channels["speed"]))
    expected = op.speed + (periodic.energy["load_work"] - CYCLE * op.load_torque) / (
        CYCLE * op.governor_gain
    )
    # The grid mean of a smooth periodic function is spectrally accurate (engine orders
    # < 90 fully resolved on 360 points); the load work is the ODE's accumulator, good to
    # ~1e-8 of 500 J at rtol 1e-10, which 1 / (4 pi k) turns into ~3e-10 of the speed
    # (measured 3.2e-10). 5e-9 leaves a 15x margin and still sees a 1e-6 J error in the
    # closed form's ingredients.
    np.testing.assert_allclose(mean, float(expected), rtol=5e-9)


def _mean_speed(engine, foundation):
    def f(x):
        e = je.with_params(engine, crank_offset=x[0], compression_ratio=x[1])
        return jnp.mean(je.simulate(e, **foundation).channels["speed"])

    return f


_GRADIENT_POINT = jnp.array([6e-3, 8.5])  # 6 mm: at 0 the offset derivative vanishes
_GRADIENT_STEPS = np.array([5e-3, 0.1])


@pytest.fixture(scope="module")
def mean_speed_differences(engine, foundation):
    """Fourth-order central differences of the periodic mean speed w.r.t. crank offset and
    compression ratio, f' = (8 (f(h) - f(-h)) - (f(2h) - f(-2h))) / 12h, error ~ 1.5 delta / h
    + h^4 f^(5) / 30 with delta the solver noise of f (its step sequence changes with the
    parameter). At rtol 1e-10 delta ~ 5e-8 rad/s: the gas-work quadrature error ~1e-5 J
    passed through the governor (1 / (4 pi k) = 0.01 rad/s/J). The mean speed is
    insensitive to the crank offset (0.46 rad/s/m), so that noise alone is 3e-5 of the
    derivative at h = 5 mm (measured 2.7e-5). So they are solved by Kvaerno5 at rtol = atol
    = 1e-12 (delta ~100x smaller, the method is 5th order): noise ~3e-7, truncation (length
    scale l + r = 0.3 m) ~1e-8. Compression ratio: f' = 0.19 rad/s, h = 0.1, noise ~1e-8
    and truncation ~1e-7 relative."""
    reference = _mean_speed(engine, {**foundation, "solver": je.Kvaerno5(rtol=1e-12, atol=1e-12)})
    out = []
    for i, h in enumerate(_GRADIENT_STEPS):
        d = np.zeros(2)
        d[i] = h
        v = {k: float(reference(_GRADIENT_POINT + k * d)) for k in (-2, -1, 1, 2)}
        out.append((8 * (v[1] - v[-1]) - (v[2] - v[-2])) / (12 * h))
    return np.array(out)


# Kvaerno5, with which the tolerance below was set. Rodas4 (the default): the offset
# derivative, whose relative sensitivity is only 1.5e-5, agreed to 1.3e-4 (5e-5 with
# newton_tol 1e-11), on a one-cycle transient to 9e-7: not tested here. ROS34PW2 takes its
# derivative with the Jacobian held constant (a W-method of the variational equation).
@pytest.mark.slow
@pytest.mark.parametrize(
    "solver", [je.Kvaerno5(rtol=1e-10, atol=1e-10), je.Ros34PW2(rtol=1e-10, atol=1e-10)]
)
def test_gradient_matches_finite_differences(engine, foundation, mean_speed_differences, solver):
    """d(cycle-mean speed)/d(crank_offset, compression_ratio) of the periodic orbit.

    The heat release is not recalibrated by `with_params`, so both parameters change the
    gas work and, through the governor, the mean speed (the closed form above).
    """
    settings = {**foundation, "solver": solver}
    grad = np.asarray(jax.grad(_mean_speed(engine, settings))(_GRADIENT_POINT))  # rtol 1e-10
    # 1e-5: the specification; measured (Kvaerno5) 4.5e-7 (offset) and 3.6e-8 (compression
    # ratio), the AD gradient's own rtol-1e-10 discretisation error included.
    for i in range(2):
        np.testing.assert_allclose(
            grad[i], mean_speed_differences[i], rtol=1e-5, err_msg=f"parameter {i}"
        )


@pytest.mark.slow
def test_vmap_equals_separate_calls(engine, foundation):
    # Batched and single solves are not bitwise equal: batched kernels round differently,
    # and the discrete decisions downstream (Newton iterations inside each implicit stage,
    # whose tolerance is the controller's; step accept/reject; the shooting Newton) turn
    # that roundoff into differences of the order of the solver tolerance. At the
    # fixtures' rtol 1e-10 they were measured at up to 1e-8 (speed) and 5.5e-9 (gas
    # work); at rtol = atol = 1e-12 (the reference settings of the gradient test, whose
    # compile this reuses) at most 3.4e-10. 1e-9 is the specification.
    settings = {**foundation, "solver": je.Rodas4(rtol=1e-12, atol=1e-12)}
    offsets = jnp.linspace(0.0, 12e-3, 8)

    def run(x):
        r = je.simulate(je.with_params(engine, crank_offset=x), **settings)
        return r.energy["gas_work"], r.energy["load_work"], r.channels["speed"]

    batched = jax.vmap(run)(offsets)
    for k, x in enumerate(offsets):
        single = run(x)
        for name, b, s in zip(("gas_work", "load_work", "speed"), batched, single, strict=True):
            np.testing.assert_allclose(b[k], s, rtol=1e-9, err_msg=f"{name} at {float(x)}")


def test_save_writes_channels_and_summary(periodic, tmp_path):
    periodic.save(str(tmp_path / "out"))
    with np.load(tmp_path / "out" / "result.npz") as data:
        assert set(data.files) == set(periodic.channels)
        for name, value in periodic.channels.items():
            np.testing.assert_array_equal(data[name], np.asarray(value), err_msg=name)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert set(summary["losses_J"]) == set(periodic.losses)
    for name, value in periodic.losses.items():
        assert summary["losses_J"][name] == float(value), name  # JSON keeps float64 exactly
    assert set(summary["energy_J"]) == set(periodic.energy)
    for name, value in periodic.energy.items():
        assert summary["energy_J"][name] == float(value), name
    assert summary["ok"] is True


def test_solver_failure(engine, foundation):
    # a cycle needs ~200 steps
    settings = {**foundation, "solver": je.Rodas4(rtol=1e-10, atol=1e-10, max_steps=5)}
    with pytest.raises(je.SimulationError, match=r"crank angle -?\d+\.\d"):
        je.simulate(engine, cycles=1, **settings)
    result = je.simulate(engine, cycles=1, throw=False, **settings)
    assert not bool(result.ok)
    assert re.search(r"crank angle", result.failure)
    # the diagnosis names the state that changes fastest there and what it belongs to
    assert "fastest state there: phi_rate of the crank rotation" in result.failure


def test_solvers_agree(engine, foundation, periodic):
    """Rodas4 (the default) and Kvaerno5 + Newton integrate the same periodic orbit: the
    cycle's work to 1e-7 (measured 1.7e-8 at rtol 1e-10; Rodas4's gas work is within
    2e-11 of the calibrated 4 pi x load torque, Kvaerno5's within 1.7e-8)."""
    kvaerno = je.simulate(engine, **{**foundation, "solver": je.Kvaerno5(rtol=1e-10, atol=1e-10)})
    assert bool(kvaerno.ok), kvaerno.failure
    for key in ("gas_work", "load_work"):
        rodas = float(periodic.energy[key])
        assert abs(float(kvaerno.energy[key]) / rodas - 1) < 1e-7, key
    np.testing.assert_allclose(
        kvaerno.channels["speed"], periodic.channels["speed"], rtol=1e-7, atol=0
    )


def test_rosenbrock_w_agrees(engine, foundation, periodic):
    """ROS34PW2 (Rosenbrock-W, order 3, its Jacobian kept two steps) and Rodas4 integrate
    the same periodic orbit."""
    solver = je.Ros34PW2(rtol=1e-10, atol=1e-10, jacobian_age=2)
    w = je.simulate(engine, **{**foundation, "solver": solver})
    assert bool(w.ok), w.failure
    for key in ("gas_work", "load_work"):
        assert abs(float(w.energy[key]) / float(periodic.energy[key]) - 1) < 1e-7, key
    np.testing.assert_allclose(w.channels["speed"], periodic.channels["speed"], rtol=1e-7)


def test_bad_jacobian_age_is_rejected(engine):
    with pytest.raises(ValueError, match="Ros34PW2.jacobian_age=0: allowed an integer >= 1"):
        je.Ros34PW2(jacobian_age=0)
    with pytest.raises(ValueError, match="jacobian_age=2: only solver='ros34pw2'"):
        je.simulate(engine, jacobian_age=2)


def test_bad_checkpoints_are_rejected():
    with pytest.raises(ValueError, match="checkpoints=0: allowed None or an integer >= 1"):
        je.CheckpointAdjoint(checkpoints=0)


def test_bad_tangent_pass_is_rejected(engine):
    with pytest.raises(ValueError, match="tangent_pass='reverse': allowed"):
        je.simulate(engine, tangent_pass="reverse")


def test_periodic_gradient_by_either_tangent_pass(engine, foundation):
    """The periodic orbit's gradient with its tangents carried by `jaxengine.numerics.sensitivity`
    (the default: ROS34PW2 steps, their error controlled) and by `jax.jvp` through the
    primal solver (Rodas4, its tangents at 1e-2 of the tolerance): two discretisations
    of the same derivative, the first with its tangents held to rtol / TANGENT_WEIGHT =
    1e-5 (2.6e-5 apart measured)."""
    settings = {**foundation, "solver": je.Rodas4(rtol=1e-7, atol=1e-7)}

    def mean_speed(x, tangents):
        e = je.with_params(engine, crank_offset=x[0], compression_ratio=x[1])
        result = je.simulate(e, run=je.Periodic(tangents=tangents), **settings)
        return jnp.mean(result.channels["speed"])

    carried = jax.grad(mean_speed)(_GRADIENT_POINT, je.SensitivityTangents())
    through = jax.grad(mean_speed)(_GRADIENT_POINT, je.ForwardModeTangents())
    assert np.all(np.isfinite(carried)) and np.all(np.abs(carried) > 0.0)
    np.testing.assert_allclose(carried, through, rtol=1e-4)


@pytest.mark.parametrize("ratio", [0.0, -1.0, float("inf"), "3", True])
def test_bad_tangent_tol_ratio_is_rejected(ratio):
    for kind in (je.SensitivityTangents, je.ForwardModeTangents):
        with pytest.raises(ValueError, match=r"\.tol_ratio=.*: allowed None or a finite"):
            kind(tol_ratio=ratio)


def test_tangent_tol_ratio_sets_the_tangent_pass_tolerance(engine, foundation):
    """`SensitivityTangents.tol_ratio` reaches the periodic gradient's tangent pass: 10x its default
    tolerance moves the slopes (a different step sequence) but not past 1e-3 of them."""

    def mean_speed(x, ratio):
        e = je.with_params(engine, crank_offset=x[0], compression_ratio=x[1])
        tangents = je.SensitivityTangents(tol_ratio=ratio)
        result = je.simulate(e, run=je.Periodic(tangents=tangents), **foundation)
        return jnp.mean(result.channels["speed"])

    default = jax.grad(mean_speed)(_GRADIENT_POINT, None)
    looser = jax.grad(mean_speed)(_GRADIENT_POINT, 10.0)
    assert not np.array_equal(default, looser)
    np.testing.assert_allclose(looser, default, rtol=1e-3)


@pytest.mark.parametrize(
    "mechanism, tangent_pass, ratio",
    [
        (dict(), None, 1.0),
        (dict(crank_modes=6), None, 3.0),
        (dict(elastic_rod=True, rod_modes=2), "sensitivity", 3.0),
        (dict(crank_modes=6), "forward_mode", 1e-2),
    ],
)
def test_default_tangent_tol_ratio(mechanism, tangent_pass, ratio):
    """The tangent pass's default tolerance ratio: 1 for the "sensitivity" pass, 3 with an
    elastic body, 1e-2 for "forward_mode"; an explicit ratio overrides it."""
    mech = Mechanism(**mechanism)
    numerics = Numerics(rtol=1e-6, atol=1e-8, tangent_pass=tangent_pass)
    assert default_tangent_tol_ratio(numerics, mech) == ratio
    tight = tangent_numerics(numerics, mech)
    assert (tight.rtol, tight.atol) == pytest.approx((1e-6 * ratio, max(1e-8 * ratio, 1e-12)))
    explicit = dataclasses.replace(numerics, tangent_tol_ratio=10.0)
    assert tangent_numerics(explicit, mech).rtol == pytest.approx(1e-5)


def _loops_outside_solves(jaxpr) -> int:
    """While loops of a jaxpr that are not inside a `diffeqsolve` (sub-jaxprs included)."""
    count = 0
    for eqn in jaxpr.eqns:
        if eqn.params.get("name") == "diffeqsolve":
            continue
        count += eqn.primitive.name == "while"
        for param in eqn.params.values():
            for sub in param if isinstance(param, (list, tuple)) else [param]:
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    count += _loops_outside_solves(inner)
    return count


def test_periodic_gradient_does_not_differentiate_the_orbit_search(engine, foundation):
    """`jax.grad` of a periodic run: the orbit search (Broyden's loop) runs in its own
    program on stop_gradient(engine), the one a forward run compiles, and the
    differentiated `periodic_cycle` holds the tangent pass (an ODE solve) but no search
    loop of its own (`periodic.implicit_orbit`)."""

    def mean_speed(x):
        e = je.with_params(engine, crank_offset=x[0], compression_ratio=x[1])
        return jnp.mean(je.simulate(e, **foundation).channels["speed"])

    jaxpr = jax.make_jaxpr(jax.grad(mean_speed))(_GRADIENT_POINT).jaxpr
    programs = [e for e in jaxpr.eqns if "name" in e.params]
    names = [e.params["name"] for e in programs]
    assert names.count("orbit_search") == 1
    cycles = [e.params["jaxpr"].jaxpr for e in programs if e.params["name"] == "periodic_cycle"]
    assert cycles and all(_loops_outside_solves(j) == 0 for j in cycles)
    search = programs[names.index("orbit_search")].params["jaxpr"].jaxpr
    assert _loops_outside_solves(search) >= 1  # the count sees Broyden's loop


def test_reverse_gradient_does_not_depend_on_checkpoints(engine, foundation):
    """jax.grad through a transient cycle (120 + 20 steps at rtol 1e-6): with 8 stored states
    most steps are recomputed several times, with the default (199) each once; same
    gradient."""
    settings = {**foundation, "solver": je.Rodas4(rtol=1e-6, atol=1e-6), "cycles": 1}

    def mean_speed(x, checkpoints):
        e = je.with_params(engine, compression_ratio=x)
        adjoint = je.CheckpointAdjoint(checkpoints=checkpoints)
        result = je.simulate(e, adjoint=adjoint, **settings)
        return jnp.mean(result.channels["speed"])

    few = jax.grad(mean_speed)(8.5, 8)
    default = jax.grad(mean_speed)(8.5, None)
    assert np.isfinite(float(default)) and abs(float(default)) > 0.0
    # two programs: their recomputed steps may round differently (1.3e-9 apart on one CPU)
    np.testing.assert_allclose(float(few), float(default), rtol=1e-7)


def test_unknown_solver_is_rejected(engine, foundation):
    with pytest.raises(ValueError, match="solver='euler': allowed"):
        je.simulate(engine, solver="euler")
    with pytest.raises(ValueError, match="solver=3: allowed Rodas4"):
        je.simulate(engine, **{**foundation, "solver": 3})


def test_zero_cycles_is_rejected(engine, foundation):
    with pytest.raises(ValueError, match="Transient.cycles=0: allowed an integer >= 1"):
        je.simulate(engine, cycles=0, **foundation)


def test_prescribed_speed_drive(engine, foundation):
    """Prescribed speed: omega stays at the set speed exactly and the drive absorbs the gas
    work (no kinetic energy change over the cycle), with a torque that fluctuates."""
    model = je.Model(
        secondary_motion=False, journal_motion=False, conjunctions=False, prescribed_speed=True
    )
    result = je.simulate(engine, cycles=1, **{**foundation, "model": model})
    speed = result.channels["speed"]
    # omega is a state with zero derivative: exact up to round-off
    np.testing.assert_allclose(speed, engine.operating.speed, rtol=1e-13)
    energy = result.energy
    balance = energy["gas_work"] - energy["load_work"] - energy["kinetic_energy_change"]
    # energy integrals at rtol 1e-10 on the scaled state (energy scale 4 pi x 40 N m)
    assert abs(float(balance)) < 1e-6 * float(energy["gas_work"])
    assert abs(float(energy["kinetic_energy_change"])) < 1e-9


def _iterations(result):
    return int(result.stats["periodic_iterations"])


def test_start_from_its_own_orbit_takes_one_cycle(engine, foundation, periodic):
    """A periodic run started from its own orbit (`Periodic(start=)` a Result) evaluates F there
    once, finds it below the shooting tolerance and keeps that cycle: the same orbit."""
    again = je.simulate(engine, run=je.Periodic(start=periodic), **foundation)
    assert bool(again.ok), again.failure
    assert _iterations(again) == 1 < _iterations(periodic)
    np.testing.assert_allclose(again.orbit_start, periodic.orbit_start, rtol=1e-9)
    np.testing.assert_allclose(again.channels["speed"], periodic.channels["speed"], rtol=1e-9)
    assert periodic.orbit_start.shape == (1,)  # the foundation model's z: the crank speed


def test_start_from_a_nearby_design(engine, foundation, periodic):
    """From the preset's orbit the search for a design with 5 % more load torque skips the
    warm-up cycle and needs fewer cycles than from rest; both orbits meet the shooting
    tolerance (newton_tol 1e-8 on the scaled state here), so the speeds agree to ~1e-8."""
    design = je.with_params(engine, load_torque=1.05 * float(engine.operating.load_torque))
    cold = je.simulate(design, **foundation)
    warm = je.simulate(design, run=je.Periodic(start=periodic.orbit_start), **foundation)
    assert bool(warm.ok), warm.failure
    assert _iterations(warm) < _iterations(cold)
    np.testing.assert_allclose(warm.channels["speed"], cold.channels["speed"], rtol=1e-7)
    np.testing.assert_allclose(warm.energy["load_work"], cold.energy["load_work"], rtol=1e-7)


def test_non_finite_start_searches_from_rest(engine, foundation, periodic):
    """A NaN start (what a failed run leaves) is a search from rest: the same cycles and
    orbit as no start, from the one program that also serves warm starts."""
    cold = je.simulate(engine, run=je.Periodic(start=jnp.full((1,), jnp.nan)), **foundation)
    assert _iterations(cold) == _iterations(periodic)
    np.testing.assert_allclose(cold.channels["speed"], periodic.channels["speed"], rtol=1e-12)


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(run=je.Periodic(start=jnp.zeros(3))), "shape (3,); allowed (1,)"),
        (dict(run=je.Periodic(start=jnp.zeros(1)), cycles=2), "give one"),
    ],
)
def test_bad_start_is_rejected(engine, foundation, kw, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        je.simulate(engine, **{**foundation, **kw})


def test_transient_result_is_no_start(engine, foundation, transient2):
    assert transient2.orbit_start is None
    with pytest.raises(ValueError, match="start: a Result of a transient run"):
        je.simulate(engine, run=je.Periodic(start=transient2), **foundation)


def test_gradient_and_vmap_with_a_start(engine, foundation, periodic):
    """The periodic gradient from a warm start is the implicit-function derivative at the
    orbit it finds: equal to the cold one to the orbits' difference (~1e-8); under vmap a
    traced start, NaN for one member, gives each member's separate call."""

    def mean_speed(x, start):
        e = je.with_params(engine, crank_offset=x[0], compression_ratio=x[1])
        return jnp.mean(
            je.simulate(e, run=je.Periodic(start=start), **foundation).channels["speed"]
        )

    cold = jax.grad(mean_speed)(_GRADIENT_POINT, None)
    warm = jax.grad(mean_speed)(_GRADIENT_POINT, periodic.orbit_start)
    np.testing.assert_allclose(warm, cold, rtol=1e-6)

    starts = jnp.stack([periodic.orbit_start, jnp.full((1,), jnp.nan)])
    batched = jax.vmap(mean_speed, in_axes=(None, 0))(_GRADIENT_POINT, starts)
    for k in range(2):
        np.testing.assert_allclose(batched[k], mean_speed(_GRADIENT_POINT, starts[k]), rtol=1e-9)
