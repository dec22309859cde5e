"""Sensor models: noise and bias statistics, ranges, frames and the psi convention."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ardrone_autoland.geometry import yaw_from_psi
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.dynamics import SimState
from ardrone_autoland.sim.sensors import (
    SensorParams,
    SensorReading,
    SensorState,
    measure,
)


def readings(
    state: SimState, params: SensorParams, n: int, dt_s: float = 0.005, seed: int = 0
) -> list[SensorReading]:
    rng = np.random.default_rng(seed)
    sensor_state = SensorState()
    out = []
    for i in range(n):
        s = dataclasses.replace(state, time_s=state.time_s + i * dt_s)
        reading, sensor_state = measure(s, sensor_state, params, rng)
        out.append(reading)
    return out


def flying_at(
    z: float, *, yaw: float = 0.0, velocity: tuple[float, float, float] = (0, 0, 0)
) -> SimState:
    return dataclasses.replace(
        SimState.hovering((0.0, 0.0, z), yaw),
        velocity_m_s=(float(velocity[0]), float(velocity[1]), float(velocity[2])),
    )


def test_sonar_noise_statistics() -> None:
    params = SensorParams()
    alts = np.array([r.altitude_m for r in readings(flying_at(1.2), params, 4000)])
    assert np.mean(alts) == pytest.approx(1.2, abs=0.002)
    assert np.std(alts) == pytest.approx(params.sonar_noise_m, rel=0.1)


def test_sonar_range_limits_and_landed_zero() -> None:
    params = SensorParams()
    low = [r.altitude_m for r in readings(flying_at(0.05), params, 200)]
    assert min(low) == params.sonar_min_m and max(low) < params.sonar_min_m + 0.001
    high = [r.altitude_m for r in readings(flying_at(8.0), params, 200)]
    assert max(high) == params.sonar_max_m
    landed = readings(SimState.initial(), params, 50)
    assert all(r.altitude_m == 0.0 for r in landed)
    assert all(r.vx_m_s == 0.0 and r.vy_m_s == 0.0 for r in landed)
    assert all(r.ctrl_state is CtrlState.LANDED and not r.flying for r in landed)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.5])
def test_optical_flow_reports_heading_frame_velocities(yaw: float) -> None:
    params = dataclasses.replace(SensorParams(), flow_bias_std_m_s=0.0)
    # Flying 1 m/s forward at this yaw: forward in world is (-sin, cos).
    v = (-math.sin(yaw), math.cos(yaw), 0.2)
    rs = readings(flying_at(1.0, yaw=yaw, velocity=v), params, 3000)
    vx = np.array([r.vx_m_s for r in rs])
    vy = np.array([r.vy_m_s for r in rs])
    vz = np.array([r.vz_m_s for r in rs])
    assert np.mean(vx) == pytest.approx(1.0, abs=0.003)
    assert np.mean(vy) == pytest.approx(0.0, abs=0.003)
    assert np.mean(vz) == pytest.approx(-0.2, abs=0.003)  # body z points down
    assert np.std(vx) == pytest.approx(params.flow_noise_m_s, rel=0.1)


def test_optical_flow_bias_is_a_slow_bounded_random_walk() -> None:
    params = dataclasses.replace(SensorParams(), flow_noise_m_s=0.0, flow_bias_time_constant_s=2.0)
    # 50 s (25 correlation times) at 200 Hz, five seeds.
    stds, lag1 = [], []
    for seed in range(5):
        rs = readings(flying_at(1.0), params, 10000, seed=seed)
        bias = np.array([r.vx_m_s for r in rs])
        assert np.max(np.abs(bias)) <= params.flow_bias_max_m_s
        stds.append(np.std(bias))
        # Slow: samples 0.2 s apart are strongly correlated (exp(-0.1) = 0.9).
        lag1.append(np.corrcoef(bias[:-40], bias[40:])[0, 1])
    assert 0.3 * params.flow_bias_std_m_s < np.median(stds) < 2.0 * params.flow_bias_std_m_s
    assert np.median(lag1) > 0.85


def test_bias_does_not_depend_on_the_sampling_rate() -> None:
    params = dataclasses.replace(SensorParams(), flow_noise_m_s=0.0, flow_bias_time_constant_s=0.5)
    # Same 50 s, sampled at 200 Hz or at 15 Hz: same stationary spread.
    fast = [
        np.std([r.vx_m_s for r in readings(flying_at(1.0), params, 10000, 0.005, s)])
        for s in range(3)
    ]
    slow = [
        np.std([r.vx_m_s for r in readings(flying_at(1.0), params, 750, 1 / 15, s)])
        for s in range(3)
    ]
    assert np.mean(slow) == pytest.approx(np.mean(fast), rel=0.3)


def test_attitude_noise_and_psi_convention() -> None:
    params = dataclasses.replace(SensorParams(), psi_offset_rad=0.4)
    state = dataclasses.replace(flying_at(1.0, yaw=1.0), theta_rad=0.1, phi_rad=-0.05)
    rs = readings(state, params, 3000)
    theta = np.array([r.theta_rad for r in rs])
    psi = np.array([r.psi_rad for r in rs])
    assert np.mean(theta) == pytest.approx(0.1, abs=0.0005)
    assert np.std(theta) == pytest.approx(params.attitude_noise_rad, rel=0.1)
    assert np.mean([r.phi_rad for r in rs]) == pytest.approx(-0.05, abs=0.0005)
    # psi = -yaw + offset, so the client's yaw_from_psi gets the world yaw back.
    assert np.mean(psi) == pytest.approx(-1.0 + 0.4, abs=0.001)
    assert yaw_from_psi(float(np.mean(psi)), 0.4) == pytest.approx(1.0, abs=0.001)


def test_battery_is_an_integer_percentage() -> None:
    state = dataclasses.replace(flying_at(1.0), battery_pct=57.9)
    (r,) = readings(state, SensorParams(), 1)
    assert r.battery_pct == 57 and isinstance(r.battery_pct, int)


def test_measure_is_pure_and_deterministic() -> None:
    state = flying_at(1.0, velocity=(0.3, 0.1, 0.0))
    a = readings(state, SensorParams(), 100, seed=7)
    b = readings(state, SensorParams(), 100, seed=7)
    assert a == b


def test_attitude_offset_shifts_the_reported_tilt_not_the_rest() -> None:
    quiet = SensorParams(attitude_noise_rad=0.0)
    state = dataclasses.replace(flying_at(1.0), theta_rad=0.02, phi_rad=-0.01)
    base = readings(state, quiet, 5)
    fixed = readings(state, dataclasses.replace(quiet, attitude_offset_rad=(0.004, -0.002)), 5)
    assert all(r.theta_rad == pytest.approx(0.024) for r in fixed)
    assert all(r.phi_rad == pytest.approx(-0.012) for r in fixed)
    assert [r.vx_m_s for r in fixed] == [r.vx_m_s for r in base]


def test_attitude_offset_draw_is_per_flight() -> None:
    quiet = SensorParams(attitude_noise_rad=0.0)
    drawn = dataclasses.replace(quiet, attitude_offset_std_rad=0.01)
    state = flying_at(1.0)
    a = readings(state, drawn, 20, seed=1)
    b = readings(state, drawn, 20, seed=2)
    # One draw per flight: constant over it, different between flights.
    assert len({r.theta_rad for r in a}) == 1 and len({r.phi_rad for r in a}) == 1
    assert a[0].theta_rad != b[0].theta_rad and 0.0 < abs(a[0].theta_rad) < 0.05
    with pytest.raises(ValueError, match="attitude_offset_std_rad"):
        SensorParams(attitude_offset_std_rad=-0.1)
