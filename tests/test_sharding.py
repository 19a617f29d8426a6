"""A sweep split across devices returns what the single-device sweep returns.

Not bitwise: XLA partitions the vmapped program (GSPMD) and compiles it differently, and
the adaptive step control amplifies the roundoff differences to the solver tolerance
(measured on 6 ring-only designs: 7e-6 relative at rtol 1e-5, 7e-9 at rtol 1e-9, all
members alike, so no member is mixed up). Hence the check at rtol 1e-9 to 1e-7.

Runs in a subprocess with four forced host (CPU) devices: XLA reads the device count when
the backend starts, so it cannot be changed inside this test process."""

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import json
    import jax
    import numpy as np
    jax.config.update("jax_enable_x64", True)
    import jaxengine as je
    from optim.problem import RING_ONLY
    from optim.sweep import sweep

    assert len(jax.local_devices()) == 4, jax.local_devices()
    engine = je.presets.ricardo_e6()
    t = float(je.get_param(engine, "ring_tension"))
    designs = np.linspace(0.8 * t, 1.2 * t, 6)[:, None]  # 6 designs: chunk 8, 2 padded
    options = dict(RING_ONLY, rtol=1e-9, atol=1e-9)
    sharded = sweep(engine, ["ring_tension"], designs, options=options, chunk=8)
    single = sweep(
        engine, ["ring_tension"], designs, options=options, chunk=8,
        devices=jax.local_devices()[:1],
    )
    keys = sorted(k for k in single if k not in ("names", "designs", "done", "ok"))
    print(json.dumps({
        "ok": bool(sharded["ok"].all() and single["ok"].all()),
        "max_rel": max(
            float(np.nanmax(np.abs(sharded[k] - single[k]) / np.maximum(np.abs(single[k]), 1e-300)))
            for k in keys
        ),
    }))
    """
)


def test_sharded_sweep_equals_single_device():
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
        "JAX_PLATFORMS": "cpu",
    }
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["ok"]
    assert report["max_rel"] < 1e-7, report
