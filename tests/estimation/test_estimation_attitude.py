"""The attitude model: the velocity predicted from the reported tilt, and its bias fit."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ardrone_autoland.estimation import (
    EstimatorParams,
    NavReading,
    estimate_at,
    fuse_navdata,
    initial_estimator,
)
from ardrone_autoland.estimation.attitude import acceleration_bias
from ardrone_autoland.estimation.kalman import KalmanParams, KalmanState, predict

G = 9.81
DRAG = 0.58
# The model with its bias fitted over a window (estimation/attitude.py), not as states.
MODEL = replace(EstimatorParams(), attitude_model=True, flow_bias_gain=0.0, bias_states=False)


def _flight(
    duration_s: float,
    noise_m_s: float,
    seed: int = 3,
    offset_rad: float = 0.0,
    dt_s: float = 1 / 15,
) -> list[tuple[NavReading, float]]:
    """A drone pitching forward and back (the hold's swings): readings whose flow is the
    true forward velocity plus noise, whose theta is the true one plus ``offset_rad``."""
    rng = np.random.default_rng(seed)
    v, t, out = 0.0, 0.0, []
    sub = 20
    while t < duration_s - 1e-9:
        for _ in range(sub):
            theta = -0.03 * math.sin(2.0 * math.pi * t / 1.5)
            v += (-G * math.tan(theta) - DRAG * v) * dt_s / sub
            t += dt_s / sub
        flow = v + noise_m_s * float(rng.standard_normal())
        out.append((NavReading(t, 1.0, flow, 0.0, 0.0, theta + offset_rad, 0.0, 0.0), v))
    return out


def _velocity_rms(params: EstimatorParams, flight: list[tuple[NavReading, float]]) -> float:
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), params=params)
    errors = []
    for reading, truth in flight:
        est = fuse_navdata(est, reading, params)
        if reading.time_s > 1.0:
            # Forward at yaw 0 is world +y.
            errors.append(estimate_at(est, reading.time_s, params).velocity_m_s[1] - truth)
    return float(np.sqrt(np.mean(np.square(errors))))


def test_predict_with_thrust_and_drag() -> None:
    k = KalmanState.create((0.0, 0.0, 1.0), (0.2, 0.0, 0.0))
    params = KalmanParams()
    plain = predict(k, 0.1, params)
    driven = predict(k, 0.1, params, accel_m_s2=(1.0, -0.5), drag_per_s=0.5)
    # Constant velocity without a control input.
    assert plain.x[0] == pytest.approx(0.02) and plain.x[3] == pytest.approx(0.2)
    # dv = a dt - drag v dt; dx = v dt + a dt^2 / 2 - drag v dt^2 / 2.
    assert driven.x[3] == pytest.approx(0.2 + 0.1 - 0.5 * 0.2 * 0.1)
    assert driven.x[4] == pytest.approx(-0.05)
    assert driven.x[0] == pytest.approx(0.02 + 0.005 - 0.5 * 0.5 * 0.2 * 0.01)


def test_attitude_model_filters_flow_noise_without_lag() -> None:
    flight = _flight(8.0, noise_m_s=0.06)
    plain = _velocity_rms(replace(MODEL, attitude_model=False), flight)
    modelled = _velocity_rms(MODEL, flight)
    # The constant-velocity filter follows the noisy flow (or lags the swings); the
    # model knows the swings from the tilt and averages the noise.
    assert modelled < 0.5 * plain
    assert modelled < 0.02


def test_acceleration_bias_fit_recovers_a_known_bias() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 4.0, 1 / 15)
    accel = 0.3 * np.sin(2.0 * np.pi * t / 1.5)
    v, vs = 0.05, []
    for i in range(len(t)):
        vs.append(v)
        if i + 1 < len(t):
            v += (accel[i] + 0.12 - DRAG * v) * (t[i + 1] - t[i])
    samples = tuple(
        (float(ti), float(vi + 0.01 * rng.standard_normal() + 0.02), 0.0, float(ai), 0.0)
        for ti, vi, ai in zip(t, vs, accel, strict=True)
    )
    fitted = acceleration_bias(samples, DRAG, min_span_s=2.0)
    assert fitted is not None
    assert fitted[0] == pytest.approx(0.12, abs=0.02)  # the flow's own 2 cm/s goes into v0
    assert fitted[1] == pytest.approx(0.0, abs=0.02)
    assert 0.0 < fitted[2] < 0.01  # 1 cm/s of flow noise over 4 s: a few mm/s^2
    assert acceleration_bias(samples[:20], DRAG, min_span_s=2.0) is None  # too short
    gap = samples[:10] + tuple((s[0] + 1.0, *s[1:]) for s in samples[10:])
    assert acceleration_bias(gap, DRAG, min_span_s=2.0) is None  # a hole in the navdata


def test_attitude_offset_is_learned_and_cancelled() -> None:
    offset = 0.01  # theta reads 10 mrad nose-up of the truth: the model sees a brake
    flight = _flight(10.0, noise_m_s=0.03, offset_rad=offset)
    unlearned = replace(MODEL, attitude_bias_window_s=0.0)
    est = initial_estimator(0.0, (0.0, 0.0, 1.0), params=MODEL)
    for reading, _ in flight:
        est = fuse_navdata(est, reading, MODEL)
    forward, right = est.accel_bias_m_s2
    assert forward == pytest.approx(G * math.tan(offset), abs=0.02)
    assert right == pytest.approx(0.0, abs=0.02)
    assert _velocity_rms(MODEL, flight) < 0.7 * _velocity_rms(unlearned, flight)
