"""Normalised sensitivities d ln q / d ln p of every quantity to every design parameter.

All of them come from one reverse-mode pass (`Pipeline.jacobian`: `jax.jacrev`, its
cotangents vmapped). For a parameter whose value is zero (the E6's crank and pin offsets)
ln p is undefined; its column is then (1 / q) dq/dp times one unit of the parameter (1 mm),
the change of ln q per unit, and is labelled so.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

import jaxengine as je

from .pipeline import Pipeline
from .problem import scale_of


def sensitivity_table(engine: je.Engine, *, options=None, pipeline: Pipeline | None = None):
    """(quantities, values, params, normaliser, S) at the engine's design.

    Returns:
        quantities: names (losses, FMEPs, film ratios, asperity loads, slap energy);
        values: their values (SI); params: `je.design_params(engine)`; normaliser: the p used for
        each column (its value, or one unit where the value is zero); S: (Q, P) with
        S[i, j] = normaliser_j / q_i * d q_i / d p_j.
    """
    pipeline = pipeline or Pipeline(engine, options)
    q, jac, ok = pipeline.jacobian(pipeline.p0)
    if not np.all(ok):
        raise je.SimulationError("the baseline simulation failed; no sensitivities")
    names = [k for k in q if not k.startswith("fmep_")]
    p = pipeline.p0
    norm = np.array(
        [v if v != 0 else scale_of(n, engine)[0] for n, v in zip(pipeline.params, p, strict=True)]
    )
    values = np.array([float(q[k]) for k in names])
    dq = np.stack([np.asarray(jac[k]).reshape(-1) for k in names])
    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.where(values[:, None] != 0, dq * norm[None, :] / values[:, None], 0.0)
    return names, values, list(pipeline.params), norm, S


def column_labels(engine: je.Engine) -> list[str]:
    """`d ln q / d ln p` column names: `crank_offset` or `crank_offset(per_mm)` at zero."""
    out = []
    for n in je.design_params(engine):
        if float(je.get_param(engine, n)) == 0:
            out.append(f"{n}(per_{scale_of(n, engine)[1]})")
        else:
            out.append(n)
    return out


def write_csv(path, engine, names, values, S) -> None:
    """sensitivity.csv: one row per quantity, its value (SI) and one column per parameter."""
    buffer = io.StringIO()
    w = csv.writer(buffer, lineterminator="\n")
    w.writerow(["quantity", "value_si", *column_labels(engine)])
    for n, v, row in zip(names, values, S, strict=True):
        w.writerow([n, repr(float(v)), *(repr(float(x)) for x in row)])
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(buffer.getvalue())
    os.replace(tmp, path)
