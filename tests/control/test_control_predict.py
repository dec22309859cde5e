"""The prediction over the command delay (control/predict.py) and its use by the hold."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ardrone_autoland.control import ControllerConfig, ControllerState, Observation, Phase, step
from ardrone_autoland.control.predict import SentCommand, predict_ahead
from ardrone_autoland.control.robust import GRAVITY_M_S2
from ardrone_autoland.control.types import LoopResponse
from ardrone_autoland.estimation.fusion import Estimate

SLOW = LoopResponse(latency_s=0.3, time_constant_s=0.1, tilt_gain_rad=0.21)
K = GRAVITY_M_S2 * 0.21  # m/s^2 per PCMD unit


Vec2 = tuple[float, float]


def _predict(
    sent: list[SentCommand],
    response: LoopResponse = SLOW,
    position: Vec2 = (0.0, 0.0),
    velocity: Vec2 = (0.0, 0.0),
    drag: float = 0.5,
) -> tuple[Vec2, Vec2]:
    return predict_ahead(
        position,
        velocity,
        10.0,
        tuple(sent),
        response,
        extra_delay_s=0.0,
        drag_per_s=drag,
        hover_gain_per_s=3.2,
    )


def _steady(tilt: Vec2, until_s: float = 10.0) -> list[SentCommand]:
    """The same command sent every 20 ms for 2 s up to ``until_s``."""
    return [SentCommand(until_s - 2.0 + 0.02 * i, tilt) for i in range(101)]


def test_coasting_follows_the_drag() -> None:
    # Nothing but level commands: the drone coasts and the drag slows it.
    (x, _), (vx, vy) = _predict(_steady((0.0, 0.0)), velocity=(0.2, 0.0), drag=0.5)
    assert vx == pytest.approx(0.2 * math.exp(-0.5 * 0.3), rel=1e-3)
    assert x == pytest.approx(0.2 * (1 - math.exp(-0.5 * 0.3)) / 0.5, rel=1e-3)
    assert vy == 0.0


def test_a_command_already_acting_accelerates_the_drone() -> None:
    # A tilt held for 2 s is fully acting: over the 0.3 s delay, accel = K * u.
    (x, _), (vx, vy) = _predict(_steady((0.1, -0.05)), drag=0.0)
    assert vx == pytest.approx(K * 0.1 * 0.3, rel=1e-3)
    assert vy == pytest.approx(-K * 0.05 * 0.3, rel=1e-3)
    assert x == pytest.approx(0.5 * K * 0.1 * 0.3**2, rel=1e-2)


def test_a_command_sent_now_has_not_acted_yet() -> None:
    # Level until now, then a big tilt: it acts only after the delay, so it changes nothing.
    sent = [*_steady((0.0, 0.0), until_s=9.99), SentCommand(10.0, (0.3, 0.3))]
    assert _predict(sent, drag=0.0) == ((0.0, 0.0), (0.0, 0.0))


def test_a_command_in_flight_acts_through_the_attitude_lag() -> None:
    # Sent 0.2 s ago: it acts for the last 0.2 s of the 0.3 s horizon, through a 0.1 s lag.
    sent = [*_steady((0.0, 0.0), until_s=9.79), SentCommand(9.8, (0.2, 0.0))]
    _, (vx, _) = _predict(sent, drag=0.0)
    lagged = K * 0.2 * (0.2 - 0.1 * (1.0 - math.exp(-2.0)))  # integral of 1 - e^{-t/tau}
    assert vx == pytest.approx(lagged, rel=0.05)


def test_hover_is_the_firmware_velocity_hold() -> None:
    # Hover commands: the firmware brakes the drone at the hover gain, far faster than drag.
    sent = [SentCommand(8.0 + 0.02 * i, (0.0, 0.0), hover=True) for i in range(101)]
    _, (vx, _) = _predict(sent, velocity=(0.2, 0.0), drag=0.0)
    assert 0.0 < vx < 0.2 * math.exp(-1.0)


def test_no_delay_or_no_history_predicts_nothing() -> None:
    assert _predict([], velocity=(0.1, 0.0)) == ((0.0, 0.0), (0.1, 0.0))
    instant = LoopResponse(latency_s=0.0, time_constant_s=0.1, tilt_gain_rad=0.21)
    assert _predict(_steady((0.1, 0.0)), response=instant) == ((0.0, 0.0), (0.0, 0.0))


def _holding_obs(t: float, vx: float, response: LoopResponse) -> Observation:
    est = Estimate(
        time_s=t,
        position_m=(0.0, 0.0, 1.0),
        velocity_m_s=(vx, 0.0, 0.0),
        yaw_rad=0.0,
        position_std_m=(0.01, 0.01, 0.01),
        last_fix_s=t,
    )
    return Observation(t, est, t, response=response)


@pytest.mark.parametrize("predict", [True, False])
def test_the_hold_brakes_on_what_it_has_already_commanded(predict: bool) -> None:
    # ALIGN over the centre, drifting +x at 5 cm/s: the hold tilts against it. A drone
    # with 300 ms of delay has not felt those commands yet; with the prediction the hold
    # counts them and eases off sooner.
    config = ControllerConfig(predict_delay=predict)
    state = ControllerState(phase=Phase.ALIGN, phase_since_s=0.0, start_s=0.0, last_time_s=0.0)
    rolls = []
    for i in range(1, 16):
        t = 0.02 * i
        command, state = step(state, _holding_obs(t, 0.05, SLOW), config)
        rolls.append(command.roll)
    assert rolls[0] < 0.0  # brakes against +x either way
    assert bool(state.sent) is predict
    if predict:
        # The braking already sent is predicted to stop the drift: less tilt later on.
        assert abs(rolls[-1]) < 0.8 * abs(rolls[0])
    else:
        assert rolls[-1] == pytest.approx(rolls[0], abs=0.01)


def test_the_history_is_bounded_and_cleared_by_a_landing() -> None:
    config = ControllerConfig(predict_delay=True)
    state = ControllerState(phase=Phase.ALIGN, phase_since_s=0.0, start_s=0.0, last_time_s=0.0)
    for i in range(1, 400):
        _, state = step(state, _holding_obs(0.02 * i, 0.0, SLOW), config)
    span = state.sent[-1].time_s - state.sent[0].time_s
    assert 0.8 < span < 1.2  # 0.3 + 0.05 + 5 * 0.1 + 0.2, plus one step
    state = replace(state, phase=Phase.TOUCHDOWN)
    _, state = step(state, _holding_obs(9.0, 0.0, SLOW), config)
    assert state.sent == ()
