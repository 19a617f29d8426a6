"""The options of `simulate` as small frozen modules, one family per question.

    run=       Periodic() | Transient(cycles=N)      what is simulated
    model=     Model(...)                            which degrees of freedom and loads
    solver=    Rodas4() | Ros34PW2() | Kvaerno5()    the ODE solver and its tolerances
    adjoint=   CheckpointAdjoint() | DiscreteAdjoint()   reverse mode through a transient
    output=    Output(n_save=...)                    the saved crank-angle grid

Each family has one abstract base (`AbstractRun`, `AbstractSolver`, `AbstractAdjoint`,
`AbstractTangents`); the concrete classes are final. Every field that selects a compiled
program (tolerances, step limits, grid sizes, flags) is static, so two equal options share
one compilation. Each class checks its fields where it is built and raises a one-line
ValueError naming the class, the field and its allowed range; checks between options
(the discrete adjoint needs ROS34PW2 and a transient run) are `simulate`'s.

`options_from_keywords` translates the keyword form of earlier releases (`rtol=`,
`solver="ros34pw2"`, `secondary_motion=False`, ...) into these objects.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check(owner, name: str, ok: bool, allowed: str) -> None:
    """A one-line ValueError `Class.field=value: allowed ...` unless ok."""
    if not ok:
        value = getattr(owner, name)
        raise ValueError(f"{type(owner).__name__}.{name}={value!r}: allowed {allowed}")


def _positive(owner, name: str, none_allowed: bool = False) -> None:
    value = getattr(owner, name)
    if none_allowed and value is None:
        return
    ok = _is_number(value) and 0.0 < value < math.inf
    _check(owner, name, ok, ("None or " if none_allowed else "") + "a finite number > 0")


def _integer(owner, name: str, least: int, none_allowed: bool = False) -> None:
    value = getattr(owner, name)
    if none_allowed and value is None:
        return
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= least
    _check(owner, name, ok, ("None or " if none_allowed else "") + f"an integer >= {least}")


def _flag(owner, name: str) -> None:
    _check(owner, name, isinstance(getattr(owner, name), bool), "True or False")


# ---------------------------------------------------------------- tangents


class AbstractTangents(eqx.Module):
    """How a periodic run's gradient gets the kept cycle's tangents (`numerics.periodic`).

    Attributes:
        tol_ratio: the tangent pass runs at the solver's rtol and atol times this
            (floored at 1e-12); None: the pass's default
            (`numerics.periodic.default_tangent_tol_ratio`).
    """

    tol_ratio: eqx.AbstractVar[float | None]

    def __check_init__(self):
        _positive(self, "tol_ratio", none_allowed=True)


class SensitivityTangents(AbstractTangents, strict=True):
    """ROS34PW2 steps carrying the tangents beside the state, their error controlled with
    the state's (`numerics.sensitivity`), whatever solver found the orbit. The default;
    tol_ratio None: 1, or 3 with an elastic crank or rod."""

    tol_ratio: float | None = eqx.field(static=True, default=None)


class ForwardModeTangents(AbstractTangents, strict=True):
    """`jax.jvp` through the primal solver (`diffrax.ForwardMode`), its step control on the
    state alone; tol_ratio None: 1e-2."""

    tol_ratio: float | None = eqx.field(static=True, default=None)


# ---------------------------------------------------------------- runs


class AbstractRun(eqx.Module):
    """What `simulate` computes: the periodic steady state or a transient from rest."""


class Periodic(AbstractRun, strict=True):
    """The periodic steady state, by single shooting on one cycle (Broyden on
    Phi(z) - z) and differentiated implicitly (`numerics.periodic`).

    Attributes:
        newton_tol: tolerance on the RMS periodicity residual of the scaled state; None:
            100 x the solver's rtol (the one-cycle map carries integration noise of
            ~10-30 rtol in the ring-film component, so a tighter default only spends
            cycles on noise).
        max_newton: most cycles the search may integrate (the warm-up included).
        warmup_cycles: plain transient cycles from rest before Broyden starts learning.
        tangents: how `jax.grad` gets the kept cycle's tangents.
        start: where the search starts instead of from rest: the `Result.orbit_start`
            (or that Result) of an earlier periodic run of the same model, e.g. of a
            nearby design (continuation). The search then skips the warm-up cycle; on the
            E6 model within a few percent of a design it takes 2 cycles instead of 4
            (docs/performance.md). A start with a non-finite entry searches from rest, so
            under `jit` or `vmap` one program serves cold and warm starts.
    """

    newton_tol: float | None = eqx.field(static=True, default=None)
    max_newton: int = eqx.field(static=True, default=30)
    warmup_cycles: int = eqx.field(static=True, default=1)
    tangents: AbstractTangents = SensitivityTangents()
    start: Any = None

    def __check_init__(self):
        _positive(self, "newton_tol", none_allowed=True)
        _integer(self, "max_newton", 1)
        _integer(self, "warmup_cycles", 0)
        _check(
            self,
            "tangents",
            isinstance(self.tangents, AbstractTangents),
            "SensitivityTangents() or ForwardModeTangents()",
        )


class Transient(AbstractRun, strict=True):
    """N cycles from the initial state (set speed, everything else at rest), the last one
    kept.

    Attributes:
        cycles: cycles to run, N >= 1.
    """

    cycles: int = eqx.field(static=True)

    def __check_init__(self):
        _integer(self, "cycles", 1)


# ---------------------------------------------------------------- model


class Model(eqx.Module, strict=True):
    """The degrees of freedom and loads modelled (all static: they select the program).

    Attributes:
        secondary_motion: the piston's lateral motion and tilt in the skirt films.
        journal_motion: the crank journals' motion in the main bearings.
        conjunctions: the ring film and the friction of ring, skirt and main bearings;
            False gives the frictionless mechanism (the energy balance of gas and load
            only). All three False is the rigid "foundation" model.
        skirt_friction_moment: apply skirt friction at the skirt surface (its tilting
            moment about the pin) rather than on the piston axis.
        elastic: model the engine's elastic bodies where it has them: the crankshaft
            (Craig-Bampton modes; it needs the journal motion, the bearings carry the
            crank, so without journal motion the crank is rigid) and the connecting rod.
            False: rigid bodies.
        prescribed_speed: the crank turns at the set speed (the drive supplies whatever
            torque that takes); False: a dynamometer absorbs the load torque through a
            speed governor.
    """

    secondary_motion: bool = eqx.field(static=True, default=True)
    journal_motion: bool = eqx.field(static=True, default=True)
    conjunctions: bool = eqx.field(static=True, default=True)
    skirt_friction_moment: bool = eqx.field(static=True, default=False)
    elastic: bool = eqx.field(static=True, default=True)
    prescribed_speed: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        for name in (
            "secondary_motion",
            "journal_motion",
            "conjunctions",
            "skirt_friction_moment",
            "elastic",
            "prescribed_speed",
        ):
            _flag(self, name)


# ---------------------------------------------------------------- solvers


class AbstractSolver(eqx.Module):
    """The ODE solver of every cycle and its step control.

    Attributes:
        rtol, atol: the PI step-size controller's tolerances on the scaled state (order-one
            variables). At the default 1e-6 the coupled E6's total friction is within 3e-6
            of its value at 1e-7 (docs/validation.md).
        max_steps: solver step limit per cycle.
    """

    rtol: eqx.AbstractVar[float]
    atol: eqx.AbstractVar[float]
    max_steps: eqx.AbstractVar[int]

    def __check_init__(self):
        _positive(self, "rtol")
        _positive(self, "atol")
        _integer(self, "max_steps", 1)


class Rodas4(AbstractSolver, strict=True):
    """RODAS4, a Rosenbrock method: one Jacobian and LU factorisation a step
    (`numerics.solvers.rodas4`). The default."""

    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-6)
    max_steps: int = eqx.field(static=True, default=20_000)


class Ros34PW2(AbstractSolver, strict=True):
    """ROS34PW2, a Rosenbrock-W method of order 3 (`numerics.solvers.ros34pw2`): its
    derivatives hold the Jacobian constant, so gradients need no second derivatives.

    Attributes:
        jacobian_age: accepted steps one Jacobian serves (1: a fresh one every step; more
            saves Jacobians in unbatched runs and costs steps).
    """

    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-6)
    max_steps: int = eqx.field(static=True, default=20_000)
    jacobian_age: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        _integer(self, "jacobian_age", 1)


class Kvaerno5(AbstractSolver, strict=True):
    """diffrax's Kvaerno5 (ESDIRK, Newton iterations in every stage)."""

    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-6)
    max_steps: int = eqx.field(static=True, default=20_000)


