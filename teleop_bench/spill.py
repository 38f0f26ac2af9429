"""Chunks written to disk as a long run goes, so the bench's own recorders do not grow in memory.

A recorder (the probe, the floor's ping) given a spill folder writes what it collected every
`every_s` seconds to DIR/NNNNNN.json and forgets it; teleop-bench reads the chunks back, in order,
after the run. Without a folder nothing is spilled and the recorder keeps everything, as before.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any


class Spill:
    def __init__(self, directory: Path | None, every_s: float) -> None:
        self.directory = directory
        self.every_s = every_s
        self.written = 0
        self._next_s = time.monotonic() + every_s
        if directory is not None:
            directory.mkdir(parents=True, exist_ok=True)

    def due(self) -> bool:
        return self.directory is not None and time.monotonic() >= self._next_s

    def write(self, chunk: dict[str, Any]) -> None:
        if self.directory is None:
            return
        path = self.directory / f"{self.written:06d}.json"
        partial = path.with_suffix(".part")
        partial.write_text(json.dumps(chunk))
        partial.rename(path)  # a reader never sees half a chunk
        self.written += 1
        self._next_s = time.monotonic() + self.every_s


def read_chunks(directory: Path) -> list[dict[str, Any]]:
    """Every complete chunk in the folder, oldest first (none if it does not exist)."""
    if not directory.is_dir():
        return []
    return [json.loads(path.read_text()) for path in sorted(directory.glob("*.json"))]


def clear(directory: Path) -> None:
    """Remove an earlier run's chunks."""
    if directory.is_dir():
        for path in directory.iterdir():
            path.unlink()
