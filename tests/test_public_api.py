"""The public names scripts outside the project call keep resolving (no simulation here)."""

import importlib

import jaxengine as je

# the design parameters every release promises, by their SI names
PROMISED_PARAMS = (
    "crank_offset",
    "pin_offset",
    "skirt_clearance",
    "bearing_clearance",
    "ring_tension",
    "speed",
    "load_torque",
    "bore",
    "stroke",
    "conrod_length",
)

PROMISED_LAWS = (
    "vogel_viscosity",
    "greenwood_tripp_F",
    "petrov_friction",
    "short_bearing_force",
    "ring_hydro_load",
)


def test_top_level_names():
    for name in ("simulate", "load", "dump", "with_params", "get_param", "presets", "Engine"):
        assert hasattr(je, name), name
    assert callable(je.presets.ricardo_e6)
    assert set(PROMISED_PARAMS) <= set(je.DESIGN_PARAMS)
    assert all(name in je.__all__ for name in ("Periodic", "Transient", "Model", "Rodas4"))


def test_tribology_has_one_import_path():
    module = importlib.import_module("jaxengine.tribology")
    assert je.tribology is module
    for name in PROMISED_LAWS:
        assert callable(getattr(module, name)), name
        assert name in module.__all__, name


def test_params_round_trip_by_name():
    engine = je.with_params(je.presets.ricardo_e6(calibrate=False), crank_offset=6e-3)
    assert float(je.get_param(engine, "crank_offset")) == 6e-3
