"""The mock's traffic and a campaign's sensor are the same model, written twice: the mock's
(sitl_mock.traffic, from its own reading of the categories) against guidance.sensing, on the
numbers and on what each reports, so that a live run can reproduce a campaign's conditions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from guidance.frames import geodetic_to_ned
from guidance.sensing import PRESETS, TrackSensor
from sitl_mock.encounter import Body
from sitl_mock.traffic import SENSORS, Intruder, Traffic, traffic_config

HOME = (47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("name", sorted(SENSORS))
def test_the_mocks_sensor_categories_are_the_campaigns(name):
    mock, campaign = traffic_config({"sensor": name}), PRESETS[name]
    assert mock.rate_hz == campaign.update_rate_hz
    assert mock.position_noise_m == pytest.approx(campaign.position_error_m)
    assert mock.vertical_noise_m == pytest.approx(campaign.vertical_error_m)
    assert mock.velocity_noise_m_s == pytest.approx(campaign.velocity_error_m_s)
    assert mock.error_correlation_s == campaign.error_correlation_s
    assert (mock.latency_s, mock.latency_spread_s) == (
        campaign.latency_s,
        campaign.latency_spread_s,
    )
    assert (mock.dropout_probability, mock.dropout_burst_s) == (
        campaign.dropout_probability,
        campaign.dropout_burst_s,
    )


def test_a_number_given_beside_the_category_wins():
    cfg = traffic_config({"sensor": "nacp-9", "latency_s": 3.0, "rate_hz": None})
    assert cfg.latency_s == 3.0 and cfg.rate_hz == 1.0
    assert traffic_config({}).rate_hz == 2.0  # no category: the mock's own default


def _mock_reports(seconds: float, dt: float = 0.05):
    """The mock reporting an intruder at rest under nacp-10 (errors fresh each report): each
    ADSB_VEHICLE's NED error (read with the companion's geodesy), its tslc, and the count of
    report slots."""
    cfg = replace(traffic_config({"sensor": "nacp-10"}), error_correlation_s=0.0, seed=4)
    body = Body("X1", np.array([100.0, 200.0, -40.0]), np.zeros(3), 10.0)
    it = Intruder(body, 0xA00001, "X1", "adsb", 100, body.position_m, body.velocity_m_s)
    traffic = Traffic([it], cfg, HOME)
    codec, parser = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 0, 0)
    errors, tslc = [], []
    for i in range(round(seconds / dt)):
        for msg, _, _ in traffic.due_from(i * dt, codec):
            m = parser.parse_buffer(msg.pack(codec))[0]
            ned = geodetic_to_ned(m.lat / 1e7, m.lon / 1e7, m.altitude / 1000.0, HOME)
            errors.append(np.asarray(ned) - body.position_m)
            tslc.append(m.tslc)
    return np.array(errors), np.array(tslc), math.floor(seconds * cfg.rate_hz)


def _campaign_reports(seconds: float, dt: float = 0.05):
    model = replace(PRESETS["nacp-10"], error_correlation_s=0.0)
    sensor = TrackSensor(model, 1, np.random.default_rng(4))
    truth = np.array([[100.0, 200.0, -40.0]])
    errors, last = [], None
    for i in range(round(seconds / dt)):
        rows, pos, _, _ = sensor.observe(i * dt, truth, np.zeros((1, 3)))
        if len(rows) and (last is None or not np.array_equal(pos[0], last)):
            last = pos[0]
            errors.append(pos[0] - truth[0])
    return np.array(errors), sensor.lost / sensor.reports


def test_the_mock_reports_as_a_campaigns_sensor_does():
    mock_err, tslc, slots = _mock_reports(2000.0)
    camp_err, camp_lost = _campaign_reports(2000.0)
    sigma = PRESETS["nacp-10"].position_error_m
    for err in (mock_err, camp_err):
        assert err[:, 0].std() == pytest.approx(sigma, rel=0.1)
        assert err[:, 1].std() == pytest.approx(sigma, rel=0.1)
        assert err[:, 2].std() == pytest.approx(PRESETS["nacp-10"].vertical_error_m, rel=0.1)
    # The same drop-outs: 5 % of reports begin one, lasting 2 s on average.
    mock_lost = 1.0 - len(mock_err) / slots
    assert 0.05 < mock_lost < 0.25 and mock_lost == pytest.approx(camp_lost, abs=0.04)
    # The age sent as tslc: 1 s +- 0.5 s, rounded to a second.
    assert set(np.unique(tslc)) <= {0, 1, 2} and np.mean(tslc == 1) > 0.9
