"""Constrained design optimisation: augmented Lagrangian, projected quasi-Newton steps with
a line search (or optax Adam), resumable.

Minimise f(x) subject to g_i(x) <= 0 (`objectives.constraints`) and lo <= x <= hi.

- Variables: each design parameter in its engineering unit (offsets mm, clearances um,
  ring tension and the rest relative to the preset) mapped affinely onto u in [0, 1] by
  its bounds, so every variable is of order one; bounds are kept by projection (clip).
- Constraints: the augmented Lagrangian of Rockafellar for inequalities,
  L = f/f0 + sum_i [ max(0, lam_i + mu g_i)^2 - lam_i^2 ] / (2 mu),
  each subproblem minimised by projected quasi-Newton steps with an Armijo line search
  (the shape of ALGENCAN: augmented Lagrangian outside, a box-constrained solver
  inside; see `optimise`'s `method`); every `inner` steps the multipliers are updated,
  lam_i <- max(0, lam_i + mu g_i), and mu grows tenfold when the worst violation has
  not fallen below a quarter of its previous value (the standard method of multipliers).
- Stopping: when the projected gradient of L in u is below `tol`, the worst constraint
  below `ctol` and complementarity |lam_i g_i| below `ctol`; or after `steps` steps.
- Every step the history (variables, objective, constraints, gradient norm, multipliers)
  is rewritten to `out/history.csv` and the whole optimiser state to `out/state.npz`, each
  atomically (temporary file + `os.replace`), so `resume=True` continues an interrupted
  run from its last finished step with nothing lost or repeated.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxengine as je

from . import objectives as obj
from .pipeline import Pipeline
from .problem import check_bounds, check_names, default_bounds, scale_of
from .records import write_bytes, write_npz


@dataclasses.dataclass(frozen=True)
class Variables:
    """The varied design parameters, their bounds [SI] and display scales."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    scale: np.ndarray  # SI size of one display unit
    units: tuple[str, ...]

    @classmethod
    def make(cls, engine: je.Engine, names, bounds: dict | None = None) -> Variables:
        """Checked variables; `bounds` maps a name to (lo, hi) in SI (default
        `problem.default_bounds`). Raises ConfigError on an unknown name or a bound
        outside the allowed range or geometric limit."""
        names = check_names(names, engine)
        bounds = dict(bounds or {})
        for n in bounds:
            if n not in names:
                raise je.ConfigError(f"bounds given for {n!r}, which is not varied", n)
        lo, hi, scale, units = [], [], [], []
        for n in names:
            a, b = bounds.get(n, default_bounds(engine, n))
            check_bounds(engine, n, a, b)
            s, u = scale_of(n, engine)
            lo.append(a), hi.append(b), scale.append(s), units.append(u)
        return cls(tuple(names), np.array(lo), np.array(hi), np.array(scale), tuple(units))

    def to_u(self, x):
        return (np.asarray(x) - self.lo) / (self.hi - self.lo)

    def from_u(self, u):
        return self.lo + np.asarray(u) * (self.hi - self.lo)

    def columns(self) -> list[str]:
        return [f"{n}_{u}" for n, u in zip(self.names, self.units, strict=True)]


@dataclasses.dataclass
class OptimiseResult:
    """Outcome of `optimise`.

    Attributes:
        x: the best feasible design [SI] by name (the start when none was feasible).
        objective: its objective [J per cycle or Pa].
        feasible: whether any step was feasible (every g <= ctol and the simulation ok).
        converged: whether the stopping test passed.
        steps: steps taken in all (including those of earlier, resumed runs).
        history: one dict per step.
        skipped: constraints asked for that the model cannot evaluate.
        evaluations: simulations run by this call (value-only trials and simulations
            with gradients alike, repeats on resuming included).
        simulations: simulations of the whole run, resumed parts included (each
            counted once; every line-search trial is one).
        gradients: how many of them also gave gradients.
        stop: why the run ended: "converged", "steps" (the step limit), or
            "line search" (no trial along the projected gradient lowered the
            augmented Lagrangian: a stationary point within the simulation's noise).
    """

    x: dict
    objective: float
    feasible: bool
    converged: bool
    steps: int
    history: list
    skipped: list
    evaluations: int
    simulations: int = 0
    gradients: int = 0
    stop: str = "steps"


