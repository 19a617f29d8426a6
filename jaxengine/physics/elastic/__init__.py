"""Elastic bodies: 3D beam finite elements and Craig–Bampton reduction (seed §2.1).

``beam`` builds frame-element stiffness and mass matrices, ``craig_bampton`` reduces them to
interface DOFs plus fixed-interface modes, ``components`` builds the crankshaft and the
connecting rod from their dimensions. All SI, float64, differentiable in the dimensions.
"""

from ...design.bodies import ConrodGeometry, CrankshaftGeometry, Steel
from . import beam, components
from .beam import assemble, point_mass_matrix, rigid_body_modes
from .components import (
    FEComponent,
    conrod,
    crankshaft,
    rigid_mass_matrix,
)
from .craig_bampton import (
    CraigBampton,
    RigidElasticSplit,
    condensed_boundary_stiffness,
    craig_bampton,
    frequencies_hz,
    generalized_eigh,
    guyan_stiffness,
    interior_dofs,
    modal_damping,
    mode_count_below,
    reduced_eigenvalues,
    reduced_frequencies_hz,
    rigid_body_coordinates,
    rigid_elastic_split,
    symmetric_eigh,
)

__all__ = [
    "ConrodGeometry",
    "CraigBampton",
    "CrankshaftGeometry",
    "FEComponent",
    "RigidElasticSplit",
    "Steel",
    "assemble",
    "beam",
    "components",
    "condensed_boundary_stiffness",
    "conrod",
    "craig_bampton",
    "crankshaft",
    "frequencies_hz",
    "generalized_eigh",
    "guyan_stiffness",
    "interior_dofs",
    "modal_damping",
    "mode_count_below",
    "point_mass_matrix",
    "reduced_eigenvalues",
    "reduced_frequencies_hz",
    "rigid_body_coordinates",
    "rigid_elastic_split",
    "rigid_body_modes",
    "rigid_mass_matrix",
    "symmetric_eigh",
]
