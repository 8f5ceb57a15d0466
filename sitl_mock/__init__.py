"""A mock autopilot that speaks real MAVLink 2, PX4 or ArduPilot flavoured, with scripted traffic.

async with MockAutopilot(config, connect=["udpin:127.0.0.1:0"], speedup=10) as ap:
    host, port = ap.address   # point any MAVLink client at udpout:host:port
    await ap.wait_for(lambda: ap.mode == "OFFBOARD", timeout_s=10)

It is a second, independent reading of MAVLink and of the vehicle: it imports nothing from the
companion (``companion``, ``guidance``), so that a mistake there fails a test here instead of
being agreed with.
"""

from sitl_mock.config import MockConfig, MockConfigError, mock_config_from_dict
from sitl_mock.endpoint import MockAutopilot

__all__ = ["MockAutopilot", "MockConfig", "MockConfigError", "mock_config_from_dict"]
