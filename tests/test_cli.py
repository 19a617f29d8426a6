"""The `jaxengine` command line: one happy path (compiles once) and fast bad-input cases.

Bad input must end the run before anything is compiled: exit code 2, exactly one stderr
line starting `jaxengine: error:`, and no output folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import numpy as np
import pytest

import jaxengine as je
from jaxengine import cli, plotting

# The foundation model on a coarse grid keeps the one compiled run short; the CLI's own
# defaults (the full model) are exercised by the experiments, not here.
_FAST = dict(
    model=je.Model(secondary_motion=False, journal_motion=False, conjunctions=False),
    output=je.Output(n_save=360),
)


@pytest.fixture(autouse=True)
def _no_disk_cache(monkeypatch):
    """Keep the persistent compilation cache out of test runs (hermetic, no ~/.cache)."""
    monkeypatch.setenv("JAXENGINE_NO_CACHE", "1")


@pytest.fixture(scope="module")
def happy(tmp_path_factory):
    """One `jaxengine simulate --cycles 1` run in-process: (exit code, out dir, stdout)."""
    out = tmp_path_factory.mktemp("cli") / "run"
    buffer = StringIO()
    with pytest.MonkeyPatch.context() as mp, redirect_stdout(buffer):
        mp.setenv("JAXENGINE_NO_CACHE", "1")
        code = cli.main(["simulate", "--cycles", "1", "--out", str(out)], simulate_options=_FAST)
    return code, out, buffer.getvalue()


def test_happy_path_writes_everything(happy):
    code, out, stdout = happy
    assert code == 0
    for name in ("result.npz", "summary.json", "engine.toml"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is True
    assert "gas_work" in summary["energy_J"] and "gas_work" not in summary["losses_J"]
    pngs = sorted(out.glob("*.png"))
    assert {p.stem for p in pngs} >= {"pressure", "pv_diagram", "piston_kinematics", "crank_speed"}
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png.name
    assert not list(out.parent.glob(".*partial")), "temporary folder left behind"
    assert "brake torque" in stdout and "rpm" in stdout and "bar at" in stdout


def test_happy_path_outputs_round_trip(happy):
    _, out, _ = happy
    engine = je.load(out / "engine.toml", calibrate=False)  # the engine actually simulated
    assert float(engine.combustion.heat_release) > 0.0
    with np.load(out / "result.npz") as data:
        angle = data["crank_angle"]
        assert angle[0] == -360.0 and angle[-1] < 360.0
        assert data["gas_pressure"].shape == angle.shape


def _bad(capsys, argv, tmp_path):
    out = tmp_path / "out"
    code = cli.main([*argv, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err, out


_CONFIGS = {
    "unknown_key": "[geometry]\nbore_mm = 75\nflux_capacitor_mm = 3\n",
    "missing_unit": "[geometry]\nbore = 75\n",
    "negative_clearance": "[skirt]\nclearance_um = -5\n",
    "bad_body_key": "[crankshaft]\nweb_thickness = 18\n",
}


@pytest.mark.parametrize("case", sorted(_CONFIGS))
def test_bad_config_file(case, tmp_path, capsys):
    path = tmp_path / "engine.toml"
    path.write_text(_CONFIGS[case])
    code, err, out = _bad(capsys, ["simulate", str(path)], tmp_path)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("jaxengine: error: "), err
    assert str(path) in err[0]  # names the file
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["simulate", "--set", "flux_mm=3"], "unknown design parameter"),
        (["simulate", "--set", "crank_offset_mm"], "missing '='"),
        (["simulate", "--set", "bore_mm=abc"], "not a number"),
        (["simulate", "--set", "rod_width_mm=14"], "needs an elastic connecting_rod"),
        (["simulate", "--cycles", "0"], "cycles >= 1"),
        (["simulate", "--cycles", "two"], "whole number"),
        (["simulate", "no_such_engine.toml"], "no such file"),
        (["simulate", "--bogus"], "unrecognized arguments"),
        ([], "required"),
    ],
)
def test_bad_arguments(argv, words, tmp_path, capsys):
    code, err, out = _bad(capsys, argv, tmp_path) if argv else (*_bare(capsys), None)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("jaxengine: error: "), err
    assert words in err[0]
    assert out is None or not out.exists()


def _bare(capsys):
    code = cli.main([])
    return code, capsys.readouterr().err.strip().splitlines()


def test_subprocess_bad_value_one_line(tmp_path):
    out = tmp_path / "X"
    env = {**os.environ, "JAXENGINE_NO_CACHE": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "jaxengine", "simulate", "--set", "bore_mm=-5", "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("jaxengine: error: "), proc.stderr
    assert "bore_mm" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_every_figure_draws_from_synthetic_channels(tmp_path):
    """All figures, including those of the tribology channels, from made-up signals
    (no simulation): each appears exactly when its channels exist."""
    n = 144
    theta = -360.0 + 720.0 * np.arange(n) / n
    wave = 1.0 + 0.5 * np.sin(np.deg2rad(theta))
    channels = {"crank_angle": theta, "time": (theta + 360.0) / 1e4, "speed": 188.0 * wave}
    channels["gas_pressure"] = 1e5 * (1.0 + 40.0 * np.exp(-((theta / 30.0) ** 2)))
    channels["piston_position"] = 0.24 + 0.06 * np.cos(np.deg2rad(theta))
    channels["piston_velocity"] = -11.0 * np.sin(np.deg2rad(theta))
    base = types.SimpleNamespace(channels=dict(channels), losses={"total": 0.0})
    engine = je.presets.ricardo_e6(calibrate=False)
    foundation = {p.stem for p in plotting.write_figures(base, engine, tmp_path, dpi=40)}
    assert foundation == {"pressure", "pv_diagram", "piston_kinematics", "crank_speed"}

    extra = [
        "ring_film",
        "ring_load_hydro",
        "ring_load_asperity",
        "ring_friction",
        "ring_heat_convection",
        "ring_heat_conduction",
        "ring_power_loss",
        "skirt_thrust_film",
        "skirt_thrust_squeeze_velocity",
        "skirt_thrust_friction_coefficient",
        "piston_lateral",
        "piston_tilt",
        "flywheel_nodding_velocity",
    ]
    extra += [  # an elastic crank's deflections
        f"{node}_deflection_{axis}"
        for node in ("crankpin", "bearing1", "bearing2", "bearing3", "flywheel")
        for axis in ("x", "y")
    ]
    extra += ["crankpin_bending_x", "crankpin_bending_y"]
    extra += ["rod_stretch", "rod_bending_deflection"]  # an elastic rod's
    extra += [
        f"bearing{i}_{s}"
        for i in (1, 2, 3)
        for s in ("radial_velocity", "friction_coefficient", "x", "y")
    ]
    channels.update({name: 1e-6 * wave for name in extra})
    losses = {k: 1.0 for k in ("ring", "skirt_thrust", "skirt_antithrust", "bearing1")}
    full = types.SimpleNamespace(channels=channels, losses=losses)
    written = plotting.write_figures(full, engine, tmp_path, dpi=40)
    assert {p.stem for p in written} == set(plotting.FIGURES)
    assert all(p.stat().st_size > 500 for p in written)


def test_cache_helper_respects_opt_out(monkeypatch):
    from jaxengine import cache as _cache

    monkeypatch.setenv("JAXENGINE_NO_CACHE", "1")
    assert _cache.enable_compilation_cache() is None
    monkeypatch.delenv("JAXENGINE_NO_CACHE")
    monkeypatch.setenv("JAXENGINE_CACHE_DIR", "/some/where")
    assert _cache.cache_dir() == Path("/some/where")


def test_simulation_failure_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """A SimulationError (here faked, so nothing compiles) is bad input too: exit 2."""
    path = tmp_path / "engine.toml"
    path.write_text("[combustion]\nheat_release_j = 1000\n")  # fixed: no calibration either

    def fail(engine, **kwargs):
        raise je.SimulationError("solver failed at crank angle 12.0 deg of the kept cycle")

    monkeypatch.setattr(je, "simulate", fail)
    code, err, out = _bad(capsys, ["simulate", str(path)], tmp_path)
    assert code == 2
    assert err[-1].startswith("jaxengine: error: simulation failed: solver failed"), err
    assert sum(line.startswith("jaxengine: error") for line in err) == 1
    assert not out.exists() and not list(tmp_path.glob(".*partial"))


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "out").write_text("not a folder")
    code, err, _ = _bad(capsys, ["simulate"], tmp_path)
    assert code == 2 and len(err) == 1 and "not a folder" in err[0], err
