"""The mission as the service reads it: the download, and the hand-back aiming at the leg the
mission flies next."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.mission import MissionReader, MissionSettings
from companion.offline.live import fly_live
from sitl_mock.scenarios import load_mock_config

HOME = (47.0, 8.0, 500.0)


def _item(seq: int, north_m: float, east_m: float, alt_m: float, command=16, frame=6):
    lat = HOME[0] + north_m / 111_195.0
    lon = HOME[1] + east_m / (111_195.0 * np.cos(np.radians(HOME[0])))
    return mav.MAVLink_mission_item_int_message(
        1, 191, seq, frame, command, 0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), alt_m
    )


def test_download_request_by_request_then_ack_and_the_next_leg():
    r = MissionReader(skip_home=True)
    out = r.start(0.0, (1, 1))
    assert [m.get_type() for m in out] == ["MISSION_REQUEST_LIST"]
    out = r.handle(mav.MAVLink_mission_count_message(1, 191, 3), 0.1)
    assert [(m.get_type(), m.seq) for m in out] == [("MISSION_REQUEST_INT", 0)]
    out = r.handle(_item(0, 0, 0, 0.0, frame=0), 0.2)  # ArduPilot's home
    assert [m.seq for m in out] == [1]
    out = r.handle(_item(1, 500, 0, 30.0), 0.3)
    out = r.handle(_item(2, 500, 500, 40.0), 0.4)
    assert [m.get_type() for m in out] == ["MISSION_ACK"] and not r.busy
    r.handle(mav.MAVLink_mission_current_message(2, 3), 0.5)
    course, height = r.next_leg(np.array([500.0, 0.0, -30.0]), HOME, HOME[2])
    np.testing.assert_allclose(course, [0, 0.999, -0.02], atol=0.01)  # east, climbing
    assert height == pytest.approx(40.0)


def test_a_reply_that_does_not_come_is_asked_for_again_then_given_up():
    r = MissionReader(MissionSettings(retry_s=1.0, max_retries=2))
    r.start(0.0)
    assert r.tick(0.5) == []
    assert [m.get_type() for m in r.tick(1.1)] == ["MISSION_REQUEST_LIST"]
    r.tick(2.2)
    assert r.tick(3.3) == [] and not r.busy and r.failures == 1


def test_a_mission_of_another_size_is_downloaded_again():
    r = MissionReader()
    r.handle(mav.MAVLink_mission_current_message(1, 4), 0.0)
    assert r.handle(mav.MAVLink_mission_current_message(1, 4), 1.0) == []
    again = r.handle(mav.MAVLink_mission_current_message(1, 6), 2.0)
    assert [m.get_type() for m in again] == ["MISSION_REQUEST_LIST"]


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_the_hand_back_checks_the_missions_next_leg_not_the_course_it_was_taken_from(
    flavour,
):
    # demo-multi: the mission turns east while three intruders pass; the course the vehicle
    # was taken from (north) still conflicts with one of them, the mission's leg does not.
    config = load_mock_config("companion/offline/scenarios/demo-multi.yaml", flavour)
    result = await fly_live(config, speedup=20)
    takeovers = [d for d in result.decisions if d.action.value == "take_over"]
    assert len(takeovers) == 1, [round(d.t_s, 1) for d in takeovers]
    assert result.daemon.pipeline.mission.downloads >= 1
    assert np.all(result.separation_m.min(axis=0) >= result.protected_radius_m)
    assert result.mission_resumed()