def _csv_bytes(rows: list[dict]) -> bytes:
    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
    return buffer.getvalue().encode()


def _psi_grad(g, lam, mu):
    """Value and d/dg of Rockafellar's augmented term for g <= 0."""
    shifted = np.maximum(0.0, lam + mu * g)
    return (shifted**2 - lam**2) / (2.0 * mu), shifted


def _settings(variables, spec, options, method, lr, inner) -> str:
    return json.dumps(
        dict(
            names=variables.names,
            lo=variables.lo.tolist(),
            hi=variables.hi.tolist(),
            spec=dataclasses.asdict(spec),
            options={k: repr(v) for k, v in sorted(options.items())},
            method=method,
            lr=lr,
            inner=inner,
        ),
        sort_keys=True,
        default=repr,
    )


METHODS = ("quasi-newton", "adam")
"""Inner solvers of the augmented Lagrangian (`optimise`'s `method`).

"quasi-newton": Bertsekas' projected Newton steps on a model Hessian of L made of a
damped-BFGS estimate of the Hessian of f/f0 + sum_i w_i g_i plus the penalty's
Gauss-Newton part mu J_a^T J_a, which is known exactly from the constraint gradients (so
a growing mu does not ill-condition the steps), with a backtracking Armijo line search
on L along the projected arc whose later trials are value-only simulations: every
accepted step lowers L. "adam": projected `optax.adam(learning_rate)` steps, no line
search (its momentum can carry it uphill)."""

ARMIJO = 1e-4
"""Sufficient-decrease fraction of the line search: accept the trial u_t = P(u + t d)
(P: projection onto the box) when L(u_t) <= L(u) + ARMIJO grad.(u_t - u)."""


@dataclasses.dataclass
class _Point:
    """A design in the unit box and what its simulation gave."""

    u: np.ndarray
    q: dict
    dq: dict | None  # d q / d u (None: evaluated without gradients)
    ok: bool


@dataclasses.dataclass
class _Merit:
    """The objective, constraints and augmented Lagrangian at a point."""

    f: float
    g: np.ndarray
    gnames: list
    lagrangian: float
    grad: np.ndarray | None  # dL/du
    df: np.ndarray | None  # d(f/f0)/du
    dg: np.ndarray | None  # dg/du, (constraints, variables)
    shifted: np.ndarray  # max(0, lam + mu g): the weights of dg in dL/du


