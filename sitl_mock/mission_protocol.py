"""The MAVLink mission protocol, autopilot side: upload, download, clear, set current.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT for each item -> MISSION_ITEM_INT -> MISSION_ACK.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT.
A missing item is asked for again after a timeout (wall clock: it is the link's latency that
matters) and the transfer is cancelled after a few tries.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.flightstack import FlightStack, MissionItem

RETRY_S = 1.0
MAX_RETRIES = 5

Send = Callable[[object], None]


class MissionServer:
    """Mission transfers with one peer at a time, for mission_type MISSION only."""

    def __init__(self, stack: FlightStack, codec, send: Send) -> None:
        self.stack = stack
        self.codec = codec
        self.send = send
        self._upload: list[MissionItem | None] | None = None
        self._peer = (0, 0)
        self._expect = 0
        self._last_request_wall = 0.0
        self._retries = 0

    def _ack(self, peer: tuple[int, int], result: int, mission_type: int = 0) -> None:
        self.send(self.codec.mission_ack_encode(peer[0], peer[1], result, mission_type))

    def _request(self, wall: float) -> None:
        self.send(
            self.codec.mission_request_int_encode(self._peer[0], self._peer[1], self._expect, 0)
        )
        self._last_request_wall = wall

    def handle(self, msg, wall: float) -> bool:
        """Handle a mission-protocol message; True if it was one."""
        name = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        if name == "MISSION_COUNT":
            if mtype != mav.MAV_MISSION_TYPE_MISSION:
                self._ack(
                    peer,
                    mav.MAV_MISSION_ACCEPTED if msg.count == 0 else mav.MAV_MISSION_UNSUPPORTED,
                    mtype,
                )
                return True
            if msg.count == 0:
                self.stack.set_mission([])
                self._ack(peer, mav.MAV_MISSION_ACCEPTED)
                return True
            self._upload = [None] * msg.count
            self._peer, self._expect, self._retries = peer, 0, 0
            self._request(wall)
            return True
        if name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if self._upload is None or peer != self._peer or mtype != 0:
                self._ack(peer, mav.MAV_MISSION_DENIED, mtype)
                return True
            if msg.seq != self._expect:
                self._request(wall)  # out of order: ask again for the one we need
                return True
            self._upload[msg.seq] = self._item(msg, name == "MISSION_ITEM")
            self._expect += 1
            self._retries = 0
            if self._expect < len(self._upload):
                self._request(wall)
            else:
                self.stack.set_mission([i for i in self._upload if i is not None])
                self._upload = None
                self._ack(peer, mav.MAV_MISSION_ACCEPTED)
            return True
        if name == "MISSION_REQUEST_LIST":
            count = len(self.stack.mission) if mtype == 0 else 0
            self.send(self.codec.mission_count_encode(peer[0], peer[1], count, mtype))
            return True
        if name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mtype != 0 or not 0 <= msg.seq < len(self.stack.mission):
                self._ack(peer, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)
                return True
            it = self.stack.mission[msg.seq]
            self.send(
                self.codec.mission_item_int_encode(
                    peer[0],
                    peer[1],
                    it.seq,
                    it.frame,
                    it.command,
                    int(it.seq == self.stack.mission_current),
                    it.autocontinue,
                    *it.params,
                    it.x,
                    it.y,
                    it.z,
                    0,
                )
            )
            return True
        if name == "MISSION_CLEAR_ALL":
            if mtype == 0:
                self.stack.set_mission([])
            self._ack(peer, mav.MAV_MISSION_ACCEPTED, mtype)
            return True
        if name == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < len(self.stack.mission):
                self.stack.mission_current = msg.seq
            self.send(self.mission_current_msg())
            return True
        return name == "MISSION_ACK"

    def mission_current_msg(self):
        total = len(self.stack.mission)
        return self.codec.mission_current_encode(self.stack.mission_current, total)

    def _item(self, msg, float_coords: bool) -> MissionItem:
        if float_coords:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            x, y = msg.x, msg.y
        frame = msg.frame
        if float_coords:
            frame = {
                mav.MAV_FRAME_GLOBAL: mav.MAV_FRAME_GLOBAL_INT,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            }.get(frame, frame)
        return MissionItem(
            seq=msg.seq,
            frame=frame,
            command=msg.command,
            params=(msg.param1, msg.param2, msg.param3, msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
            autocontinue=msg.autocontinue,
            position_m=self.stack.item_position(frame, x, y, float(msg.z)),
        )

    def tick(self, wall: float) -> None:
        """Ask again for a missing upload item, or give up."""
        if self._upload is None or wall - self._last_request_wall < RETRY_S:
            return
        self._retries += 1
        if self._retries > MAX_RETRIES:
            self._upload = None
            self._ack(self._peer, mav.MAV_MISSION_OPERATION_CANCELLED)
            return
        self._request(wall)
