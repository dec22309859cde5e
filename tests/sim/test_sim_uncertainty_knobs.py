"""The simulator's knobs for what a real AR.Drone 2.0 may do and we could not measure:
each changes what the fake drone produces, and its default changes nothing."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from ardrone_autoland.sim import dynamics, sensors
from ardrone_autoland.sim.camera_model import native_resolution, sensor_view
from ardrone_autoland.sim.dynamics import ActuatorCommand, DynamicsParams, SimState
from ardrone_autoland.sim.faults import VideoFaults
from ardrone_autoland.sim.latency import LatencyVariation, LatencyWander, wander_step
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.sensors import SensorParams, SensorState


class _Stats:
    video_frames_stalled = video_disconnects = video_bytes_corrupted = 0


def _image() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (360, 640), dtype=np.uint8)


def test_native_resolution_blurs_detail_and_keeps_the_size() -> None:
    image = _image()
    qvga = native_resolution(image, (320, 240))
    assert qvga.shape == image.shape
    # Pixel-to-pixel detail is lost: neighbouring pixels differ much less.
    assert (
        np.abs(np.diff(qvga.astype(int), axis=1)).mean()
        < 0.6 * np.abs(np.diff(image.astype(int), axis=1)).mean()
    )
    # The geometry is kept: the mean brightness of each quadrant stays.
    assert abs(float(qvga[:180, :320].mean()) - float(image[:180, :320].mean())) < 2.0


def test_the_default_camera_is_the_stream() -> None:
    image = _image()
    assert sensor_view(image, Scenario(), True) is image
    assert (
        sensor_view(image, Scenario(camera_native_width_px=320, camera_native_height_px=240), False)
        is image
    )
    with pytest.raises(ValueError, match="both"):
        Scenario(camera_native_width_px=320)


def test_latency_wander_moves_only_when_asked() -> None:
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    assert wander_step(LatencyWander(), LatencyVariation(), 0.1, rng) == LatencyWander()
    assert rng.bit_generator.state == state  # nothing drawn
    variation = LatencyVariation(walk_std_s=0.02, step_s=0.1, step_rate_hz=1.0)
    w, seen = LatencyWander(), set()
    for _ in range(200):
        w = wander_step(w, variation, 0.05, rng)
        seen.add(round(w.walk_s + w.step_s, 4))
        assert abs(w.walk_s) <= 0.06 + 1e-12 and 0.0 <= w.step_s <= 0.1
    assert len(seen) > 50


def _delays(scenario: Scenario, frames: int = 100) -> list[float]:
    faults = VideoFaults(scenario, scenario.rng("video"), _Stats())
    out = []
    for i in range(frames):
        faults.next_frame(i / 30)
        out.append(faults.delay_s())
    return out


def test_video_latency_varies_within_a_flight() -> None:
    assert set(_delays(Scenario(video_latency_s=0.1))) == {0.1}
    varied = _delays(Scenario(video_latency_s=0.1, video_latency_walk_std_s=0.02))
    assert len(set(varied)) > 50 and min(varied) >= 0.0
    stepped = _delays(Scenario(video_latency_s=0.1, video_latency_step_s=0.1), 900)  # 30 s
    assert min(stepped) >= 0.1 and max(stepped) > 0.1


def _first_response_s(params: DynamicsParams, seed: int) -> list[float]:
    """When each of several pitch commands starts to tilt the drone (latency FIFO)."""
    rng = np.random.default_rng(seed)
    state = SimState.hovering((0.0, 0.0, 1.0), 0.0)
    times = []
    for k in range(6):
        cmd = ActuatorCommand(pitch=0.5 if k % 2 == 0 else -0.5, progressive=True, fly=True)
        start = state.time_s
        for _ in range(400):
            state = dynamics.step(state, cmd, 0.005, params, rng)
            if state.active == cmd:
                times.append(round(state.time_s - start, 3))
                break
    return times


def test_command_latency_varies_within_a_flight() -> None:
    assert set(_first_response_s(DynamicsParams(), 0)) == {0.1}
    walk = _first_response_s(DynamicsParams(command_latency_walk_std_s=0.03), 0)
    assert len(set(walk)) > 2


def _climb_m(params: DynamicsParams, battery_pct: float) -> float:
    rng = np.random.default_rng(0)
    state = SimState.hovering((0.0, 0.0, 1.0), 0.0, battery_pct=battery_pct)
    cmd = ActuatorCommand(gaz=1.0, pitch=0.0, progressive=True, fly=True)
    for _ in range(200):
        state = dynamics.step(state, cmd, 0.005, params, rng)
    return state.position_m[2] - 1.0


def test_battery_sag_slows_the_climb_and_trims_the_pitch() -> None:
    sag = DynamicsParams(battery_thrust_sag=0.3, trim_error_std_rad=0.0)
    assert _climb_m(sag, 20.0) < 0.85 * _climb_m(sag, 100.0)
    assert _climb_m(DynamicsParams(), 20.0) == _climb_m(DynamicsParams(), 100.0)
    rng = np.random.default_rng(0)
    trim = DynamicsParams(battery_trim_sag_rad=0.05, trim_error_std_rad=0.0)
    state = SimState.hovering((0.0, 0.0, 1.0), 0.0, battery_pct=10.0)
    for _ in range(100):
        state = dynamics.step(state, ActuatorCommand(progressive=True, fly=True), 0.005, trim, rng)
    assert state.theta_rad > 0.03


def _tilted(**kw: Any) -> SimState:
    base = SimState.hovering((0.0, 0.0, 1.0), 0.0)
    return dataclasses.replace(base, velocity_m_s=(0.0, 0.5, -0.3), **kw)


def _read(state: SimState, params: SensorParams, seed: int = 0) -> sensors.SensorReading:
    return sensors.measure(state, SensorState(), params, np.random.default_rng(seed))[0]


def test_velocity_frame_body_differs_from_heading_only_when_tilted() -> None:
    quiet = SensorParams(flow_noise_m_s=0.0, flow_bias_std_m_s=0.0)
    body = dataclasses.replace(quiet, velocity_frame="body")
    level = _tilted()
    assert _read(level, body).vx_m_s == pytest.approx(_read(level, quiet).vx_m_s)
    tilted = _tilted(theta_rad=0.2)
    # Nose up 0.2 rad while descending at 0.3 m/s: body x sees -sin(0.2)*0.3 of it.
    assert _read(tilted, quiet).vx_m_s == pytest.approx(0.5)
    expected = np.cos(0.2) * 0.5 - np.sin(0.2) * 0.3
    assert _read(tilted, body).vx_m_s == pytest.approx(expected)
    with pytest.raises(ValueError, match="velocity_frame"):
        SensorParams(velocity_frame="world")


def test_velocity_scale_error() -> None:
    quiet = SensorParams(flow_noise_m_s=0.0, flow_bias_std_m_s=0.0)
    state = _tilted()
    scaled = _read(state, dataclasses.replace(quiet, velocity_scale=0.9)).vx_m_s
    assert scaled == pytest.approx(0.9 * _read(state, quiet).vx_m_s)


def test_sonar_dropouts_repeat_the_last_reading_and_outliers_jump() -> None:
    state = _tilted()
    drop = SensorParams(sonar_dropout_prob=1.0)
    reading, _ = sensors.measure(
        state, SensorState(last_altitude_m=0.77), drop, np.random.default_rng(0)
    )
    assert reading.altitude_m == 0.77
    outliers = SensorParams(sonar_outlier_prob=1.0, sonar_noise_m=0.0)
    values = {round(_read(state, outliers, seed).altitude_m, 3) for seed in range(20)}
    assert len(values) > 10 and all(0.2 <= v <= 6.0 for v in values)
    assert _read(state, SensorParams(sonar_noise_m=0.0)).altitude_m == 1.0


# The defaults change nothing: tests/bench/test_bench_issue12.py flies a bench trial with
# every new knob at its default and compares it with one stored before they existed.


def _forward_readings(
    params: SensorParams, rate_hz: float, step_at_s: float = 1.0
) -> list[tuple[float, float]]:
    """(time, navdata vx) at ``rate_hz`` while the forward speed steps 0 -> 1 m/s."""
    rng = np.random.default_rng(0)
    sensor_state = SensorState()
    base = SimState.hovering((0.0, 0.0, 1.0), 0.0)  # yaw 0: forward is world +y
    out = []
    for k in range(round(2.0 * rate_hz)):
        t = k / rate_hz
        speed = 1.0 if t >= step_at_s else 0.0
        state = dataclasses.replace(base, time_s=t, velocity_m_s=(0.0, speed, 0.0))
        reading, sensor_state = sensors.measure(state, sensor_state, params, rng)
        out.append((t, reading.vx_m_s))
    return out


@pytest.mark.parametrize("rate_hz", [200.0, 15.0])
def test_velocity_lag_delays_a_step_by_its_time_constant(rate_hz: float) -> None:
    quiet = SensorParams(flow_noise_m_s=0.0, flow_bias_std_m_s=0.0)
    lagged = dataclasses.replace(quiet, velocity_lag_s=0.2)
    now = _forward_readings(quiet, rate_hz)
    assert min(t for t, v in now if v >= 0.999) == pytest.approx(1.0, abs=1.0 / rate_hz)
    # A first-order lag reaches 1 - 1/e of a step one time constant after it.
    readings = _forward_readings(lagged, rate_hz)
    crossed = min(t for t, v in readings if v >= 1.0 - math.exp(-1.0))
    assert crossed - 1.0 == pytest.approx(0.2, abs=1.0 / rate_hz + 1e-9)
    assert readings[-1][1] == pytest.approx(1.0, abs=0.01)  # 1 s = 5 time constants


def test_velocity_lag_delays_the_velocity_not_the_noise() -> None:
    # Constant speed: the lag has nothing to delay, and the same draws give the same noise.
    noisy = SensorParams()
    lagged = dataclasses.replace(noisy, velocity_lag_s=0.3)
    plain = [v for _, v in _forward_readings(noisy, 15.0, step_at_s=0.0)]
    assert [v for _, v in _forward_readings(lagged, 15.0, step_at_s=0.0)] == plain
    assert np.std(plain) > 0.01
    with pytest.raises(ValueError, match="velocity_lag_s"):
        SensorParams(velocity_lag_s=-0.1)
