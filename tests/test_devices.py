"""One CPU device per core by default (`JAXENGINE_CPU_DEVICES`, jaxengine/__init__.py).

JAX fixes the number of CPU devices when its backend starts, so each case runs in a
subprocess of its own."""

import os
import subprocess
import sys

import pytest

PROBE = "import jaxengine, jax; print(len(jax.devices('cpu')))"


def _devices(env: dict, code: str = PROBE) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    clean.pop("JAXENGINE_CPU_DEVICES", None)
    return subprocess.run(
        [sys.executable, "-c", code],
        env={**clean, "JAX_PLATFORMS": "cpu", **env},
        capture_output=True,
        text=True,
        timeout=120,
    )


def _count(env: dict, code: str = PROBE) -> int:
    done = _devices(env, code)
    assert done.returncode == 0, done.stderr[-2000:]
    return int(done.stdout.split()[-1])


def test_default_is_one_cpu_device_per_core():
    assert _count({}) == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("wanted", ["1", "3"])
def test_the_setting_gives_the_count(wanted):
    assert _count({"JAXENGINE_CPU_DEVICES": wanted}) == int(wanted)


def test_a_users_own_count_wins():
    assert _count({"XLA_FLAGS": "--xla_force_host_platform_device_count=3"}) == 3
    assert _count({"JAX_NUM_CPU_DEVICES": "1", "JAXENGINE_CPU_DEVICES": "4"}) == 1


def test_a_running_backend_is_left_as_it_is():
    code = "import jax; jax.numpy.zeros(1); " + PROBE
    assert _count({"JAXENGINE_CPU_DEVICES": "3"}, code) == 1


@pytest.mark.parametrize("bad", ["0", "two", "-1", "1.5"])
def test_a_bad_setting_is_a_one_line_error_naming_it(bad):
    done = _devices({"JAXENGINE_CPU_DEVICES": bad})
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("ValueError: JAXENGINE_CPU_DEVICES=") and "'auto'" in last, last