def _bfgs_update(hessian: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Powell's damped BFGS update of a positive definite Hessian estimate from the step
    s and the gradient change y (stays positive definite whatever the sign of s.y)."""
    bs = hessian @ s
    sbs = float(s @ bs)
    if not sbs > 0.0:
        return hessian
    sy = float(s @ y)
    theta = 1.0 if sy >= 0.2 * sbs else 0.8 * sbs / (sbs - sy)
    r = theta * y + (1.0 - theta) * bs
    return hessian - np.outer(bs, bs) / sbs + np.outer(r, r) / float(s @ r)


def _projected_newton_step(u: np.ndarray, grad: np.ndarray, hessian: np.ndarray) -> np.ndarray:
    """Bertsekas' projected Newton direction in the unit box: variables on a bound whose
    gradient pushes outward stay there; the others take the Newton step of the reduced
    quadratic model (the line search projects u + t d back into the box)."""
    margin = min(1e-3, float(np.linalg.norm(np.clip(u - grad, 0.0, 1.0) - u)))
    binding = ((u <= margin) & (grad > 0.0)) | ((u >= 1.0 - margin) & (grad < 0.0))
    free = ~binding
    d = np.zeros_like(u)
    if free.any():
        d[free] = -np.linalg.solve(hessian[np.ix_(free, free)], grad[free])
    return d


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What stays fixed during one `optimise` call: the variables, the simulations, the
    settings of the inner solver and where the run is recorded."""

    variables: Variables
    pipeline: Pipeline
    cols: list  # the variables' positions in the pipeline's parameter vector
    settings: str  # `_settings`: what a resumed run must match
    method: str
    learning_rate: float
    max_move: float
    max_backtracks: int
    inner: int
    steps: int
    tol: float
    ctol: float
    out: Path | None
    adam: optax.GradientTransformation

    @property
    def state_path(self) -> Path | None:
        return None if self.out is None else self.out / "state.npz"

    @classmethod
    def make(cls, engine, names, spec, options, bounds, pipeline, out, **solver) -> _Problem:
        """The checked problem of `optimise`'s arguments (`solver`: its keyword arguments
        from `method` to `ctol`); the output folder is made here."""
        _check_method(solver["method"], solver["learning_rate"], solver["max_move"])
        options = dict(options or {})
        variables = Variables.make(engine, names, bounds)
        pipeline = pipeline or Pipeline(engine, options, spec.points_array())
        settings = _settings(
            variables, spec, options, solver["method"], solver["learning_rate"], solver["inner"]
        )
        out = None if out is None else Path(out)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        cols = [pipeline.params.index(n) for n in variables.names]
        adam = optax.adam(solver["learning_rate"])
        return cls(variables, pipeline, cols, settings, out=out, adam=adam, **solver)


@dataclasses.dataclass
class _State:
    """The optimiser's state between steps: all that `state.npz` keeps, and the current
    point (None where it is still to be simulated, as after resuming)."""

    u: np.ndarray
    opt_state: object  # Adam's
    spec: obj.Spec  # with the slap limit of the baseline
    lam: np.ndarray
    mu: float
    f0: float
    prev_violation: float
    hessian: np.ndarray | None  # quasi-Newton estimate of L's Hessian less the penalty part
    count: dict  # simulations and gradients of the whole run
    stop: str
    history: list
    skipped: list
    current: _Point | None


def _evaluate(problem: _Problem, state: _State, u, gradient=True, counted=True) -> _Point:
    """The simulation at u (counted in the history unless it repeats, on resuming, one
    that an earlier run counted)."""
    pipeline, variables = problem.pipeline, problem.variables
    p = pipeline.full(variables.names, variables.from_u(u))
    state.count["simulations"] += counted
    if not gradient:
        q, ok = pipeline.values(p)
        return _Point(np.asarray(u), q, None, bool(np.all(ok)))
    state.count["gradients"] += counted
    q, jac, ok = pipeline.jacobian(p, keys=state.spec.quantity_keys())
    width = variables.hi - variables.lo
    dq = {k: v[..., problem.cols] * width for k, v in jac.items()}
    return _Point(np.asarray(u), q, dq, bool(np.all(ok)))


def _merit(point: _Point, state: _State) -> _Merit:
    """f, g and L at `point` under the state's multipliers and penalty, with dL/du when
    the point was simulated with gradients (the chain rule over the differentiated
    quantities; the others enter neither f nor g)."""
    spec, f0, n = state.spec, state.f0, len(point.u)
    f = float(obj.objective(point.q, spec))
    g, gnames = obj.constraint_vector(point.q, spec)
    g = np.asarray(g)
    psi, shifted = _psi_grad(g, state.lam, state.mu)
    lagrangian = f / f0 + float(np.sum(psi))
    if not (point.ok and np.isfinite(lagrangian)):
        lagrangian = np.inf
    if point.dq is None:
        return _Merit(f, g, gnames, lagrangian, None, None, None, shifted)
    df_dq, dg_dq = jax.jacrev(
        lambda q: (obj.objective(q, spec), obj.constraint_vector(q, spec)[0])
    )(point.q)
    dq = point.dq
    df = sum(np.tensordot(np.asarray(df_dq[k]), dq[k], axes=np.ndim(point.q[k])) for k in dq)
    dg = sum(
        np.tensordot(np.asarray(dg_dq[k]), dq[k], axes=np.ndim(point.q[k])).reshape(len(g), n)
        for k in dq
    )
    dg = np.asarray(dg).reshape(len(g), n)
    df = np.asarray(df, dtype=np.float64).reshape(n) / f0
    return _Merit(f, g, gnames, lagrangian, df + shifted @ dg, df, dg, shifted)


def _cap(d: np.ndarray, max_move: float) -> np.ndarray:
    """`d` scaled down so that no variable moves more than `max_move`."""
    longest = float(np.max(np.abs(d), initial=0.0))
    return d if longest <= max_move else d * (max_move / longest)


def _direction(problem: _Problem, state: _State, point: _Point, m: _Merit) -> np.ndarray:
    """The quasi-Newton direction from `point` (the line search projects u + t d into
    the box), or a projected gradient step where that is no descent direction."""
    scale = max(float(np.max(np.abs(m.grad))), 1e-300)
    active = m.shifted > 0.0  # the penalty's Gauss-Newton part is known exactly
    curvature = state.hessian + state.mu * m.dg[active].T @ m.dg[active]
    d = _cap(_projected_newton_step(point.u, m.grad, curvature), problem.max_move)
    if float(m.grad @ (np.clip(point.u + d, 0.0, 1.0) - point.u)) < 0.0:
        return d
    # not a descent direction once projected: a projected gradient step instead
    step = np.clip(point.u - problem.learning_rate / scale * m.grad, 0.0, 1.0) - point.u
    return _cap(step, problem.max_move)


def _line_search(problem: _Problem, state: _State, point: _Point, m: _Merit, d: np.ndarray):
    """The first point u + t d (t = 1, then backtracking) with sufficient decrease of
    L, evaluated with its gradients; None when `max_backtracks` more trials fail."""
    slope = float(m.grad @ d)
    if not slope < 0.0:
        return None
    t = 1.0
    for trial in range(problem.max_backtracks + 1):
        u = np.clip(point.u + t * d, 0.0, 1.0)
        candidate = _evaluate(problem, state, u, gradient=trial == 0)
        value = _merit(candidate, state).lagrangian
        decrease = float(m.grad @ (candidate.u - point.u))  # along the projected arc
        if value <= m.lagrangian + ARMIJO * min(decrease, 0.0):
            if candidate.dq is not None:
                return candidate
            return _evaluate(problem, state, candidate.u)
        # minimiser of the quadratic through L(0), L'(0) and L(t), kept in [t/10, t/2]
        excess = value - m.lagrangian - t * slope
        t_new = -slope * t * t / (2.0 * excess) if np.isfinite(value) else 0.1 * t
        t = float(np.clip(t_new, 0.1 * t, 0.5 * t))
    return None


def _fresh_state(problem: _Problem, engine: je.Engine, spec: obj.Spec, mu: float) -> _State:
    """The state at the engine's own design: simulated once, the objective's scale f0 and
    (unless given) the slap limit taken from it, no multipliers yet."""
    variables = problem.variables
    u = variables.to_u([float(je.get_param(engine, n)) for n in variables.names])
    state = _State(
        u=u,
        opt_state=problem.adam.init(jnp.asarray(u)),
        spec=spec,
        lam=np.zeros(0),  # f0, lam and skipped: from the first simulation, below
        mu=mu,
        f0=1.0,
        prev_violation=np.inf,
        hessian=None,
        count=dict(simulations=0, gradients=0),
        stop="",
        history=[],
        skipped=[],
        current=None,
    )
    current = _evaluate(problem, state, u)
    if spec.slap and spec.slap_limit is None and "slap_energy" in current.q:
        state.spec = spec.with_baseline(current.q)
    state.f0 = max(abs(float(obj.objective(current.q, state.spec))), 1e-30)
    state.lam = np.zeros(len(obj.constraint_vector(current.q, state.spec)[1]))
    state.skipped = state.spec.skipped(set(current.q))
    state.current = current
    return state


def _resumed_state(problem: _Problem, spec: obj.Spec) -> _State:
    """The state that `_save` wrote after the last finished step of an earlier run."""
    saved = np.load(problem.state_path, allow_pickle=False)
    if str(saved["settings"]) != problem.settings:
        raise je.ConfigError(
            f"--resume: {problem.out} holds a run with other settings; "
            "use a new --out or drop --resume"
        )
    u = saved["u"]
    template = problem.adam.init(jnp.asarray(u))
    leaves = [saved[f"adam_{i}"] for i in range(len(jax.tree_util.tree_leaves(template)))]
    slap = saved["slap"]
    stop = str(saved["stop"])
    pipeline = problem.pipeline
    if pipeline.starts is not None and "starts" in saved.files and saved["starts"].size:
        # the orbit starts of the simulation the run repeats first: a quasi-Newton run
        # re-evaluates its current point (started from `previous_starts` when it ran),
        # an Adam run goes on to its next one (started from `starts`)
        pipeline.starts = saved["starts" if problem.method == "adam" else "previous_starts"]
    return _State(
        u=u,
        opt_state=jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves),
        spec=dataclasses.replace(spec, slap_limit=None if slap.size == 0 else float(slap)),
        lam=saved["lam"],
        mu=float(saved["mu"]),
        f0=float(saved["f0"]),
        prev_violation=float(saved["prev_violation"]),
        hessian=None if saved["hessian"].size == 0 else saved["hessian"],
        count=json.loads(str(saved["count"])),
        stop="" if stop == "steps" else stop,  # a step limit: more steps may be asked now
        history=json.loads(str(saved["history"])),
        skipped=json.loads(str(saved["skipped"])),
        current=None,
    )


