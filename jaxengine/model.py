"""The engine model: applied forces on the mechanism and everything reported about them.

One function, `evaluate`, computes at a state every generalised force that drives the
dynamics *and* every diagnostic channel and power that is reported; the vector field and
the output channels both call it, so no force has a second implementation for reporting.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from . import dynamics, gas
from .dynamics import Mechanism
from .params import Engine

DRIVES = ("dynamometer", "prescribed_speed")


class Model(eqx.Module):
    """Static model structure plus the precomputed cylinder-pressure table."""

    mechanism: Mechanism
    pressure: gas.PressureTable
    drive: str = eqx.field(static=True, default="dynamometer")


def make_model(engine: Engine, mechanism: Mechanism, drive: str = "dynamometer") -> Model:
    if drive not in DRIVES:
        raise ValueError(f"drive={drive!r}: allowed {DRIVES}")
    return Model(mechanism=mechanism, pressure=gas.pressure_table(engine), drive=drive)


def cycle_angle(engine: Engine, phi) -> jax.Array:
    """Cycle crank angle theta [rad] (0 = firing TDC) from the geometric crank angle phi."""
    from .kinematics import tdc_angle

    return phi - tdc_angle(engine.geometry)


def crown_height(engine: Engine) -> jax.Array:
    """Height above the pin [m] where the gas force is applied, on the piston axis
    (the ring belt; any point on the axis gives the same force and pin moment)."""
    return engine.ring.height_above_pin


class Evaluation(eqx.Module):
    """Forces and diagnostics at one state."""

    generalised_force: jax.Array  # N or N m per coordinate (without the drive torque)
    powers: dict  # W, for the energy accumulators (gas, friction per conjunction)
    channels: dict  # reported diagnostics, SI


def evaluate(engine: Engine, model: Model, t, q, qd) -> Evaluation:
    """All applied generalised forces (except the crank drive) and the reported quantities.

    Args:
        t: time, s. q, qd: active coordinates and their rates (SI).
    """
    mech = model.mechanism
    c = dynamics.unpack(mech, q)
    theta = cycle_angle(engine, c["phi"])
    p = gas.cylinder_pressure(theta, model.pressure)
    area = jnp.pi * engine.geometry.bore**2 / 4
    gas_force = -(p - engine.combustion.crankcase_pressure) * area

    def crown(q):
        return dynamics.piston_point(engine, dynamics.unpack(mech, q), crown_height(engine))

    q_gas = dynamics.point_force(crown, q, jnp.stack([jnp.zeros_like(gas_force), gas_force]))
    pin, pin_velocity = jax.jvp(
        lambda q: dynamics.gudgeon_pin(engine, dynamics.unpack(mech, q)), (q,), (qd,)
    )
    channels = {
        "gas_pressure": p,
        "piston_position": pin[1],
        "piston_velocity": pin_velocity[1],
        "gas_force": gas_force,
    }
    powers = {"gas": jnp.dot(q_gas, qd)}
    return Evaluation(generalised_force=q_gas, powers=powers, channels=channels)


def drive_torque(engine: Engine, omega) -> jax.Array:
    """Torque the dynamometer absorbs [N m]: load torque plus the speed governor,
    T = T_load + k_gov (omega - omega_set)."""
    op = engine.operating
    return op.load_torque + op.governor_gain * (omega - op.speed)


def power_names(model: Model) -> tuple[str, ...]:
    """Names of the powers `evaluate` returns (static), accumulated into energies."""
    return ("gas",)
