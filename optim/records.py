"""Small on-disk records for long runs: atomic JSON files and wall times summed over
interrupted and resumed runs."""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_json(path, data) -> None:
    """Write `data` as JSON to `path` atomically (temporary file + `os.replace`)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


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
