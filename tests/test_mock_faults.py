"""The mock's fault hooks: an autopilot reboot in flight, and the mock restarting on its port."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock import MockAutopilot
from sitl_mock.transport import LinkError
from tests.mavclient import Client
from tests.test_mock import scenario, stream

OFFBOARD = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}
HOLD = {"px4": "POSCTL", "ardupilot": "LOITER"}


def mode_of(flavour: str, hb) -> str:
    if flavour == "px4":
        main, sub = (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF
        return next(n for n, (_, m, s) in mavutil.px4_map.items() if (m, s) == (main, sub))
    return mavutil.mode_mapping_acm[hb.custom_mode]


async def take_offboard(ap, c, flavour):
    await stream(ap, c, (4.0, 0.0, 0.0), 0.3)
    if flavour == "px4":
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 129, 6, 0) == mav.MAV_RESULT_ACCEPTED
    else:
        assert await c.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
    await stream(ap, c, (4.0, 0.0, 0.0), 3.0)
    assert ap.mode == OFFBOARD[flavour]


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_a_reboot_in_flight_restarts_the_boot_clock_and_drops_offboard(flavour):
    async with MockAutopilot(scenario(flavour, start="airborne"), speedup=20) as ap:
        c = Client(f"udpout:{ap.address[0]}:{ap.address[1]}")
        await c.recv("HEARTBEAT")
        await take_offboard(ap, c, flavour)
        assert await c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 500_000) == 0  # GPI 2 Hz
        assert ap.boot_s > 3.0
        pos, vel, t_before = ap.vehicle.pos.copy(), ap.vehicle.vel.copy(), ap.t_s

        ap.reboot()

        # The physics go on: same place, same velocity, still armed; sim time continues.
        np.testing.assert_array_equal(ap.vehicle.pos, pos)
        np.testing.assert_array_equal(ap.vehicle.vel, vel)
        assert ap.armed and ap.t_s == t_before and ap.boot_s == 0.0 and ap.reboots == 1
        # Offboard/guided control is lost: the hold mode, no setpoint.
        assert ap.mode == HOLD[flavour] and ap.stack.setpoint is None
        assert ap.stack.mode_changes[-1][1:] == (OFFBOARD[flavour], HOLD[flavour])
        # (The client's recv skips what it is not waiting for: the heartbeat, sent first in
        # a step, is waited for first.)
        booting = await c.recv("HEARTBEAT", where=lambda m: m.system_status == mav.MAV_STATE_BOOT)
        assert mode_of(flavour, booting) == HOLD[flavour]
        assert booting.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert booting.get_seq() < 30  # sequence numbers restarted with it
        # Every message carries the new boot clock (it was over 3000 ms before).
        att = await c.recv("ATTITUDE")
        assert att.time_boot_ms < 500
        # BOOT for the first second of vehicle time after the reboot, then ACTIVE as before
        # (read a little later than it was sent on a busy host: the upper bound has room).
        await c.recv("HEARTBEAT", 10, lambda m: m.system_status == mav.MAV_STATE_ACTIVE)
        assert 0.99 <= ap.boot_s < 5.0
        # Stream rates are the configured ones again: GLOBAL_POSITION_INT at 10 Hz, not 2.
        n0, t0 = c.counts["GLOBAL_POSITION_INT"], ap.t_s
        await ap.run_for(4.0)
        rate = (c.counts["GLOBAL_POSITION_INT"] - n0) / (ap.t_s - t0)
        assert rate == pytest.approx(10.0, abs=1.5)
        # Setpoints that still arrive are not flown: the vehicle holds where it was.
        await stream(ap, c, (4.0, 0.0, 0.0), 4.0)
        assert ap.mode == HOLD[flavour] and np.linalg.norm(ap.vehicle.vel) < 0.5
        c.close()


async def test_a_new_mock_can_take_over_the_port_of_a_stopped_one():
    config = scenario("px4", start="airborne")
    first = MockAutopilot(config, speedup=20)
    await first.start()
    host, port = first.address
    url = f"udpin:{host}:{port}"
    c = Client(f"udpout:{host}:{port}")
    try:
        await c.recv("HEARTBEAT")
        # While one holds the address, another is refused rather than sharing it.
        with pytest.raises(LinkError, match="Address already in use"):
            await MockAutopilot(config, connect=[url]).start()
        await first.stop()
        for _ in range(3):  # restart it a few times over, mid-flight for the client
            ap = MockAutopilot(config, connect=[url], speedup=20)
            await ap.start()
            try:
                assert ap.address == (host, port)
                while not c.queue.empty():  # what the stopped one sent
                    c.queue.get_nowait()
                c.heartbeat()  # a udpin link learns its peer from what the peer sends
                hb = await c.recv("HEARTBEAT")
                assert hb.get_srcSystem() == 1
                result = await c.command(mav.MAV_CMD_REQUEST_MESSAGE, 148)
                assert result == mav.MAV_RESULT_ACCEPTED
                assert ap.received_names.get("COMMAND_LONG") == 1
            finally:
                await ap.stop()
        assert first.links == [] and ap.links == []
    finally:
        c.close()
