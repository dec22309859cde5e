"""The video latency fit: vision displacements against the integrated navdata velocity."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ardrone_autoland.estimation import latency as lat

P = lat.LatencyParams()


def _flight(
    latency_s: float, yaw_offset_rad: float = 0.0, speed: float = 0.3, flow_noise_m_s: float = 0.02
) -> lat.LatencySamples:
    """Navdata at 15 Hz (compass frame) and fixes at 30 fps received latency_s late."""
    rng = np.random.default_rng(1)
    samples = lat.LatencySamples()

    def velocity(t: float) -> tuple[float, float]:  # marker frame
        return speed * math.sin(2.0 * t), speed * math.cos(1.3 * t)

    def position(t: float) -> tuple[float, float]:
        return -speed / 2.0 * math.cos(2.0 * t), speed / 1.3 * math.sin(1.3 * t)

    c, s = math.cos(-yaw_offset_rad), math.sin(-yaw_offset_rad)
    for k in range(60):
        t = k / 15.0
        vx, vy = velocity(t)
        # What navdata says in the compass frame: the marker frame turned back by the offset.
        cvx, cvy = c * vx - s * vy, s * vx + c * vy
        noise = rng.normal(0.0, flow_noise_m_s, 2)
        samples = lat.add_velocity(samples, t, cvx + noise[0], cvy + noise[1], P)
    for k in range(1, 115):
        t = k / 30.0
        x, y = position(t)
        noise = rng.normal(0.0, 0.001, 2)
        samples = lat.add_fix(samples, t + latency_s, x + noise[0], y + noise[1], P)
    return samples


@pytest.mark.parametrize("latency_s", [0.0, 0.1, 0.25])
def test_the_fit_finds_the_latency(latency_s: float) -> None:
    estimate = lat.estimate_latency(_flight(latency_s), P)
    assert estimate is not None
    assert estimate.latency_s == pytest.approx(latency_s, abs=0.011)
    assert estimate.pairs >= P.min_pairs


def test_the_yaw_offset_turns_the_navdata_into_the_marker_frame() -> None:
    samples = _flight(0.15, yaw_offset_rad=1.2)
    right = lat.estimate_latency(samples, P, yaw_offset_rad=1.2)
    assert right is not None and right.latency_s == pytest.approx(0.15, abs=0.011)
    wrong = lat.estimate_latency(samples, P, yaw_offset_rad=0.0)
    assert wrong is None or abs(wrong.latency_s - 0.15) > 0.011


def test_no_motion_no_estimate() -> None:
    assert lat.estimate_latency(_flight(0.1, speed=0.0), P) is None
    assert lat.estimate_latency(lat.LatencySamples(), P) is None


def test_a_slow_flight_on_noisy_flow_is_measured() -> None:
    # 5 cm/s of swing on 6 cm/s of flow noise: the cost is flat, its rise 30 ms from the
    # minimum below min_contrast; 60 ms away (the default) it is four times larger.
    samples = _flight(0.25, speed=0.05, flow_noise_m_s=0.06)
    assert lat.estimate_latency(samples, replace(P, resolution_s=0.03)) is None
    estimate = lat.estimate_latency(samples, P)
    assert estimate is not None and estimate.latency_s == pytest.approx(0.25, abs=0.025)
