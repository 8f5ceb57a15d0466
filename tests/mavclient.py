"""A small asyncio MAVLink client for tests: pymavlink for the bytes, awaits for the waiting."""

from __future__ import annotations

import asyncio
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav


class Client:
    """A GCS-like peer of the mock: system 255, component 190 by default."""

    def __init__(self, url: str, system: int = 255, component: int = 190) -> None:
        self.conn = mavutil.mavlink_connection(
            url, source_system=system, source_component=component
        )
        self.codec = mav.MAVLink(None, system, component)
        self.parser = mav.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.queue: asyncio.Queue = asyncio.Queue()
        self.counts: dict[str, int] = {}
        self.last: dict[str, object] = {}
        loop = asyncio.get_running_loop()
        loop.add_reader(self.conn.fd, self._readable)
        self.heartbeat()  # a udpin peer learns our address from what we send

    def _readable(self) -> None:
        while True:
            data = self.conn.recv()
            if not data:
                return
            for m in self.parser.parse_buffer(bytes(data)) or []:
                name = m.get_type()
                self.counts[name] = self.counts.get(name, 0) + 1
                self.last[name] = m
                self.queue.put_nowait(m)

    def send(self, msg) -> None:
        self.conn.write(msg.pack(self.codec))

    def raw(self, data: bytes) -> None:
        self.conn.write(data)

    async def recv(self, name: str, timeout: float = 10.0, where=None):
        """The next message called ``name`` (and matching ``where``), or TimeoutError. The
        timeout (wall s) only bounds a test that has failed: on a loaded host an answer the
        mock gives at once can take seconds to be read."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {name} within {timeout} s")
            m = await asyncio.wait_for(self.queue.get(), left)
            if m.get_type() == name and (where is None or where(m)):
                return m

    async def command(self, command: int, *params: float, timeout: float = 10.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.codec.command_long_encode(1, 1, command, 0, *p))
        ack = await self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)
        return ack.result

    async def command_int(
        self, command: int, *params: float, frame: int = 0, z: float = 0.0, timeout: float = 10.0
    ) -> int:
        """A COMMAND_INT (params 1-4, x = y = 0, ``z``); its ACK's result."""
        p = list(params) + [0.0] * (4 - len(params))
        self.send(self.codec.command_int_encode(1, 1, frame, command, 0, 0, *p, 0, 0, z))
        ack = await self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)
        return ack.result

    def heartbeat(self) -> None:
        self.send(self.codec.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def velocity(self, vn: float, ve: float, vd: float, yaw: float = 0.0) -> None:
        self.send(
            self.codec.set_position_target_local_ned_encode(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0x09C7, 0, 0, 0, vn, ve, vd, 0, 0, 0, yaw, 0
            )
        )

    def close(self) -> None:
        asyncio.get_running_loop().remove_reader(self.conn.fd)
        self.conn.close()
