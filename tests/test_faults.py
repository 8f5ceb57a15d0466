"""Each fault of the resilience issue flown end to end: the daemon against the mock autopilot
over UDP loopback, through a relay that drops, rewrites and injects frames (tests/relay.py).

Every test flies a head-on encounter and asserts the separation from the mock's OWN positions
(its truth, not the daemon's view) against the protected radius, that the encounter resumed
and cleared (the vehicle handed back to its mission), and what the service said about the
fault. Times are vehicle times, with room; nothing is a wall-clock bound. The same behaviour
is pinned in milliseconds through the core in tests/test_core_faults.py.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.offline.live import Flight, LiveResult, fly_live
from companion.service.config import CompanionConfig, SigningConfig
from companion.service.daemon import SHED_SAY_EVERY_S
from guidance.frames import ned_to_geodetic
from tests.relay import BOTH, TO_DAEMON, Relay
from tests.test_daemon import ENCOUNTERS, body, mission_north

SPEEDUP = 10.0
"""Vehicle time per wall second. At 20x a 25 ms stall of a busy host was half a second of
vehicle time, the state timeout: the daemon stopped on data it had not yet read (with a
campaign beside it, two runs of this file in three failed at 20x; at 10x the tests flown at
this speed passed every time, the event-loop stall test, at its own 5x, not always)."""
HEAD_ON = [body("HEADON", [700, 1, -30], [-8, 0, 0])]
"""Closest approach 1 m at 44 s, taken over at about 14 s: a fault in the manoeuvre falls
well after the daemon has learnt the simulator's speed (its first few vehicle seconds)."""
COMPANION = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}
MISSION = {"px4": "MISSION", "ardupilot": "AUTO"}
KEY = bytes(range(32))
WRONG_KEY = b"\x01" * 32
FLAVOURS = pytest.mark.parametrize("flavour", ["px4", "ardupilot"])


# ----- flying ------------------------------------------------------------------------------
def cleared(ap, daemon) -> bool:
    """The encounter is over: handed back to the mission, nothing left to avoid."""
    handed_back = any(d.event.value == "handed_back" for d in daemon.decisions)
    return handed_back and daemon.state.state.value == "clear" and ap.mode in MISSION.values()


async def fly(
    flavour="px4", script=None, relay=None, mock=None, config=None, intruders=HEAD_ON, **kw
) -> LiveResult:
    """The head-on encounter through ``relay`` (a plain one if None), until it has cleared."""
    kw.setdefault("speedup", SPEEDUP)
    flight = fly_live(
        mission_north(intruders, flavour=flavour, mock=mock),
        config=config,
        duration_s=100,
        until=cleared,
        via=relay if relay is not None else Relay(),
        script=script,
        **kw,
    )
    return await asyncio.wait_for(flight, 600)  # a hang fails, it does not block the suite


def check(result: LiveResult) -> None:
    """Separation kept on the mock's own positions, the limits kept, handed back to the
    mission once clear."""
    radius = result.protected_radius_m
    sep = result.separation_m.min(axis=0)
    assert np.all(sep >= radius), f"separation {sep} m below {radius} m"
    assert result.max_load_factor_g <= 0.5 + 1e-9
    assert result.took_over and result.handed_back, transitions(result)
    assert result.truth.mode[-1] in MISSION.values(), transitions(result)


def transitions(result: LiveResult) -> str:
    """The decisions that changed something, one a line, and the mock's mode changes."""
    lines = [
        f"{d.t_s:.2f} {d.event.value} {d.action.value} {d.vehicle_mode}: {d.reason}"
        for d in result.decisions
        if d.transition
    ]
    lines += [f"mock {t:.2f} {a} -> {b}" for t, a, b in result.mock.stack.mode_changes]
    return "\n".join(lines)


def events(result: LiveResult, name: str) -> list:
    return [d for d in result.decisions if d.event.value == name]


