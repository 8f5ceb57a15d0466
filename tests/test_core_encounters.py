"""The live encounters of tests/test_daemon.py, both flavours, through the sans-I/O core on a
simulated clock (tests/corefaults.py): the same configuration the live daemon gets, ADS-B at
2 Hz, separation asserted on the simulator's truth. Milliseconds of vehicle-time work each,
where the live runs depend on the host keeping up; tests/test_daemon.py flies them live for
PX4 and three of them for ArduPilot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.offline.live import daemon_config_for
from companion.service.config import core_config
from tests.corefaults import COMPANION_MODE, MISSION_MODE, Sim
from tests.test_daemon import ENCOUNTERS, mission_north

STRAIGHT = sorted(
    name for name, bodies in ENCOUNTERS.items() if not any(b.get("manoeuvres") for b in bodies)
)
"""The encounters whose intruders fly straight (the simulator moves them on straight lines)."""


def fly(encounter: str, flavour: str, until_s: float = 90.0) -> tuple[Sim, dict[int, float]]:
    """Fly ``encounter`` for ``flavour`` until 10 s after it was handed back and cleared (or
    ``until_s``); returns the simulator and each intruder's least separation, m."""
    bodies = ENCOUNTERS[encounter]
    config = core_config(daemon_config_for(mission_north(bodies, flavour=flavour)))
    intruders = {
        0xA00001 + i: (np.array(b["position_m"], float), np.array(b["velocity_m_s"], float))
        for i, b in enumerate(bodies)
    }
    sim = Sim(flavour, intruders, config=config)
    least = dict.fromkeys(intruders, math.inf)
    taken, end = False, until_s
    while sim.t < end:
        sim.run(0.1)
        for icao, (pos, _) in sim.intruders.items():
            least[icao] = min(least[icao], float(np.linalg.norm(pos - sim.pos)))
        taken = taken or sim.mode == COMPANION_MODE[flavour]
        back = taken and sim.mode == MISSION_MODE[flavour] and sim.state == "clear"
        if back and end == until_s:
            end = min(until_s, sim.t + 10.0)  # and on along the mission: nothing retaken
    return sim, least


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
@pytest.mark.parametrize("encounter", STRAIGHT)
def test_encounter_keeps_separation_and_hands_back_through_the_core(encounter, flavour):
    sim, least = fly(encounter, flavour)
    radii = [5.0 + b["radius_m"] for b in ENCOUNTERS[encounter]]
    for (icao, sep), radius in zip(least.items(), radii, strict=True):
        assert sep >= radius, (encounter, hex(icao), sep, sim.events())
    events = sim.events()
    assert events[:2] == ["threat", "threat_confirmed"] and events[-1] == "handed_back", events
    assert sim.mode == MISSION_MODE[flavour] and sim.state == "clear", events
    assert not [d for d in sim.decisions if d.action.value == "stop"], events
    texts = " ".join(sim.texts())
    assert "ALERT" in texts and "avoiding" in texts and "handed back" in texts, texts
