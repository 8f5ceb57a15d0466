"""The daemon's loop without sockets, on a fake monotonic clock: the vehicle/wall ratio learnt
from when positions arrived however busy the daemon is, its own work never taken for a silent
link, and the time a read may spend on traffic bounded."""

from __future__ import annotations

import asyncio
import itertools

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

import companion.service.daemon as daemon_module
from companion.service.config import CompanionConfig, ConnectionConfig
from companion.service.daemon import Daemon

SPEEDUP = 20.0


def parsed(msg, system: int, component: int):
    return mav.MAVLink(None, 0, 0).parse_buffer(msg.pack(mav.MAVLink(None, system, component)))[0]


def heartbeat():
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    msg = mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, 4 << 16 | 4 << 24, 4, 3
    )
    return parsed(msg, 1, mav.MAV_COMP_ID_AUTOPILOT1)


def adsb(icao: int, north_m: float):
    lat = 473977420 + round(north_m / 111_195.0 * 1e7)
    msg = mav.MAVLink_adsb_vehicle_message(
        icao, lat, 85455940, 0, 518000, 18000, 800, 0, b"T", 1, 1, 0x1F, 1200
    )
    return parsed(msg, 1, mav.MAV_COMP_ID_ADSB)


def position(t_s: float):
    msg = mav.MAVLink_global_position_int_message(
        round(t_s * 1000), 473977420, 85455940, 518000, 30000, 800, 0, 0, 65535
    )
    return parsed(msg, 1, mav.MAV_COMP_ID_AUTOPILOT1)


@pytest.fixture
def busy_daemon(monkeypatch):
    """A daemon (no sockets) on a fake monotonic clock, whose every message costs 2 ms."""
    wall = {"now": 100.0}
    monkeypatch.setattr(daemon_module.time, "monotonic", lambda: wall["now"])
    d = Daemon(CompanionConfig(connection=ConnectionConfig(url="udpout:127.0.0.1:9")))
    feed = d.pipeline.feed

    def costly(msg, wall_s=None):
        wall["now"] += 0.002
        return feed(msg, wall_s)

    d.pipeline.feed = costly
    return d, wall


def test_the_ratio_is_the_vehicles_however_busy_the_daemon_and_its_work_is_not_silence(
    busy_daemon,
):
    d, wall = busy_daemon
    d._feed([heartbeat()])
    for i in range(100):  # 10 positions a vehicle second, 20 times faster than real time
        wall["now"] = max(wall["now"], 100.0 + i * 0.1 / SPEEDUP)
        d._feed([position(i * 0.1)])
    # Each message cost 2 of every 5 wall ms: the vehicle still went 20 times the wall clock.
    assert d.clock.ratio == pytest.approx(SPEEDUP, rel=0.05)
    last = d.clock.t_s
    assert d.vehicle_now() == pytest.approx(last, abs=0.05)  # our own work was not silence
    wall["now"] += 0.025  # then 25 wall ms of a silent link: half a vehicle second
    assert d.vehicle_now() == pytest.approx(last + 0.5, abs=0.05)


def test_a_read_spends_half_a_setpoint_period_on_traffic_and_never_sheds_a_threat(busy_daemon):
    d, _ = busy_daemon
    d._feed([heartbeat()])
    d._feed([position(0.0)])
    d._feed([adsb(0xA00001, 300)])  # head-on, 300 m ahead: a threat from now on
    assert d.state.threat_ids == ("A00001",)
    # The ownship, then 150 far tracks (2 ms each, under load) and the threat's report last.
    batch = [position(0.1), *(adsb(0x100000 + i, 5000.0) for i in range(150)), adsb(0xA00001, 300)]
    d._feed(batch)
    # 1 vehicle s a wall second: half of the 50 ms setpoint period is 25 ms, a dozen reports.
    handled = len(d.world.tracks) - 1
    assert 10 <= handled <= 16 and d.world.tracks["A00001"].reports == 2
    assert d.pipeline.shed == 150 - handled
    assert d.clock.t_s == pytest.approx(0.1)  # the ownship went first


async def test_the_ticker_catches_up_on_a_backlog_one_read_budget_a_callback():
    # Five full read budgets are waiting (a burst of traffic, or a loop that was held up),
    # then a short read. Every one is read before the tick judges the link, and the loop runs
    # its other callbacks between them: in one go they held it for tens of milliseconds.
    d = Daemon(CompanionConfig(connection=ConnectionConfig(url="udpout:127.0.0.1:9")))
    d._feed([heartbeat()])
    d._feed([position(0.0)])
    loop = asyncio.get_running_loop()
    turns, reads, ticked_after = [0], [], []
    backlog = [d.link.max_reads] * 5 + [3]

    def spin() -> None:
        turns[0] += 1
        loop.call_soon(spin)

    def poll() -> int:
        reads.append(turns[0])
        return backlog.pop(0) if backlog else 0

    d.link.poll = poll  # type: ignore[method-assign]
    d._tick = lambda t_s: ticked_after.append(len(reads))  # type: ignore[method-assign]
    loop.call_soon(spin)
    task = asyncio.create_task(d._ticker())
    while not ticked_after:
        await asyncio.sleep(0)
    task.cancel()
    assert ticked_after[0] == 6  # the tick came after the short read, not before
    assert len(reads) == 6 and all(b > a for a, b in itertools.pairwise(reads))
