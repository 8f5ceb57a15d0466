"""One encounter of a shipped campaign flown by angleshift alone, as ``angleshift evaluate``
flies it (the campaign's sensor, manoeuvres and equipped intruders included): for tests that
pin an encounter a campaign lost once."""

from __future__ import annotations

import numpy as np

from companion.evaluation.campaign import controller_for, load_campaign, pilots_for
from companion.evaluation.encounters import draw_encounter
from guidance.sim import simulate_batch


def fly(index: int, preset: str = "small-uas", seed: int = 1) -> tuple[object, np.ndarray]:
    """Encounter ``index`` of ``preset`` seeded ``seed``: angleshift's controller (its
    ``decisions``, the sensor's wrapping taken off) and the clearance to each intruder's
    protected radius over the flight, m (steps, intruders)."""
    campaign = load_campaign(preset)
    enc = draw_encounter(campaign.model, seed, index)
    ctl = controller_for("angleshift", enc, campaign)
    res = simulate_batch([enc.scenario], [ctl], [pilots_for(enc, campaign)])[0]
    return getattr(ctl, "inner", ctl), res.separation_m - res.scenario.protected_radius_m[None, :]
