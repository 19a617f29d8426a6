"""TOML load/dump, unit conversion, input validation and `--set` parsing (jaxengine.design.toml)."""

from __future__ import annotations

import math
import random
import sys
import types

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxengine as je
from jaxengine.design import toml
from jaxengine.design.toml import ConfigError, dump, dumps, load, loads, parse_set, validate
from jaxengine.design.units import FIELDS, UNITS, to_si, to_toml


@pytest.fixture(scope="module")
def preset():
    return je.presets.ricardo_e6(calibrate=False)


@pytest.fixture
def fake_gas(monkeypatch):
    """A stand-in `jaxengine.physics.gas`: calibration is another helper's (and compiles); here we
    only check that load calls it when it should, and what CSV path it hands over."""
    calls = {"calibrate": 0, "trace": []}

    def calibrate_heat_release(engine):
        calls["calibrate"] += 1
        return je.with_params(engine)  # unchanged copy

    def load_pressure_trace(path):
        calls["trace"].append(path)
        if "broken" in str(path):
            raise ValueError("bad header 'x,y'\nsecond line")
        return jnp.linspace(1e5, 40e5, 16)

    module = types.ModuleType("jaxengine.physics.gas")
    module.calibrate_heat_release = calibrate_heat_release
    module.load_pressure_trace = load_pressure_trace
    monkeypatch.setitem(sys.modules, "jaxengine.physics.gas", module)
    return calls