def _row(k: int, problem: _Problem, state: _State, m: _Merit) -> dict:
    """The history row of step k at the state's current point (before its step)."""
    variables, u = problem.variables, state.u
    violation = float(np.max(m.g, initial=0.0))
    pgrad = np.clip(u - m.grad, 0.0, 1.0) - u
    row = dict(
        step=k,
        objective=m.f,
        objective_rel=m.f / state.f0,
        lagrangian=m.lagrangian,
        grad_norm=float(np.linalg.norm(pgrad)),
        max_violation=violation,
        mu=state.mu,
        ok=int(state.current.ok),
        feasible=int(state.current.ok and violation <= problem.ctol),
        simulations=state.count["simulations"],
        gradients=state.count["gradients"],
    )
    x = variables.from_u(u)
    row.update(
        {c: float(v / s) for c, v, s in zip(variables.columns(), x, variables.scale, strict=True)}
    )
    row.update({f"g_{n}": float(v) for n, v in zip(m.gnames, m.g, strict=True)})
    row.update({f"lambda_{n}": float(v) for n, v in zip(m.gnames, state.lam, strict=True)})
    row.update({f"x_{n}": float(v) for n, v in zip(variables.names, x, strict=True)})
    return row


def _step(problem: _Problem, state: _State, m: _Merit) -> _Merit:
    """Move the state's point by one inner step (Adam, or quasi-Newton with its line
    search and BFGS update); sets `state.stop` when the line search fails. Returns the
    merit the multiplier update reads: the new point's after a quasi-Newton step."""
    if problem.method == "adam":
        updates, state.opt_state = problem.adam.update(jnp.asarray(m.grad), state.opt_state)
        state.u = np.clip(state.u + np.asarray(updates), 0.0, 1.0)
        state.current = None
        return m
    current = state.current
    nxt = _line_search(problem, state, current, m, _direction(problem, state, current, m))
    if nxt is None:
        state.stop = "line search"
        return m
    new = _merit(nxt, state)  # the BFGS part: the Hessian of L less its penalty term
    y = new.df - m.df + new.shifted @ (new.dg - m.dg)
    state.hessian = _bfgs_update(state.hessian, nxt.u - current.u, y)
    state.u, state.current = nxt.u, nxt
    return new


