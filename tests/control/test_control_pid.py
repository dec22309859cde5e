"""PID: derivative on the measurement (no setpoint kick), anti-windup, limits."""

from __future__ import annotations

import math

import pytest

from ardrone_autoland.control import ALTITUDE_PID, YAW_PID, PidConfig, PidState, pid_update


def test_papers_gains_are_the_defaults() -> None:
    assert (YAW_PID.kp, YAW_PID.ki, YAW_PID.kd) == (0.5, 0.001, 0.001)
    assert (ALTITUDE_PID.kp, ALTITUDE_PID.ki, ALTITUDE_PID.kd) == (0.5, 0.01, 0.001)


def test_proportional_integral_by_hand() -> None:
    cfg = PidConfig(kp=2.0, ki=0.5, kd=0.0, output_limit=10.0, integral_limit=10.0)
    u, s = pid_update(PidState(), 1.0, 0.0, 0.0, cfg)
    assert u == pytest.approx(2.0)  # no dt yet: no integral
    u, s = pid_update(s, 1.0, 0.0, 0.1, cfg)
    assert u == pytest.approx(2.0 + 0.5 * 0.1)
    assert s.integral == pytest.approx(0.1)


def test_no_derivative_kick_on_setpoint_step() -> None:
    cfg = PidConfig(kp=1.0, ki=0.0, kd=5.0, output_limit=100.0)
    s = PidState()
    u = 0.0
    for i in range(10):
        u, s = pid_update(s, 0.0, 0.2, i * 0.01, cfg)
    before = u
    u, s = pid_update(s, 1.0, 0.2, 0.10, cfg)  # the setpoint jumps by 1
    # Only the proportional term moves: exactly kp * 1, no kd / dt spike.
    assert u - before == pytest.approx(1.0)
    # An error-derivative PID would have jumped by kd * 1 / 0.01 = 500.


def test_derivative_opposes_measurement_motion() -> None:
    cfg = PidConfig(kp=0.0, kd=2.0, output_limit=100.0)
    _, s = pid_update(PidState(), 0.0, 0.0, 0.0, cfg)
    u, s = pid_update(s, 0.0, 0.1, 0.1, cfg)  # measurement rising at 1 /s
    assert u == pytest.approx(-2.0)
    u, _ = pid_update(s, 0.0, 0.1, 0.2, cfg, measurement_rate=-0.5)
    assert u == pytest.approx(1.0)  # the given rate wins over the finite difference


def test_anti_windup_clamp_and_saturation() -> None:
    cfg = PidConfig(kp=1.0, ki=1.0, output_limit=1.5, integral_limit=0.5)
    s = PidState()
    # A large error held for 10 s: saturated from the start, the integral must not grow.
    for i in range(1000):
        u, s = pid_update(s, 5.0, 0.0, i * 0.01, cfg)
        assert abs(u) <= 1.5
    assert s.integral == pytest.approx(0.0)
    # Small error: integrates, but never beyond the clamp.
    cfg2 = PidConfig(kp=0.1, ki=1.0, output_limit=10.0, integral_limit=0.5)
    s = PidState()
    for i in range(1000):
        u, s = pid_update(s, 1.0, 0.0, i * 0.01, cfg2)
    assert s.integral == pytest.approx(0.5)
    # Once the error reverses, the output recovers at once (nothing wound up).
    u, s = pid_update(s, -1.0, 0.0, 10.01, cfg2)
    assert u == pytest.approx(-0.1 + (0.5 - 1.0 * 0.02), abs=1e-9)  # dt = 10.01 - 9.99


def test_angle_mode_wraps() -> None:
    cfg = PidConfig(kp=1.0, angle=True, output_limit=10.0)
    u, _ = pid_update(PidState(), math.pi - 0.1, -math.pi + 0.1, 0.0, cfg)
    assert u == pytest.approx(-0.2)


def test_non_finite_input_gives_zero() -> None:
    u, s = pid_update(PidState(), math.nan, 0.0, 0.0, PidConfig(kp=1.0))
    assert u == 0.0 and s == PidState()
