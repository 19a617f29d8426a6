"""Beam finite elements and Craig–Bampton reduction against independent answers.

References: Euler–Bernoulli beam frequencies omega_n = (beta_n L)^2 sqrt(EI / (rho A L^4))
(Blevins, *Formulas for Natural Frequency and Mode Shape*, 1979, Table 8-1); bar and shaft
frequencies omega_n = (2n - 1) pi / (2L) sqrt(E / rho) (sqrt(G / rho) in torsion); the full
FE model solved by scipy's generalised eigen-solver; static condensation; rigid-body mass
properties computed from the geometry; central finite differences.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import jaxengine.physics.elastic as el
from jaxengine.physics.elastic import beam

E, G, RHO = 2.1e11, 8.1e10, 7850.0
LENGTH, RADIUS = 1.0, 0.01
CANTILEVER = np.array([1.8751040687, 4.6940911330, 7.8547574382, 10.9955407349])
FREE_FREE = np.array([4.7300407449, 7.8532046241, 10.9956078380, 14.1371654913])
CUTOFF_HZ = 20e3  # fixed-interface modes kept below this
BAND_HZ = CUTOFF_HZ / 4  # compare free-free modes below this (keep modes to ~4x the band)


@functools.cache
def straight_beam(n_elements, direction=(1.0, 0.0, 0.0), orientation=(0.0, 1.0, 0.0)):
    """Uniform circular beam of LENGTH from the origin along ``direction``: (K, M) numpy."""
    d = np.asarray(direction) / np.linalg.norm(direction)
    elements = np.stack([np.arange(n_elements), np.arange(1, n_elements + 1)], axis=1)

    @jax.jit
    def build(radius):
        nodes = jnp.asarray(np.linspace(0.0, LENGTH, n_elements + 1)[:, None] * d)
        area, iy, iz, j = beam.circle_section(radius)
        ones = jnp.ones(n_elements)
        sections = (E * ones, G * ones, RHO * ones, area * ones, iy * ones, iz * ones, j * ones)
        orient = jnp.tile(jnp.asarray(orientation, dtype=float), (n_elements, 1))
        return beam.assemble(nodes, elements, orient, sections)

    k, m = build(RADIUS)
    return np.asarray(k), np.asarray(m)


def field_frequencies(n_elements, local_dofs, clamped):
    """Frequencies [Hz] of the DOFs ``local_dofs`` of every node (beam along x), by scipy."""
    k, m = straight_beam(n_elements)
    nodes = np.arange(1 if clamped else 0, n_elements + 1)
    dofs = (6 * nodes[:, None] + np.asarray(local_dofs)).reshape(-1)
    w = sla.eigh(k[np.ix_(dofs, dofs)], m[np.ix_(dofs, dofs)], eigvals_only=True)
    return np.sqrt(np.abs(w)) / (2 * np.pi)


def bending_exact_hz(beta_l):
    area, _, iz, _ = beam.circle_section(RADIUS)
    return beta_l**2 * np.sqrt(E * float(iz) / (RHO * float(area) * LENGTH**4)) / (2 * np.pi)


@pytest.mark.parametrize("clamped", [True, False], ids=["cantilever", "free-free"])
def test_bending_frequencies_converge_at_fourth_order(clamped):
    exact = bending_exact_hz(CANTILEVER if clamped else FREE_FREE)
    first = 0 if clamped else 2  # free-free in-plane bending: two rigid modes first
    errors = {}
    for n in (8, 16, 32):
        f = field_frequencies(n, (1, 5), clamped)[first : first + 4]  # (u_y, theta_z)
        errors[n] = np.abs(f / exact - 1.0)
    order = np.log2(errors[8] / errors[16])
    # Cubic Hermite with consistent mass: eigenvalue error O(h^4) (Strang & Fix ch. 6).
    assert np.all(order > 3.5), f"observed orders {order}, errors {errors}"
    # At 32 elements the 4th mode has ~8 elements per wavelength: error ~1e-5.
    assert np.all(errors[32] < 1e-4), errors[32]


@pytest.mark.parametrize("field", ["axial", "torsion"])
def test_axial_and_torsional_frequencies_converge_at_second_order(field):
    dof, modulus = (0, E) if field == "axial" else (3, G)
    wave = np.sqrt(modulus / RHO)  # torsion of a circle: J = polar moment, so c = sqrt(G/rho)
    exact = (2 * np.arange(1, 4) - 1) * np.pi / (2 * LENGTH) * wave / (2 * np.pi)
    errors = {n: np.abs(field_frequencies(n, (dof,), True)[:3] / exact - 1.0) for n in (16, 32)}
    order = np.log2(errors[16] / errors[32])
    # Linear elements with consistent mass: eigenvalue error O(h^2).
    assert np.all(order > 1.9), f"observed orders {order}"
    # Leading term of the consistent-mass bar's dispersion: omega_h / omega = 1 + (kh)^2/24.
    kh = (2 * np.arange(1, 4) - 1) * np.pi / 2 / 32
    np.testing.assert_allclose(errors[32], kh**2 / 24, rtol=0.02)


def test_rotated_beam_has_the_same_spectrum_and_strain_free_rigid_modes():
    k0, m0 = straight_beam(6)
    direction, orientation = (1.0, -2.0, 0.5), (0.3, 0.2, 1.0)
    k1, m1 = straight_beam(6, direction, orientation)
    f0 = sla.eigh(k0, m0, eigvals_only=True)
    f1 = sla.eigh(k1, m1, eigvals_only=True)
    scale = f0.max()
    # Same physics in rotated axes: eigenvalues equal to rounding of the largest one.
    np.testing.assert_allclose(f1, f0, rtol=0, atol=1e-12 * scale)
    d = np.asarray(direction) / np.linalg.norm(direction)
    nodes = jnp.asarray(np.linspace(0.0, LENGTH, 7)[:, None] * d)
    r = np.asarray(el.rigid_body_modes(nodes, jnp.array([0.1, 0.2, -0.3])))
    assert np.abs(k1 @ r).max() < 1e-12 * np.abs(k1).max()


@pytest.fixture(scope="module")
def components():
    crank = jax.jit(el.crankshaft)(el.CrankshaftGeometry())
    rod = jax.jit(el.conrod)(el.ConrodGeometry())
    return {"crankshaft": crank, "conrod": rod}


def analyse(comp, n_modes):
    """Everything the reduction tests look at, in one jitted call per component."""
    b = tuple(comp.interface_dofs.tolist())
    red = el.craig_bampton(comp.stiffness, comp.mass, b, n_modes)
    rigid_cg = el.rigid_body_modes(comp.nodes, comp.mass_centre)
    reference = comp.nodes[comp.interface_nodes[0]]
    split = el.rigid_elastic_split(
        red, el.rigid_body_modes(comp.nodes, reference), np.arange(6), mean_axes=True
    )
    return dict(
        reduced=red,
        reduced_eigenvalues=el.reduced_eigenvalues(red)[0],
        guyan=el.guyan_stiffness(comp.stiffness, b),
        condensed=el.condensed_boundary_stiffness(red),
        rigid_modes=rigid_cg,
        rigid_coordinates=el.rigid_body_coordinates(red, rigid_cg),
        rigid_mass_cg=el.rigid_mass_matrix(comp, comp.mass_centre),
        rigid_mass_reference=el.rigid_mass_matrix(comp, reference),
        split=split,
        damping=el.modal_damping(red, 0.02),
    )


@pytest.fixture(scope="module")
def analysed(components):
    out = {}
    for name, comp in components.items():
        n_modes = el.mode_count_below(comp.stiffness, comp.mass, comp.interface_dofs, CUTOFF_HZ)
        out[name] = jax.jit(analyse, static_argnums=1)(comp, n_modes)
    return out


NAMES = ["crankshaft", "conrod"]


def full_eigenvalues(comp):
    return sla.eigh(np.asarray(comp.stiffness), np.asarray(comp.mass), eigvals_only=True)


@pytest.mark.parametrize("name", NAMES)
def test_assembled_mass_matches_geometry_rigid_body_properties(components, analysed, name):
    comp, a = components[name], analysed[name]
    r = np.asarray(a["rigid_modes"])
    fe = r.T @ np.asarray(comp.mass) @ r
    exact = np.asarray(a["rigid_mass_cg"])
    # Consistent beam mass integrates rigid (linear) fields exactly: only rounding remains.
    np.testing.assert_allclose(fe, exact, rtol=0, atol=1e-12 * np.abs(exact).max())


@pytest.mark.parametrize("name", NAMES)
def test_reduced_frequencies_match_full_model_in_band(components, analysed, name):
    full_w = full_eigenvalues(components[name])
    cb_w = np.asarray(analysed[name]["reduced_eigenvalues"])
    full = np.sqrt(np.abs(full_w[6 : len(cb_w)])) / (2 * np.pi)
    cb = np.sqrt(np.abs(cb_w[6:])) / (2 * np.pi)
    band = full < BAND_HZ
    err = np.abs(cb[band] / full[band] - 1.0)
    assert band.sum() >= 5, band.sum()
    # Craig–Bampton converges from above and fastest at low frequency; keeping modes to
    # 4x the band puts every mode in it within 0.5 % (0.22 % crank, 0.02 % rod measured).
    assert err.max() < 5e-3, err
    # Rayleigh–Ritz: a reduced model never underestimates a frequency.
    assert np.all(cb[band] >= full[band] * (1 - 1e-10))


@pytest.mark.parametrize("name", NAMES)
def test_reduced_model_has_six_rigid_body_zeros(analysed, name):
    f = np.asarray(el.frequencies_hz(analysed[name]["reduced_eigenvalues"]))
    # Rigid "zeros" are rounding of omega^2 ~ 1e-16 x the largest: far below 1 Hz.
    assert np.all(f[:6] < 1e-2), f[:6]
    assert f[6] > 100.0, f[6]


@pytest.mark.parametrize("name", NAMES)
def test_reduced_boundary_stiffness_condenses_to_guyan(analysed, name):
    a = analysed[name]
    red = a["reduced"]
    guyan, condensed = np.asarray(a["guyan"]), np.asarray(a["condensed"])
    scale = np.abs(guyan).max()
    # Same matrix by two routes; differences are rounding of K's largest entries.
    np.testing.assert_allclose(condensed, guyan, rtol=0, atol=1e-10 * scale)
    nb = red.n_boundary
    assert np.abs(np.asarray(red.stiffness)[:nb, nb:]).max() < 1e-10 * scale  # K_bm = 0


@pytest.mark.parametrize("name", NAMES)
def test_modes_are_mass_normalised_and_damped(components, analysed, name):
    red = analysed[name]["reduced"]
    nb = red.n_boundary
    i = np.asarray(red.interior_dofs)
    m_ii = np.asarray(components[name].mass)[np.ix_(i, i)]
    phi = np.asarray(red.normal_modes)
    np.testing.assert_allclose(phi.T @ m_ii @ phi, np.eye(red.n_modes), atol=1e-10)
    np.testing.assert_allclose(red.mass[nb:, nb:], np.eye(red.n_modes), atol=1e-10)
    lam = np.asarray(red.modal_eigenvalues)
    k_mm = np.asarray(red.stiffness)[nb:, nb:]
    np.testing.assert_allclose(k_mm, np.diag(lam), atol=1e-10 * lam.max())
    c = np.asarray(analysed[name]["damping"])
    np.testing.assert_allclose(np.diag(c)[nb:], 0.04 * np.sqrt(lam), rtol=1e-14)
    assert np.abs(c[:nb]).max() == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_reduced_model_preserves_rigid_mass_and_inertia(components, analysed, name):
    comp, a = components[name], analysed[name]
    red = a["reduced"]
    r, q = np.asarray(a["rigid_modes"]), np.asarray(a["rigid_coordinates"])
    # Constraint modes reproduce rigid motion exactly: T q = R, no strain energy
    # (to the rounding of the K_ii solve: cond(K_ii) eps x lever arm ~ 1e-11).
    np.testing.assert_allclose(np.asarray(red.transformation) @ q, r, atol=1e-10)
    k_r = np.asarray(red.stiffness)
    assert np.abs(k_r @ q).max() < 1e-10 * np.abs(k_r).max()
    full, cb = r.T @ np.asarray(comp.mass) @ r, q.T @ np.asarray(red.mass) @ q
    np.testing.assert_allclose(cb, full, rtol=0, atol=1e-12 * np.abs(full).max())
    np.testing.assert_allclose(cb[0, 0], float(comp.total_mass), rtol=1e-13)


@pytest.mark.parametrize("name", NAMES)
def test_rigid_elastic_split_decouples(analysed, name):
    a = analysed[name]
    k, m = np.asarray(a["split"].stiffness), np.asarray(a["split"].mass)
    assert np.abs(k[:6]).max() < 1e-10 * np.abs(k).max()  # rigid motion is strain-free
    assert np.abs(m[:6, 6:]).max() < 1e-10 * np.abs(m).max()  # mean axes
    # Rigid block = the body's mass matrix about the reference node (node 0's motion).
    exact = np.asarray(a["rigid_mass_reference"])
    np.testing.assert_allclose(m[:6, :6], exact, rtol=0, atol=1e-11 * np.abs(exact).max())
    elastic = sla.eigh(k[6:, 6:], m[6:, 6:], eigvals_only=True)
    np.testing.assert_allclose(elastic, np.asarray(a["reduced_eigenvalues"][6:]), rtol=1e-9)


def fourth_order_difference(f, x, rel_step=1e-4):
    """(-f(x+2h) + 8 f(x+h) - 8 f(x-h) + f(x-2h)) / 12h: truncation O(h^4)."""
    h = rel_step * x
    return (-f(x + 2 * h) + 8 * f(x + h) - 8 * f(x - h) + f(x - 2 * h)) / (12 * h)


def test_gradient_of_first_elastic_crank_frequency_wrt_web_thickness(analysed):
    geometry = el.CrankshaftGeometry()
    n_modes = analysed["crankshaft"]["reduced"].n_modes

    @jax.jit
    def first_elastic_hz(thickness):
        g = eqx.tree_at(lambda g: g.web_thickness, geometry, thickness)
        comp = el.crankshaft(g)
        red = el.craig_bampton(comp.stiffness, comp.mass, tuple(comp.interface_dofs), n_modes)
        return el.reduced_frequencies_hz(red)[6]

    t0 = geometry.web_thickness
    grad = float(jax.grad(first_elastic_hz)(t0))
    fd = float(fourth_order_difference(first_elastic_hz, t0))
    assert np.isfinite(grad)
    # FD: truncation ~h^4 ~ 1e-16, rounding ~1e-13 / 1e-4 ~ 1e-9 relative.
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_gradient_of_rod_interface_stiffness_wrt_width():
    geometry = el.ConrodGeometry()

    @jax.jit
    def small_end_lateral_stiffness(width):
        comp = el.conrod(eqx.tree_at(lambda g: g.width, geometry, width))
        guyan = el.guyan_stiffness(comp.stiffness, comp.interface_dofs)
        return guyan[6, 6]  # small-end u_x with the big end held: in-plane bending

    w0 = geometry.width
    grad = float(jax.grad(small_end_lateral_stiffness)(w0))
    fd = float(fourth_order_difference(small_end_lateral_stiffness, w0))
    # In-plane EI is linear in the width: k ~ 3 EI / l^3-like, so d ln k / d ln b ~ 1.
    assert 0.5 < grad * float(w0) / float(small_end_lateral_stiffness(w0)) < 1.5
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_mode_count_keeps_repeated_pairs_together(components):
    comp = components["crankshaft"]
    b = comp.interface_dofs
    i = el.interior_dofs(comp.stiffness.shape[0], b)
    w = sla.eigh(
        np.asarray(comp.stiffness)[np.ix_(i, i)],
        np.asarray(comp.mass)[np.ix_(i, i)],
        eigvals_only=True,
    )
    # Clamped at the interfaces, the round journal spans bend alike in x and y: the
    # lowest fixed-interface mode is an exact pair, split only by rounding.
    assert w[1] - w[0] < 1e-10 * w[0] and w[2] - w[1] > 0.1 * w[1], w[:3]
    # How rounding splits the pair depends on the eigensolver: mode_count_below's own
    # (Cholesky, then eigvalsh) puts it ~1e-12 above scipy's generalised eigh, its two
    # values ~1e-12 apart. So scan cuts across +-5e-12 of the pair: none may keep only one.
    pair_hz = np.sqrt(w[0]) / (2 * np.pi)
    cuts = pair_hz * (1.0 + 2.5e-14 * np.arange(-200, 201))
    counts = {el.mode_count_below(comp.stiffness, comp.mass, b, cut) for cut in cuts}
    assert counts == {0, 2}, counts
    # and on a pencil whose eigenvalues are exact (diagonal, unit mass; dof 0 the interface):
    # modes at 1, 1 + 5e-14 (a pair split by 1e-13 in w^2), 2 and 3 Hz, cut between the pair
    k = np.diag([10.0, 1.0, 1.0 + 1e-13, 4.0, 9.0]) * (2 * np.pi) ** 2
    assert el.mode_count_below(k, np.eye(5), np.array([0]), 1.0 + 2.5e-14) == 2
    assert el.mode_count_below(k, np.eye(5), np.array([0]), 1.5) == 2
    assert el.mode_count_below(k, np.eye(5), np.array([0]), 2.5) == 3