def _update_multipliers(problem: _Problem, state: _State, m: _Merit, k: int, solved: bool):
    """Every `inner` steps, or once the subproblem is solved (projected gradient below
    tol) while constraints remain: lam <- max(0, lam + mu g); mu grows tenfold (to at most
    1e4) when the worst violation has not fallen below a quarter of its previous value."""
    if state.stop or not ((k + 1) % problem.inner == 0 or solved) or not len(m.g):
        return
    violation = float(np.max(m.g, initial=0.0))
    state.lam = np.maximum(0.0, state.lam + state.mu * m.g)
    if violation > 0.25 * state.prev_violation:
        state.mu = min(10.0 * state.mu, 1e4)
    state.prev_violation = violation


def _save(problem: _Problem, state: _State) -> None:
    """history.csv and state.npz into the output folder, each atomically."""
    pipeline = problem.pipeline
    leaves = jax.tree_util.tree_leaves(state.opt_state)
    write_bytes(problem.out / "history.csv", _csv_bytes(state.history))
    write_npz(
        problem.state_path,
        settings=np.array(problem.settings),
        u=state.u,
        lam=state.lam,
        mu=np.array(state.mu),
        f0=np.array(state.f0),
        slap=np.array([] if state.spec.slap_limit is None else state.spec.slap_limit),
        prev_violation=np.array(state.prev_violation),
        hessian=np.array([]) if state.hessian is None else state.hessian,
        count=np.array(json.dumps(state.count)),
        stop=np.array(state.stop),
        history=np.array(json.dumps(state.history)),
        skipped=np.array(json.dumps(state.skipped)),
        starts=np.array([]) if pipeline.starts is None else pipeline.starts,
        previous_starts=np.array([])
        if pipeline.previous_starts is None
        else pipeline.previous_starts,
        **{f"adam_{i}": np.asarray(x) for i, x in enumerate(leaves)},
    )


