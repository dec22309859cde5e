"""Fusion around the filter: navdata, late vision fixes replayed at capture time, yaw."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ardrone_autoland.estimation import (
    EstimatorParams,
    EstimatorState,
    NavReading,
    VisionFix,
    estimate_at,
    fuse_navdata,
    fuse_vision,
    initial_estimator,
)

P = EstimatorParams()
# The biases measured over windows of fixes and readings instead of as filter states.
WINDOW = replace(P, bias_states=False)


def _nav(
    t: float, vx_fwd: float = 0.0, psi: float = 0.0, alt: float = 1.0, theta: float = 0.0
) -> NavReading:
    return NavReading(t, alt, vx_fwd, 0.0, 0.0, theta, 0.0, psi)


def _cruise_theta(v: float) -> float:
    """The pitch that holds ``v`` against the attitude model's drag (nose down forward)."""
    return -math.atan(P.attitude_model_drag_per_s * v / 9.81)


def _fly(est, t0: float, t1: float, v: float, params: EstimatorParams = P, dt: float = 0.01):  # type: ignore[no-untyped-def]
    t = t0
    while t < t1 - 1e-9:
        t = round(t + dt, 6)
        est = fuse_navdata(est, _nav(t, v, theta=_cruise_theta(v)), params)
    return est


@pytest.mark.parametrize("params", [P, WINDOW], ids=["states", "window"])
def test_coasts_on_velocity_without_marker(params: EstimatorParams) -> None:
    est = initial_estimator(0.0, (0.0, -1.0, 1.0), params=params)
    est = _fly(est, 0.0, 1.0, 0.5, params)  # forward at yaw 0 = world +y
    e = estimate_at(est, 1.0, params)
    # The bias states take a little of the first readings' surprise as flow bias.
    assert e.position_m[1] == pytest.approx(-0.5, abs=0.03 if params.bias_states else 0.02)
    assert e.velocity_m_s[1] == pytest.approx(0.5, abs=0.01)
    assert e.last_fix_s is None and math.isinf(e.fix_age_s())


def test_late_fix_is_fused_at_capture_time() -> None:
    # Truth: y(t) = -1 + 0.5 t. The filter starts 0.3 m off (y = -0.7).
    est = initial_estimator(0.0, (0.0, -0.7, 1.0), params=P)
    est = _fly(est, 0.0, 1.0, 0.5)
    # A frame captured at 0.85 s (true y = -0.575) arrives now, at 1.0 s.
    late = fuse_vision(est, VisionFix(0.85, (0.0, -0.575, 1.0), 0.0), P)
    y_late = estimate_at(late, 1.0, P).position_m[1]
    assert y_late == pytest.approx(-0.5, abs=0.01)  # the truth now, not where it was
    # Fused naively as if taken now, the estimate would lag by 0.15 s * 0.5 m/s.
    naive = fuse_vision(est, VisionFix(1.0, (0.0, -0.575, 1.0), 0.0), P)
    assert estimate_at(naive, 1.0, P).position_m[1] == pytest.approx(-0.575, abs=0.01)
    assert late.fixes == 1 and late.last_fix is not None and late.last_fix.capture_s == 0.85


def test_out_of_order_fixes_both_count() -> None:
    est = initial_estimator(0.0, (0.0, -0.7, 1.0), params=P)
    est = _fly(est, 0.0, 1.0, 0.5)
    a = fuse_vision(est, VisionFix(0.9, (0.0, -0.55, 1.0), 0.0), P)
    b = fuse_vision(a, VisionFix(0.8, (0.0, -0.6, 1.0), 0.0), P)
    assert b.fixes == 2
    assert b.last_fix is not None and b.last_fix.capture_s == 0.9
    assert estimate_at(b, 1.0, P).position_m[1] == pytest.approx(-0.5, abs=0.01)


def test_fix_older_than_the_buffer_is_dropped() -> None:
    est = initial_estimator(0.0, (0.0, -0.7, 1.0), params=P)
    est = _fly(est, 0.0, 2.0, 0.5)
    old = fuse_vision(est, VisionFix(2.0 - P.history_s - 0.2, (0.0, 0.0, 1.0), 0.0), P)
    assert old.dropped_fixes == 1 and old.fixes == 0
    assert estimate_at(old, 2.0, P).position_m == estimate_at(est, 2.0, P).position_m


