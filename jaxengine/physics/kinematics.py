"""Exact slider-crank kinematics with crank and gudgeon-pin offsets (no series expansions).

Conventions (shared with the dynamics):

* Axes: ``y`` along the bore axis toward the head, ``x`` lateral, positive toward the
  major thrust side, ``z`` along the crank axis.
* The crank axis sits at ``(x, y) = (e_c, 0)``, ``e_c = geometry.crank_offset``. The
  *geometric* crank angle ``phi`` is measured from ``+y``, counter-clockwise about ``+z``:
  the crankpin is at ``(e_c - r sin(phi), r cos(phi))``, ``r = stroke / 2``.
* The gudgeon pin is at ``x = e_p + lateral`` (``e_p = geometry.pin_offset``; ``lateral``
  is any piston lateral displacement the dynamics adds, held constant in the rate
  functions) and height ``y = r cos(phi) + l cos(beta)``.
* The conrod angle ``beta`` is measured from the bore axis, positive when the small end
  lies toward ``+x`` of the big end: ``sin(beta) = (e + r sin(phi)) / l`` with
  ``e = e_p + lateral - e_c``. In the power stroke ``beta > 0`` and the rod pushes the
  piston toward ``+x``, the thrust side.
* The *cycle* crank angle is ``theta = phi - phi_TDC`` (0 = firing TDC); one four-stroke
  cycle is ``theta`` in ``[-2 pi, 2 pi)``.

Every function is pure, broadcasts over its array arguments and works under ``jit``,
``grad``, ``vmap`` and ``jvp``. Lengths in m, angles in rad, times in s.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ..design.params import Geometry

CYCLE = 4.0 * math.pi
"""Crank angle of one four-stroke cycle [rad]."""


def _offset(geometry: Geometry, lateral=0.0) -> jax.Array:
    """Net offset e = e_p + lateral - e_c of the pin from the crank axis [m]."""
    return geometry.pin_offset + lateral - geometry.crank_offset


def tdc_angle(geometry: Geometry) -> jax.Array:
    """Geometric crank angle of top dead centre [rad]: sin(phi) = -e / (l + r), cos > 0."""
    e = _offset(geometry)
    return -jnp.arcsin(e / (geometry.conrod_length + geometry.crank_radius))


def bdc_angle(geometry: Geometry) -> jax.Array:
    """Geometric crank angle of bottom dead centre [rad]: sin(phi) = e / (l - r), cos < 0.

    Returned in (pi/2, 3 pi/2).
    """
    e = _offset(geometry)
    return jnp.pi - jnp.arcsin(e / (geometry.conrod_length - geometry.crank_radius))


def exact_stroke(geometry: Geometry) -> jax.Array:
    """Piston travel between the dead centres [m]: sqrt((l+r)^2 - e^2) - sqrt((l-r)^2 - e^2)."""
    e = _offset(geometry)
    l, r = geometry.conrod_length, geometry.crank_radius
    return jnp.sqrt((l + r) ** 2 - e**2) - jnp.sqrt((l - r) ** 2 - e**2)


def geometric_angle(theta, geometry: Geometry) -> jax.Array:
    """Geometric crank angle phi = theta + phi_TDC [rad] of the cycle angle theta [rad]."""
    return theta + tdc_angle(geometry)


def cycle_angle(phi, geometry: Geometry) -> jax.Array:
    """Cycle crank angle theta = phi - phi_TDC [rad] (0 = TDC), not wrapped."""
    return phi - tdc_angle(geometry)


def crankpin_position(phi, geometry: Geometry) -> tuple[jax.Array, jax.Array]:
    """Crankpin centre (x, y) = (e_c - r sin(phi), r cos(phi)) [m]."""
    r = geometry.crank_radius
    return geometry.crank_offset - r * jnp.sin(phi), r * jnp.cos(phi)


def _rod_sine(phi, geometry: Geometry, lateral=0.0) -> jax.Array:
    """sin(beta) = (e + r sin(phi)) / l [-]."""
    return (_offset(geometry, lateral) + geometry.crank_radius * jnp.sin(phi)) / (
        geometry.conrod_length
    )


def conrod_angle(phi, geometry: Geometry, lateral=0.0) -> jax.Array:
    """Conrod angle from the bore axis [rad]: beta = arcsin((e + r sin(phi)) / l).

    Positive when the small end lies toward +x (the thrust side) of the big end.
    """
    return jnp.arcsin(_rod_sine(phi, geometry, lateral))


def conrod_angle_rate(phi, omega, geometry: Geometry, lateral=0.0) -> jax.Array:
    """d(beta)/dt [rad/s] = r cos(phi) omega / (l cos(beta)), lateral held fixed."""
    cos_beta = jnp.cos(conrod_angle(phi, geometry, lateral))
    return geometry.crank_radius * jnp.cos(phi) * omega / (geometry.conrod_length * cos_beta)


def conrod_angle_acceleration(phi, omega, alpha, geometry: Geometry, lateral=0.0) -> jax.Array:
    """d^2(beta)/dt^2 [rad/s^2], lateral held fixed.

    From l sin(beta) = e + r sin(phi) differentiated twice:
    ``beta'' = (r (cos(phi) alpha - sin(phi) omega^2) / l + sin(beta) beta'^2) / cos(beta)``,
    with alpha = d(omega)/dt the crank angular acceleration [rad/s^2].
    """
    beta = conrod_angle(phi, geometry, lateral)
    beta_dot = conrod_angle_rate(phi, omega, geometry, lateral)
    s_ddot = (
        geometry.crank_radius
        * (jnp.cos(phi) * alpha - jnp.sin(phi) * omega**2)
        / geometry.conrod_length
    )
    return (s_ddot + jnp.sin(beta) * beta_dot**2) / jnp.cos(beta)


def piston_position(phi, geometry: Geometry, lateral=0.0) -> jax.Array:
    """Gudgeon-pin height along the bore axis [m]: y = r cos(phi) + sqrt(l^2 - (l sin(beta))^2)."""
    l = geometry.conrod_length
    s = _rod_sine(phi, geometry, lateral)
    return geometry.crank_radius * jnp.cos(phi) + l * jnp.sqrt(1.0 - s**2)


def piston_position_derivative(phi, geometry: Geometry, lateral=0.0) -> jax.Array:
    """dy/dphi [m/rad] = -r sin(phi + beta) / cos(beta)."""
    beta = conrod_angle(phi, geometry, lateral)
    return -geometry.crank_radius * jnp.sin(phi + beta) / jnp.cos(beta)


def piston_velocity(phi, omega, geometry: Geometry, lateral=0.0) -> jax.Array:
    """Pin velocity along the bore axis [m/s]: dy/dt = -r sin(phi + beta) omega / cos(beta)."""
    return piston_position_derivative(phi, geometry, lateral) * omega


def piston_acceleration(phi, omega, alpha, geometry: Geometry, lateral=0.0) -> jax.Array:
    """Pin acceleration along the bore axis [m/s^2].

    ``y'' = -r (cos(phi) omega^2 + sin(phi) alpha) - l (cos(beta) beta'^2 + sin(beta) beta'')``,
    with omega, alpha the crank angular velocity [rad/s] and acceleration [rad/s^2].
    """
    l, r = geometry.conrod_length, geometry.crank_radius
    beta = conrod_angle(phi, geometry, lateral)
    beta_dot = conrod_angle_rate(phi, omega, geometry, lateral)
    beta_ddot = conrod_angle_acceleration(phi, omega, alpha, geometry, lateral)
    return -r * (jnp.cos(phi) * omega**2 + jnp.sin(phi) * alpha) - l * (
        jnp.cos(beta) * beta_dot**2 + jnp.sin(beta) * beta_ddot
    )


def piston_area(geometry: Geometry) -> jax.Array:
    """Bore cross-section (pi/4) bore^2 [m^2]."""
    return 0.25 * jnp.pi * geometry.bore**2


def displacement_volume(geometry: Geometry) -> jax.Array:
    """Swept volume V_d = (pi/4) bore^2 * exact_stroke [m^3]."""
    return piston_area(geometry) * exact_stroke(geometry)


def clearance_volume(geometry: Geometry, compression_ratio) -> jax.Array:
    """Clearance volume V_c = V_d / (CR - 1) [m^3]."""
    return displacement_volume(geometry) / (compression_ratio - 1.0)


def cylinder_volume(theta, geometry: Geometry, compression_ratio) -> jax.Array:
    """Cylinder volume [m^3] at cycle angle theta [rad]: V_c + (pi/4) bore^2 (y_TDC - y).

    ``y_TDC = sqrt((l + r)^2 - e^2)`` is the pin height at TDC. The piston lateral motion
    is ignored here (a micrometre effect on a millimetre-scale clearance height).
    """
    y_tdc = jnp.sqrt((geometry.conrod_length + geometry.crank_radius) ** 2 - _offset(geometry) ** 2)
    y = piston_position(geometric_angle(theta, geometry), geometry)
    return clearance_volume(geometry, compression_ratio) + piston_area(geometry) * (y_tdc - y)


def cylinder_volume_rate(theta, geometry: Geometry) -> jax.Array:
    """dV/dtheta [m^3/rad] = -(pi/4) bore^2 dy/dphi at phi = theta + phi_TDC."""
    dy = piston_position_derivative(geometric_angle(theta, geometry), geometry)
    return -piston_area(geometry) * dy
