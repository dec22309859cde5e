"""The measured trim error in the commands (ControllerConfig.learn_trim)."""

from __future__ import annotations

from typing import Any

import pytest

from ardrone_autoland.control import ControllerConfig, ControllerState, Observation, Phase, step
from ardrone_autoland.control.types import LoopResponse
from ardrone_autoland.estimation.fusion import Estimate


def _obs(t: float, response: LoopResponse, yaw_rad: float = 0.0) -> Observation:
    est = Estimate(
        time_s=t,
        position_m=(0.0, 0.0, 1.0),
        velocity_m_s=(0.0, 0.0, 0.0),
        yaw_rad=yaw_rad,
        position_std_m=(0.01, 0.01, 0.01),
        last_fix_s=t,
    )
    return Observation(t, est, t, response=response)


def _holding(**kw: Any) -> ControllerState:
    return ControllerState(phase=Phase.ALIGN, phase_since_s=0.0, start_s=0.0, last_time_s=0.0, **kw)


ON = ControllerConfig(learn_trim=True)
OFF = ControllerConfig(learn_trim=False)
TRIMMED = LoopResponse(0.1, 0.1, 0.2, trim_rad=(0.01, -0.006))


@pytest.mark.parametrize("yaw_rad", [0.0, 1.2])
def test_the_measured_trim_is_cancelled(yaw_rad: float) -> None:
    # Over the centre, still: the command is the tilt that cancels the trim, in the
    # drone's own axes whatever its heading: pitch = trim_forward / gain, roll = -right / gain.
    command, state = step(_holding(), _obs(0.02, TRIMMED, yaw_rad), ON)
    assert command.pitch == pytest.approx(0.01 / 0.2, abs=1e-6)
    assert command.roll == pytest.approx(0.006 / 0.2, abs=1e-6)
    assert state.trim_applied == TRIMMED.trim_rad


def test_the_integral_starts_over_when_the_trim_is_measured() -> None:
    learned = _holding(velocity_integral=(0.03, -0.02))
    _, state = step(learned, _obs(0.02, TRIMMED), ON)
    assert state.velocity_integral == (0.0, 0.0)
    # ...once per fit: afterwards it learns on top of the trim, until the next fit.
    _, again = step(
        _holding(velocity_integral=(0.03, -0.02), trim_applied=TRIMMED.trim_rad),
        _obs(0.02, TRIMMED),
        ON,
    )
    assert again.velocity_integral == (0.03, -0.02)
    nudged = LoopResponse(0.1, 0.1, 0.2, trim_rad=(0.0103, -0.006))
    _, kept = step(
        _holding(velocity_integral=(0.03, -0.02), trim_applied=TRIMMED.trim_rad),
        _obs(0.02, nudged),
        ON,
    )
    assert kept.velocity_integral == (0.03, -0.02)  # 0.3 mrad: the integral keeps learning
    refitted = LoopResponse(0.1, 0.1, 0.2, trim_rad=(0.0115, -0.006))
    _, after = step(
        _holding(velocity_integral=(0.03, -0.02), trim_applied=TRIMMED.trim_rad),
        _obs(0.02, refitted),
        ON,
    )
    assert after.velocity_integral == (0.0, 0.0)


def test_off_or_unmeasured_changes_nothing() -> None:
    untrimmed = LoopResponse(0.1, 0.1, 0.2)
    for response, config in (
        (untrimmed, ON),
        (TRIMMED, OFF),
    ):
        command, state = step(_holding(), _obs(0.02, response), config)
        assert (command.roll, command.pitch) == (0.0, 0.0)
        assert state.trim_applied is None


def test_a_wild_fit_gets_no_more_authority_than_the_integral() -> None:
    wild = LoopResponse(0.1, 0.1, 0.2, trim_rad=(0.5, 0.0))
    command, _ = step(_holding(), _obs(0.02, wild), ON)
    assert command.pitch == pytest.approx(ON.velocity_integral_limit)