def test_vision_altitude_is_fused_with_sonar_eq27() -> None:
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), params=P)
    est = fuse_navdata(est, _nav(0.01, alt=1.0), P)
    est = fuse_vision(est, VisionFix(0.01, (0.0, 0.0, 1.2), 0.0), P)
    z = estimate_at(est, 0.01, P).position_m[2]
    # The measurement is 0.7 * 1.0 + 0.3 * 1.2 = 1.06, trusted far more than the prior.
    assert 1.0 < z < 1.07


def test_vision_yaw_learns_the_compass_offset() -> None:
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), 0.0, P)
    t = 0.0
    for _ in range(40):
        t += 0.03
        est = fuse_navdata(est, _nav(t, psi=0.2), P)
        # Truth: world yaw = 0.5, so the offset is yaw + psi = 0.7.
        est = fuse_vision(est, VisionFix(t, (0.0, 0.0, 1.0), 0.5), P)
    assert est.yaw_offset_rad == pytest.approx(0.7, abs=1e-3)
    assert estimate_at(est, t, P).yaw_rad == pytest.approx(0.5, abs=1e-3)


def test_garbage_is_ignored() -> None:
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), params=P)
    est = fuse_navdata(est, _nav(0.1), P)
    same = fuse_navdata(est, _nav(0.05), P)  # older than the filter
    assert same is est
    nan = fuse_navdata(est, NavReading(0.2, math.nan, 0, 0, 0, 0, 0, 0), P)
    assert nan is est
    bad = fuse_vision(est, VisionFix(0.1, (math.nan, 0.0, 1.0), 0.0), P)
    assert bad.fixes == 0 and bad.dropped_fixes == 1


def _biased_hover(params: EstimatorParams, bias: tuple[float, float], psi: float, seconds: float):  # type: ignore[no-untyped-def]
    """At rest over the marker, yaw -psi: navdata reads the flow bias, fixes read (0, 0)."""
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), params=params)
    t = 0.0
    for k in range(round(seconds * 30)):
        t = round((k + 1) / 30, 6)
        if k % 2 == 0:  # navdata at 15 Hz, frames at 30 fps
            est = fuse_navdata(est, NavReading(t, 1.0, *bias, 0.0, 0.0, 0.0, psi), params)
        est = fuse_vision(est, VisionFix(t - 0.1, (0.0, 0.0, 1.0), -psi), params)
    return est, t


@pytest.mark.parametrize("psi", [0.0, 0.7, -2.0])
def test_learns_the_optical_flow_bias_against_the_fixes(psi: float) -> None:
    est, _ = _biased_hover(WINDOW, (0.03, -0.02), psi, 8.0)
    assert est.flow_bias_updates >= 5
    assert est.flow_bias_m_s[0] == pytest.approx(0.03, abs=0.004)
    assert est.flow_bias_m_s[1] == pytest.approx(-0.02, abs=0.004)


@pytest.mark.parametrize("psi", [0.0, 0.7, -2.0])
def test_the_bias_states_learn_the_optical_flow_bias(psi: float) -> None:
    # The navdata noise is the paper's 0.05-0.1 (m/s)^2, so the state learns more slowly
    # than the window's mean: half in 8 s, more than four fifths in 20 s.
    for seconds, share in ((8.0, 0.5), (20.0, 0.8)):
        est, _ = _biased_hover(P, (0.03, -0.02), psi, seconds)
        assert 0.03 * share < est.flow_bias_m_s[0] < 0.031
        assert -0.021 < est.flow_bias_m_s[1] < -0.02 * share
    assert est.flow_bias_updates == 0  # the window observer is not used
    assert est.accel_bias_m_s2 == pytest.approx((0.0, 0.0), abs=0.002)


def _blind_drift_m(params: EstimatorParams) -> float:
    """How far the estimate coasts in 2 s blind after a hover with a 4 cm/s flow bias."""
    est, t = _biased_hover(params, (0.04, 0.0), 0.0, 8.0)
    for k in range(30):  # 2 s blind at 15 Hz
        reading = NavReading(t + (k + 1) / 15, 1.0, 0.04, 0.0, 0.0, 0.0, 0.0, 0.0)
        est = fuse_navdata(est, reading, params)
    return math.hypot(*estimate_at(est, t + 2.0, params).position_m[:2])


