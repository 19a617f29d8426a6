"""The experiments' `--quick` modes (ring-only model; elastic_bodies and reproduce_paper:
two transient cycles of the coupled model), end to end: each runs, writes what its
docstring lists, and its checks hold. Slow (a few minutes each on 2 cores)."""

import ast
import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

import jaxengine as je
from optim.objectives import CONJUNCTIONS

_EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _script(name):
    spec = importlib.util.spec_from_file_location(name, _EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _is_main_guard(node) -> bool:
    return isinstance(node, ast.If) and ast.unparse(node.test) == "__name__ == '__main__'"


@pytest.mark.parametrize("path", sorted(_EXPERIMENTS.glob("*.py")), ids=lambda p: p.stem)
def test_a_script_configures_the_cpu_before_it_computes(path):
    # import jaxengine sets no device count; a script owns its process and sets it first.
    guards = [node for node in ast.parse(path.read_text()).body if _is_main_guard(node)]
    assert len(guards) == 1, f"{path.name}: one `if __name__ == '__main__':` block"
    first = ast.unparse(guards[0].body[0])
    assert first == "je.configure_cpu()", f"{path.name}: its __main__ block starts with {first}"


@pytest.mark.slow
def test_offset_study_quick_optima_match_the_sweep(tmp_path):
    assert _script("offset_study").main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "offset_study.json").read_text())
    for name in report["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    for row in report["operating_points"]:
        assert row["all_ok"] and row["converged"], row
        assert row["agree_within_grid_step"], row
        # the optimum is no worse than the best swept design (up to solver noise)
        assert row["gradient_optimum_loss_J"] <= row["sweep_optimum_loss_J"] * (1 + 1e-5), row
        # jax.grad at zero offset against central differences of the sweep (coarse grid)
        assert row["slope_at_zero_J_per_mm"] == pytest.approx(
            row["slope_at_zero_fd_J_per_mm"], rel=0.2
        ), row
    # resuming a finished run recomputes nothing and gives the same report
    assert _script("offset_study").main(["--quick", "--out", str(tmp_path), "--resume"]) == 0
    again = json.loads((tmp_path / "offset_study.json").read_text())
    assert again["operating_points"] == report["operating_points"]


@pytest.mark.slow
def test_sensitivity_map_quick(tmp_path):
    module = _script("sensitivity_map")
    assert module.main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "sensitivity_map.json").read_text())
    S = np.array(report["S"])
    assert S.shape == (2, 2, len(module.COLUMNS))
    assert np.all(np.isfinite(S))
    columns = report["columns"]
    # the ring-only model: ring tension raises the loss; the skirt's and bearings'
    # parameters do not act at all
    assert np.all(S[..., columns.index("ring_tension")] > 0)
    assert np.all(S[..., columns.index("skirt_clearance")] == 0)
    for name in report["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    # --check: the saved AD gradient against extrapolated central differences at the middle
    # point (the quick map at rtol 1e-8: measured <= 3.6e-5; at 1e-6 the crank offset's was
    # noise, 5.6e-4 or 6.4e-3 as rounding moved). The pin offset's micrometre steps, sized
    # for the coupled model's skirt, are too small for this one: its loss moves 7e-7 J
    # across +-2 um, and the 0.67 um difference came out 3.5 % off the 2 um one (noise)
    assert module.main(["--quick", "--out", str(tmp_path), "--check"]) == 0
    rows = json.loads((tmp_path / "fd_check.json").read_text())["rows"]
    assert len(rows) == len(module.COLUMNS)
    for row in rows:
        assert row["name"] == "pin_offset" or row["relative_difference"] < 2e-3, row


def test_richardson_extrapolation_removes_the_step_squared_error():
    """sensitivity_map --check's extrapolation against a closed-form derivative."""
    richardson = _script("sensitivity_map").richardson
    x, h = 0.7, 0.1

    def central(step):
        return (np.sin(x + step) - np.sin(x - step)) / (2.0 * step)

    raw = abs(central(h / 3.0) - np.cos(x))  # cos(x) (h/3)^2 / 6 ~ 1e-4
    extrapolated = abs(richardson(central(h), central(h / 3.0)) - np.cos(x))
    assert raw > 1e-4
    assert extrapolated < 1e-7


@pytest.mark.slow
def test_optimise_e6_quick_beats_the_preset_and_the_same_size_doe(tmp_path):
    assert _script("optimise_e6").main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "comparison.json").read_text())
    assert report["optimum_feasible"], report["optimum_constraints"]
    assert report["optimum_J"] < report["baseline_J"]
    assert report["per_conjunction"]["ring"]["change_pct"] < 0
    # the 1x hypercube runs as many simulations as the optimiser (line-search trials included)
    assert report["doe_1x"]["simulations"] == report["optimiser_simulations"]
    assert report["optimum_J"] <= report["doe_1x"]["best_feasible_J"]
    for name in ("history.csv", "optimum.toml", *report["figures"]):
        assert (tmp_path / name).is_file()


