"""optim: sweeps, optimisation, sensitivities and the three commands, on the ring-only model.

The ring-only model (rigid crank train with the compression-ring film, one transient cycle)
keeps every compiled program small; the coupled model is the experiments' business. The
programs each compile once per test run (module-level jits in optim, shared settings here).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import jaxengine as je
from optim import objectives as obj
from optim.optimise import optimise, read_history
from optim.pipeline import Pipeline
from optim.problem import RING_ONLY, check_bounds, default_bounds, quantities, simulate_design
from optim.sensitivity import sensitivity_table
from optim.sweep import grid, latin_hypercube, load_sweep, sweep

FAST = dict(RING_ONLY)

# The gradient checks need the solver's noise far below the finite-difference signal: the
# ring loss is ~0.7 J read from an energy accumulator scaled by ~500 J, so rtol = atol =
# 1e-10 (measured: FD of the ring loss at 1e-11 and the AD at 1e-9 agree to 1e-4 rel).
ACCURATE = dict(RING_ONLY, solver=je.Rodas4(rtol=1e-10, atol=1e-10))


@pytest.fixture(scope="module")
def engine():
    return je.presets.ricardo_e6()


# ---------------------------------------------------------------- bad input (no compile)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["sweep", "crank_ofset_mm=0:5:3"], ["unknown design parameter", "crank_offset_mm"]),
        (["sweep", "crank_offset_mm=5:0:3"], ["empty range"]),
        (["sweep", "crank_offset_mm=0:5:0"], ["empty range"]),
        (["sweep", "crank_offset=0:5:3"], ["missing unit", "crank_offset_mm"]),
        (["sweep", "crank_offset_mm=0:700:3"], ["crank_offset_mm", "allowed"]),
        (["optimise", "--vary", "ring_tensoin"], ["unknown design parameter", "ring_tension"]),
        (
            ["optimise", "--vary", "crank_offset", "--bound", "crank_offset_mm=-200:5"],
            ["crank_offset_mm", "locks", "allowed"],
        ),
        (
            ["optimise", "--vary", "ring_tension", "--bound", "ring_tension_mpa=0.3:0.1"],
            ["empty range"],
        ),
        (["optimise", "--vary", "ring_tension", "--steps", "0"], ["--steps"]),
        (["sensitivity", "--of", "piston"], ["--of", "allowed"]),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, argv, words):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxengine", *argv, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env={"JAXENGINE_NO_CACHE": "1", "PATH": "/usr/bin:/bin"},
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("jaxengine: error:"), proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists(), "nothing may be written on bad input"


def test_bounds_checked_against_geometric_limits(engine):
    rod, r = float(engine.geometry.conrod_length), 0.5 * float(engine.geometry.stroke)
    with pytest.raises(je.ConfigError, match="locks"):
        check_bounds(engine, "crank_offset", 0.0, 1.01 * (rod - r))
    with pytest.raises(je.ConfigError, match="empty range"):
        check_bounds(engine, "ring_tension", 2e5, 1e5)
    for name in je.DESIGN_PARAMS:  # every default box is an allowed, non-empty range
        lo, hi = default_bounds(engine, name)
        check_bounds(engine, name, lo, hi)
        x = float(je.get_param(engine, name))
        assert lo <= x <= hi, name


def test_latin_hypercube_is_stratified(engine):
    box = {"ring_tension": (1e5, 3e5), "crank_offset": (-5e-3, 5e-3)}
    x = latin_hypercube(engine, box, 10, seed=3)
    for j, (lo, hi) in enumerate(box.values()):
        cells = np.floor((x[:, j] - lo) / (hi - lo) * 10).astype(int)
        assert sorted(cells) == list(range(10)), "one design per stratum and axis"


# ---------------------------------------------------------------- sweeps


# vmapped members against single runs: batched linear algebra rounds differently, which
# can flip an adaptive-step decision, so the two agree only to the solver's accuracy;
# measured at rtol = atol = 1e-12 (ring tensions 1.0, 1.5, 2.0e5 Pa): loss 4e-11, film
# ratio 1.8e-10, asperity peak 6.2e-10 relative (at 1e-10: up to 7e-9; at 1e-11: up to
# 1.3e-9). Checked at 5e-9: eight times the largest difference measured.
TIGHT = dict(RING_ONLY, solver=je.Rodas4(rtol=1e-12, atol=1e-12))


def test_sweep_equals_single_simulations(engine):
    designs = grid(engine, {"ring_tension": (1.0e5, 2.0e5, 2)})
    data = sweep(engine, ["ring_tension"], designs, options=TIGHT, chunk=2)
    assert data["ok"].all() and data["done"].all()
    for i, (x,) in enumerate(designs):
        e = je.with_params(engine, ring_tension=x)
        q = quantities(simulate_design(e, TIGHT), e)
        for k in ("loss_ring", "film_ratio_ring", "asperity_ring"):
            np.testing.assert_allclose(data[k][i], float(q[k]), rtol=5e-9, err_msg=k)


def test_sweep_interrupted_and_resumed_matches(engine, tmp_path):
    # 3 designs in chunks of 2 (the last chunk padded): the resumed sweep runs the same
    # compiled program on the same chunks, so it must equal the uninterrupted one bit for bit
    designs = grid(engine, {"ring_tension": (1.0e5, 2.0e5, 3)})
    kw = dict(options=FAST, chunk=2)
    full = sweep(engine, ["ring_tension"], designs, out=tmp_path / "full", **kw)
    assert full["ok"].all() and full["done"].all()
    cut = tmp_path / "cut"
    part = sweep(engine, ["ring_tension"], designs, out=cut, max_chunks=1, **kw)
    assert part["done"].tolist() == [True, True, False]
    on_disk = load_sweep(cut / "sweep.npz")
    assert on_disk["done"].tolist() == [True, True, False]
    resumed = sweep(engine, ["ring_tension"], designs, out=cut, resume=True, **kw)
    final = load_sweep(cut / "sweep.npz")
    for k in ("loss_ring", "film_ratio_ring", "ok", "done"):
        np.testing.assert_array_equal(resumed[k], full[k], err_msg=k)
        np.testing.assert_array_equal(final[k], full[k], err_msg=k)


def test_sweep_reports_failed_members(engine):
    # max_steps=20 cannot integrate a cycle: every member must come back with ok False
    bad = dict(FAST, solver=je.Rodas4(max_steps=20))
    data = sweep(engine, ["ring_tension"], [[1.5e5], [1.6e5]], options=bad, chunk=2)
    assert data["done"].all() and not data["ok"].any()


def test_batched_lapack_calls_names_only_the_batched_ones():
    import jax
    import jax.numpy as jnp

    from optim.sweep import batched_lapack_calls

    def text(f, *args):
        return jax.jit(f).lower(*args).as_text()

    assert batched_lapack_calls(text(jnp.linalg.solve, jnp.eye(3), jnp.ones(3))) == []
    assert batched_lapack_calls(text(jnp.linalg.eigh, jnp.eye(3))) == []
    many = text(jax.vmap(jnp.linalg.solve), jnp.ones((4, 3, 3)), jnp.ones((4, 3)))
    assert "lapack_dgetrf_ffi" in batched_lapack_calls(many)
    assert batched_lapack_calls(text(jax.vmap(jnp.linalg.eigh), jnp.ones((4, 3, 3)))) == [
        "lapack_dsyevd_ffi"
    ]
    # without jaxlib's num_batch_dims attribute the operands' ranks decide
    call = "%0 = stablehlo.custom_call @lapack_dpotrf_ffi(%x) {api_version = 4 : i32} : "
    assert batched_lapack_calls(call + "(tensor<4x6x6xf64>) -> tensor<4x6x6xf64>")
    assert not batched_lapack_calls(call + "(tensor<6x6xf64>) -> tensor<6x6xf64>")


def test_elastic_sweep_chunks_run_side_by_side_unless_the_bodies_are_swept():
    # the modal set-up calls LAPACK on one matrix when the swept parameters leave the
    # bodies alone; sweeping a body's own dimension batches its eigh
    import jax

    from optim.sweep import _run_chunk, runs_side_by_side

    elastic = je.presets.ricardo_e6(elastic_crank=True)
    cpus = jax.devices("cpu")
    for names, side_by_side in ((("crank_offset",), True), (("crank_web_thickness",), False)):
        x = np.full((2, 1), float(je.get_param(elastic, names[0])))
        args = (names, (("cycles", 1),), elastic, x)
        assert runs_side_by_side(_run_chunk, args, cpus * 2) is side_by_side, names


@pytest.mark.slow
def test_sweep_64_equals_loop_and_throughput(engine, capsys):
    import time

    designs = latin_hypercube(
        engine, {"ring_tension": (1.0e5, 2.5e5), "crank_offset": (-5e-3, 5e-3)}, 64, seed=1
    )
    names = ["ring_tension", "crank_offset"]
    first = sweep(engine, names, designs[:16], options=FAST, chunk=16)  # compiles
    t = time.perf_counter()
    rest = sweep(engine, names, designs[16:], options=FAST, chunk=16)
    t_vmap = time.perf_counter() - t
    assert first["ok"].all() and rest["ok"].all()
    vmapped = np.concatenate([first["loss_ring"], rest["loss_ring"]])
    # every fourth design (16) by itself; the first single run compiles
    picked = list(range(0, 64, 4))
    loop = []
    for n, i in enumerate(picked):
        if n == 1:
            t = time.perf_counter()
        e = je.with_params(engine, ring_tension=designs[i, 0], crank_offset=designs[i, 1])
        loop.append(float(simulate_design(e, FAST).losses["ring"]))
    t_loop = (time.perf_counter() - t) / (len(picked) - 1)
    # at the fast model's rtol = atol = 1e-6 batched round-off can flip step decisions:
    # measured up to 1.4e-4 relative over these 64 (the 1e-9 check runs at 1e-12 above)
    np.testing.assert_allclose(vmapped[picked], loop, rtol=1e-3)
    with capsys.disabled():
        print(f"\n64 designs: vmap {48 / t_vmap:.2f}/s, loop {1 / t_loop:.2f}/s")


# ---------------------------------------------------------------- gradients, sensitivity


@pytest.mark.slow
def test_gradients_and_sensitivity_match_central_differences(engine, tmp_path):
    pipe = Pipeline(engine, ACCURATE)
    q, jac, ok = pipe.jacobian(pipe.p0)
    assert ok
    names, values, params, norm, S = sensitivity_table(engine, pipeline=pipe)
    keys = ("loss_ring", "film_ratio_ring", "asperity_ring")
    for j, name in enumerate(je.DESIGN_PARAMS):
        p = pipe.p0[j]
        h = 1e-2 * (abs(p) if p != 0 else 1e-3)  # 1 % (offsets: 10 um); noise << signal
        plus, _ = pipe.values(pipe.p0 + h * np.eye(len(pipe.p0))[j])
        minus, _ = pipe.values(pipe.p0 - h * np.eye(len(pipe.p0))[j])
        for k in keys:
            fd = (plus[k] - minus[k]) / (2 * h)
            ad = jac[k][j]
            # 1e-3 of the quantity's largest normalised sensitivity: parameters the
            # ring-only model does not see must give zero on both sides
            scale = np.max(np.abs(jac[k] * norm))
            assert abs(ad - fd) * norm[j] <= 1e-3 * scale + 1e-3 * abs(fd) * norm[j], (
                name,
                k,
                ad,
                fd,
            )
            i = names.index(k)
            np.testing.assert_allclose(
                S[i, j] * values[i] / norm[j], ad, rtol=1e-12, atol=1e-300, err_msg=(name, k)
            )
            assert abs(S[i, j] - fd * norm[j] / values[i]) <= 1e-3 * np.max(
                np.abs(S[i])
            ) + 1e-3 * abs(S[i, j])


@pytest.mark.slow
def test_duty_cycle_gradient_vmapped_over_speeds_matches_single_points(engine):
    """The duty-cycle objective vmaps the operating points; its members step differently
    (the faster engine takes more steps), which once gave wrong batched derivatives."""
    rpm = 2 * np.pi / 60
    points = np.array([[1200 * rpm, 40.0], [2400 * rpm, 40.0]])
    batched = Pipeline(engine, ACCURATE, points)
    _, jac, ok = batched.jacobian(batched.p0, keys=("loss_ring",))
    assert np.all(ok)
    columns = [je.DESIGN_PARAMS.index(n) for n in ("crank_offset", "ring_tension")]
    for i, (speed, load) in enumerate(points):
        single = Pipeline(je.with_params(engine, speed=speed, load_torque=load), ACCURATE)
        p = np.array(single.p0)
        _, one, _ = single.jacobian(p, keys=("loss_ring",))
        np.testing.assert_allclose(
            jac["loss_ring"][i, columns], one["loss_ring"][columns], rtol=1e-4
        )


def test_beam_dimensions_are_design_variables_only_of_an_elastic_body(engine):
    from optim.optimise import Variables

    elastic = je.presets.ricardo_e6(calibrate=False, elastic_rod=True)
    assert je.design_params(elastic)[: len(je.DESIGN_PARAMS)] == je.DESIGN_PARAMS
    assert "rod_width" in je.design_params(elastic)
    assert "crank_web_thickness" not in je.design_params(elastic)
    variables = Variables.make(elastic, ["rod_width"])
    assert variables.lo[0] < 13e-3 < variables.hi[0]
    with pytest.raises(je.ConfigError, match="needs an elastic connecting_rod"):
        Variables.make(engine, ["rod_width"])
    with pytest.raises(KeyError, match="^unknown design parameter 'rod_widht'"):
        je.get_param(elastic, "rod_widht")  # a failed name lookup is also a KeyError


# ---------------------------------------------------------------- optimisation


class Kill(Exception):
    """What a kill does to an optimisation: an exception out of its callback."""


def kill_after_second_step(k, row):
    if k == 1:
        raise Kill


@pytest.mark.slow
def test_optimise_beats_preset_feasibly_and_resumes_exactly(engine, tmp_path):
    base = quantities(simulate_design(engine, FAST), engine)
    spec = obj.Spec(
        film_limits={"ring": 0.9 * float(base["film_ratio_ring"]), "bearing1": 3.0},
        asperity_limits={"ring": 1.05 * float(base["asperity_ring"])},
    )
    names = ["ring_tension", "crank_offset"]
    kw = dict(options=FAST, steps=4, learning_rate=0.1, inner=2)
    full = optimise(engine, names, spec, out=tmp_path / "full", **kw)
    assert full.skipped == ["film_bearing1", "slap"], "no bearing or skirt channels here"

    with pytest.raises(Kill):
        optimise(engine, names, spec, out=tmp_path / "cut", callback=kill_after_second_step, **kw)
    assert len(read_history(tmp_path / "cut")) == 2
    resumed = optimise(engine, names, spec, out=tmp_path / "cut", resume=True, **kw)
    a, b = read_history(tmp_path / "full"), read_history(tmp_path / "cut")
    assert [r["step"] for r in b] == list(range(len(a))), "nothing lost or duplicated"
    assert a == b
    assert resumed.x == full.x
    # the optimum, checked by a fresh simulation
    assert full.feasible
    best = je.with_params(engine, **full.x)
    q = quantities(simulate_design(best, FAST), best)
    assert float(q["loss_total"]) < float(base["loss_total"])
    g = obj.constraints(q, spec)
    assert all(float(v) <= 1e-3 for v in g.values()), g  # optimise's default ctol


# The ring-only model at its periodic steady state: the cheapest model with an orbit
# search (z: crank speed and ring film), for the Pipeline's continuation.
PERIODIC_RING = {k: v for k, v in RING_ONLY.items() if k != "cycles"}


def test_pipeline_continues_from_the_previous_orbit(engine):
    """Each periodic search starts from the previous simulation's orbit: fewer cycles
    than from rest for a design 5 % away, the same values to the shooting tolerance, and
    the same gradient (one program serves the first, cold, call and the later ones)."""
    warm = Pipeline(engine, PERIODIC_RING)
    cold = Pipeline(engine, PERIODIC_RING, continuation=False)
    assert np.all(np.isnan(warm.starts)) and np.all(np.isnan(cold.starts))
    tension = float(je.get_param(engine, "ring_tension"))
    p = warm.full(["ring_tension"], [1.05 * tension])
    warm.values(warm.p0)
    first = warm.search_cycles
    q_warm, dq_warm, ok = warm.jacobian(p, keys=("loss_ring",))
    q_cold, dq_cold, _ = cold.jacobian(p, keys=("loss_ring",))
    assert ok and np.all(np.isfinite(warm.starts)) and np.all(np.isnan(cold.starts))
    assert warm.search_cycles - first < cold.search_cycles
    np.testing.assert_allclose(q_warm["loss_ring"], q_cold["loss_ring"], rtol=1e-5)
    np.testing.assert_allclose(dq_warm["loss_ring"], dq_cold["loss_ring"], rtol=1e-3)


def test_optimise_by_continuation_resumes_exactly(engine, tmp_path):
    """A periodic model's optimisation killed after its second step and resumed writes
    the history of the uninterrupted run, bit for bit: state.npz keeps the orbit starts
    (no constraints: also the empty constraint Jacobian of the merit function)."""
    kw = dict(options=PERIODIC_RING, steps=3, learning_rate=0.1)
    full = optimise(engine, ["ring_tension"], out=tmp_path / "full", **kw)

    with pytest.raises(Kill):
        optimise(
            engine, ["ring_tension"], out=tmp_path / "cut", callback=kill_after_second_step, **kw
        )
    resumed = optimise(engine, ["ring_tension"], out=tmp_path / "cut", resume=True, **kw)
    assert read_history(tmp_path / "full") == read_history(tmp_path / "cut")
    assert resumed.x == full.x
