"""The options of `je.simulate` as objects: validation where they are built, the keyword
form of earlier releases (deprecated: it warns and runs the same program), and the
friction losses kept apart from the energy balance terms (`Result.energy`)."""

import math
import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.result import Losses

# The cheap model: rigid crank train with the ring film only, one transient cycle.
RING_ONLY = je.Model(secondary_motion=False, journal_motion=False, conjunctions=True)
OLD_RING_ONLY = dict(secondary_motion=False, journal_motion=False, conjunctions=True)


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: je.Rodas4(rtol=-1.0), "Rodas4.rtol=-1.0: allowed a finite number > 0"),
        (lambda: je.Rodas4(atol=math.inf), "Rodas4.atol=inf: allowed a finite number > 0"),
        (lambda: je.Kvaerno5(rtol="1e-6"), "Kvaerno5.rtol='1e-6': allowed a finite number > 0"),
        (lambda: je.Ros34PW2(max_steps=0), "Ros34PW2.max_steps=0: allowed an integer >= 1"),
        (lambda: je.Ros34PW2(jacobian_age=0), "Ros34PW2.jacobian_age=0: allowed an integer >= 1"),
        (lambda: je.Transient(cycles=0), "Transient.cycles=0: allowed an integer >= 1"),
        (lambda: je.Transient(cycles=1.5), "Transient.cycles=1.5: allowed an integer >= 1"),
        (
            lambda: je.Periodic(newton_tol=0.0),
            "Periodic.newton_tol=0.0: allowed None or a finite number > 0",
        ),
        (lambda: je.Periodic(max_newton=0), "Periodic.max_newton=0: allowed an integer >= 1"),
        (
            lambda: je.Periodic(warmup_cycles=-1),
            "Periodic.warmup_cycles=-1: allowed an integer >= 0",
        ),
        (lambda: je.Periodic(tangents="sensitivity"), "Periodic.tangents='sensitivity': allowed"),
        (
            lambda: je.SensitivityTangents(tol_ratio=True),
            "SensitivityTangents.tol_ratio=True: allowed None or a finite number > 0",
        ),
        (
            lambda: je.ForwardModeTangents(tol_ratio=-1.0),
            "ForwardModeTangents.tol_ratio=-1.0: allowed None or a finite number > 0",
        ),
        (lambda: je.Model(elastic=1), "Model.elastic=1: allowed True or False"),
        (
            lambda: je.CheckpointAdjoint(checkpoints=0),
            "CheckpointAdjoint.checkpoints=0: allowed None or an integer >= 1",
        ),
        (lambda: je.Output(n_save=0), "Output.n_save=0: allowed an integer >= 1"),
    ],
)
def test_each_option_names_its_field_and_range(build, message):
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        build()
    assert "\n" not in str(info.value)


def test_options_are_static_and_hashable():
    """Options select compiled programs: equal options are equal and hash alike (a jit
    cache key), and none of them has an array leaf (except a periodic run's start)."""
    assert je.Rodas4(rtol=1e-7) == je.Rodas4(rtol=1e-7)
    assert hash(je.Periodic()) == hash(je.Periodic())
    for option in (je.Periodic(), je.Transient(cycles=2), RING_ONLY, je.Ros34PW2(), je.Output()):
        assert jax.tree.leaves(option) == []
    assert jax.tree.leaves(je.Periodic(start=jnp.zeros(3)))[0].shape == (3,)


def test_wrong_family_and_both_forms_are_rejected(engine):
    with pytest.raises(ValueError, match=re.escape("solver=Output(): allowed Rodas4(...)")):
        je.simulate(engine, solver=je.Output())
    twice = "the same option given twice; give {}="
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match=twice.format("solver")):
        je.simulate(engine, solver=je.Rodas4(), rtol=1e-7)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match=twice.format("model")):
        je.simulate(engine, model=RING_ONLY, secondary_motion=False)
    with pytest.raises(ValueError, match=re.escape("give one (run=Transient(cycles=2))")):
        je.simulate(engine, run=je.Periodic(), cycles=2)
    with pytest.raises(TypeError, match="unexpected keyword argument 'rtl'"):
        je.simulate(engine, rtl=1e-6)