# ---------------------------------------------------------------- adjoints


class AbstractAdjoint(eqx.Module):
    """How reverse mode (`jax.grad`) differentiates a transient run's cycles. A periodic
    run's gradient is implicit (`Periodic.tangents`) and uses none."""


class CheckpointAdjoint(AbstractAdjoint, strict=True):
    """diffrax's checkpointed reverse pass through the solver's loop. The default.

    Attributes:
        checkpoints: solver states stored per cycle (None: diffrax's default,
            ~sqrt(2 max_steps)); steps beyond it are recomputed more than once. More costs
            memory (~0.3 kB each for the rigid coupled model).
    """

    checkpoints: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        _integer(self, "checkpoints", 1, none_allowed=True)


class DiscreteAdjoint(AbstractAdjoint, strict=True):
    """The discrete adjoint of ROS34PW2's steps (`numerics.adjoint`), ~2x faster than the
    checkpointed pass; only with `Ros34PW2(jacobian_age=1)` and a `Transient` run, and
    `jax.jvp` through it is not defined."""


# ---------------------------------------------------------------- output


class Output(eqx.Module, strict=True):
    """What the Result keeps.

    Attributes:
        n_save: points of the uniform crank-angle output grid of the kept cycle.
    """

    n_save: int = eqx.field(static=True, default=720)

    def __check_init__(self):
        _integer(self, "n_save", 1)


# ---------------------------------------------------------------- the keyword form

