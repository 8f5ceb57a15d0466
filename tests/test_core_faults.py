"""The fault behaviour through the sans-I/O core, in milliseconds: hand-built messages into a
``Pipeline`` on a simulated clock (tests/corefaults.py), the messages it sends asserted.

The same faults are flown end to end through a fault-injecting relay in tests/test_faults.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.coverage import SetpointCoverage
from tests.corefaults import (
    COMPANION_MODE,
    HOLD_MODE,
    MISSION_MODE,
    Sim,
    avoiding,
    is_setpoint,
)


def stops(sim) -> list:
    return [d for d in sim.decisions if d.action.value == "stop"]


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


def test_after_a_stop_the_vehicle_waits_in_the_failsafe_mode_then_goes_back_to_its_mission():
    # A crossing intruder: it passes far from where the vehicle holds, across its course.
    sim = Sim("px4", {0xA00002: (np.array([200.0, -200.0, -30.0]), np.array([0.0, 8.0, 0.0]))})
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"
    sim.link = False
    sim.run(1.2)
    sim.mode = HOLD_MODE["px4"]
    sim.link = True
    sim.heartbeat()
    sim.run(0.5)
    # Nothing threatens the vehicle where it holds, but the course back does: the companion
    # waits rather than forget the encounter, and hands back to the mission once it is clear.
    assert sim.state == "suspended" and sim.events()[-1] in ("autopilot_failsafe", "stale")
    assert [d.event.value for d in sim.decisions[-3:]] == ["resume_blocked"] * 3
    sim.run(40.0)
    assert "handed_back" in sim.events() and sim.mode == MISSION_MODE["px4"]


# ----- a reboot ----------------------------------------------------------------------------
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_an_autopilot_reboot_suspends_and_the_vehicle_is_taken_again(flavour):
    sim = avoiding(flavour)
    before = sim.pipe.vehicle_time_s
    sim.reboot()  # boot clock back to zero, BOOT heartbeat in the hold mode
    sim.run(0.2)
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
    # BOOT state. The first position of the new time base is an outlier; the next confirms.
    sim = avoiding("px4")
    sim.reboot(announce=False)
    sim.run(0.3)
    assert sim.notice_names().count("clock_outlier") == 1
    assert "autopilot_rebooted" in sim.notice_names()
    assert "override" not in sim.events() and "autopilot_rebooted" in sim.events()
    sim.run(3.0)
    assert sim.state == "avoiding" and sim.mode == "OFFBOARD"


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