def _bitwise_equal(a, b) -> bool:
    """Same tree structure and every leaf the same float64 bits."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(
        np.asarray(x).dtype == np.float64
        and np.array_equal(np.asarray(x).view(np.int64), np.asarray(y).view(np.int64))
        for x, y in zip(la, lb, strict=True)
    )


def _modified(engine):
    """An engine with awkward values: many digits, negative, a measured trace."""
    engine = je.with_params(
        engine,
        crank_offset=6.123456789012345e-3,
        pin_offset=-1.1e-3,
        skirt_clearance=2.9999999999999997e-05 * 1.7,
        speed=2345.6789 * math.pi / 30,
        ring_tension=0.1234567e6,
        compression_ratio=9.87654321,
    )
    trace = jnp.asarray(np.random.default_rng(0).uniform(0.5e5, 60e5, 37))
    return eqx.tree_at(
        lambda e: e.combustion.measured_pressure, engine, trace, is_leaf=lambda x: x is None
    )


# ---------------------------------------------------------------- round trips


def test_unit_conversion_round_trips_every_float():
    # Property check of the exact scheme: 600 random floats per unit over 18 decades
    # must come back with the very same bits (no tolerance: the claim is exactness).
    rng = random.Random(1)
    for unit in UNITS.values():
        for _ in range(600):
            si = rng.uniform(-1, 1) * 10 ** rng.randint(-9, 9)
            assert to_si(to_toml(si, unit), unit) == si, (unit.suffix, si)


def test_preset_round_trip_is_exact_and_readable(preset, tmp_path):
    path = tmp_path / "e6.toml"
    dump(preset, path)
    text = path.read_text()
    assert text.startswith("# jaxengine engine parameters")
    # Preset numbers are written as typed in presets.py, not as 74.99999999999999.
    assert "bore_mm = 75.0\n" in text and "speed_rpm = 1800.0\n" in text
    assert "clearance_um = 30.0\n" in text and "ignition_deg_btdc = 25.0\n" in text
    for field in FIELDS.values():  # complete: every leaf has its key
        assert f"\n{field.key} = " in text, field.key
    assert _bitwise_equal(load(path, calibrate=False), preset)


def test_modified_engine_round_trip_is_exact(preset, tmp_path, fake_gas):
    engine = _modified(preset)
    dump(engine, tmp_path / "m.toml")
    back = load(tmp_path / "m.toml", base=preset)
    assert _bitwise_equal(back, engine)
    assert bool(eqx.tree_equal(back, engine))
    assert fake_gas["calibrate"] == 0  # heat_release_j was in the file


def test_empty_trace_list_selects_wiebe_over_a_measured_base(preset, fake_gas):
    base = _modified(preset)
    engine = loads(dumps(preset), base=base)
    assert engine.combustion.measured_pressure is None
    assert _bitwise_equal(engine, preset)


# ---------------------------------------------------------------- partial files


def test_partial_file_inherits_base_and_recalibrates(preset, fake_gas):
    engine = loads("[geometry]\ncrank_offset_mm = 6\n[operating]\nspeed_rpm = 2000\n")
    assert float(engine.geometry.crank_offset) == 6 * 1e-3  # exact: same rounding as presets
    assert float(engine.operating.speed) == 2000 * (2 * math.pi / 60)
    rest = je.with_params(engine, crank_offset=0.0, speed=preset.operating.speed)
    assert _bitwise_equal(rest, preset)
    assert fake_gas["calibrate"] == 1  # no heat_release_j in the file


def test_partial_file_with_heat_release_is_not_recalibrated(preset, fake_gas):
    engine = loads("[combustion]\nheat_release_j = 812.5\n", base=preset)
    assert float(engine.combustion.heat_release) == 812.5
    assert fake_gas["calibrate"] == 0


def test_csv_trace_path_is_relative_to_the_file(preset, tmp_path, fake_gas):
    (tmp_path / "e.toml").write_text('[combustion]\nmeasured_pressure_csv = "p.csv"\n')
    engine = load(tmp_path / "e.toml", base=preset)
    assert fake_gas["trace"] == [tmp_path / "p.csv"]
    np.testing.assert_array_equal(engine.combustion.measured_pressure, jnp.linspace(1e5, 40e5, 16))
    # dump writes the trace inline, in bar, and it reads back exactly
    assert _bitwise_equal(loads(dumps(engine), base=preset), engine)


# ---------------------------------------------------------------- bad input

BAD = [
    # (TOML text, substrings the one-line message must contain)
    ("[geometri]\nbore_mm = 75", ["[geometri]", "did you mean geometry"]),
    ("[geometry]\nbor_mm = 75", ["geometry.bor_mm", "did you mean bore_mm"]),
    ("[geometry]\nbore = 75", ["geometry.bore", "missing unit: write bore_mm"]),
    ("[geometry]\nbore_in = 3", ["geometry.bore_in", "wrong unit 'in'", "bore_mm"]),
    ("[combustion]\ncompression_ratio_x = 9", ["compression_ratio", "dimensionless"]),
    ("[geometry]\nclearance_um = 30", ["geometry.clearance_um", "belongs in [bearings]"]),
    ("speed_rpm = 1800", ["speed_rpm", "under [operating]"]),
    ("[geometry]\nbore_mm = 'big'", ["geometry.bore_mm", "wrong type", "allowed 0 < bore_mm"]),
    ("[geometry]\nbore_mm = true", ["geometry.bore_mm", "wrong type", "allowed 0 < bore_mm"]),
    ("[geometry]\nbore_mm = [75]", ["geometry.bore_mm", "wrong type", "allowed 0 < bore_mm"]),
    ("[bearings]\npositions_mm = [1, 2]", ["bearings.positions_mm", "2 numbers", "list of 3"]),
    ("[bearings]\npositions_mm = [1, 2, 'x']", ["bearings.positions_mm", "wrong type"]),
    ("[bearings]\nclearance_um = -5", ["bearings.clearance_um = -5 um", "1 <= clearance_um"]),
    ("[skirt]\nclearance_um = 0", ["skirt.clearance_um = 0 um", "1 <= clearance_um <= 1000"]),
    ("[geometry]\nbore_mm = 0", ["geometry.bore_mm = 0 mm", "0 < bore_mm <= 1000 mm"]),
    ("[geometry]\nbore_mm = nan", ["geometry.bore_mm = nan", "0 < bore_mm"]),
    ("[operating]\nspeed_rpm = -100", ["operating.speed_rpm", "100 <= speed_rpm <= 10000 rpm"]),
    ("[operating]\nspeed_rpm = 0", ["operating.speed_rpm = 0 rpm", "100 <= speed_rpm"]),
    ("[combustion]\ncompression_ratio = 30", ["compression_ratio = 30", "4 <= compression_ratio"]),
    ("[lubricant]\nliner_temperature_c = 250", ["liner_temperature_c", "<= 200 degC"]),
    (
        "[geometry]\nconrod_length_mm = 50",
        ["geometry.conrod_length_mm = 50 mm", "allowed conrod_length > stroke/2 = 60 mm"],
    ),
    (
        "[geometry]\ncrank_offset_mm = 190",
        ["geometry.crank_offset_mm = 190 mm", "locks", "conrod_length - stroke/2 = 180 mm"],
    ),
    (
        "[geometry]\nconrod_length_mm = 80\npin_offset_mm = 30",
        ["geometry.pin_offset_mm = 30 mm", "locks", "conrod_length - stroke/2 = 20 mm"],
    ),
    (
        '[combustion]\nmeasured_pressure_bar = [1, 2]\nmeasured_pressure_csv = "p.csv"',
        ["measured_pressure_bar", "not both"],
    ),
    ("[geometry]\nbore_mm = \n", ["TOML syntax error", "line 2"]),
    ("[geometry]\nbore_mm = 75\nbore_mm = 76\n", ["TOML syntax error", "line 3"]),
]


@pytest.mark.parametrize("text,needles", BAD, ids=[b[0].splitlines()[-1] for b in BAD])
def test_bad_input_gives_one_line_config_error(text, needles, preset, tmp_path, fake_gas):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load(path, base=preset)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: "), message  # names the file
    for needle in needles:
        assert needle in message, message
    assert fake_gas["calibrate"] == 0  # failed before any compilation


def test_missing_file_and_broken_csv(preset, tmp_path, fake_gas):
    with pytest.raises(ConfigError, match=r"nope\.toml: no such file$"):
        load(tmp_path / "nope.toml")
    text = '[combustion]\nmeasured_pressure_csv = "broken.csv"'
    with pytest.raises(ConfigError) as info:
        loads(text, base=preset)
    assert str(info.value) == "combustion.measured_pressure_csv = 'broken.csv': bad header 'x,y'"


def test_config_error_is_a_value_error_with_the_key():
    with pytest.raises(ValueError) as info:
        loads("[ring]\nelastic_pressure_mpa = -1")
    assert info.value.key == "ring.elastic_pressure_mpa"


# ---------------------------------------------------------------- validate(engine)


def test_validate_accepts_preset_and_rejects_python_built_values(preset):
    validate(preset)  # must not raise
    with pytest.raises(ConfigError, match=r"^bearings\.clearance_um = -1 um: .*allowed 1 <="):
        validate(je.with_params(preset, bearing_clearance=-1e-6))
    # a concrete batch is checked entry-wise and the bad entry is reported
    batch = je.with_params(preset, crank_offset=jnp.array([0.0, 5e-3, 0.19]))
    with pytest.raises(ConfigError, match=r"crank_offset_mm = 190 mm: offset so large"):
        validate(batch)


def test_validate_skips_tracers_under_vmap_and_jit(preset):
    def f(x):
        engine = je.with_params(preset, crank_offset=x)
        validate(engine)
        return engine.geometry.crank_offset * 2.0

    # 0.19 m would lock the mechanism: a concrete check would raise; traced it is skipped
    x = jnp.array([0.0, 6e-3, 0.19])
    np.testing.assert_array_equal(jax.vmap(f)(x), 2.0 * x)
    np.testing.assert_array_equal(jax.jit(f)(0.19), 0.38)
    assert float(jax.grad(f)(6e-3)) == 2.0


# ---------------------------------------------------------------- --set NAME=VALUE


def test_design_param_units_cover_every_design_param():
    assert set(toml.DESIGN_PARAM_UNITS) == set(je.DESIGN_PARAMS + je.ELASTIC_DESIGN_PARAMS)
    assert toml.DESIGN_PARAM_UNITS["crank_offset"] == ("mm", 1e-3)
    assert toml.design_key("ring_tension") == "ring_tension_mpa"
    assert toml.design_key("compression_ratio") == "compression_ratio"
    for name in je.DESIGN_PARAMS:
        assert toml.design_param_from_key(toml.design_key(name))[0] == name


def test_parse_set_happy_path():
    got = parse_set(
        [
            "crank_offset_mm=6",
            " speed_rpm = 2000 ",
            "ring_tension_mpa=0.2",
            "skirt_clearance_um=40",
            "compression_ratio=9.5",
            "crank_offset_mm=7",  # a later item overrides
        ]
    )
    assert got == {
        "crank_offset": 7 * 1e-3,  # exact: the same rounding as the TOML loader
        "speed": 2000 * (2 * math.pi / 60),
        "ring_tension": 0.2e6,
        "skirt_clearance": 40 * 1e-6,
        "compression_ratio": 9.5,
    }


@pytest.mark.parametrize(
    "item,needles",
    [
        ("crank_offset=6", ["crank_offset", "missing unit: write crank_offset_mm"]),
        ("crank_ofset_mm=6", ["crank_ofset_mm", "did you mean crank_offset_mm"]),
        ("crank_offset_in=6", ["wrong unit 'in'", "crank_offset_mm"]),
        ("crank_offset_mm", ["crank_offset_mm", "missing '='"]),
        ("crank_offset_mm=six", ["crank_offset_mm = 'six'", "not a number", "allowed"]),
        ("crank_offset_mm=inf", ["not a number", "-500 <= crank_offset_mm <= 500 mm"]),
        ("skirt_clearance_um=0", ["skirt_clearance_um = 0 um", "1 <= skirt_clearance_um"]),
        ("speed_rpm=-5", ["speed_rpm = -5 rpm", "100 <= speed_rpm <= 10000 rpm"]),
    ],
)
def test_parse_set_errors(item, needles):
    with pytest.raises(ConfigError) as info:
        parse_set([item])
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    same_tree = jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    return same_tree and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


def test_elastic_bodies_round_trip_exactly_whatever_the_base(tmp_path):
    elastic = je.presets.ricardo_e6(calibrate=False, elastic_crank=True, elastic_rod=True)
    elastic = eqx.tree_at(
        lambda e: (e.crankshaft.geometry.web_thickness, e.connecting_rod.geometry.width),
        elastic,
        (jnp.asarray(19.1e-3), jnp.asarray(14.2e-3)),
    )
    path = tmp_path / "elastic.toml"
    dump(elastic, path)
    assert _leaves_equal(load(path, calibrate=False), elastic)
    rigid = je.presets.ricardo_e6(calibrate=False)
    back = loads(dumps(rigid), base=elastic, calibrate=False)  # elastic = false wins
    assert back.crankshaft is None and back.connecting_rod is None
    assert _leaves_equal(back, rigid)


def test_body_section_keeps_base_values_and_statics():
    engine = loads("[connecting_rod]\nmodes = 3\nwidth_mm = 14\n", calibrate=False)
    assert engine.crankshaft is None
    assert engine.connecting_rod.modes == 3
    assert float(engine.connecting_rod.geometry.width) == 14e-3
    assert float(engine.connecting_rod.geometry.big_end_depth) == 24e-3  # the default


@pytest.mark.parametrize(
    "text, needles",
    [
        ("[crankshaft]\nweb_thickness_mm = -1", ["crankshaft.web_thickness_mm", "0 <"]),
        ("[crankshaft]\nweb_thicknes_mm = 1", ["unknown key", "web_thickness_mm"]),
        ("[connecting_rod]\nmodes = 2.5", ["connecting_rod.modes", "whole number"]),
        ("[connecting_rod]\nmodes = 99", ["connecting_rod.modes", "<= 20"]),
        ("[crankshaft]\nelastic = false\nmodes = 3", ["elastic = false", "modes"]),
        ("[crankshft]\nmodes = 3", ["unknown section", "crankshaft"]),
        ("[connecting_rod]\nbig_end_inertia_kg_m2 = [1e-4]", ["big_end_inertia", "3 numbers"]),
        ("[crankshaft]\nweb_width_mm = 'wide'", ["crankshaft.web_width_mm", "wrong type (str)"]),
    ],
)
def test_bad_body_input_gives_one_line_config_error(text, needles):
    with pytest.raises(ConfigError) as info:
        loads(text, calibrate=False)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message


def test_validate_checks_the_elastic_bodies():
    engine = je.presets.ricardo_e6(calibrate=False, elastic_rod=True)
    bad = eqx.tree_at(lambda e: e.connecting_rod.damping_ratio, engine, jnp.asarray(1.5))
    with pytest.raises(ConfigError, match="connecting_rod.damping_ratio"):
        validate(bad)
