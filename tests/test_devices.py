"""`import jaxengine` changes no process-wide setting; `je.configure_cpu` sets them on request.

JAX fixes the number of CPU devices when its backend starts, and XLA reads `XLA_FLAGS` then,
so each case runs in a fresh Python process that prints what it saw as JSON.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

import jaxengine as je

_PROBE = textwrap.dedent(
    """
    import json, os, sys
    import jax

    def state():
        return {
            "XLA_FLAGS": os.environ.get("XLA_FLAGS"),
            "JAX_NUM_CPU_DEVICES": os.environ.get("JAX_NUM_CPU_DEVICES"),
            "jax_num_cpu_devices": jax.config.jax_num_cpu_devices,
        }

    before = state()
    SETUP
    import jaxengine as je
    imported = state()
    returned = CALL
    configured = state()
    print(json.dumps({
        "before": before, "imported": imported, "configured": configured,
        "returned": returned, "devices": len(jax.devices("cpu")),
        "x64": bool(jax.config.jax_enable_x64),
    }))
    """
)


def _run(env: dict, call: str = "None", setup: str = "") -> dict:
    """Run the probe with `env` added to a clean environment: its JSON report."""
    names = ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES", "JAXENGINE_CPU_DEVICES")
    clean = {k: v for k, v in os.environ.items() if k not in names}
    done = subprocess.run(
        [sys.executable, "-c", _PROBE.replace("SETUP", setup).replace("CALL", call)],
        env={**clean, "JAX_PLATFORMS": "cpu", **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.parametrize(
    "env",
    [{}, {"XLA_FLAGS": "--xla_cpu_enable_fast_math=false"}, {"JAX_NUM_CPU_DEVICES": "2"}],
)
def test_import_changes_no_setting(env):
    # A count the user did not ask for must not appear: one device unless they chose.
    seen = _run({**env, "JAXENGINE_CPU_DEVICES": "3"})
    assert seen["imported"] == seen["before"], seen
    assert seen["devices"] == int(env.get("JAX_NUM_CPU_DEVICES", 1)), seen
    assert seen["x64"], "import jaxengine enables float64 (jaxengine/__init__.py says why)"


def test_configure_cpu_gives_one_device_per_core():
    seen = _run({}, call="je.configure_cpu()")
    assert seen["devices"] == seen["returned"] == len(os.sched_getaffinity(0)), seen
    assert seen["configured"]["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=false", seen


@pytest.mark.parametrize(
    "env, call, count",
    [
        ({}, "je.configure_cpu(3)", 3),
        ({"JAXENGINE_CPU_DEVICES": "3"}, "je.configure_cpu()", 3),
        ({"JAXENGINE_CPU_DEVICES": "3"}, "je.configure_cpu(1)", 1),  # the argument wins
        ({"XLA_FLAGS": "--xla_force_host_platform_device_count=3"}, "je.configure_cpu(2)", 3),
        ({"JAX_NUM_CPU_DEVICES": "1", "JAXENGINE_CPU_DEVICES": "4"}, "je.configure_cpu()", 1),
    ],
)
def test_the_count_asked_and_a_users_own_count_wins(env, call, count):
    seen = _run(env, call=call)
    assert seen["devices"] == seen["returned"] == count, seen


def test_a_users_emitter_choice_is_kept():
    flags = "--xla_cpu_use_fusion_emitters=true"
    seen = _run({"XLA_FLAGS": flags}, call="je.configure_cpu(classic_emitters=True)")
    assert seen["configured"]["XLA_FLAGS"] == flags, seen
    seen = _run({}, call="je.configure_cpu(classic_emitters=False)")
    assert seen["configured"]["XLA_FLAGS"] is None, seen


def test_after_jax_started_nothing_changes():
    seen = _run({}, call="je.configure_cpu(3)", setup="jax.numpy.zeros(1).block_until_ready()")
    assert seen["configured"] == seen["before"], seen
    assert seen["devices"] == seen["returned"] == 1, seen


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "two", "3"])
def test_a_bad_count_is_a_one_line_error_naming_it(bad):
    # Checked before anything is set, so this process is safe to ask.
    with pytest.raises(ValueError) as error:
        je.configure_cpu(bad)
    message = str(error.value)
    assert message == f"devices={bad!r}: allowed 'auto' or a whole number >= 1", message


@pytest.mark.parametrize("bad", ["0", "two", "-1", "1.5", ""])
def test_a_bad_environment_count_is_a_one_line_error_naming_it(bad, monkeypatch):
    monkeypatch.setenv("JAXENGINE_CPU_DEVICES", bad)
    with pytest.raises(ValueError, match=r"^JAXENGINE_CPU_DEVICES=.*allowed 'auto'") as error:
        je.configure_cpu()
    assert "\n" not in str(error.value)


def test_the_command_line_names_a_bad_environment_count():
    # The command line calls configure_cpu first: exit 2, one line, nothing computed.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run(
        [sys.executable, "-m", "jaxengine", "simulate"],
        env={**env, "JAX_PLATFORMS": "cpu", "JAXENGINE_CPU_DEVICES": "two"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.strip().splitlines() == [
        "jaxengine: error: JAXENGINE_CPU_DEVICES='two': allowed 'auto' or a whole number >= 1"
    ], done.stderr