SOLVERS = {"rodas4": Rodas4, "ros34pw2": Ros34PW2, "kvaerno5": Kvaerno5}
"""Solver names (the keyword form, the CLI's --solver) -> their option classes."""
ADJOINTS = {"checkpoint": CheckpointAdjoint, "discrete": DiscreteAdjoint}
"""Adjoint names of the keyword form -> their option classes."""
TANGENTS = {"sensitivity": SensitivityTangents, "forward_mode": ForwardModeTangents}
"""Tangent-pass names (the keyword form's tangent_pass) -> their option classes."""
_DRIVES = ("dynamometer", "prescribed_speed")

OLD_KEYWORDS = {
    "run": (
        "newton_tol",
        "max_newton",
        "warmup_cycles",
        "tangent_pass",
        "tangent_tol_ratio",
        "start",
    ),
    "model": (
        "drive",
        "secondary_motion",
        "journal_motion",
        "conjunctions",
        "skirt_friction_moment",
        "elastic",
    ),
    "solver": ("solver", "rtol", "atol", "max_steps", "jacobian_age"),
    "adjoint": ("adjoint", "checkpoints"),
    "output": ("n_save",),
}
"""The keyword arguments of earlier releases, by the option that replaces them (`cycles`
stays a keyword of its own)."""


def _choice(name: str, value, table) -> type:
    if value not in table:
        raise ValueError(f"{name}={value!r}: allowed {tuple(table)}")
    return table[value]


def _run_of(old: dict, cycles) -> AbstractRun | None:
    start = old.pop("start", None)
    if start is not None and cycles is not None:
        raise ValueError(f"start: allowed with cycles=None (periodic runs), not cycles={cycles}")
    if cycles is not None:
        if old:
            given = ", ".join(old)
            raise ValueError(f"{given}: periodic-run settings; not allowed with cycles={cycles}")
        return Transient(cycles=cycles)
    if not old and start is None:
        return None
    kind = _choice("tangent_pass", old.get("tangent_pass", "sensitivity"), TANGENTS)
    return Periodic(
        newton_tol=old.get("newton_tol"),
        max_newton=old.get("max_newton", 30),
        warmup_cycles=old.get("warmup_cycles", 1),
        tangents=kind(tol_ratio=_float_or_none(old.get("tangent_tol_ratio"))),
        start=start,
    )


def _float_or_none(value):
    return float(value) if _is_number(value) else value


def _solver_of(old: dict) -> AbstractSolver | None:
    if not old:
        return None
    kind = _choice("solver", old.get("solver", "rodas4"), SOLVERS)
    fields = {k: old[k] for k in ("rtol", "atol", "max_steps") if k in old}
    age = old.get("jacobian_age", 1)
    if kind is Ros34PW2:
        return Ros34PW2(**fields, jacobian_age=age)
    if age != 1:
        raise ValueError(
            f"jacobian_age={age!r}: only solver='ros34pw2' keeps a Jacobian; allowed 1 with "
            f"solver={old.get('solver', 'rodas4')!r}"
        )
    return kind(**fields)


def _model_of(old: dict) -> Model | None:
    if not old:
        return None
    drive = old.pop("drive", "dynamometer")
    if drive not in _DRIVES:
        raise ValueError(f"drive={drive!r}: allowed {_DRIVES}")
    return Model(**old, prescribed_speed=drive == "prescribed_speed")


def _adjoint_of(old: dict) -> AbstractAdjoint | None:
    if not old:
        return None
    kind = _choice("adjoint", old.get("adjoint", "checkpoint"), ADJOINTS)
    if kind is DiscreteAdjoint:
        if old.get("checkpoints") is not None:
            raise ValueError("checkpoints: allowed with adjoint='checkpoint' only")
        return DiscreteAdjoint()
    return CheckpointAdjoint(checkpoints=old.get("checkpoints"))


def options_from_keywords(old: dict, cycles=None) -> dict:
    """The option objects that the keyword form `old` (`OLD_KEYWORDS`' names) with
    `cycles` means: {"run": ..., "model": ..., ...}, None where it says nothing.
    An unknown keyword is a TypeError, as for any function."""
    known = {k for names in OLD_KEYWORDS.values() for k in names}
    unknown = sorted(set(old) - known)
    if unknown:
        raise TypeError(f"simulate() got an unexpected keyword argument {unknown[0]!r}")
    part = {
        family: {k: old[k] for k in names if k in old} for family, names in OLD_KEYWORDS.items()
    }
    return {
        "run": _run_of(part["run"], cycles),
        "model": _model_of(part["model"]),
        "solver": _solver_of(part["solver"]),
        "adjoint": _adjoint_of(part["adjoint"]),
        "output": Output(n_save=old["n_save"]) if "n_save" in old else None,
    }


def replacement_hint(old: dict) -> str:
    """A sentence naming the keywords in `old` and the options that replace them."""
    lines = []
    for family, names in OLD_KEYWORDS.items():
        given = [k for k in names if k in old]
        if given:
            lines.append(f"{', '.join(given)} -> {family}=")
    return "; ".join(lines)
