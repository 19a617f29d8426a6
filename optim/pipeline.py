"""Compiled maps from the full design vector to the quantities, and their Jacobian.

The design vector `p` holds every parameter of `je.design_params(engine)` in that order
(SI: `je.DESIGN_PARAMS`, then the beam dimensions of the engine's elastic bodies). One
reverse-mode pass (`jax.jacrev`, its cotangents vmapped) gives the derivative of every
quantity with respect to every design parameter; its cost grows with the number of
quantities, not of parameters, so the optimiser (any subset of variables), the
sensitivity table and the gradient checks share one compiled program.

Periodic models run by continuation: each simulation's orbit search starts from the
orbit of the Pipeline's previous one at the same operating point (`je.simulate`'s
`start`), which on the coupled E6 halves the search's cycles for an optimiser's steps
(docs/performance.md, "Orbit searches from a nearby design"). The start is a traced
argument (NaN: from rest), so the first call and the later ones share one program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import jaxengine as je

from .problem import DEFAULT_OPTIONS, as_numpy, is_periodic, point_quantities_from

# keywords of `je.simulate`'s deprecated form that describe the model
_MODEL_KEYWORDS = (
    "drive",
    "secondary_motion",
    "journal_motion",
    "conjunctions",
    "skirt_friction_moment",
    "elastic",
)


def design_vector(engine: je.Engine) -> np.ndarray:
    """The engine's values of every `je.design_params(engine)` entry (SI), in that order."""
    return np.array([float(je.get_param(engine, n)) for n in je.design_params(engine)])


def _quantities(p, engine, options, points, keys=None, starts=None):
    """(the quantities named `keys` (all when None), (all quantities, ok, (orbit starts,
    search cycles)))."""
    values = dict(zip(je.design_params(engine), p, strict=True))
    q, search = point_quantities_from(engine, values, dict(options), points, starts)
    ok = q.pop("ok")
    wanted = q if keys is None else {k: q[k] for k in keys if k in q}
    return wanted, (q, ok, search)


# Module-level programs (engine and points are arguments, options and keys static) so
# every Pipeline of the same model shares one compilation per process.
_values = jax.jit(
    lambda p, e, o, pts, starts: _quantities(p, e, o, pts, None, starts)[1], static_argnums=2
)
_jacobian = jax.jit(jax.jacrev(_quantities, has_aux=True), static_argnums=(2, 4))


class Pipeline:
    """`values(p)` and `jacobian(p)` of `problem.point_quantities` for one engine, model and
    set of operating points (compiled on first use, shared between instances).

    Args:
        engine: the base engine (SI); the design vector replaces its design parameters.
        options: `je.simulate` keyword arguments (see `problem.simulate_design`).
        points: None or (P, 2) (speed rad/s, load torque N m) evaluated with `vmap`.
        continuation: periodic models: start each orbit search from the previous
            simulation's orbit (module docstring); False: every search from rest (the
            same program), so a design's values do not depend on what ran before.

    Attributes:
        starts: the orbit starts the next simulation gets (None: a transient model): the
            last successful simulation's orbit per point, NaN (from rest) where it
            failed, before the first and without continuation. `optimise` saves and
            restores them (with `previous_starts`, those the last simulation got) so a
            resumed run repeats the uninterrupted one exactly.
        search_cycles: cycles the periodic orbit searches have run, all points summed.
    """

    def __init__(
        self,
        engine: je.Engine,
        options: dict | None = None,
        points=None,
        continuation: bool = True,
    ):
        self.engine = engine
        self.options = dict(options or {})
        self._static = tuple(sorted(self.options.items()))
        self.points = None if points is None else jnp.asarray(points, dtype=jnp.float64)
        self.params = je.design_params(engine)
        self.p0 = design_vector(engine)
        self.evaluations = 0  # simulations run (a Jacobian counts as one)
        self._last = None  # (key of the call, Jacobian result): the last one, reused
        self.search_cycles = 0  # cycles the periodic orbit searches ran, all points
        self.continuation = continuation
        self.starts = self.previous_starts = None
        run = {**DEFAULT_OPTIONS, **self.options}  # what simulate_design passes
        if is_periodic(run):
            flags = {k: run[k] for k in _MODEL_KEYWORDS if k in run}
            n_z = je.orbit_start_size(engine, run.get("model"), **flags)
            shape = (n_z,) if self.points is None else (self.points.shape[0], n_z)
            self.starts = self.previous_starts = np.full(shape, np.nan)

    def _ran(self, ok, search, starts):
        """Keep the orbits of a simulation that ran from `starts` (NaN where not ok) and
        count its search's cycles."""
        orbits, cycles = search
        if cycles is not None:
            self.search_cycles += int(np.sum(cycles))
        if self.starts is None or not self.continuation:
            return  # a transient model, or all starts stay NaN: from rest
        ok = np.asarray(ok, dtype=bool)
        self.previous_starts = starts
        self.starts = np.where(ok[..., None], np.asarray(orbits), np.nan)

    def full(self, names, x) -> jnp.ndarray:
        """The design vector with the parameters `names` set to `x` (SI)."""
        p = np.array(self.p0)
        for n, v in zip(names, np.atleast_1d(x), strict=True):
            p[self.params.index(n)] = v
        return jnp.asarray(p)

    def values(self, p, from_rest: bool = False):
        """(quantities, ok) at design vector `p`, as numpy; `from_rest`: this search from
        rest whatever the continuation (the same program, NaN starts)."""
        self.evaluations += 1
        p = jnp.asarray(p, dtype=jnp.float64)
        starts = self.starts
        if from_rest and starts is not None:
            starts = np.full_like(starts, np.nan)
        q, ok, search = _values(p, self.engine, self._static, self.points, starts)
        self._ran(ok, search, starts)
        return as_numpy(q), np.asarray(ok)

    def central_difference(self, name, step, key="loss_total"):
        """(q(p0 + step) - q(p0 - step)) / (2 step) of quantity `key` with parameter `name`
        stepped by `step` (SI) from the base design: two simulations; one value per
        operating point, as numpy. Both search from rest: a continued search stops as
        soon as it meets the shooting tolerance, which on the coupled E6 leaves ~1e-5 of
        the friction to the start (a search from rest ends ~20x closer), too much noise
        for a difference quotient."""
        x0 = self.p0[self.params.index(name)]
        up = self.values(self.full([name], x0 + step), from_rest=True)[0][key]
        down = self.values(self.full([name], x0 - step), from_rest=True)[0][key]
        return (up - down) / (2.0 * step)

    def jacobian(self, p, keys=None):
        """(quantities, d quantity / d p with a trailing axis over `self.params`, ok).

        Args:
            keys: the quantities to differentiate (None: all). Reverse mode costs one
                backward pass per differentiated quantity, so the optimiser asks only
                for what its objective and constraints read.

        The last result is kept: asking again at the same `p` and `keys` (the sensitivity
        table after a gradient check, say) costs nothing and counts no evaluation."""
        keys = None if keys is None else tuple(sorted(keys))
        key = (np.asarray(p, dtype=np.float64).tobytes(), keys)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        self.evaluations += 1
        p = jnp.asarray(p, dtype=jnp.float64)
        starts = self.starts
        jac, (q, ok, search) = _jacobian(p, self.engine, self._static, self.points, keys, starts)
        self._ran(ok, search, starts)
        out = as_numpy(q), as_numpy(jac), np.asarray(ok)
        self._last = (key, out)
        return out
