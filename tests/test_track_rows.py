"""The world's track rows: a scene read from them is the scene built from the track entries.

Random streams of reports (new tracks, updates, reports that state their accuracy, reports out
of range, a full table evicting, tracks timing out and coming back) into a ``World``; after
each, its scene is compared with one built from ``world.tracks`` entry by entry, as the table
was read before it kept rows.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.ingest import OwnshipFix, TrafficReport
from companion.core.scene import TrackSource
from companion.core.track_rows import TrackRows
from companion.core.world import World, WorldSettings
from guidance.track_filter import TrackFilterSettings, position_sigma_m, widening_m

ORIGIN = (47.0, 8.0, 500.0)
M_PER_DEG = 111_195.0


def reference(world: World, t_s: float) -> dict:
    """The track part of a scene at ``t_s``, built from the entries (after the scene's own
    timeout sweep, which the call before this one made)."""
    s = world.settings
    entries = list(world.tracks.values())
    k = len(entries)
    if not k:
        return {"ids": ()}
    vel = np.array([e.velocity_m_s for e in entries])
    age = np.array([t_s - e.t_s for e in entries])
    pos = np.array([e.position_m for e in entries]) + vel * np.maximum(age, 0.0)[:, None]
    sigma = position_sigma_m([e.estimate for e in entries], age, s.tracks)
    exact_rows = [e.estimate.exact for e in entries]
    widening = np.where(exact_rows, 0.0, widening_m(sigma, age, s.tracks))
    own = world.ownship
    if own is not None:
        # Plus the velocity's error until each one's closest approach on the ownship's
        # velocity (at most the horizon), written out here.
        rel, rel_v = pos - own.position_m, vel - own.velocity_m_s
        speed2 = (rel_v * rel_v).sum(axis=1)
        t_cpa = np.where(speed2 > 1e-12, -(rel * rel_v).sum(axis=1) / np.maximum(speed2, 1e-12), 0)
        t_cpa = np.clip(t_cpa, 0.0, s.tracks.approach_horizon_s)
        growth = s.tracks.sigmas * s.tracks.velocity_sigma_m_s * t_cpa
        widening = widening + np.where(exact_rows, 0.0, growth)
    exact = all(exact_rows)
    return {
        "ids": tuple(e.id for e in entries),
        "position_m": pos,
        "velocity_m_s": vel,
        "radius_m": s.ownship_radius_m + s.intruder_radius_m + widening,
        "uncertainty_m": None if exact else widening,
        "acceleration_m_s2": np.array([e.estimate.acceleration_m_s2 for e in entries]),
        "sources": tuple(e.source for e in entries),
        "numbers": tuple(e.number for e in entries),
    }


report = st.tuples(
    st.integers(0, 11),  # which track
    st.floats(-3000.0, 25_000.0),  # north, m (beyond 20 km: out of range, dropped)
    st.floats(-500.0, 500.0),  # east, m
    st.sampled_from([None, 3.0, 30.0]),  # the accuracy it states (None: none)
    st.floats(0.0, 4.0),  # time since the previous report, s
)


@settings(max_examples=60, deadline=None)
@given(st.lists(report, min_size=1, max_size=80), st.booleans())
def test_a_scene_read_from_the_rows_is_the_scene_built_from_the_entries(reports, filtered):
    tracks = TrackFilterSettings(position_sigma_m=5.0, velocity_sigma_m_s=1.0) if filtered else None
    kw = {"tracks": tracks} if tracks is not None else {}
    w = World(WorldSettings(max_tracks=6, track_timeout_s=5.0, **kw))
    w.update(OwnshipFix(0.0, *ORIGIN, np.zeros(3), 0.0, 30.0), 0.0)
    t = 0.0
    for n, (which, north, east, accuracy, dt) in enumerate(reports):
        t += dt
        lat = ORIGIN[0] + north / M_PER_DEG
        lon = ORIGIN[1] + east / (M_PER_DEG * math.cos(math.radians(ORIGIN[0])))
        ev = TrafficReport(
            f"T{which}",
            TrackSource.ADSB if which % 3 else TrackSource.REMOTE_ID,
            lat,
            lon,
            ORIGIN[2] + 10.0 * (which % 4),
            np.array([-8.0 + which, 0.5 * n % 3, 0.0]),
            0.0,
            number=which + 100 * (n % 2),
            horizontal_accuracy_m=accuracy,
        )
        w.update(ev, t)
        at = t + 0.5 * (n % 3)
        scene = w.scene(at)
        want = reference(w, at)
        k = len(want["ids"])
        assert scene.ids == want["ids"]
        if not k:
            continue
        for name in ("position_m", "velocity_m_s", "radius_m", "acceleration_m_s2"):
            np.testing.assert_allclose(getattr(scene, name)[:k], want[name], rtol=0, atol=1e-9)
        if want["uncertainty_m"] is None:
            assert scene.uncertainty_m is None
        else:
            assert scene.uncertainty_m is not None
            np.testing.assert_allclose(scene.uncertainty_m[:k], want["uncertainty_m"], atol=1e-9)
        assert scene.sources[:k] == want["sources"] and scene.numbers[:k] == want["numbers"]


def test_rows_keep_the_order_of_first_holding_through_removals_and_growth():
    from guidance.track_filter import EXACT, TrackFilter

    rows = TrackRows(capacity=2)
    for i in range(5):
        rows.put(
            f"T{i}", TrackFilter(EXACT, float(i), np.full(3, i), np.zeros(3)), TrackSource.ADSB, i
        )
    rows.remove("T1")
    rows.remove("T3")
    rows.put("T1", TrackFilter(EXACT, 9.0, np.full(3, 9.0), np.zeros(3)), TrackSource.ADSB, 1)
    pos, _, t = rows.rows()
    assert rows.ids == ["T0", "T2", "T4", "T1"]
    assert t.tolist() == [0.0, 2.0, 4.0, 9.0] and pos[:, 0].tolist() == [0.0, 2.0, 4.0, 9.0]
    assert rows.older_than(10.0, 7.0) == ["T0", "T2"]