# ---------------------------------------------------------------- elastic bodies


@pytest.mark.slow
def test_elastic_bodies_quick_stiff_limit_energy_balance_and_spectrum(tmp_path):
    """Two transient cycles of the coupled model with rigid bodies, the elastic crank, the
    elastic crank and rod, and both 1e6 x stiffer (one test: the four runs are shared)."""
    assert _script("elastic_bodies").main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "elastic_bodies.json").read_text())
    for name in report["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    # infinitely stiff bodies are the rigid bodies
    assert set(report["stiff_vs_rigid_rel"]) >= {"total", *CONJUNCTIONS}
    for k, rel in report["stiff_vs_rigid_rel"].items():
        assert rel <= 1e-3, (k, rel)
    # the energy balance closes with strain energy and structural damping
    for name in ("crank", "crank_and_rod"):
        losses = report["losses_J"][name]
        assert losses["elastic_damping_work"] > 0.0
        assert abs(report["energy_balance_residual_J"][name]) <= 2e-3 * losses["gas_work"]
    # flexibility changes the nodding spectrum above the third engine order
    change = report["nodding_spectrum_change"]
    assert change["3rd_to_30th"] > 0.1, change
    assert change["3rd_to_30th"] > 2 * change["up_to_3rd"], change
    # the firing load compresses the rod (~ -76 um measured on the assumed shank)
    assert report["rod_stretch_um"][0] < -10.0


@pytest.mark.slow
def test_reproduce_paper_quick_covers_every_figure_with_a_verdict(tmp_path):
    module = _script("reproduce_paper")
    module.main(["--quick", "--out", str(tmp_path)])
    report = (tmp_path / "REPORT.md").read_text()
    for stem, (figs, _) in module.FIGS.items():
        assert (tmp_path / "paper" / f"{stem}.png").stat().st_size > 10_000, stem
        for fig in figs.split(", "):
            verdict = next(
                line for line in report.splitlines() if line.startswith(f"| Fig {fig} |")
            )
            assert verdict.split("|")[4].strip(), verdict
    assert "elastic crank + rod" in report
    assert not re.search(r"\bnan\b", report, flags=re.IGNORECASE)


@pytest.mark.slow
@pytest.mark.parametrize("solver", [je.Rodas4(), je.Ros34PW2()], ids=["rodas4", "ros34pw2"])
def test_coupled_periodic_slopes_at_1200_rpm_match_the_committed_sweep(solver):
    """jax.grad of the coupled model's periodic total friction w.r.t. crank offset at 0 mm,
    vmapped over (1200 rpm, 20 N m), (1200, 40), (2400, 20) (the offset study's slope
    program), against central differences of the committed crank-offset sweep (+-1.25 mm).
    With tangents solved at the primal tolerance the 1200 / 20 member comes out 5.7e5 J/m,
    by the reverse pass 1.3e14 J/m; docs/validation.md, "Wrong gradients at 1200 rpm".
    Both take the default tangent pass, ROS34PW2 steps with the tangents' error controlled
    (`jaxengine.numerics.sensitivity`); without that control, from Rodas4's orbit, the 1200 / 40
    member came out -20.53 (the 40.001 N m neighbour -3316, docs/performance.md)."""
    import jax.numpy as jnp

    from optim.problem import MODELS

    sweep = np.load(_EXPERIMENTS / "results" / "offset_study" / "crank_sweep" / "sweep.npz")
    designs, loss = sweep["designs"], sweep["q_loss_total"]
    rpm = 2 * np.pi / 60
    points = [(1200.0, 20.0), (1200.0, 40.0), (2400.0, 20.0)]
    slopes = _script("offset_study").slope_program({**MODELS["coupled"], "solver": solver})
    speeds = jnp.array([s for s, _ in points]) * rpm
    loads = jnp.array([lo for _, lo in points])
    value, slope, ok = (
        np.asarray(a) for a in slopes(je.presets.ricardo_e6(), jnp.zeros(3), speeds, loads)
    )
    assert np.all(ok)
    for k, (speed, load) in enumerate(points):
        at = np.isclose(designs[:, 0], speed * rpm) & np.isclose(designs[:, 1], load)
        order = np.argsort(designs[at, 2])
        x, l = designs[at, 2][order], loss[at][order]
        i = int(np.searchsorted(x, 0.0))
        assert x[i] == 0.0 and l[i] == pytest.approx(value[k], rel=1e-5)  # 6e-7 measured
        fd = (l[i + 1] - l[i - 1]) / (x[i + 1] - x[i - 1])
        # the 2.5 mm span carries the loss's curvature: measured 0.4-0.6 % apart
        assert slope[k] == pytest.approx(fd, rel=0.02), (speed, load, slope[k], fd)