def test_the_learned_bias_stops_the_blind_drift() -> None:
    # After the fixes stop (the blind end of a descent), the position coasts on navdata.
    assert _blind_drift_m(replace(WINDOW, flow_bias_gain=0.0)) > 0.06  # 4 cm/s for 2 s
    assert _blind_drift_m(WINDOW) < 0.01
    # The states: a filter that never learns its biases drifts as far; this one a third.
    assert _blind_drift_m(replace(P, bias_learn_max_std_m=0.0)) > 0.06
    assert _blind_drift_m(P) < 0.03


def _fast_flight(params: EstimatorParams) -> EstimatorState:
    est = initial_estimator(0.0, (0.0, -1.0, 1.0), params=params)
    for k in range(120):  # forward at 0.5 m/s (world +y), fixes agree, navdata reads +0.05
        t = round((k + 1) / 30, 6)
        if k % 2 == 0:
            reading = NavReading(t, 1.0, 0.55, 0.0, 0.0, 0.0, 0.0, 0.0)
            est = fuse_navdata(est, reading, params)
        est = fuse_vision(est, VisionFix(t - 0.1, (0.0, -1.0 + 0.5 * (t - 0.1), 1.0), 0.0), params)
    return est


def test_no_bias_is_learned_while_moving_fast() -> None:
    est = _fast_flight(WINDOW)
    assert est.flow_bias_updates == 0 and est.flow_bias_m_s == (0.0, 0.0)
    # The states learn only until the filter's own velocity passes the limit.
    est = _fast_flight(P)
    assert abs(est.flow_bias_m_s[0]) < 0.01 and abs(est.accel_bias_m_s2[0]) < 0.01


def test_the_bias_states_learn_an_attitude_offset() -> None:
    # Level and still over the marker, but theta reads 10 mrad nose-up: the attitude
    # model sees a brake of g tan(0.01) the fixes do not; the state learns it.
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), params=P)
    for k in range(450):
        t = round((k + 1) / 30, 6)
        if k % 2 == 0:
            est = fuse_navdata(est, NavReading(t, 1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0), P)
        est = fuse_vision(est, VisionFix(t - 0.1, (0.0, 0.0, 1.0), 0.0), P)
    forward, right = est.accel_bias_m_s2
    assert forward == pytest.approx(9.81 * math.tan(0.01), abs=0.03)
    assert right == pytest.approx(0.0, abs=0.005)
    assert abs(estimate_at(est, t, P).velocity_m_s[1]) < 0.006


def _hover_at(alt: float, seconds: float = 2.0):  # type: ignore[no-untyped-def]
    est = initial_estimator(0.0, (0.0, 0.0, alt), params=P)
    for k in range(round(seconds * 15)):
        est = fuse_navdata(est, _nav((k + 1) / 15, alt=alt), P)
    return est, round(seconds * 15) / 15


def test_a_lone_sonar_echo_is_not_fused() -> None:
    est, t = _hover_at(1.0)
    est = fuse_navdata(est, _nav(t + 1 / 15, alt=3.2), P)  # an echo off the carpet
    assert estimate_at(est, t + 1 / 15, P).position_m[2] == pytest.approx(1.0, abs=0.02)
    est = fuse_navdata(est, _nav(t + 2 / 15, alt=1.0), P)
    assert estimate_at(est, t + 2 / 15, P).position_m[2] == pytest.approx(1.0, abs=0.02)


def test_a_real_step_is_taken_at_the_second_reading() -> None:
    est, t = _hover_at(1.0)
    for k in range(1, 6):  # flew over a 0.5 m table
        est = fuse_navdata(est, _nav(t + k / 15, alt=0.5), P)
    assert estimate_at(est, t + 5 / 15, P).position_m[2] == pytest.approx(0.5, abs=0.05)


def test_the_sonar_floor_pulls_a_coasting_estimate_down() -> None:
    # The filter believes 0.5 m, the sonar reads its floor (the drone is in the ground
    # effect): after a few readings the estimate is below the floor's reach.
    est, t = _hover_at(0.5)
    for k in range(1, 10):
        est = fuse_navdata(est, _nav(t + k / 15, alt=0.15), P)
    assert estimate_at(est, t + 9 / 15, P).position_m[2] <= P.sonar_min_valid_m + 0.01
    # A lone floor glitch at 1 m is an echo, not a descent.
    est, t = _hover_at(1.0)
    est = fuse_navdata(est, _nav(t + 1 / 15, alt=0.15), P)
    est = fuse_navdata(est, _nav(t + 2 / 15, alt=1.0), P)
    assert estimate_at(est, t + 2 / 15, P).position_m[2] == pytest.approx(1.0, abs=0.02)
