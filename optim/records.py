"""Small on-disk records for long runs: atomic JSON and npz files and wall times summed
over interrupted and resumed runs."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np


def write_bytes(path, data: bytes) -> None:
    """Write `data` to `path` atomically (temporary file + `os.replace`): a reader, or a
    run resumed after a kill, sees the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_json(path, data) -> None:
    """Write `data` as JSON to `path` atomically."""
    write_bytes(path, json.dumps(data, indent=2).encode())


def write_npz(path, **arrays) -> None:
    """Write `arrays` as an npz file to `path` atomically."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_bytes(path, buffer.getvalue())


def add_wall_time(folder, part: str, seconds: float) -> dict:
    """Add `seconds` to `part` in folder/timings.json and return every part's total [s]:
    the wall time that produced a result, summed over the runs that resumed it."""
    path = Path(folder) / "timings.json"
    times = json.loads(path.read_text()) if path.is_file() else {}
    times[part] = times.get(part, 0.0) + float(seconds)
    write_json(path, times)
    return times


def reset_wall_times(folder) -> None:
    """Forget folder/timings.json (a fresh, not resumed, run starts its sums at zero)."""
    (Path(folder) / "timings.json").unlink(missing_ok=True)
