"""Writing a JSON file so that a reader (or a crash) never sees half of it."""

import json
import os
from pathlib import Path

__all__ = ["write_json_atomically"]


def write_json_atomically(path, data, *, indent: int = 2) -> Path:
    """`data` as JSON at `path`: written to `.NAME.tmp` beside it, fsynced, then renamed over
    it (a rename within one directory is atomic). Returns the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=indent)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path
