"""The drone's response to our commands, fitted from the navdata attitude that follows."""

from __future__ import annotations

import numpy as np
import pytest

from ardrone_autoland.estimation import response as r

P = r.ResponseParams()


def _flight(
    latency_s: float,
    tau_s: float = 0.12,
    gain_rad: float | tuple[float, float] = 0.21,
    seconds: float = 5.0,
    change_prob: float = 0.15,
    hover_from_s: float | None = None,
) -> r.ResponseSamples:
    """Commands every 30 ms (random steps), attitude = delayed first-order lag + trim +
    noise, navdata at 15 Hz; from ``hover_from_s`` on, hover commands (which also arrive
    ``latency_s`` later), under which the firmware flies an unrelated attitude."""
    rng = np.random.default_rng(3)
    s = r.ResponseSamples()
    dt, t = 0.005, 0.0
    cmd = (0.0, 0.0)
    sent: list[tuple[float, tuple[float, float]]] = []
    att = np.zeros(2)
    next_cmd = next_nav = 0.0
    while t < seconds:
        hover = hover_from_s is not None and t >= hover_from_s
        if t >= next_cmd:
            if rng.random() < change_prob:
                cmd = (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1))
            s = r.add_command(s, t, *((0.0, 0.0) if hover else cmd), not hover, P)
            sent.append((t, (0.0, 0.0) if hover else cmd))
            next_cmd += 0.03
        acting = (0.0, 0.0)
        for ts, c in sent:
            if ts <= t - latency_s:
                acting = c
        hovering = hover_from_s is not None and t - latency_s >= hover_from_s
        wobble = 0.05 * np.sin(np.array([9.0, 11.0]) * t)  # the firmware's own braking
        target = wobble if hovering else np.array(acting) * np.asarray(gain_rad) + 0.004
        att += (target - att) * dt / tau_s
        if t >= next_nav:
            noisy = att + rng.normal(0.0, 0.002, 2)
            s = r.add_attitude(s, t, float(noisy[0]), float(noisy[1]), P)
            next_nav += 1 / 15
        t += dt
    return s


@pytest.mark.parametrize("latency_s", [0.1, 0.2, 0.3, 0.45])
def test_fits_the_command_latency(latency_s: float) -> None:
    e = r.estimate_response(_flight(latency_s), P)
    assert e is not None
    # L and tau trade off a little on their grids: the sum is what the loop sees.
    assert e.latency_s + e.time_constant_s == pytest.approx(latency_s + 0.12, abs=0.04)
    assert e.latency_s == pytest.approx(latency_s, abs=0.04)
    assert abs(e.gain_rad[0]) == pytest.approx(0.21, rel=0.1)


def test_axes_that_disagree_are_not_a_drone() -> None:
    # Roll and pitch share euler_angle_max: a pitch gain at a third of the roll's is a
    # fit to noise, and a controller trusting it would divide by it.
    assert r.estimate_response(_flight(0.2, gain_rad=(0.21, 0.07)), P) is None
    assert r.estimate_response(_flight(0.2, gain_rad=(0.21, 0.18)), P) is not None


def test_steady_commands_tell_nothing() -> None:
    assert r.estimate_response(_flight(0.3, change_prob=0.0), P) is None
    assert r.estimate_response(r.ResponseSamples(), P) is None


def test_hover_samples_are_left_out() -> None:
    # The last 2 s in hover (the firmware flies its own attitude) do not move the fit.
    e = r.estimate_response(_flight(0.25, seconds=6.0, hover_from_s=4.0), P)
    assert e is not None
    assert e.latency_s == pytest.approx(0.25, abs=0.04)
    # The window holds 5 s of 15 Hz attitudes (75); about 3.3 s of them (50) followed
    # progressive commands.
    assert e.samples <= 3.5 * 15


def test_only_the_window_is_kept() -> None:
    s = _flight(0.1, seconds=12.0)
    assert s.attitudes[-1][0] - s.attitudes[0][0] <= P.window_s
    assert s.commands[-1][0] - s.commands[0][0] <= P.window_s + P.max_latency_s + 1.0
