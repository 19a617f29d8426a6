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
from jaxengine.design.toml import ConfigError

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
                raise ConfigError(f"bounds given for {n!r}, which is not varied", n)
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
"""Inner solvers of the augmented Lagrangian (see `optimise`)."""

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
        method: the inner solver of each augmented-Lagrangian subproblem.
            "quasi-newton" (default): Bertsekas' projected Newton steps on a model
            Hessian of L made of a damped-BFGS estimate of the Hessian of f/f0 +
            sum_i w_i g_i plus the penalty's Gauss-Newton part mu J_a^T J_a, which is
            known exactly from the constraint gradients (so a growing mu does not
            ill-condition the steps), with a backtracking Armijo line search on L
            along the projected arc whose later trials are value-only simulations:
            every accepted step lowers L. "adam": projected
            `optax.adam(learning_rate)` steps, no line search (its momentum can carry
            it uphill).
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
    if method not in METHODS:
        raise ConfigError(f"method = {method!r}: allowed {', '.join(METHODS)}", "method")
    for name, value in (("learning_rate", learning_rate), ("max_move", max_move)):
        if not 0.0 < value <= 1.0:
            raise ConfigError(f"{name} = {value:g}: allowed 0 < {name} <= 1 (unit box)", name)
    spec = spec or obj.Spec()
    options = dict(options or {})
    variables = Variables.make(engine, names, bounds)
    pipeline = pipeline or Pipeline(engine, options, spec.points_array())
    cols = [pipeline.params.index(n) for n in variables.names]
    width = variables.hi - variables.lo
    settings = _settings(variables, spec, options, method, learning_rate, inner)
    out = None if out is None else Path(out)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    adam = optax.adam(learning_rate)
    evaluations0 = pipeline.evaluations
    count = dict(simulations=0, gradients=0)

    def evaluate(u, gradient=True, counted=True) -> _Point:
        """The simulation at u (counted in the history unless it repeats, on resuming,
        one that an earlier run counted)."""
        p = pipeline.full(variables.names, variables.from_u(u))
        count["simulations"] += counted
        if not gradient:
            q, ok = pipeline.values(p)
            return _Point(np.asarray(u), q, None, bool(np.all(ok)))
        count["gradients"] += counted
        q, jac, ok = pipeline.jacobian(p, keys=spec.quantity_keys())
        dq = {k: v[..., cols] * width for k, v in jac.items()}
        return _Point(np.asarray(u), q, dq, bool(np.all(ok)))

    state_path = None if out is None else out / "state.npz"
    if resume and state_path is not None and state_path.is_file():
        saved = np.load(state_path, allow_pickle=False)
        if str(saved["settings"]) != settings:
            raise ConfigError(
                f"--resume: {out} holds a run with other settings; use a new --out or drop --resume"
            )
        u = saved["u"]
        template = adam.init(jnp.asarray(u))
        leaves = [saved[f"adam_{i}"] for i in range(len(jax.tree_util.tree_leaves(template)))]
        opt_state = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)
        lam, mu, f0 = saved["lam"], float(saved["mu"]), float(saved["f0"])
        slap, prev_violation = saved["slap"], float(saved["prev_violation"])
        hessian = None if saved["hessian"].size == 0 else saved["hessian"]
        count.update(json.loads(str(saved["count"])))
        stop = str(saved["stop"])
        stop = "" if stop == "steps" else stop  # a step limit: more steps may be asked now
        history = json.loads(str(saved["history"]))
        spec = dataclasses.replace(spec, slap_limit=None if slap.size == 0 else float(slap))
        skipped = json.loads(str(saved["skipped"]))
        k0 = len(history)
        current = None
        if pipeline.starts is not None and "starts" in saved.files and saved["starts"].size:
            # the orbit starts of the simulation the run repeats first: a quasi-Newton
            # run re-evaluates its current point (started from `previous_starts` when it
            # ran), an Adam run goes on to its next one (started from `starts`)
            pipeline.starts = saved["starts" if method == "adam" else "previous_starts"]
    else:
        u = variables.to_u([float(je.get_param(engine, n)) for n in variables.names])
        opt_state = adam.init(jnp.asarray(u))
        current = evaluate(u)
        if spec.slap and spec.slap_limit is None and "slap_energy" in current.q:
            spec = spec.with_baseline(current.q)
        f0 = max(abs(float(obj.objective(current.q, spec))), 1e-30)
        lam = np.zeros(len(obj.constraint_vector(current.q, spec)[1]))
        prev_violation = np.inf
        hessian = None  # quasi-Newton estimate of L's Hessian less the penalty part
        history, k0, stop = [], 0, ""
        skipped = spec.skipped(set(current.q))

    grad_parts = jax.jacrev(lambda q: (obj.objective(q, spec), obj.constraint_vector(q, spec)[0]))

    def merit(point: _Point) -> _Merit:
        f = float(obj.objective(point.q, spec))
        g, gnames = obj.constraint_vector(point.q, spec)
        g = np.asarray(g)
        psi, shifted = _psi_grad(g, lam, mu)
        lagrangian = f / f0 + float(np.sum(psi))
        if not (point.ok and np.isfinite(lagrangian)):
            lagrangian = np.inf
        grad = df = dg = None
        if point.dq is not None:
            df_dq, dg_dq = grad_parts(point.q)
            # chain rule over the differentiated quantities (the others enter neither f nor g)
            dq = point.dq
            df = sum(
                np.tensordot(np.asarray(df_dq[n]), dq[n], axes=np.ndim(point.q[n])) for n in dq
            )
            dg = sum(
                np.tensordot(np.asarray(dg_dq[n]), dq[n], axes=np.ndim(point.q[n])).reshape(
                    len(g), len(cols)
                )
                for n in dq
            )
            dg = np.asarray(dg).reshape(len(g), len(cols))
            df = np.asarray(df, dtype=np.float64).reshape(len(cols)) / f0
            grad = df + shifted @ dg
        return _Merit(f, g, gnames, lagrangian, grad, df, dg, shifted)

    def direction(point: _Point, m: _Merit) -> np.ndarray:
        """The quasi-Newton direction from `point` (the line search projects u + t d into
        the box), or a projected gradient step where that is no descent direction."""
        scale = max(float(np.max(np.abs(m.grad))), 1e-300)
        active = m.shifted > 0.0  # the penalty's Gauss-Newton part is known exactly
        curvature = hessian + mu * m.dg[active].T @ m.dg[active]
        d = _cap(_projected_newton_step(point.u, m.grad, curvature))
        if float(m.grad @ (np.clip(point.u + d, 0.0, 1.0) - point.u)) < 0.0:
            return d
        # not a descent direction once projected: a projected gradient step instead
        return _cap(np.clip(point.u - learning_rate / scale * m.grad, 0.0, 1.0) - point.u)

    def _cap(d: np.ndarray) -> np.ndarray:
        longest = float(np.max(np.abs(d), initial=0.0))
        return d if longest <= max_move else d * (max_move / longest)

    def line_search(point: _Point, m: _Merit, d: np.ndarray):
        """The first point u + t d (t = 1, then backtracking) with sufficient decrease of
        L, evaluated with its gradients; None when `max_backtracks` more trials fail."""
        slope = float(m.grad @ d)
        if not slope < 0.0:
            return None
        t = 1.0
        for trial in range(max_backtracks + 1):
            candidate = evaluate(np.clip(point.u + t * d, 0.0, 1.0), gradient=trial == 0)
            value = merit(candidate).lagrangian
            decrease = float(m.grad @ (candidate.u - point.u))  # along the projected arc
            if value <= m.lagrangian + ARMIJO * min(decrease, 0.0):
                return candidate if candidate.dq is not None else evaluate(candidate.u)
            # minimiser of the quadratic through L(0), L'(0) and L(t), kept in [t/10, t/2]
            excess = value - m.lagrangian - t * slope
            t_new = -slope * t * t / (2.0 * excess) if np.isfinite(value) else 0.1 * t
            t = float(np.clip(t_new, 0.1 * t, 0.5 * t))
        return None

    for k in range(k0, steps):
        if stop:
            break
        if current is None:
            current = evaluate(u, counted=method == "adam")  # a quasi-Newton run counted it
        m = merit(current)
        if hessian is None:
            hessian = np.eye(len(u)) * max(float(np.max(np.abs(m.grad))), 1e-300) / learning_rate
        violation = float(np.max(m.g, initial=0.0))
        feasible = current.ok and violation <= ctol
        pgrad = np.clip(u - m.grad, 0.0, 1.0) - u
        row = dict(
            step=k,
            objective=m.f,
            objective_rel=m.f / f0,
            lagrangian=m.lagrangian,
            grad_norm=float(np.linalg.norm(pgrad)),
            max_violation=violation,
            mu=mu,
            ok=int(current.ok),
            feasible=int(feasible),
            simulations=count["simulations"],
            gradients=count["gradients"],
        )
        row.update(
            {
                c: float(x / s)
                for c, x, s in zip(
                    variables.columns(), variables.from_u(u), variables.scale, strict=True
                )
            }
        )
        row.update({f"g_{n}": float(v) for n, v in zip(m.gnames, m.g, strict=True)})
        row.update({f"lambda_{n}": float(v) for n, v in zip(m.gnames, lam, strict=True)})
        row.update(
            {f"x_{n}": float(v) for n, v in zip(variables.names, variables.from_u(u), strict=True)}
        )
        # the step from u (taken before writing, so the saved state is the next one)
        if _converged_row(row, tol, ctol):
            stop = "converged"
        elif method == "adam":
            updates, opt_state = adam.update(jnp.asarray(m.grad), opt_state)
            u = np.clip(u + np.asarray(updates), 0.0, 1.0)
            current = None
        else:
            nxt = line_search(current, m, direction(current, m))
            if nxt is None:
                stop = "line search"
            else:
                new = merit(nxt)  # the BFGS part: the Hessian of L less its penalty term
                y = new.df - m.df + new.shifted @ (new.dg - m.dg)
                hessian = _bfgs_update(hessian, nxt.u - current.u, y)
                u, current = nxt.u, nxt
                m, violation = new, float(np.max(new.g, initial=0.0))  # for the multipliers
        solved = row["grad_norm"] <= tol  # the subproblem is solved, the constraints not yet
        if not stop and ((k + 1) % inner == 0 or solved) and len(m.g):
            lam = np.maximum(0.0, lam + mu * m.g)
            if violation > 0.25 * prev_violation:
                mu = min(10.0 * mu, 1e4)
            prev_violation = violation
        if not stop and k + 1 == steps:
            stop = "steps"
        history.append(row)
        if out is not None:
            leaves = jax.tree_util.tree_leaves(opt_state)
            write_bytes(out / "history.csv", _csv_bytes(history))
            write_npz(
                state_path,
                settings=np.array(settings),
                u=u,
                lam=lam,
                mu=np.array(mu),
                f0=np.array(f0),
                slap=np.array([] if spec.slap_limit is None else spec.slap_limit),
                prev_violation=np.array(prev_violation),
                hessian=np.array([]) if hessian is None else hessian,
                count=np.array(json.dumps(count)),
                stop=np.array(stop),
                history=np.array(json.dumps(history)),
                skipped=np.array(json.dumps(skipped)),
                starts=np.array([]) if pipeline.starts is None else pipeline.starts,
                previous_starts=np.array([])
                if pipeline.previous_starts is None
                else pipeline.previous_starts,
                **{f"adam_{i}": np.asarray(x) for i, x in enumerate(leaves)},
            )
        if progress is not None:
            progress(k + 1, steps, row)
        if callback is not None:
            callback(k, row)
    feasible_rows = [r for r in history if r["feasible"]]
    best = min(feasible_rows, key=lambda r: r["objective"]) if feasible_rows else history[0]
    return OptimiseResult(
        x={n: best[f"x_{n}"] for n in variables.names},
        objective=best["objective"],
        feasible=bool(feasible_rows),
        converged=stop == "converged",
        steps=len(history),
        history=history,
        skipped=skipped,
        evaluations=pipeline.evaluations - evaluations0,
        simulations=count["simulations"],
        gradients=count["gradients"],
        stop=stop or "steps",
    )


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
