"""A recorded tlog's frames in file order, decoding only the message types asked for.

pymavlink's ``mavmmaplog`` indexes a tlog by message id (offsets into a read-only map of the
file). ``TlogIndex`` lays that index out in file order with each frame's end, recorder time
(the 8-byte big-endian microseconds before each frame) and CRC verdict (pymavlink's own
``x25crc`` with the message's CRC extra, as ``MAVLink.decode`` checks it), and
``TlogIndex.frames`` decodes through ``MAVLink.decode`` only the frames of the wanted types:
the others are counted, not unpacked. A file whose frames do not follow one another exactly
(bytes between frames, a message id outside the dialect, a recorder time after a bad frame
that pymavlink would scan past) is not indexed: ``TlogIndex.open`` gives None and the caller
reads it through pymavlink's robust parser, which resynchronises byte by byte.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

MARKER_V2 = 0xFD
SIGNATURE_LEN = 13
"""Bytes of a MAVLink 2 signature (link id, timestamp, signature)."""
TIMESTAMP_JUMP_S = 3 * 24 * 3600
"""After a bad frame pymavlink's tlog reader scans for a recorder time within this of the last
good one; a file that needs that scan is left to it."""


INDEX_MAX_BYTES = 128 * 1024 * 1024
"""A larger file is read frame by frame: the index holds about 40 bytes a frame and about 100
while it is built (pymavlink's lists of offsets), a frame being 30-60 bytes of file, and the
sequential reader's memory does not grow with the file."""
BLOCK_FRAMES = 4096
"""Frames handed out per block (the index's arrays become Python numbers a block at a time)."""


def use_mavlink2() -> None:
    """Put pymavlink's tlog readers on the MAVLink 2 definitions of the dialect before one is
    opened. They take their message definitions from a process-wide module that starts as
    MAVLink 1 and switches for good at the first MAVLink 2 frame any reader meets (setting
    ``MAVLINK20`` in the environment, as done here): before that, a message above id 255 is
    unknown, so a log would read differently after another log than alone. The MAVLink 2
    definitions decode MAVLink 1 frames as well."""
    if mavutil.mavlink is not mav:
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")


class _MapLog(mavutil.mavmmaplog):
    """pymavlink's mmap log, closing its file and map when indexing fails (pymavlink leaves
    them to the garbage collector: its parser refers back to the log)."""

    def init_arrays(self, progress_callback=None) -> None:
        try:
            super().init_arrays(progress_callback)
        except BaseException:
            self.close()
            raise


class TlogIndex:
    """The frames of one tlog, in file order (see the module docstring)."""

    def __init__(self, log: mavutil.mavmmaplog, offsets: np.ndarray, msgids: np.ndarray) -> None:
        self._log = log
        self.size = int(log.data_len)
        buf = np.frombuffer(log.data_map, dtype=np.uint8)
        v2 = buf[offsets + 8] == MARKER_V2
        payload = buf[offsets + 9].astype(np.int64)
        incompat = np.where(v2, buf[offsets + 10], 0)
        signed = (incompat & mav.MAVLINK_IFLAG_SIGNED) != 0
        self.flags_ok = (incompat & ~np.uint8(mav.MAVLINK_IFLAG_SIGNED)) == 0
        """False for a MAVLink 2 frame with an incompatibility flag beyond signing: pymavlink
        refuses it whatever its CRC."""
        header = np.where(v2, 10, 6)
        self.offsets = offsets
        self.msgids = msgids
        self.crc_at = offsets + 8 + header + payload
        """Where each frame's CRC is (bytes into the file)."""
        self.ends = self.crc_at + 2 + np.where(signed, SIGNATURE_LEN, 0)
        stamps = np.zeros(len(offsets), dtype=np.uint64)
        for j in range(8):  # big-endian, a byte at a time: no (frames, 8) array
            stamps = (stamps << np.uint64(8)) | buf[offsets + j]
        self.t_s = stamps * 1.0e-6
        """Recorder time of each frame, s (as pymavlink's tlog reader gives it)."""
        self.good = np.zeros(len(offsets), dtype=bool)

    @classmethod
    def open(cls, path: str | Path) -> TlogIndex | None:
        """Index ``path``, or None when pymavlink's sequential reader should read it."""
        try:
            if Path(path).stat().st_size > INDEX_MAX_BYTES:
                return None
            use_mavlink2()
            log = _MapLog(str(path))
        except Exception:  # pymavlink on a mangled file: the sequential reader says why
            return None
        if log.data_map is None or not log.offsets:
            log.close()
            return None
        ids = [np.full(len(v), k, dtype=np.int64) for k, v in log.offsets.items()]
        offsets = np.concatenate([np.asarray(v, dtype=np.int64) for v in log.offsets.values()])
        log.offsets = {}  # its lists of offsets (a Python int each) are in the arrays now
        order = np.argsort(offsets, kind="stable")
        index = cls(log, offsets[order], np.concatenate(ids)[order])
        if not index._chained():
            index.close()
            return None
        return index

    def _chained(self) -> bool:
        """Whether the frames follow one another from the file's first byte, checking the
        CRCs on the way (the last frame may be cut short: it is dropped)."""
        if self.offsets[0] != 0 or np.any(self.ends[:-1] != self.offsets[1:]):
            return False
        if self.ends[-1] > self.size:  # the file stops inside its last frame
            for column in ("offsets", "msgids", "crc_at", "ends", "t_s", "flags_ok", "good"):
                setattr(self, column, getattr(self, column)[:-1])
            if not len(self.offsets):
                return False
        elif self.ends[-1] < self.size:
            return False  # bytes after the last frame: the parser's count of them is its own
        data = self._log.data_map
        extra = {k: v.crc_extra for k, v in mav.mavlink_map.items()}
        good = self.good
        ignore_crc = bool(mav.MAVLINK_IGNORE_CRC)  # MAV_IGNORE_CRC: pymavlink decodes them all
        last_good_s = None
        rows = self._blocks(self.offsets, self.crc_at, self.msgids, self.t_s, self.flags_ok)
        for i, (o, c, m, t, flags_ok) in enumerate(rows):
            after_bad = i and not good[i - 1] and last_good_s is not None
            if after_bad and abs(t - last_good_s) > TIMESTAMP_JUMP_S:
                return False  # pymavlink scans on for a plausible time here: left to it
            crc = mav.x25crc(data[o + 9 : c])
            crc.accumulate(bytes((extra[m],)))
            good[i] = flags_ok and (ignore_crc or crc.crc == data[c] | data[c + 1] << 8)
            if good[i]:
                last_good_s = t
        return True

    def frames(self, wanted: frozenset[str]) -> Iterator[tuple[str, float, object | None, int]]:
        """(type name, recorder time s, the decoded message or None when its type is not
        wanted, where the frame ends) per frame in file order; a frame that fails its CRC or
        does not decode is named "BAD_DATA" (as pymavlink's reader names it)."""
        data = self._log.data_map
        decode = self._log.mav.decode
        names = {k: v.msgname for k, v in mav.mavlink_map.items()}
        rows = self._blocks(self.offsets, self.ends, self.msgids, self.t_s, self.good)
        for o, e, m, t, ok in rows:
            if not ok:
                yield "BAD_DATA", t, None, e
                continue
            name = names[m]
            if name not in wanted:
                yield name, t, None, e
                continue
            try:
                msg = decode(bytearray(data[o + 8 : e]))
            except Exception:  # as pymavlink's robust reader: a frame it cannot read is bad data
                yield "BAD_DATA", t, None, e
                continue
            msg._timestamp = t
            yield name, t, msg, e

    @staticmethod
    def _blocks(*columns: np.ndarray) -> Iterator[tuple]:
        """The columns' rows as Python numbers, a block at a time."""
        for a in range(0, len(columns[0]), BLOCK_FRAMES):
            yield from zip(*(c[a : a + BLOCK_FRAMES].tolist() for c in columns), strict=True)

    def close(self) -> None:
        """Release the file and its map."""
        self._log.close()
