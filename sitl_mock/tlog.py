"""Recording a flight as a tlog: each frame in or out, after an 8-byte big-endian count of
microseconds since the Unix epoch (wall clock), the format MAVProxy writes and pymavlink reads."""

from __future__ import annotations

import struct
import time
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends frames to one tlog file, created (with its folder) when opened."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self.frames = 0

    def write(self, frame: bytes, wall_time_s: float | None = None) -> None:
        """Record one MAVLink frame, stamped ``wall_time_s`` (default now, s since the epoch)."""
        t = time.time() if wall_time_s is None else wall_time_s
        self._file.write(_STAMP.pack(int(t * 1e6)) + bytes(frame))
        self.frames += 1

    def close(self) -> None:
        """Flush and close; closing twice is harmless."""
        if not self._file.closed:
            self._file.close()