def said(caplog, name: str) -> list[dict]:
    """The fields of every log line of event ``name``."""
    return [
        r.fields
        for r in caplog.records
        if getattr(r, "fields", None) and r.fields.get("event") == name
    ]


def stops_between(result: LiveResult, t0: float, t1: float) -> list[str]:
    """The stops decided in [t0, t1] of vehicle time (a CPU-starved shared loop can make a
    stop of its own elsewhere: it is not the fault's)."""
    return [
        f"{d.t_s:.2f} {d.reason}"
        for d in result.decisions
        if d.action.value == "stop" and t0 <= d.t_s <= t1
    ]


def taken_over(flight: Flight) -> float | None:
    d = flight.daemon.decisions or []
    return next((x.t_s for x in d if x.action.value == "take_over"), None)


async def in_the_manoeuvre(flight: Flight, flavour: str, after_s: float = 3.0) -> float:
    """Wait until the vehicle has been the companion's for ``after_s``; the vehicle time."""
    await flight.wait_until(lambda: flight.mock.mode == COMPANION[flavour], 40)
    start = flight.mock.t_s
    await flight.wait_until(lambda: flight.mock.t_s >= start + after_s, after_s + 5)
    return flight.mock.t_s


# ----- the link ----------------------------------------------------------------------------
@FLAVOURS
async def test_link_gap_during_avoidance_resumes_and_keeps_separation(flavour, caplog):
    relay = Relay()
    gap = []

    async def script(flight):
        await flight.wait_until(lambda: taken_over(flight) is not None, 40)
        start = taken_over(flight) + 2.0
        await flight.wait_until(lambda: flight.mock.t_s >= start, 10)
        # Both ways, a second of vehicle time, timed on the wall clock as a radio drop-out is:
        # right after a take-over the mock may be catching up on the synthesis that blocked
        # the loop, and a window of its own time would then pass in a few wall milliseconds.
        now = relay.now("wall")
        relay.drop(BOTH, between_s=(now, now + 1.0 / SPEEDUP), clock="wall")
        gap.append(flight.mock.t_s)

    result = await fly(flavour, script, relay)
    check(result)
    stale = [d for d in events(result, "stale") if d.t_s > gap[0]]
    assert stale and stale[0].action.value == "stop", transitions(result)
    assert stale[0].state_age_s >= 0.5 and stale[0].t_s - gap[0] <= 1.5  # state_timeout_s
    assert "stopped: position" in " ".join(result.daemon.statustexts)
    assert not events(result, "override")
    if ("OFFBOARD", "POSCTL") in [c[1:] for c in result.mock.stack.mode_changes]:
        # PX4 went a second without our setpoints (its COM_OF_LOSS_T) and fell to Position by
        # itself: read as its failsafe, not a pilot.
        assert events(result, "autopilot_failsafe")
        assert "autopilot failsafe to POSCTL" in " ".join(result.daemon.statustexts)
    # Taken again: the interrupted manoeuvre taken up, or a new plan (and handed back: check).
    resumed = [d for d in result.decisions if d.action.value == "take_over" and d.t_s > gap[0]]
    assert resumed and resumed[0].t_s - gap[0] < 10.0, transitions(result)


# ----- the autopilot restarting -------------------------------------------------------------
@FLAVOURS
async def test_mock_restarted_mid_encounter_is_a_restart_and_the_vehicle_is_taken_again(
    flavour, caplog
):
    restarted = []

    async def script(flight):
        restarted.append(await in_the_manoeuvre(flight, flavour))
        await flight.restart_mock()  # a new autopilot on the port: boot clock 0, its mission

    result = await fly(flavour, script)
    check(result)
    assert said(caplog, "autopilot_rebooted")  # its positions ran on: no outlier, a restart
    rebooted = events(result, "autopilot_rebooted")
    assert rebooted and rebooted[0].vehicle_mode == MISSION[flavour]
    # The stop is the restart's, or, when the new autopilot's first position comes later than
    # state_timeout_s after the old one's last (a loaded host starting the process), the stale
    # data's, and the restart is then found while suspended: either way not a pilot's.
    stops = [d for d in result.decisions if d.action.value == "stop"]
    assert stops and stops[0].event.value in ("autopilot_rebooted", "stale"), transitions(result)
    assert stops[0].event.value == "autopilot_rebooted" or rebooted[0].state.value == "suspended"
    assert not events(result, "override")
    assert "autopilot restarted" in " ".join(result.daemon.statustexts)
    retaken = [
        d for d in result.decisions if d.action.value == "take_over" and d.t_s > rebooted[0].t_s
    ]
    assert retaken and retaken[0].t_s - restarted[0] < 2.0