def _iterate(problem: _Problem, state: _State, k: int) -> dict:
    """Step k: the row of the current point, then the step from it (taken before the
    state is written, so the saved state is the next step's)."""
    if state.current is None:  # after an Adam step, or resumed (quasi-Newton: counted)
        state.current = _evaluate(problem, state, state.u, counted=problem.method == "adam")
    m = _merit(state.current, state)
    if state.hessian is None:
        scale = max(float(np.max(np.abs(m.grad))), 1e-300)
        state.hessian = np.eye(len(state.u)) * scale / problem.learning_rate
    row = _row(k, problem, state, m)
    if _converged_row(row, problem.tol, problem.ctol):
        state.stop = "converged"
    else:
        m = _step(problem, state, m)
    _update_multipliers(problem, state, m, k, solved=row["grad_norm"] <= problem.tol)
    if not state.stop and k + 1 == problem.steps:
        state.stop = "steps"
    state.history.append(row)
    return row


def _check_method(method: str, learning_rate: float, max_move: float) -> None:
    if method not in METHODS:
        raise je.ConfigError(f"method = {method!r}: allowed {', '.join(METHODS)}", "method")
    for name, value in (("learning_rate", learning_rate), ("max_move", max_move)):
        if not 0.0 < value <= 1.0:
            raise je.ConfigError(f"{name} = {value:g}: allowed 0 < {name} <= 1 (unit box)", name)


def _outcome(problem: _Problem, state: _State, evaluations: int) -> OptimiseResult:
    """The best feasible step of the history (the first step when none was feasible)."""
    history = state.history
    feasible_rows = [r for r in history if r["feasible"]]
    best = min(feasible_rows, key=lambda r: r["objective"]) if feasible_rows else history[0]
    return OptimiseResult(
        x={n: best[f"x_{n}"] for n in problem.variables.names},
        objective=best["objective"],
        feasible=bool(feasible_rows),
        converged=state.stop == "converged",
        steps=len(history),
        history=history,
        skipped=state.skipped,
        evaluations=evaluations,
        simulations=state.count["simulations"],
        gradients=state.count["gradients"],
        stop=state.stop or "steps",
    )


