"""The optimiser itself on an analytic design problem with a known constrained optimum.

A stand-in pipeline maps the design vector to quantities by closed forms, so the
augmented Lagrangian, the line search, the bounds and the resume logic are tested
against the exact Karush-Kuhn-Tucker point in milliseconds, apart from any simulation.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxengine as je
from optim import objectives as obj
from optim.optimise import optimise, read_history
from optim.pipeline import Pipeline

NAMES = ["crank_offset", "ring_tension", "skirt_clearance"]
CRANK, RING, SKIRT = (je.DESIGN_PARAMS.index(n) for n in NAMES)


class AnalyticPipeline(Pipeline):
    """`optim.pipeline.Pipeline` with closed-form quantities instead of simulations.

    With a = crank offset [mm], b = ring tension / preset, c = skirt clearance / preset:
    loss_total = (a - 6)^2 + 5 (b - 1.2)^2 + 3 c + 1 [J], film_ratio_ring = 4 - a / 2.
    Under film_ratio_ring >= 2.5 and the default box (c >= 0.4) the optimum is a = 3
    (the film constraint active), b = 1.2 (interior), c = 0.4 (on its bound): 11.2 J.
    """

    def __init__(self, engine):
        super().__init__(engine)
        self._fn = jax.jit(self._quantities)
        self._jac = jax.jit(jax.jacrev(self._quantities))

    def _quantities(self, p):
        a = p[CRANK] / 1e-3
        b = p[RING] / self.p0[RING]
        c = p[SKIRT] / self.p0[SKIRT]
        return dict(
            loss_total=(a - 6.0) ** 2 + 5.0 * (b - 1.2) ** 2 + 3.0 * c + 1.0,
            film_ratio_ring=4.0 - 0.5 * a,
        )

    def values(self, p):
        self.evaluations += 1
        return {k: np.asarray(v) for k, v in self._fn(p).items()}, np.asarray(True)

    def jacobian(self, p, keys=None):
        self.evaluations += 1
        q = {k: np.asarray(v) for k, v in self._fn(p).items()}
        return q, {k: np.asarray(v) for k, v in self._jac(p).items()}, np.asarray(True)


SPEC = obj.Spec(film_limits={"ring": 2.5}, slap=False)


@pytest.fixture(scope="module")
def engine():
    return je.presets.ricardo_e6()


def _run(engine, **kw):
    kw = {**dict(steps=60, tol=1e-4, ctol=1e-4), **kw}
    return optimise(engine, NAMES, SPEC, pipeline=AnalyticPipeline(engine), **kw)


def test_quasi_newton_reaches_the_kkt_point(engine):
    res = _run(engine)
    assert res.stop == "converged", res.history[-1]
    x = res.x
    assert abs(x["crank_offset"] / 1e-3 - 3.0) < 1e-3
    assert abs(x["ring_tension"] / float(je.get_param(engine, "ring_tension")) - 1.2) < 1e-3
    skirt0 = float(je.get_param(engine, "skirt_clearance"))
    assert x["skirt_clearance"] == pytest.approx(0.4 * skirt0, rel=1e-12), "held on its bound"
    # feasible within ctol = 1e-4 of the film limit (2.5e-4 in h/sigma, 5e-4 mm in a)
    assert res.objective == pytest.approx(11.2, abs=4e-3)
    assert res.steps < 30
    assert res.history[-1]["simulations"] < 40


def test_every_step_lowers_the_augmented_lagrangian(engine):
    """Between multiplier updates each accepted step lowers L."""
    rows = _run(engine).history

    def multipliers(r):
        return [r[k] for k in r if k.startswith("lambda_")] + [r["mu"]]

    same = 0
    for a, b in zip(rows, rows[1:], strict=False):
        if multipliers(a) == multipliers(b):
            assert b["lagrangian"] <= a["lagrangian"], a["step"]
            same += 1
    assert same >= len(rows) // 2
    assert rows[-1]["simulations"] >= rows[-1]["gradients"] >= len(rows)


def test_adam_is_still_available_and_feasible(engine):
    res = _run(engine, method="adam", learning_rate=0.05, steps=80)
    assert res.feasible
    assert res.objective < 15.0


def test_resumes_exactly(engine, tmp_path):
    full = _run(engine, steps=12, out=tmp_path / "full")

    class Kill(Exception):
        pass

    def kill(k, row):
        if k == 4:
            raise Kill

    with pytest.raises(Kill):
        _run(engine, steps=12, out=tmp_path / "cut", callback=kill)
    assert len(read_history(tmp_path / "cut")) == 5
    resumed = _run(engine, steps=12, out=tmp_path / "cut", resume=True)
    assert read_history(tmp_path / "full") == read_history(tmp_path / "cut")
    assert resumed.x == full.x
    # asking for more steps continues a run that stopped on its step limit
    more = _run(engine, steps=16, out=tmp_path / "cut", resume=True)
    assert more.steps == 16


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(method="lbfgs"), ["method", "quasi-newton"]),
        (dict(learning_rate=2.0), ["learning_rate", "allowed"]),
        (dict(max_move=0.0), ["max_move", "allowed"]),
    ],
)
def test_bad_settings_one_line_error(engine, kw, words):
    with pytest.raises(je.ConfigError) as err:
        _run(engine, **kw)
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value)
