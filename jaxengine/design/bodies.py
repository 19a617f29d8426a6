"""The elastic bodies' parameters: beam geometry, material and the modes kept.

Every dimension is an array leaf (SI), so the stiffness and mass matrices built from them
(`physics.elastic.components`) are differentiable with respect to it; mesh densities and mode
counts are static. The paper gives none of these dimensions: each default is marked (A) with
its reason, for a Ricardo E6-size engine (bore 76.2 mm, stroke 111.1 mm).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .units import MM


def _leaf(default):
    return eqx.field(default=default, converter=jnp.asarray)


class Steel(eqx.Module):
    """Isotropic elastic material [Pa, Pa, kg/m^3]."""

    young: jax.Array = _leaf(2.1e11)  # (A) forged/carbon steel
    shear: jax.Array = _leaf(2.1e11 / 2.6)  # (A) G = E / (2 (1 + nu)), nu = 0.3
    density: jax.Array = _leaf(7850.0)  # (A) steel


class CrankshaftGeometry(eqx.Module):
    """Single-throw crankshaft with three main journals and a flywheel, SI units.

    Layout along z (from the throw plane): bearing 1 (free end), web 1, crankpin, web 2,
    bearings 2 and 3, flywheel. Each web is a rectangular beam from the crank axis to the
    crankpin (along +y) and on to the counterweight centre (along -y), which carries a
    lumped counterweight mass.
    """

    crank_radius: jax.Array = _leaf(111.1 / 2 * MM)  # (A) E6 stroke 111.1 mm / 2
    journal_radius: jax.Array = _leaf(25.0 * MM)  # (A) as presets.ricardo_e6's main journals
    pin_radius: jax.Array = _leaf(22.0 * MM)  # (A) 44 mm big-end journal, typical E6 size
    pin_length: jax.Array = _leaf(28.0 * MM)  # (A) big-end width + side clearances
    web_thickness: jax.Array = _leaf(18.0 * MM)  # (A) axial web thickness, ~0.3 x bore/4
    web_width: jax.Array = _leaf(75.0 * MM)  # (A) web width across x, ~1.6 x pin diameter
    counterweight_radius: jax.Array = _leaf(45.0 * MM)  # (A) counterweight mass centre
    counterweight_mass: jax.Array = _leaf(0.9)  # kg each (A) balances the rotating mass
    # of pin, webs and big end plus ~half the reciprocating mass
    bearing_positions: jax.Array = _leaf((-0.07, 0.07, 0.11))  # m (A) as presets.ricardo_e6
    flywheel_position: jax.Array = _leaf(0.16)  # m (A) as presets.ricardo_e6
    flywheel_mass: jax.Array = _leaf(30.0)  # kg (A) heavy test-bed flywheel
    flywheel_polar_inertia: jax.Array = _leaf(0.80)  # kg m^2 (A) presets' crank_inertia
    flywheel_diametral_inertia: jax.Array = _leaf(0.40)  # kg m^2 (A) thin disc: half polar
    material: Steel = eqx.field(default_factory=Steel)
    elements_per_segment: int = eqx.field(default=4, static=True)


class ConrodGeometry(eqx.Module):
    """Connecting rod: tapered rectangular shank between big-end and small-end centres.

    The shank's in-plane depth (along x at TDC) tapers linearly from ``big_end_depth`` to
    ``small_end_depth``; its out-of-plane ``width`` (along z) is constant. Each element
    takes the section at its midpoint (a stepped taper, converging with the mesh). The
    eyes, bearing shells, cap and bolts are lumped masses at the two centres.
    """

    length: jax.Array = _leaf(241.0 * MM)  # (A) E6 rod ~241 mm between centres
    width: jax.Array = _leaf(13.0 * MM)  # (A) equivalent solid width of an I-shank;
    # gives a rod of ~0.8 kg, presets.ricardo_e6's conrod mass
    big_end_depth: jax.Array = _leaf(24.0 * MM)  # (A) shank depth next to the big end
    small_end_depth: jax.Array = _leaf(17.0 * MM)  # (A) shank depth next to the small end
    big_end_mass: jax.Array = _leaf(0.25)  # kg (A) eye + cap + bolts + shells; rod ~0.8 kg
    big_end_inertia: jax.Array = _leaf((1.3e-4, 1.3e-4, 2.6e-4))  # kg m^2 (A) ring r=32 mm,
    # about x, y, z through the big-end centre
    small_end_mass: jax.Array = _leaf(0.06)  # kg (A) eye + bush
    small_end_inertia: jax.Array = _leaf((0.7e-5, 0.7e-5, 1.35e-5))  # kg m^2 (A) ring r=15 mm
    material: Steel = eqx.field(default_factory=Steel)
    n_elements: int = eqx.field(default=12, static=True)


class ElasticCrank(eqx.Module):
    """An elastic crankshaft: its beam geometry and what of its modes to keep.

    The crank radius and the bearing positions of `geometry` are replaced by the engine's
    (`crank_modes`), so the beam model and the multibody model share their layout.

    Attributes:
        geometry: beam dimensions [SI] (defaults marked (A) in `components`).
        damping_ratio: modal damping ratio of every kept mode [-] (A: 2 %, typical of
            a steel crankshaft in its bearings).
        stiffness_scale: factor on the beam stiffness [-]; 1 is the steel crank, a large
            value tends to the rigid crank (the stiff-limit check).
        modes: static, elastic modes kept (the lowest free-free ones).
        fixed_interface_modes: static, Craig–Bampton interior modes before the
            orthonormalisation (more than `modes`, so the kept ones converge).
    """

    geometry: CrankshaftGeometry = eqx.field(default_factory=CrankshaftGeometry)
    damping_ratio: jax.Array = eqx.field(default=0.02, converter=jnp.asarray)
    stiffness_scale: jax.Array = eqx.field(default=1.0, converter=jnp.asarray)
    modes: int = eqx.field(default=6, static=True)
    fixed_interface_modes: int = eqx.field(default=16, static=True)


class ElasticRod(eqx.Module):
    """An elastic connecting rod: its beam geometry and what of its modes to keep.

    The rod moves in the chord frame: the line from the big-end centre (on the crankpin)
    to the small-end centre (on the gudgeon pin). Its elastic coordinates are the chord's
    stretch (the Craig–Bampton constraint mode of the small end's axial translation) and
    the lowest `modes` fixed-interface modes with both ends held on the chord: pinned-pinned
    bending in the plane of the mechanism (the ends are free to rotate on their pins).
    The rod length of `geometry` is replaced by the engine's conrod length (`rod_modes`).

    Attributes:
        geometry: beam dimensions [SI] (defaults marked (A) in `components`).
        damping_ratio: damping ratio of every elastic coordinate [-] (A: 2 %).
        stiffness_scale: factor on the beam stiffness [-]; a large value tends to the
            rigid rod (the stiff-limit check).
        modes: static, pinned-pinned modes kept besides the stretch.
    """

    geometry: ConrodGeometry = eqx.field(default_factory=ConrodGeometry)
    damping_ratio: jax.Array = eqx.field(default=0.02, converter=jnp.asarray)
    stiffness_scale: jax.Array = eqx.field(default=1.0, converter=jnp.asarray)
    modes: int = eqx.field(default=2, static=True)
