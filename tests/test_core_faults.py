"""The fault behaviour through the sans-I/O core, in milliseconds: hand-built messages into a
``Pipeline`` on a simulated clock (tests/corefaults.py), the messages it sends asserted.

The same faults are flown end to end through a fault-injecting relay in tests/test_faults.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.clock import VehicleClock
from companion.core.coverage import SetpointCoverage
from companion.core.session import STATUSTEXT_CHUNK, statustext_chunks
from companion.service.config import CompanionConfig, core_config
from tests.corefaults import (
    COMPANION_MODE,
    HOLD_MODE,
    MISSION_MODE,
    Sim,
    adsb,
    avoiding,
    head_on,
    heartbeat_of,
    is_set_mode,
    is_setpoint,
    parsed,
)
from tests.test_sources import MAC, UAS_ID, remote_id, utm


def stops(sim) -> list:
    return [d for d in sim.decisions if d.action.value == "stop"]


# ----- a track's reports stop -----------------------------------------------------------------
def test_a_threat_whose_reports_stop_past_the_track_timeout_is_avoided_on_until_it_has_passed():
    # The head-on intruder's ADS-B stops 1 s into the avoidance, for 25 s (it flies on): the
    # world drops its track after track_timeout_s, long before the closest approach. The
    # companion keeps the vehicle, still avoiding that track where it was flown on to, and
    # hands back only once the course back is clear of it; separation is kept on the truth.
    sim = avoiding("px4")
    icao = 0xA00001
    radius = 15.0  # the ownship's 5 m and the intruder's 10 m
    sim.run(1.0)
    sim.unheard.add(icao)
    least, dropped_t, handed_back_t = math.inf, None, None
    while sim.t < 40.0:
        sim.run(0.1)
        least = min(least, float(np.linalg.norm(sim.intruders[icao][0] - sim.pos)))
        if dropped_t is None and not sim.pipe.world.tracks:
            dropped_t = sim.t
        if handed_back_t is None and sim.mode == MISSION_MODE["px4"]:
            handed_back_t = sim.t
        if sim.t > 27.0:
            sim.unheard.discard(icao)
    assert least > radius, least
    assert not stops(sim), [d.reason for d in stops(sim)]
    assert dropped_t is not None and handed_back_t is not None
    assert handed_back_t > dropped_t + 3.0, (dropped_t, handed_back_t)
    unheard = [d for d in sim.decisions if dropped_t < d.t_s < handed_back_t - 1.0]
    assert unheard and all(d.state.value == "avoiding" for d in unheard)
    assert any(d.threat is not None and d.threat.id == "A00001" for d in unheard)


def test_a_threat_lost_while_the_companion_is_stopped_is_still_avoided_when_it_resumes():
    # The link fails 2 s into the avoidance (a stale stop, suspended) and, as it comes back
    # 7 s later, the head-on intruder's ADS-B stays silent: the world has dropped its track
    # (track_timeout_s) while the companion was stopped. It still flies: the companion, taking
    # the vehicle again on fresh data, avoids it where it was flown on to, not the mission's
    # course into it; separation kept on the truth.
    sim = avoiding("px4")
    icao = 0xA00001
    sim.run(2.0)
    sim.link = False
    sim.unheard.add(icao)
    sim.run(0.8)
    assert sim.state == "suspended", sim.events()
    sim.mode = HOLD_MODE["px4"]  # PX4's failsafe: Position, holding where it is
    sim.run(6.2)
    assert not sim.pipe.world.tracks  # dropped while the companion was stopped
    sim.link = True
    least, held = math.inf, []
    while sim.t < 40.0:
        sim.run(0.1)
        least = min(least, float(np.linalg.norm(sim.intruders[icao][0] - sim.pos)))
        if not sim.pipe.world.tracks and sim.state == "avoiding":
            held.append(sim.t)
        if sim.t > 30.0:
            sim.unheard.discard(icao)
    # Handed back at once, it flew its mission 6 m past the intruder.
    assert held, sim.events()  # taken again for a track the world no longer has
    assert least > 15.0, least
    assert sim.mode == MISSION_MODE["px4"] and sim.events()[-1] == "handed_back"


# ----- a silent link -----------------------------------------------------------------------
def test_a_link_gap_stops_at_once_then_the_late_failsafe_heartbeat_is_the_autopilots():
    sim = avoiding("px4")
    sim.link = False  # both ways: positions, heartbeats and setpoints are lost
    sim.run(1.2)
    assert sim.events()[-1] == "stale" and sim.state == "suspended"
    stale = stops(sim)[-1]
    assert 0.5 <= stale.state_age_s <= 0.6  # stopped at the state timeout, decided on a tick
    # PX4 has had no setpoint for over COM_OF_LOSS_T: it falls to Position. The link comes
    # back; the first heartbeat that shows it is a second late, so the companion takes the
    # vehicle again on fresh data first, while the last heartbeat still says OFFBOARD.
    sim.mode = HOLD_MODE["px4"]
    sim.link = True
    sim.run(0.3)
    assert sim.events()[-1] == "threat_confirmed" and sim.state == "avoiding"
    sim.heartbeat()
    sim.run(0.1)
    d = next(d for d in reversed(sim.decisions) if d.event.value == "autopilot_failsafe")
    assert d.setpoint_gap_s >= 1.2 and d.state.value == "suspended"
    assert "override" not in sim.events()
    assert any("autopilot failsafe to POSCTL" in t for t in sim.texts())
    # Taken again, into OFFBOARD once the setpoints have streamed.
    sim.run(1.5)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"


def test_a_failsafe_seen_while_already_stopped_is_said_and_logged():
    sim = avoiding("px4")
    sim.link = False
    sim.run(1.2)
    sim.mode = HOLD_MODE["px4"]
    sim.link = True
    sim.heartbeat()  # the failsafe's mode comes before any fresh position
    sim.run(0.2)
    d = next(d for d in sim.decisions if d.event.value == "autopilot_failsafe")
    assert d.state.value == "suspended" and d.action.value == "none" and d.transition
    texts = sim.texts()
    i = texts.index("angleshift: stopped: position 0.5 s old: will resume")
    assert texts[i + 1] == (
        f"angleshift: stopped: autopilot failsafe to POSCTL ({d.setpoint_gap_s:.1f} s gap): "
        "will resume"
    )


@pytest.mark.parametrize("per_read", [None, 4])
def test_a_stall_of_the_companions_loop_makes_px4_fail_safe_and_that_is_read_as_such(per_read):
    sim = avoiding("px4")
    sim.stalled = True  # 1.5 s of vehicle time without a setpoint; the autopilot goes on
    sim.run(1.05)
    sim.mode = HOLD_MODE["px4"]  # COM_OF_LOSS_T passed
    sim.run(0.45)
    # Everything that waited is read (in one read, or a few messages a read with a tick and
    # the setpoints it sends between reads: those go out now, not in the stall), and the
    # setpoints flow again...
    sim.unstall(per_read)
    sim.run(0.6)  # ... before the next heartbeat shows the failsafe
    d = next(d for d in sim.decisions if d.event.value == "autopilot_failsafe")
    assert d.setpoint_gap_s >= 1.4
    assert per_read is not None or "stale" not in sim.events()  # read late: stale meanwhile
    assert "override" not in sim.events()
    sim.run(1.5)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"


def test_a_pilot_taking_the_vehicle_while_data_and_setpoints_flow_is_obeyed():
    sim = avoiding("px4")
    sim.mode = "ALTCTL"
    sim.heartbeat()
    sim.run(0.2)
    assert sim.events()[-1] == "override" and sim.state == "yielded"
    assert stops(sim)[-1].setpoint_gap_s < 0.2
    n = len(sim.sent_of(is_setpoint))
    sim.run(3.0)
    assert len(sim.sent_of(is_setpoint)) == n and sim.state == "yielded"


def test_ardupilot_leaving_guided_after_a_gap_is_a_pilot():
    # GUIDED never fails safe by itself (GUID_TIMEOUT keeps the mode): a change is someone's.
    sim = avoiding("ardupilot")
    sim.link = False
    sim.run(1.5)
    sim.link = True
    sim.mode = "LOITER"
    sim.run(1.2)
    assert "override" in sim.events() and "autopilot_failsafe" not in sim.events()
    assert sim.state == "yielded"


def test_after_a_failsafe_the_interrupted_manoeuvre_is_taken_up_then_the_mission_resumed():
    # A crossing intruder: it passes far from where the vehicle now flies (or holds), across
    # the course back to the mission.
    sim = Sim("px4", {0xA00002: (np.array([200.0, -200.0, -30.0]), np.array([0.0, 8.0, 0.0]))})
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"
    sim.link = False
    sim.run(1.2)
    sim.mode = HOLD_MODE["px4"]
    sim.link = True
    sim.heartbeat()
    sim.run(0.5)
    # Nothing threatens the present course, but the course back does: the encounter is not
    # over, and the manoeuvre the stop interrupted is taken up at once.
    assert sim.events()[-3:] == ["stale", "autopilot_failsafe", "resume_plan"]
    assert any(t.startswith("angleshift: resuming A00002") for t in sim.texts())
    sim.run(1.0)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"
    sim.run(40.0)
    assert "handed_back" in sim.events() and sim.mode == MISSION_MODE["px4"]


# ----- a reboot ----------------------------------------------------------------------------
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_an_autopilot_reboot_suspends_and_the_vehicle_is_taken_again(flavour):
    sim = avoiding(flavour)
    before = sim.pipe.vehicle_time_s
    sim.reboot()  # boot clock back to zero, BOOT heartbeat in the hold mode
    sim.run(0.35)  # the new time base has run 0.2 s: a restart, before the state is stale
    assert "autopilot_rebooted" in sim.notice_names()
    d = next(d for d in sim.decisions if d.event.value == "autopilot_rebooted")
    assert d.action.value == "stop" and d.vehicle_mode == HOLD_MODE[flavour]
    assert "override" not in sim.events()
    assert any("autopilot restarted" in t for t in sim.texts())
    # The continuous vehicle time went on; the streams the companion needs are asked again.
    assert sim.pipe.vehicle_time_s > before and sim.pipe.clock.reboots == 1
    intervals = sim.sent_of(
        lambda m: m.get_type() == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
    )
    assert len(intervals) == 8  # at the connection, and again after the reboot
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == COMPANION_MODE[flavour]


def test_an_autopilot_restarting_without_a_boot_heartbeat_is_a_restart_not_a_pilot():
    # A new autopilot process on the same link: boot clock from zero, its mission mode, no
    # BOOT state. Its positions are held back until they have run on for 0.4 s.
    sim = avoiding("px4")
    sim.reboot(announce=False)
    sim.run(0.3)
    assert "autopilot_rebooted" not in sim.notice_names()
    sim.run(0.2)
    assert "autopilot_rebooted" in sim.notice_names()
    assert "clock_outlier" not in sim.notice_names()
    assert "override" not in sim.events() and "autopilot_rebooted" in sim.events()
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
@pytest.mark.parametrize("gap_s", [0.6, 1.2, 1.5, 2.5])
def test_a_silent_restart_behind_a_link_gap_is_a_restart_whatever_stopped_the_companion_first(
    flavour, gap_s
):
    # The link drops, and the autopilot restarts silently behind it: the companion stops on
    # stale data (and, with the heartbeat unheard 3 s, stops again on that) before the restart
    # is seen. The first mode shown after the restart is still the restart's: plan again.
    sim = avoiding(flavour)
    sim.link = False
    sim.run(gap_s)
    sim.link = True
    sim.reboot(announce=False)
    sim.run(6.0)
    assert "override" not in sim.events() and "autopilot_rebooted" in sim.events()
    assert sim.state == "avoiding" and sim.mode == COMPANION_MODE[flavour]


def far_head_on(flavour: str) -> Sim:
    """An intruder 420 m ahead, closing at 16 m/s: a threat; with the ownship held still by
    its autopilot, its closest approach is beyond the alert horizon."""
    far = {0xA00001: (np.array([420.0, 1.0, -30.0]), np.array([-8.0, 0.0, 0.0]))}
    sim = Sim(flavour, far)
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == COMPANION_MODE[flavour], sim.events()
    return sim


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_a_restart_whose_positions_come_late_is_a_restart_and_the_mission_is_resumed(flavour):
    # The restart's BOOT heartbeat (hold mode) arrives, its positions only 0.8 s later (a busy
    # host): the companion stops on stale data with the vehicle already in the hold mode. Who
    # left the mode is asked once the data is fresh: the restart; the manoeuvre is taken up and
    # the vehicle handed back to its mission, not left holding with the companion released.
    sim = far_head_on(flavour)
    n = len(sim.events())
    sim.reboot()
    sim.quiet = {"position"}
    sim.run(0.8)
    sim.quiet = set()
    sim.run(40.0)
    events = sim.events()[n:]
    assert events[0] == "stale" and "autopilot_rebooted" in events, events
    assert "override" not in events and "no_threat" not in events, events
    assert any("autopilot restarted" in t for t in sim.texts())
    assert events[-1] == "handed_back" and sim.mode == MISSION_MODE[flavour], events
    assert sim.min_range_m > 15.0


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_a_pilot_taking_the_vehicle_as_its_positions_stop_is_still_obeyed(flavour):
    # The pilot's mode switch and a gap in the position stream come together: the stale stop
    # is decided first, and the pilot's choice once the data is fresh: yielded, not taken again.
    sim = far_head_on(flavour)
    n = len(sim.decisions)
    sim.quiet = {"position"}
    sim.mode = HOLD_MODE[flavour]
    sim.heartbeat()
    sim.run(0.8)
    sim.quiet = set()
    sim.run(10.0)
    assert sim.events()[-2:] == ["stale", "override"], sim.events()
    assert sim.state == "yielded" and sim.mode == HOLD_MODE[flavour]
    assert not [d for d in sim.decisions[n:] if d.action.value == "take_over"]


# ----- forged time stamps -------------------------------------------------------------------
def test_a_forged_attitude_an_hour_ahead_is_dropped_and_counted_and_nothing_goes_stale():
    sim = avoiding("px4")
    dropped, t0 = sim.pipe.dropped_stamps, sim.pipe.vehicle_time_s
    sim.attitude(boot_ms=sim.boot_ms + 3_600_000)
    sim.run(2.0)
    assert sim.pipe.dropped_stamps == dropped + 1
    assert sim.pipe.clock.outliers == 0 and sim.pipe.vehicle_time_s == pytest.approx(t0 + 2.0)
    assert "stale" not in sim.events() and sim.state == "avoiding"


def test_a_forged_position_an_hour_ahead_is_an_outlier_and_the_clock_keeps_its_time():
    sim = avoiding("px4")
    t0 = sim.pipe.vehicle_time_s
    sim.position(boot_ms=sim.boot_ms + 3_600_000)
    assert sim.notice_names()[-1] == "clock_outlier"
    assert sim.pipe.vehicle_time_s == t0  # dropped, not the new time
    sim.run(1.0)
    assert sim.pipe.vehicle_time_s == pytest.approx(t0 + 1.0)
    assert sim.pipe.clock.jumps == 0 and "stale" not in sim.events()


def test_the_clock_learns_a_simulators_speed_and_ages_a_silent_link_at_it():
    clock = VehicleClock()
    assert clock.ratio == 1.0  # until 0.2 wall seconds of positions say otherwise
    for i in range(60):  # 20 times real time: positions every 5 wall ms
        clock.observe(i * 0.1, 100.0 + i * 0.005)
    assert clock.ratio == pytest.approx(20.0, rel=1e-6)
    assert clock.now(100.0 + 59 * 0.005 + 0.025) == pytest.approx(5.9 + 0.5)


# ----- who the autopilot is -----------------------------------------------------------------
def test_a_heartbeat_from_system_42_before_the_autopilots_is_ignored():
    sim = head_on("px4")
    sim.heartbeat("AUTO", system=42, flavour="ardupilot")  # heard first, never the autopilot
    sim.run(3.0)
    sim.heartbeat("AUTO", system=42, flavour="ardupilot")
    sim.heartbeat("AUTO", system=42, flavour="ardupilot")
    assert sim.pipe.ingest.autopilot_system == 1 and sim.pipe.adapter.flavour == "px4"
    foreign = [n for n in sim.notices if n.name == "foreign_autopilot"]
    assert len(foreign) == 1 and foreign[0].fields == {
        "system": 42,
        "component": 1,
        "ignored": True,
    }
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"
    assert all(m.target_system == 1 for _, m in sim.sent_of(is_set_mode))


def test_only_the_autopilots_own_parameters_set_its_failsafe():
    sim = head_on("px4")
    sim.run(0.5)

    def param(value: float):
        return mav.MAVLink_param_value_message(
            b"COM_OF_LOSS_T", value, mav.MAV_PARAM_TYPE_REAL32, 1, 0
        )

    sim.send(param(30.0), system=42)  # anyone on the link can say so
    assert sim.pipe.adapter.failsafe_gap_s == 1.0  # PX4's default, still
    sim.send(param(0.5))
    assert sim.pipe.adapter.failsafe_gap_s == 0.5


def test_the_vehicles_own_transponder_is_found_named_and_never_a_threat():
    sim = head_on("px4")
    sim.intruders = {}  # only the transponder, riding on the ownship
    for _ in range(80):
        sim.run(0.05)
        sim.send(adsb(0xC0FFEE, sim.pos, sim.vel), component=mav.MAV_COMP_ID_ADSB)
    own = [n for n in sim.notices if n.name == "own_transponder"]
    assert len(own) == 1
    assert own[0].fields == {"track": "C0FFEE", "fix": "set traffic.ownship_icao: 0xC0FFEE"}
    assert "C0FFEE" not in sim.pipe.world.tracks and sim.state == "clear"
    assert not sim.sent_of(is_setpoint)


# ----- busy airspace -----------------------------------------------------------------------
def test_a_burst_of_harmless_new_tracks_waits_for_the_next_position_a_new_threat_does_not():
    sim = Sim("px4", {})
    sim.run(2.0)  # the ownship on its mission, nothing near
    before = len(sim.decisions)
    # 90 tracks never seen before, far off and opening, all in one read: none can change
    # this instant's decision, so none decides over every track.
    for i in range(90):
        pos = np.array([3000.0 + 10 * i, -3000.0, -60.0])
        sim.send(adsb(0xB00000 + i, pos, [0.0, -5.0, 0.0]), component=mav.MAV_COMP_ID_ADSB)
    assert len(sim.decisions) == before
    assert len(sim.pipe.world.tracks) == 90
    # A newcomer on a collision course is decided on as it arrives, between two positions.
    threat = sim.pos + np.array([120.0, 0.5, 0.0])
    sim.send(adsb(0xA00001, threat, [-8.0, 0.0, 0.0]), component=mav.MAV_COMP_ID_ADSB)
    assert len(sim.decisions) == before + 1
    assert sim.decisions[-1].threat_id == "A00001"


def test_a_noisy_newcomer_is_judged_with_its_velocitys_error_until_the_approach():
    # Tracks filtered at NACp 10's 4.1 m and 0.4 m/s. A newcomer head-on 300 m ahead, passing
    # 45 m to the side: outside its release radius widened by its position's error, inside
    # it once its velocity's error until the approach (about 19 s off: 15 m) is counted too,
    # as the scene counts it. So it is decided on as it arrives, not at the next position.
    base = CompanionConfig()
    noisy = replace(
        base,
        avoidance=replace(base.avoidance, track_position_sigma_m=4.1, track_velocity_sigma_m_s=0.4),
    )
    sim = Sim("px4", {}, config=core_config(noisy))
    sim.run(2.0)
    before = len(sim.decisions)
    track = sim.pos + np.array([300.0, 45.0, 0.0])
    sim.send(adsb(0xA00001, track, [-8.0, 0.0, 0.0]), component=mav.MAV_COMP_ID_ADSB)
    assert len(sim.decisions) == before + 1


def test_harmless_newcomers_during_an_encounter_wait_too_and_the_encounter_goes_on():
    sim = avoiding("px4")
    before = len(sim.decisions)
    for i in range(60):
        pos = sim.pos + np.array([-2500.0 - 10 * i, 2500.0, -30.0])
        sim.send(adsb(0xB10000 + i, pos, [-5.0, 5.0, 0.0]), component=mav.MAV_COMP_ID_ADSB)
    assert len(sim.decisions) == before  # far behind and opening, on every course flown
    sim.run(1.0)
    assert sim.state == "avoiding" and sim.setpoint_t is not None
    assert sim.t - sim.setpoint_t < 0.2


# ----- the take-over handshake -------------------------------------------------------------
def test_px4_setpoints_stream_evenly_before_offboard_is_asked_and_the_request_is_retried():
    sim = head_on("px4", obey_mode_requests=False)  # PX4 does not enter OFFBOARD
    sim.run(4.0, dt=0.01)
    take = next(d for d in sim.decisions if d.action.value == "take_over")
    setpoints = [t for t, _ in sim.sent_of(is_setpoint)]
    assert setpoints[0] == pytest.approx(take.t_s)
    np.testing.assert_allclose(np.diff(setpoints[:40]), 0.05, atol=1e-6)  # 20 Hz, vehicle time
    requests = [t for t, _ in sim.sent_of(is_set_mode)]
    assert requests[0] - take.t_s == pytest.approx(0.3, abs=0.011)  # after the prestream
    np.testing.assert_allclose(np.diff(requests[:3]), 1.0, atol=0.011)  # mode_retry_s
    # Refused past takeover_timeout_s: stopped, and tried again after takeover_retry_s.
    assert "takeover_failed" in sim.events()


def test_ardupilot_is_asked_for_guided_at_once_and_setpoints_follow():
    sim = head_on("ardupilot")
    sim.run(2.0, dt=0.01)
    take = next(d for d in sim.decisions if d.action.value == "take_over")
    request_t, request = sim.sent_of(is_set_mode)[0]
    assert request_t == pytest.approx(take.t_s) and request.param2 == 4  # GUIDED
    assert sim.mode == "GUIDED"


def test_the_hand_back_is_asked_for_and_retried_while_recovery_setpoints_flow():
    sim = avoiding("px4")
    sim.obey_mode_requests = False
    sim.run(40.0)
    back = next(d for d in sim.decisions if d.action.value == "hand_back")
    requests = [t for t, m in sim.sent_of(is_set_mode) if t >= back.t_s]
    assert requests[0] == pytest.approx(back.t_s)
    np.testing.assert_allclose(np.diff(requests[:4]), 1.0, atol=0.051)
    during = [t for t, _ in sim.sent_of(is_setpoint) if back.t_s <= t <= requests[3]]
    assert len(during) >= 55  # PX4 must not fail safe meanwhile


# ----- what is said --------------------------------------------------------------------------
def test_a_long_statustext_is_chunked_and_its_end_is_marked():
    text = "angleshift: " + "x" * 88  # 100 characters
    chunks = statustext_chunks(mav.MAV_SEVERITY_WARNING, text, 7)
    assert [len(c.text) for c in chunks] == [50, 50, 0]  # an empty chunk ends a full one
    assert {c.id for c in chunks} == {7} and [c.chunk_seq for c in chunks] == [0, 1, 2]
    back = [parsed(c, 1, 191) for c in chunks]
    assert "".join(m.text for m in back) == text
    short = statustext_chunks(mav.MAV_SEVERITY_INFO, "angleshift: ok", 8)
    assert len(short) == 1 and short[0].id == 0
    odd = statustext_chunks(mav.MAV_SEVERITY_INFO, "y" * (2 * STATUSTEXT_CHUNK + 3), 9)
    assert [len(c.text) for c in odd] == [50, 50, 3]


def test_every_stop_is_said_once_and_the_stop_texts_name_the_cause():
    sim = avoiding("px4")
    sim.link = False
    sim.run(0.8)
    sim.link = True
    sim.run(0.5)
    stops_said = [t for t in sim.texts() if "stopped:" in t]
    assert stops_said == ["angleshift: stopped: position 0.5 s old: will resume"]


# ----- the coverage measure ----------------------------------------------------------------
def test_the_setpoint_coverage_joins_a_silent_link_and_a_stopped_stream():
    c = SetpointCoverage()
    for i in range(20):
        c.sent(i * 0.05)  # flowing until 0.95
        c.heard(i * 0.1)  # positions until 1.9
    for i in range(39, 60):
        c.heard(i * 0.1)  # silent 1.9 .. 3.9
    c.sent(3.95)  # the stream resumed after the companion stopped at 0.95
    assert c.longest_gap_s(4.0) == pytest.approx(3.0)
    assert c.longest_gap_s(4.0, since_s=4.0) == pytest.approx(0.05)  # nothing since then
    assert SetpointCoverage().longest_gap_s(1.0) == math.inf


def test_a_flood_of_remote_id_utm_and_adsb_reports_is_ranked_and_the_threat_kept():
    sim = avoiding()
    pipe = sim.pipe
    threat = parsed(adsb(0xA00001, [150.0, 1.0, -30.0], [-8.0, 0.0, 0.0]), 1, 1)
    batch = [threat]
    for n in range(150):
        far = adsb(0xB00000 + n, [4000.0 + 10 * n, 3000.0, -30.0], [0.0, 5.0, 0.0])
        batch.append(parsed(far, 1, 1))
        batch.append(remote_id(id_or_mac=[0x03, n % 256, n // 256, *MAC[3:]]))
        batch.append(utm(system=100, uas_id=[0xA6, n % 256, n // 256, *UAS_ID[3:]]))
    ordered, shed = pipe.order_batch(batch)
    assert shed == len(batch) - pipe.config.traffic_budget  # no own messages in the batch
    assert ordered[0] is threat  # the threat first, never shed
    assert pipe.is_threat_report(threat)
    assert not pipe.is_threat_report(batch[2]) and not pipe.is_threat_report(batch[3])
    kept_ids = {pipe._traffic_id(m) for m in ordered}
    assert len(kept_ids) == len(ordered)  # one report per track, each its own
    assert any(t.startswith("RID-") for t in kept_ids) and any(
        t.startswith("UTM-") for t in kept_ids
    )


def test_positions_read_late_from_a_backlog_do_not_put_the_clock_back_in_the_stall():
    clock = VehicleClock()
    for i in range(30):  # 10 Hz on time, vehicle time = wall time
        clock.observe(i * 0.1, wall_s=i * 0.1)
    assert clock.now(3.0) == pytest.approx(3.0)
    # The loop stalls from 2.9 to 4.4 s; the 15 positions sent meanwhile are read at 4.4.
    for i in range(30, 45):
        clock.observe(i * 0.1, wall_s=4.4)
        # Not the late position's time: at most the on-time tolerance (0.2 s) behind.
        assert clock.now(4.4) >= 4.2 - 1e-9
    assert clock.late_positions >= 10
    clock.observe(4.5, wall_s=4.5)  # on time again: the clock follows the stream
    assert clock.now(4.5) == pytest.approx(4.5) and clock.now() == pytest.approx(4.5)


def test_a_ratio_estimate_a_little_off_never_holds_the_clock_ahead_of_the_stream():
    clock = VehicleClock()
    clock.observe(0.0, wall_s=0.0)
    clock.ratio = 1.1  # as if learned a tenth too fast; the stream keeps real time
    for i in range(1, 600):
        clock.observe(i * 0.1, wall_s=i * 0.1)
        clock.ratio = 1.1
    assert clock.now(59.9) == pytest.approx(59.9)
    assert clock.late_positions == 0


@pytest.mark.parametrize("booting", [False, True])
def test_old_positions_replayed_onto_the_link_are_never_a_restart(booting):
    """Genuine frames recorded earlier in the flight and sent again (a replay, a looping
    router), a BOOT heartbeat among them: they jump about in time, the real stream goes on
    between them, and the clock never takes them for a restart."""
    sim = head_on("px4")
    sim.boot0 = -60.0  # a minute into the flight: what is replayed is from its start
    sim.run(3.0)
    assert sim.state == "avoiding"
    old = [
        mav.MAVLink_global_position_int_message(ms, 473977420, 85455940, 518000, 30000, 0, 0, 0, 0)
        for ms in range(500, 6000, 100)
    ]
    rng = np.random.default_rng(5)
    for _ in range(40):
        if booting:
            sim.heartbeat()
            sim.send(heartbeat_of("px4", "OFFBOARD", mav.MAV_STATE_BOOT))
        for i in sorted(rng.choice(len(old), 4, replace=False)):
            sim.send(old[i])  # four in a row, in order, all at once
        sim.run(0.1)
    assert sim.pipe.clock.reboots == 0 and "autopilot_rebooted" not in sim.events()
    assert sim.state == "avoiding" and "stale" not in sim.events()