@FLAVOURS
async def test_autopilot_reboot_re_anchors_the_clock_asks_for_the_streams_and_avoids(
    flavour, caplog
):
    rebooted = []

    async def script(flight):
        rebooted.append(await in_the_manoeuvre(flight, flavour))
        flight.mock.reboot()  # time_boot_ms back to zero, BOOT, the hold mode

    result = await fly(flavour, script)
    check(result)
    (note,) = said(caplog, "autopilot_rebooted")
    assert note["reboots"] == 1 and abs(note["t"] - rebooted[0]) < 1.0  # the time goes on
    stop = events(result, "autopilot_rebooted")
    assert stop and stop[0].vehicle_mode == {"px4": "POSCTL", "ardupilot": "LOITER"}[flavour]
    assert not events(result, "override")
    # The streams the companion needs, asked for again after the reboot.
    assert result.mock.commands_seen.count((191, mav.MAV_CMD_SET_MESSAGE_INTERVAL)) >= 8
    assert "autopilot restarted" in " ".join(result.daemon.statustexts)


async def test_a_forged_stamp_an_hour_ahead_is_dropped_and_counted_without_a_stop(caplog):
    relay = Relay()
    before = {}

    async def script(flight):
        before["t"] = await in_the_manoeuvre(flight, "px4")
        before["dropped"] = flight.daemon.pipeline.dropped_stamps
        relay.rewrite("ATTITUDE", time_boot_ms=lambda ms: ms + 3_600_000, count=1)
        await flight.wait_until(lambda: relay.rules[-1].matched == 1, 5)
        relay.rewrite("GLOBAL_POSITION_INT", time_boot_ms=lambda ms: ms + 3_600_000, count=1)
        await flight.wait_until(lambda: relay.rules[-1].matched == 1, 5)

    result = await fly("px4", script, relay)
    check(result)
    assert before, transitions(result)
    d = result.daemon
    assert d.pipeline.dropped_stamps == before["dropped"] + 2
    assert len(said(caplog, "clock_outlier")) == 1 and d.clock.jumps == 0
    assert not stops_between(result, before["t"], before["t"] + 3.0)  # the avoidance went on


