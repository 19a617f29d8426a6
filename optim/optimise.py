"""Constrained design optimisation: augmented Lagrangian, projected optax steps, resumable.

Minimise f(x) subject to g_i(x) <= 0 (`objectives.constraints`) and lo <= x <= hi.

- Variables: each design parameter in its engineering unit (offsets mm, clearances um,
  ring tension and the rest relative to the preset) mapped affinely onto u in [0, 1] by
  its bounds, so every variable is of order one; bounds are kept by projection (clip).
- Constraints: the augmented Lagrangian of Rockafellar for inequalities,
  L = f/f0 + sum_i [ max(0, lam_i + mu g_i)^2 - lam_i^2 ] / (2 mu),
  minimised by projected Adam steps; every `inner` steps the multipliers are updated,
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
from jaxengine.config import ConfigError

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
        names = check_names(names)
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
        feasible: whether any step was feasible (every g <= 0 and the simulation ok).
        converged: whether the stopping test passed.
        steps: steps taken in all (including those of earlier, resumed runs).
        history: one dict per step.
        skipped: constraints asked for that the model cannot evaluate.
        evaluations: simulations (with their gradients) run.
    """

    x: dict
    objective: float
    feasible: bool
    converged: bool
    steps: int
    history: list
    skipped: list
    evaluations: int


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


def _settings(variables, spec, options, lr, inner) -> str:
    return json.dumps(
        dict(
            names=variables.names,
            lo=variables.lo.tolist(),
            hi=variables.hi.tolist(),
            spec=dataclasses.asdict(spec),
            options={k: repr(v) for k, v in sorted(options.items())},
            lr=lr,
            inner=inner,
        ),
        sort_keys=True,
        default=repr,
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
    learning_rate: float = 0.05,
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
        names: any subset of `je.DESIGN_PARAMS`.
        spec: objective and constraints (default: total friction, no constraints).
        options: `je.simulate` keyword arguments (model and numerics).
        bounds: name -> (lo, hi) SI (default `problem.default_bounds`).
        steps: most steps in all, counting those of a resumed run.
        tol, ctol: stopping tolerances on the projected gradient (in the unit-box
            variables) and on constraint violation and complementarity.
        learning_rate: Adam step size in the unit-box variables.
        inner: steps between multiplier updates.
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
    options = dict(options or {})
    variables = Variables.make(engine, names, bounds)
    pipeline = pipeline or Pipeline(engine, options, spec.points_array())
    cols = [je.DESIGN_PARAMS.index(n) for n in variables.names]
    width = variables.hi - variables.lo
    settings = _settings(variables, spec, options, learning_rate, inner)
    out = None if out is None else Path(out)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    adam = optax.adam(learning_rate)

    def evaluate(u):
        p = pipeline.full(variables.names, variables.from_u(u))
        q, jac, ok = pipeline.jacobian(p, keys=spec.quantity_keys())
        return q, {k: v[..., cols] * width for k, v in jac.items()}, bool(np.all(ok))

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
        history = json.loads(str(saved["history"]))
        spec = dataclasses.replace(spec, slap_limit=None if slap.size == 0 else float(slap))
        skipped = json.loads(str(saved["skipped"]))
        k0 = len(history)
        pending = None
    else:
        u = variables.to_u([float(je.get_param(engine, n)) for n in variables.names])
        opt_state = adam.init(jnp.asarray(u))
        q, dq, ok = evaluate(u)
        if spec.slap and spec.slap_limit is None and "slap_energy" in q:
            spec = spec.with_baseline(q)
        f0 = max(abs(float(obj.objective(q, spec))), 1e-30)
        lam = np.zeros(len(obj.constraint_vector(q, spec)[1]))
        prev_violation = np.inf
        history, k0 = [], 0
        pending = (q, dq, ok)
        skipped = spec.skipped(set(q))

    def scalar_parts(q):
        f = obj.objective(q, spec)
        g, gnames = obj.constraint_vector(q, spec)
        return f, g, gnames

    grad_parts = jax.jacrev(lambda q: scalar_parts(q)[:2])
    converged = False
    for k in range(k0, steps):
        q, dq, ok = pending if pending is not None else evaluate(u)
        pending = None
        f, g, gnames = (np.asarray(a) if not isinstance(a, list) else a for a in scalar_parts(q))
        df_dq, dg_dq = grad_parts(q)
        # chain rule over the differentiated quantities (the others do not enter f or g)
        df = sum(np.tensordot(np.asarray(df_dq[n]), dq[n], axes=np.ndim(q[n])) for n in dq)
        dg = sum(
            np.tensordot(np.asarray(dg_dq[n]), dq[n], axes=np.ndim(q[n])).reshape(len(g), -1)
            for n in dq
        )
        dg = np.asarray(dg).reshape(len(g), len(cols))
        psi, shifted = _psi_grad(g, lam, mu)
        lagrangian = float(f) / f0 + float(np.sum(psi))
        grad = np.asarray(df) / f0 + shifted @ dg
        pgrad = np.clip(u - grad, 0.0, 1.0) - u
        violation = float(np.max(g, initial=0.0))
        feasible = ok and violation <= 0.0
        row = dict(
            step=k,
            objective=float(f),
            objective_rel=float(f) / f0,
            lagrangian=lagrangian,
            grad_norm=float(np.linalg.norm(pgrad)),
            max_violation=violation,
            mu=mu,
            ok=int(ok),
            feasible=int(feasible),
        )
        row.update(
            {
                c: float(x / s)
                for c, x, s in zip(
                    variables.columns(), variables.from_u(u), variables.scale, strict=True
                )
            }
        )
        row.update({f"g_{n}": float(v) for n, v in zip(gnames, g, strict=True)})
        row.update({f"lambda_{n}": float(v) for n, v in zip(gnames, lam, strict=True)})
        row.update(
            {f"x_{n}": float(v) for n, v in zip(variables.names, variables.from_u(u), strict=True)}
        )
        converged = _converged_row(row, tol, ctol)
        # the step from u (computed before writing, so the saved state is the next one)
        if not converged:
            updates, opt_state = adam.update(jnp.asarray(grad), opt_state)
            u = np.clip(u + np.asarray(updates), 0.0, 1.0)
            if (k + 1) % inner == 0 and len(g):
                lam = np.maximum(0.0, lam + mu * g)
                if violation > 0.25 * prev_violation:
                    mu = min(10.0 * mu, 1e4)
                prev_violation = violation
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
                history=np.array(json.dumps(history)),
                skipped=np.array(json.dumps(skipped)),
                **{f"adam_{i}": np.asarray(x) for i, x in enumerate(leaves)},
            )
        if progress is not None:
            progress(k + 1, steps, row)
        if callback is not None:
            callback(k, row)
        if converged:
            break
    feasible_rows = [r for r in history if r["feasible"]]
    best = min(feasible_rows, key=lambda r: r["objective"]) if feasible_rows else history[0]
    return OptimiseResult(
        x={n: best[f"x_{n}"] for n in variables.names},
        objective=best["objective"],
        feasible=bool(feasible_rows),
        converged=bool(history and _converged_row(history[-1], tol, ctol)),
        steps=len(history),
        history=history,
        skipped=skipped,
        evaluations=pipeline.evaluations,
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