def optimise(
    engine: je.Engine,
    names,
    spec: obj.Spec | None = None,
    *,
    options: dict | None = None,
    bounds: dict | None = None,
    steps: int = 40,
    tol: float = 1e-3,
    ctol: float = 1e-3,
    method: str = "quasi-newton",
    learning_rate: float = 0.1,
    max_move: float = 0.25,
    max_backtracks: int = 4,
    inner: int = 5,
    mu: float = 10.0,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    pipeline: Pipeline | None = None,
    callback=None,
    progress=None,
) -> OptimiseResult:
    """Minimise `spec`'s objective over the design parameters `names` under its constraints.

    Args:
        engine: the baseline design (SI); the slap limit defaults to its slap energy.
        names: any subset of `je.design_params(engine)`.
        spec: objective and constraints (default: total friction, no constraints).
        options: `je.simulate` keyword arguments (model and numerics).
        bounds: name -> (lo, hi) SI (default `problem.default_bounds`).
        steps: most steps in all, counting those of a resumed run.
        tol, ctol: stopping tolerances on the projected gradient (in the unit-box
            variables) and on constraint violation and complementarity; a design
            counts as feasible when no normalised constraint exceeds `ctol`.
        method: the inner solver of each augmented-Lagrangian subproblem, one of
            `METHODS` ("quasi-newton", the default, or "adam"; see `METHODS`).
        learning_rate: the first step's largest move in the unit box (quasi-newton:
            the initial Hessian estimate is |grad|_inf / learning_rate times I), or
            Adam's step size.
        max_move: the largest move of one variable in one quasi-Newton step (unit box).
        max_backtracks: value-only trials after the first before the line search gives up.
        inner: steps between multiplier updates (earlier when the projected gradient
            of L is below `tol` while a constraint is still violated).
        mu: initial penalty parameter.
        out: folder for history.csv and state.npz (None: nothing written).
        resume: continue from `out/state.npz` (its settings must match).
        pipeline: a `Pipeline` to reuse (its compiled programs); built when None.
        callback: called as callback(step, row) after each step is written; an
            exception it raises stops the run there (what a kill does).
        progress: called as progress(step, steps, row) for display.

    Returns:
        OptimiseResult.
    """
    spec = spec or obj.Spec()
    problem = _Problem.make(
        engine,
        names,
        spec,
        options,
        bounds,
        pipeline,
        out,
        method=method,
        learning_rate=learning_rate,
        max_move=max_move,
        max_backtracks=max_backtracks,
        inner=inner,
        steps=steps,
        tol=tol,
        ctol=ctol,
    )
    evaluations0 = problem.pipeline.evaluations
    if resume and out is not None and problem.state_path.is_file():
        state = _resumed_state(problem, spec)
    else:
        state = _fresh_state(problem, engine, spec, mu)
    _run(problem, state, progress, callback)
    return _outcome(problem, state, problem.pipeline.evaluations - evaluations0)


def _run(problem: _Problem, state: _State, progress, callback) -> None:
    """The steps from the state's to `problem.steps`, each written (when there is an
    output folder) and reported, until a stopping test holds."""
    for k in range(len(state.history), problem.steps):
        if state.stop:
            break
        row = _iterate(problem, state, k)
        if problem.out is not None:
            _save(problem, state)
        if progress is not None:
            progress(k + 1, problem.steps, row)
        if callback is not None:
            callback(k, row)


def _converged_row(row, tol, ctol) -> bool:
    lam_g = [abs(row[k] * row["g_" + k[len("lambda_") :]]) for k in row if k.startswith("lambda_")]
    return (
        row["grad_norm"] <= tol
        and row["max_violation"] <= ctol
        and max(lam_g, default=0.0) <= ctol
        and row["ok"] == 1
    )


def read_history(folder) -> list[dict]:
    """The rows of `folder/history.csv` (numbers as floats)."""
    with open(Path(folder) / "history.csv", newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