# ----- the autopilot's failsafe -------------------------------------------------------------
@FLAVOURS
async def test_a_stall_of_the_event_loop_is_read_as_the_autopilots_failsafe_not_a_pilot(
    flavour, caplog
):
    speedup = 5.0  # a synthesis (tens of ms) must stay well inside COM_OF_LOSS_T here
    stalled = []

    async def script(flight):
        stalled.append(await in_the_manoeuvre(flight, flavour))
        # A blocking callback: the daemon's loop stops for 1.5 s of vehicle time while the
        # mock, in a thread of its own, flies on.
        asyncio.get_running_loop().call_soon(time.sleep, 1.5 / speedup)

    # The mock in its own thread, straight to the daemon: a relay would stall with the loop.
    result = await asyncio.wait_for(
        fly_live(
            mission_north(HEAD_ON, flavour=flavour),
            speedup=speedup,
            duration_s=100,
            until=cleared,
            script=script,
            mock_thread=True,
        ),
        600,
    )
    check(result)
    assert not events(result, "override")
    # What waited in the socket was read before anything was judged old: no stop for a stale
    # state per read of the backlog after the stall (one such stop and take-over a read, four
    # in a row, it had been). At 5x a 100 ms stall of a busy host is a real state timeout, so
    # one is allowed.
    backlog = [
        d
        for d in events(result, "stale")
        if d.action.value == "stop" and stalled[0] <= d.t_s <= stalled[0] + 3.0
    ]
    assert len(backlog) <= 1, transitions(result)
    changes = [c[1:] for c in result.mock.stack.mode_changes]
    if flavour == "px4":
        assert ("OFFBOARD", "POSCTL") in changes  # PX4 failed safe during the stall
        failsafe = events(result, "autopilot_failsafe")
        assert failsafe and failsafe[0].setpoint_gap_s >= 1.0
        assert failsafe[0].t_s - stalled[0] < 2.5
        assert [d for d in result.decisions if d.action.value == "take_over"][-1].t_s > (
            failsafe[0].t_s
        )
    else:
        assert ("GUIDED", "LOITER") not in changes  # GUIDED keeps its mode


# ----- traffic -----------------------------------------------------------------------------
def far_tracks(n: int, range_m: float = 6000.0) -> list[bytes]:
    """ADSB_VEHICLE frames of ``n`` tracks on a ring ``range_m`` around home."""
    codec = mav.MAVLink(None, 1, mav.MAV_COMP_ID_ADSB)
    frames = []
    for i in range(n):
        a = 2 * math.pi * i / n
        lat, lon, _ = ned_to_geodetic(
            np.array([range_m * math.cos(a), range_m * math.sin(a), -30.0]),
            (47.397742, 8.545594, 488.0),
        )
        frames.append(
            codec.adsb_vehicle_encode(
                0x100000 + i,
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                518_000,
                round(math.degrees(a) % 360 * 100) % 36000,
                3000,
                0,
                b"FAR",
                mav.ADSB_EMITTER_TYPE_LIGHT,
                1,
                mav.ADSB_FLAGS_VALID_COORDS
                | mav.ADSB_FLAGS_VALID_ALTITUDE
                | mav.ADSB_FLAGS_VALID_HEADING
                | mav.ADSB_FLAGS_VALID_VELOCITY,
                1200,
            ).pack(codec)
        )
    return frames


async def test_an_adsb_flood_never_makes_the_ownship_stale_and_the_threat_is_avoided(caplog):
    relay = Relay()

    async def script(flight):
        relay.flood(far_tracks(300), per_wall_s=3000)  # from the start, all along

    # The flood is per wall second, so the vehicle is slowed to 4x: 750 reports a vehicle
    # second, and the state timeout (0.5 s) is 125 wall ms, more than a loaded machine's
    # scheduler takes from a process (at 20x that alone would stop the setpoints).
    result = await fly("px4", script, relay, speedup=4.0, intruders=ENCOUNTERS["head_on"])
    check(result)
    d = result.daemon
    assert relay.flooded > 10_000  # 3000 a wall second over a flight of 5-10 wall seconds
    actions = [x.action.value for x in result.decisions]
    # The ownship first: the flood never stops the commanding. A host so loaded that it
    # starves this process (mock, relay and daemon share it) past the state timeout (125 wall
    # ms here) makes the data truly stale; that stop is right, and the manoeuvre is taken up
    # again at once. A run of them would be the flood's doing.
    stops = [x for x in result.decisions if x.action.value == "stop"]
    assert all(x.event.value == "stale" for x in stops) and len(stops) <= 3, transitions(result)
    assert actions.count("take_over") == 1 + len(stops) and not events(result, "override")
    # Counted always, said once every SHED_SAY_EVERY_S of wall time (once, unless the machine
    # is so loaded that the flight takes longer than that).
    shed_lines = len(said(caplog, "traffic_shed"))
    assert d.pipeline.shed > 0 and 1 <= shed_lines <= 1 + result.wall_s // SHED_SAY_EVERY_S
    assert 1 < len(d.world.tracks) <= 100  # far tracks were handled too, in a bounded table


