"""Objectives and constraints as functions of `problem.quantities` (pure, differentiable).

An objective is friction energy per cycle [J] or FMEP [Pa] of one conjunction, of a sum of
conjunctions, or `total`, averaged with weights over a duty cycle of operating points
(evaluated with `vmap`, see `problem.point_quantities`). Constraints are normalised to
the form g <= 0 (feasible), each of order one at a unit violation:

- film:      1 - min(h/sigma) / limit             per conjunction with a limit
- asperity:  peak asperity load / limit - 1       per conjunction with a limit
- slap:      slap energy / baseline slap - 1      (the baseline design's, see `Spec.with_baseline`)

Bounds on the design variables are not here: the optimiser keeps them by projection.
A constraint whose quantity the model does not produce is skipped and listed in
`Spec.skipped(quantity_names)`.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

CONJUNCTIONS = (
    "ring",
    "skirt_thrust",
    "skirt_antithrust",
    "bearing1",
    "bearing2",
    "bearing3",
)


@dataclasses.dataclass(frozen=True)
class Spec:
    """What to minimise and what to respect.

    Attributes:
        objective: loss keys summed into the objective (`("total",)`, or e.g.
            `("bearing1", "bearing2", "bearing3")`).
        measure: "energy" (J per cycle) or "fmep" (Pa).
        points: None (the engine's operating point) or ((speed rad/s, load torque N m), ...).
        weights: duty-cycle weights of the points (normalised to sum 1), None for equal.
        film_limits: conjunction -> minimum allowed film ratio h/sigma.
        asperity_limits: conjunction -> maximum allowed peak asperity load, N.
        slap_limit: maximum piston-slap energy, J (None: the baseline design's, set by
            the optimiser from its first simulation).
        slap: whether to impose the slap constraint at all.
    """

    objective: tuple[str, ...] = ("total",)
    measure: str = "energy"
    points: tuple | None = None
    weights: tuple | None = None
    film_limits: dict = dataclasses.field(default_factory=dict)
    asperity_limits: dict = dataclasses.field(default_factory=dict)
    slap_limit: float | None = None
    slap: bool = True

    def __post_init__(self):
        if self.measure not in ("energy", "fmep"):
            raise ValueError(f"measure={self.measure!r}: allowed 'energy' or 'fmep'")
        for k in self.objective:
            if k not in CONJUNCTIONS + ("total",):
                raise ValueError(f"objective {k!r}: allowed {CONJUNCTIONS + ('total',)}")
        for table in (self.film_limits, self.asperity_limits):
            for k in table:
                if k not in CONJUNCTIONS:
                    raise ValueError(f"constraint on {k!r}: allowed {CONJUNCTIONS}")

    def points_array(self):
        return None if self.points is None else np.asarray(self.points, dtype=np.float64)

    def weight_array(self):
        if self.points is None:
            return None
        n = len(self.points)
        w = np.ones(n) if self.weights is None else np.asarray(self.weights, dtype=np.float64)
        return w / w.sum()

    def constraint_names(self, available) -> list[str]:
        """The constraints this spec imposes whose quantities are `available`."""
        names = [f"film_{c}" for c in self.film_limits if f"film_ratio_{c}" in available]
        names += [f"asperity_{c}" for c in self.asperity_limits if f"asperity_{c}" in available]
        if self.slap and self.slap_limit is not None and "slap_energy" in available:
            names.append("slap")
        return names

    def quantity_keys(self) -> tuple[str, ...]:
        """The `problem.quantities` names that the objective and constraints read."""
        prefix = "loss_" if self.measure == "energy" else "fmep_"
        keys = [prefix + k for k in self.objective]
        keys += [f"film_ratio_{c}" for c in self.film_limits]
        keys += [f"asperity_{c}" for c in self.asperity_limits]
        keys += ["slap_energy"] if self.slap else []
        return tuple(keys)

    def skipped(self, available) -> list[str]:
        """Constraints asked for that the model cannot evaluate (no such channel)."""
        want = [f"film_{c}" for c in self.film_limits]
        want += [f"asperity_{c}" for c in self.asperity_limits]
        want += ["slap"] if self.slap else []
        return [n for n in want if n not in self.constraint_names(available)]

    def with_baseline(self, q: dict) -> Spec:
        """This spec with the slap limit set to the baseline design's slap energy `q`."""
        if "slap_energy" not in q:
            return self
        return dataclasses.replace(self, slap_limit=float(np.max(q["slap_energy"])))


def _mean(x, w):
    return x if w is None else jnp.sum(jnp.asarray(w) * x)


def objective(q: dict, spec: Spec):
    """The weighted objective [J per cycle or Pa] from quantities (scalars or per point)."""
    w = spec.weight_array()
    prefix = "loss_" if spec.measure == "energy" else "fmep_"
    return sum(_mean(q[prefix + k], w) for k in spec.objective)


def constraints(q: dict, spec: Spec) -> dict:
    """Normalised constraint values g (feasible when <= 0), each scalar or per point."""
    out = {}
    for name in spec.constraint_names(q):
        kind, _, c = name.partition("_")
        if kind == "film":
            out[name] = 1.0 - q[f"film_ratio_{c}"] / spec.film_limits[c]
        elif kind == "asperity":
            out[name] = q[f"asperity_{c}"] / spec.asperity_limits[c] - 1.0
        else:
            out[name] = q["slap_energy"] / spec.slap_limit - 1.0
    return out


def constraint_vector(q: dict, spec: Spec):
    """All constraints flattened (every point of each), and their names."""
    g = constraints(q, spec)
    names, parts = [], []
    for k, v in g.items():
        v = jnp.atleast_1d(v)
        parts.append(v)
        names += [k] if v.shape[0] == 1 else [f"{k}@{i}" for i in range(v.shape[0])]
    return (jnp.concatenate(parts) if parts else jnp.zeros((0,))), names
