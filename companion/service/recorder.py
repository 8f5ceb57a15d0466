"""Writing tlogs: (8-byte big-endian microseconds since the epoch, MAVLink frame) records, the
format pymavlink reads back. pymavlink's own ``setup_logfile`` writes nothing on UDP links, so
the frames are written here, as they cross the link.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path


class TlogRecorder:
    """Append frames to one tlog file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self.frames = 0
        self.bytes = 0

    def write(self, frame: bytes, wall_time_s: float | None = None) -> None:
        t = time.time() if wall_time_s is None else wall_time_s
        record = struct.pack(">Q", int(t * 1e6)) + bytes(frame)
        self._file.write(record)
        self.frames += 1
        self.bytes += len(record)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


class RotatingTlog:
    """Tlogs in ``directory``, each at most ``max_file_bytes``, the oldest deleted beyond
    ``max_files``: a bounded record of everything received and sent."""

    def __init__(self, directory: str | Path, max_file_bytes: int, max_files: int) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.max_file_bytes = max_file_bytes
        self.max_files = max_files
        self._current: TlogRecorder | None = None
        self._seq = 0

    def _open(self) -> TlogRecorder:
        self._seq += 1
        stamp = time.strftime("%Y%m%d-%H%M%S")
        rec = TlogRecorder(self.directory / f"angleshift-{stamp}-{self._seq:03d}.tlog")
        files = sorted(self.directory.glob("angleshift-*.tlog"), key=lambda p: p.stat().st_mtime)
        for old in files[: max(len(files) - self.max_files, 0)]:
            old.unlink(missing_ok=True)
        return rec

    def write(self, frame: bytes) -> None:
        if self._current is None or self._current.bytes >= self.max_file_bytes:
            if self._current is not None:
                self._current.close()
            self._current = self._open()
        self._current.write(frame)

    def files(self) -> list[Path]:
        return sorted(self.directory.glob("angleshift-*.tlog"))

    def close(self) -> None:
        if self._current is not None:
            self._current.close()
