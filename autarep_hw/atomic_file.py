"""``write_atomically``: a file no reader ever sees half-written (summary.json, latch files)."""

from __future__ import annotations

import os
from pathlib import Path


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that no reader ever sees a partial file: a temporary file
    beside it, flushed to disk, then renamed over it (atomic on POSIX)."""
    temporary = path.with_name(f".{path.name}.partial")
    with temporary.open("w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temporary, path)