async def test_the_own_transponder_without_ownship_icao_is_found_and_named(caplog):
    result = await fly("px4", mock={"ownship_icao": 0xC0FFEE})
    check(result)
    (note,) = said(caplog, "own_transponder")
    assert note["track"] == "C0FFEE" and note["fix"] == "set traffic.ownship_icao: 0xC0FFEE"
    assert "C0FFEE" not in result.daemon.world.seen_ids
    assert {d.threat_id for d in result.decisions if d.threat is not None} == {"A00001"}


async def test_a_heartbeat_from_system_42_before_the_autopilot_is_ignored(caplog):
    relay = Relay()
    impostor = mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR,
        mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED,
        3,
        mav.MAV_STATE_ACTIVE,
        3,
    )
    relay.inject(impostor, sysid=42, compid=1)  # the first thing the daemon hears

    async def script(flight):
        relay.every(1.0, lambda: relay.inject(impostor, sysid=42, compid=1))

    result = await fly("px4", script, relay)
    check(result)
    d = result.daemon
    assert d.ingest.autopilot_system == 1 and d.adapter.flavour == "px4"
    (note,) = said(caplog, "foreign_autopilot")
    assert note["system"] == 42 and note["ignored"] is True
    assert result.mock.received_names["SET_POSITION_TARGET_LOCAL_NED"] > 100


# ----- signing -----------------------------------------------------------------------------
async def test_signed_link_holds_against_a_wrong_key_frame_and_replays_after_garbage(
    tmp_path, caplog
):
    key_file = tmp_path / "signing.key"
    key_file.write_text(KEY.hex())
    key_file.chmod(0o600)
    config = replace(CompanionConfig(), signing=SigningConfig(str(key_file), True, 0))
    relay = Relay()
    old = relay.capture(TO_DAEMON, ("HEARTBEAT", "GLOBAL_POSITION_INT"))  # MISSION, early on
    attacks = []

    async def script(flight):
        attacks.append(await in_the_manoeuvre(flight, "px4", after_s=2.0))
        # One frame from "the autopilot", signed with the wrong key, a day ahead, saying
        # MISSION: plain pymavlink would then refuse every genuine frame as old.
        forged = mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 157, 4 << 16 | 4 << 24, 4, 3
        )
        ticks = int((time.time() - 1_420_070_400) * 100_000) + 100_000 * 86_400
        relay.inject(forged, sysid=1, compid=1, key=WRONG_KEY, timestamp=ticks)
        t = flight.mock.t_s
        await flight.wait_until(lambda: flight.mock.t_s > t + 2.0, 5)
        relay.send_raw(b"\xfd\x09\x00\x00garbage, not a frame")
        for frame in old[:40]:  # genuine, signed, old: heartbeats in MISSION, old positions
            relay.send_raw(frame.data)
        attacks.append(flight.mock.t_s)

    result = await fly(
        "px4",
        script,
        relay,
        mock={"signing": {"key_hex": KEY.hex(), "require": True}},
        config=config,
    )
    check(result)
    link = result.daemon.link
    assert link.refused["wrong_key"] == 1 and link.refused["replayed"] == 40
    assert link.bad_frames >= 1
    lines = [r.getMessage() for r in caplog.records if "signing_refused" in r.getMessage()]
    assert any("why=wrong_key" in x for x in lines) and any("why=replayed" in x for x in lines)
    assert len(attacks) == 2 and not stops_between(result, attacks[0], attacks[1] + 3.0)
    assert not events(result, "override")
    assert all(lk.rejected == 0 for lk in result.mock.links)  # all the daemon sent was signed


@pytest.fixture(autouse=True)
def _logs(caplog):
    caplog.set_level(logging.INFO, logger="angleshift")
