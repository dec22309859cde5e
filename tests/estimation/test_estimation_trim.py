"""The trim error fitted from the velocity response to our commands (estimation/trim.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ardrone_autoland.estimation.trim import (
    GRAVITY_M_S2,
    TrimEstimate,
    TrimParams,
    add_velocity,
    estimate_trim,
)

LATENCY_S = 0.2
TAU_S = 0.12
GAIN = 0.21


Commands = tuple[tuple[float, float, float, float], ...]
Velocities = tuple[tuple[float, float, float], ...]


def _fly(
    trim_rad: tuple[float, float],
    drag: float = 0.7,
    seconds: float = 6.0,
    hover_every_s: float | None = None,
    noise: float = 0.03,
    seed: int = 1,
) -> tuple[Commands, Velocities]:
    """A drone of the fit's model under varying progressive commands, with noisy readings
    at 15 Hz: (commands, velocities)."""
    rng = np.random.default_rng(seed)
    dt = 0.005
    commands: list[tuple[float, float, float, float]] = []
    velocities: list[tuple[float, float, float]] = []
    v = np.zeros(2)
    tilt = np.zeros(2)
    sent: list[tuple[float, float, float, bool]] = []  # (time, forward, right, progressive)
    for i in range(int(seconds / dt)):
        t = i * dt
        if i % 10 == 0:  # a command every 50 ms: a slow weave on both axes
            roll = 0.08 * math.sin(1.3 * t) - 0.02
            pitch = 0.06 * math.cos(0.9 * t)
            hover = hover_every_s is not None and (t % hover_every_s) > 0.7 * hover_every_s
            on = 0.0 if hover else 1.0
            commands.append((t, on * roll, on * pitch, on))
            sent.append((t, -pitch, roll, not hover))
        acting = [c for c in sent if c[0] <= t - LATENCY_S]
        if acting and acting[-1][3]:
            target = np.array(acting[-1][1:3]) * GAIN + np.array(trim_rad)
        else:  # the firmware's hover hold
            target = -3.2 * v / GRAVITY_M_S2
        tilt += (target - tilt) * (1 - math.exp(-dt / TAU_S))
        v += (GRAVITY_M_S2 * tilt - drag * v) * dt
        if i % 13 == 0:
            fwd, right = v + noise * rng.standard_normal(2)
            velocities.append((t, float(fwd), float(right)))
    return tuple(commands), tuple(velocities)


DEFAULT = TrimParams()


def _fit(
    commands: Commands, velocities: Velocities, params: TrimParams = DEFAULT
) -> TrimEstimate | None:
    return estimate_trim(commands, velocities, LATENCY_S, TAU_S, GAIN, params)


@pytest.mark.parametrize("trim", [(0.008, -0.004), (-0.012, 0.0), (0.0, 0.006)])
def test_recovers_the_trim_and_the_drag(trim: tuple[float, float]) -> None:
    est = _fit(*_fly(trim))
    assert est is not None
    assert est.tilt_rad[0] == pytest.approx(trim[0], abs=0.0015)
    assert est.tilt_rad[1] == pytest.approx(trim[1], abs=0.0015)
    assert est.drag_per_s == pytest.approx(0.7, abs=0.25)
    assert est.clean_s > 5.0


def test_hovers_are_left_out() -> None:
    # Every 1.5 s the last 30 % is a hover: the firmware flies its own attitude there,
    # which the model does not have. The fit still finds the trim from the rest (noise
    # free: short stretches leave the noise little to average, +-2.5 mrad at 3 cm/s).
    est = _fit(*_fly((0.01, -0.006), seconds=8.0, hover_every_s=1.5, noise=0.0))
    assert est is not None
    assert est.tilt_rad == pytest.approx((0.01, -0.006), abs=0.0005)
    assert est.clean_s < 0.7 * 8.0


def test_needs_enough_progressive_flight() -> None:
    commands, velocities = _fly((0.01, 0.0), seconds=2.0)
    assert _fit(commands, velocities) is None
    assert _fit(commands, velocities, TrimParams(min_clean_s=1.0, max_std_rad=1.0)) is not None


def test_a_fit_unsure_of_itself_is_not_given() -> None:
    # Noisy readings over short stretches: the fit's standard error is above 2 mrad.
    flight = _fly((0.01, -0.006), seconds=8.0, hover_every_s=1.5, noise=0.06)
    assert _fit(*flight) is None
    loose = _fit(*flight, TrimParams(max_std_rad=1.0))
    assert loose is not None
    assert max(loose.std_rad) > 0.002


def test_refuses_what_is_not_a_trim_error() -> None:
    # 0.08 rad (4.6 deg) of unexplained tilt is a wind or a broken model, not a trim.
    assert _fit(*_fly((0.08, 0.0))) is None
    assert _fit(*_fly((0.08, 0.0)), TrimParams(max_trim_rad=0.1)) is not None


def test_add_velocity_keeps_the_window() -> None:
    samples: tuple[tuple[float, float, float], ...] = ()
    for i in range(200):
        samples = add_velocity(samples, 0.1 * i, 0.0, 0.0, TrimParams(window_s=6.0))
    assert samples[-1][0] - samples[0][0] <= 6.0
    assert len(samples) >= 60