@pytest.fixture(scope="module")
def ring_cycle(engine):
    """One transient cycle of the ring-only model by the option objects."""
    return je.simulate(engine, run=je.Transient(cycles=1), model=RING_ONLY)


def test_old_keywords_warn_and_give_the_same_result(engine, ring_cycle):
    """The keyword form maps onto the same options, hence the same compiled program:
    bitwise the same result, with one DeprecationWarning naming the old keywords and
    what replaces them."""
    with pytest.warns(DeprecationWarning) as record:
        old = je.simulate(engine, cycles=1, rtol=1e-6, n_save=720, **OLD_RING_ONLY)
    assert len(record) == 1
    message = str(record[0].message)
    for words in ("rtol -> solver=", "n_save -> output=", "secondary_motion", "model="):
        assert words in message, message
    for name in ring_cycle.channels:
        np.testing.assert_array_equal(old.channels[name], ring_cycle.channels[name], name)
    for name in ring_cycle.losses:
        assert float(old.losses[name]) == float(ring_cycle.losses[name]), name
    assert old.energy.keys() == ring_cycle.energy.keys()


def test_cycles_keyword_is_silent(engine, ring_cycle):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = je.simulate(engine, cycles=1, model=RING_ONLY)
    assert float(again.losses["total"]) == float(ring_cycle.losses["total"])


def test_losses_hold_friction_and_energy_the_balance(ring_cycle):
    losses, energy = ring_cycle.losses, ring_cycle.energy
    assert set(losses) == {"ring", "total"}  # the ring-only model's one conjunction
    # summing the losses' entries is the friction and its total, nothing of the gas work
    np.testing.assert_allclose(sum(float(v) for v in losses.values()), 2 * float(losses["ring"]))
    assert {"gas_work", "load_work", "kinetic_energy_change", "potential_energy_change"} <= set(
        energy
    )
    assert not set(energy) & set(losses)
    for key in ("gas_work", "load_work"):
        assert key not in losses
        with pytest.warns(DeprecationWarning, match=f"Result.energy\\['{key}'\\]"):
            assert float(losses[key]) == float(energy[key])
        with pytest.warns(DeprecationWarning):
            assert float(losses.get(key)) == float(energy[key])
    assert losses.get("nothing", 1.0) == 1.0
    with pytest.raises(KeyError):
        losses["nothing"]


def test_losses_and_result_are_pytrees(ring_cycle):
    """`Losses` (a dict subclass) is a pytree of its entries and the energy terms it
    forwards, so jit and vmap return it; the Result's leaves hold each number once."""
    losses = Losses({"ring": jnp.ones(()), "total": jnp.ones(())}, {"gas_work": jnp.zeros(())})
    doubled = jax.jit(lambda x: jax.tree.map(lambda v: 2 * v, x))(losses)
    assert isinstance(doubled, Losses) and float(doubled["total"]) == 2.0
    with pytest.warns(DeprecationWarning):
        assert float(doubled["gas_work"]) == 0.0
    leaves = jax.tree.leaves(ring_cycle)
    n_numbers = len(ring_cycle.channels) + len(ring_cycle.friction) + len(ring_cycle.energy)
    assert len(leaves) == n_numbers + 1 + len(ring_cycle.stats)  # + ok


def test_orbit_start_size_old_form_warns(engine):
    model = je.Model(secondary_motion=False, journal_motion=False, conjunctions=False)
    assert je.orbit_start_size(engine, model) == 1  # the foundation model: the crank speed
    with pytest.warns(DeprecationWarning):
        old = je.orbit_start_size(
            engine, secondary_motion=False, journal_motion=False, conjunctions=False
        )
    assert old == 1
