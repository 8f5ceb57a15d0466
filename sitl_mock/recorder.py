"""Recording of every frame, in and out, to a .tlog in pymavlink's format.

A tlog is a sequence of (8-byte big-endian microseconds since the epoch, MAVLink frame) records,
which is what pymavlink's ``mavlogfile`` reads back. The timestamp is the recorder's wall clock,
as with every other recorder (so a flight at speedup N spans 1/N of its vehicle time).
"""

from __future__ import annotations

import struct
import time
from pathlib import Path


class TlogRecorder:
    """Append frames to a tlog file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self.frames = 0

    def write(self, frame: bytes, wall_time_s: float | None = None) -> None:
        t = time.time() if wall_time_s is None else wall_time_s
        self._file.write(struct.pack(">Q", int(t * 1e6)) + bytes(frame))
        self.frames += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()
