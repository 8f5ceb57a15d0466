import numpy as np

from guidance.aim import choose_aim_point
from guidance.law import b1_bounds
from guidance.limits import VehicleLimits
from guidance.synthesis import predict, synthesize

LIM = VehicleLimits(max_load_factor_g=0.5, max_speed_m_s=20.0, max_tangential_accel_m_s2=5.0)
R = 15.0


def _encounter(t_cpa, miss, intruder_speed, intruder_heading, own_speed=10.0):
    """Ownship north at own_speed; the intruder placed so that, unavoided, the closest approach
    is ``miss`` metres at ``t_cpa`` seconds."""
    own_v = np.array([own_speed, 0.0, 0.0])
    iv = intruder_speed * np.array([np.cos(intruder_heading), np.sin(intruder_heading), 0.0])
    rel = own_v - iv
    u = rel / np.linalg.norm(rel)
    perp = np.array([-u[1], u[0], 0.0])
    return np.zeros(3), own_v, (rel * t_cpa + perp * miss)[None, :], iv[None, :]


def test_eq20_alone_can_break_the_load_limit_but_the_synthesis_does_not():
    own_p, own_v, obs_p, obs_v = _encounter(6.304, 4.0105, 5.3376, -1.4766)
    aim = choose_aim_point(own_v, obs_p - own_p, obs_v, R, [True], LIM, margin_m=5.0).aim
    b0 = aim.psi0_rad - aim.theta0_rad
    lo, hi = b1_bounds(b0, aim.t_reach_s, aim.rel_speed_in_plane_m_s, LIM.max_load_factor_g)
    b1 = 1.6934
    assert lo < b1 < hi  # inside the eq 20 band...
    paper = predict(aim, b0, 4.0, b1, own_p, own_v, obs_p, obs_v, R, LIM)
    assert paper.peak_load_factor_g[0] > 0.53  # ...and still over the 0.5 g limit
    s = synthesize(aim, own_p, own_v, obs_p, obs_v, R, LIM)
    assert s.feasible
    assert s.predicted_peak_load_factor_g <= 0.95 * 0.5
    assert s.predicted_min_clearance_m >= 0.0
    assert "feasible" in s.reason


def test_no_feasible_parameters_is_reported_with_the_reason():
    tight = VehicleLimits(max_load_factor_g=0.01, max_speed_m_s=20.0)
    own_p, own_v, obs_p, obs_v = _encounter(4.0, 0.0, 8.0, np.pi)
    aim = choose_aim_point(own_v, obs_p - own_p, obs_v, R, [True], tight, margin_m=5.0).aim
    s = synthesize(aim, own_p, own_v, obs_p, obs_v, R, tight)
    assert not s.feasible and s.feasible_candidates == 0
    assert s.reason.startswith("infeasible:") and "every candidate asks" in s.reason
    assert s.params is not None  # the least-bad one, for the report


def test_prediction_with_a_slow_vehicle_response_stays_clear():
    own_p, own_v, obs_p, obs_v = _encounter(15.0, 2.0, 8.0, 2.5)
    aim = choose_aim_point(own_v, obs_p - own_p, obs_v, R, [True], LIM, margin_m=8.0).aim
    from guidance.synthesis import SynthesisConfig

    s = synthesize(aim, own_p, own_v, obs_p, obs_v, R, LIM, SynthesisConfig(time_constant_s=0.5))
    assert s.feasible and s.predicted_min_clearance_m > 0.0
