"""A sweep spread over several devices, or several processes under `jax.distributed`,
returns bitwise what the single-device sweep returns.

Each chunk runs the single-device program on its own device (optim/sweep.py), so no
member's arithmetic depends on how the sweep is spread. Both checks run in subprocesses:
XLA reads the forced host device count when its backend starts, and `jax.distributed`
needs one process per participant (here two on localhost, as on two hosts)."""

import json
import os
import socket
import subprocess
import sys
import textwrap

import pytest

# 6 ring-tension designs in chunks of 2: three chunks, so four devices leave one idle, and
# two processes of one device each leave the second without a chunk in the second round
COMMON = textwrap.dedent(
    """
    import json
    import jax
    import numpy as np
    jax.config.update("jax_enable_x64", True)
    import jaxengine as je
    from optim.problem import RING_ONLY
    from optim.sweep import sweep

    engine = je.presets.ricardo_e6()
    t = float(je.get_param(engine, "ring_tension"))
    designs = np.linspace(0.8 * t, 1.2 * t, 6)[:, None]
    options = dict(RING_ONLY, solver=je.Rodas4(rtol=1e-6, atol=1e-6))

    def run(**kw):
        return sweep(engine, ["ring_tension"], designs, options=options, chunk=2, **kw)

    def same(a, b):
        keys = sorted(k for k in b if k not in ("names", "designs"))
        return {k: bool(np.array_equal(a[k], b[k], equal_nan=True)) for k in keys}
    """
)

LOCAL = COMMON + textwrap.dedent(
    """
    assert len(jax.local_devices()) == 4, jax.local_devices()
    spread = run()
    single = run(devices=jax.local_devices()[:1])
    # the default chunk gives each of the four devices a share: 2, 2, 2 and none
    default = sweep(engine, ["ring_tension"], designs, options=options)
    report = {"spread": same(spread, single), "default chunk": same(default, single)}
    print(json.dumps({"ok": bool(single["ok"].all()), "same": report}))
    """
)

DISTRIBUTED = (
    textwrap.dedent(
        """
        import sys
        import jax
        jax.distributed.initialize(sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
        """
    )
    + COMMON
    + textwrap.dedent(
        """
        assert jax.process_count() == 2 and len(jax.local_devices()) == 1
        spread = run(out=sys.argv[3])
        keep = {k: v for k, v in spread.items() if k != "names"}
        np.savez(f"{sys.argv[3]}/returned{jax.process_index()}.npz", **keep)
        """
    )
)

# the single-device sweep, in a process of its own, against what the two processes wrote
REFERENCE = COMMON + textwrap.dedent(
    """
    import sys
    from optim.sweep import load_sweep
    single = run()
    saved = load_sweep(sys.argv[1] + "/sweep.npz")
    report = {"ok": bool(single["ok"].all()), "file": same(saved, single)}
    for k in (0, 1):
        with np.load(f"{sys.argv[1]}/returned{k}.npz") as returned:
            report[f"returned{k}"] = same(dict(returned), single)
    print(json.dumps(report))
    """
)


def _env(devices: int) -> dict:
    return {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
        "JAX_PLATFORMS": "cpu",
    }


def _last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


def test_sweep_over_four_devices_is_bitwise_the_single_device_sweep():
    done = subprocess.run(
        [sys.executable, "-c", LOCAL], env=_env(4), capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = _last_json(done.stdout)
    assert report["ok"]
    assert all(all(kind.values()) for kind in report["same"].values()), report


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_sweep_over_two_processes_is_bitwise_the_single_device_sweep(tmp_path):
    address = f"localhost:{_free_port()}"
    out = str(tmp_path / "sweep")
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", DISTRIBUTED, address, str(k), out],
            env=_env(1),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in (0, 1)
    ]
    outputs = [p.communicate(timeout=1200) for p in procs]
    for p, (_, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, err[-3000:]
    done = subprocess.run(
        [sys.executable, "-c", REFERENCE, out],
        env=_env(1),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = _last_json(done.stdout)
    assert report["ok"]
    for part in ("file", "returned0", "returned1"):
        assert all(report[part].values()), (part, report)
