"""Loading a scenario file for the mock (the shared format plus ``mock:``)."""

from __future__ import annotations

from pathlib import Path

from sitl_mock.config import MockConfig, mock_config_from_dict
from sitl_mock.schema import MockConfigError
from sitl_mock.yamlfile import read_yaml

DEFAULT_SCENARIO = {
    "name": "hover",
    "duration_s": 600,
    "ownship": {"position_m": [0, 0, -20], "velocity_m_s": [0, 0, 0], "radius_m": 5},
    "intruders": [
        {
            "id": "TRAFFIC1",
            "position_m": [300, -300, -40],
            "velocity_m_s": [0, 8, 0],
            "radius_m": 10,
        }
    ],
    "limits": {"max_load_factor_g": 1.0, "max_speed_m_s": 15},
}


def load_mock_config(path: str | Path | None, flavour: str | None = None) -> MockConfig:
    """The mock configuration of a scenario file, or of a hovering vehicle with one intruder.
    Anything wrong with the file raises :class:`MockConfigError` with one line."""
    if path is None:
        return mock_config_from_dict(DEFAULT_SCENARIO, flavour)
    data = read_yaml(path, "scenario")
    if not isinstance(data, dict):
        raise MockConfigError(f"scenario {str(path)!r}: must be a YAML mapping of scenario keys")
    return mock_config_from_dict(data, flavour, default_name=Path(path).stem)
