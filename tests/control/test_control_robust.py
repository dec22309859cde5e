"""Velocity gains limited by the drone's measured response, and the landing point's lead."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest

from ardrone_autoland.control import ControllerConfig, ControllerState, Observation, Phase, step
from ardrone_autoland.control.phases import landing_lead_s, landing_point
from ardrone_autoland.control.robust import critical_gain, velocity_gain_limit
from ardrone_autoland.control.types import LoopResponse
from ardrone_autoland.estimation import Estimate

CFG = ControllerConfig()
NOMINAL = LoopResponse(latency_s=0.12, time_constant_s=0.12, tilt_gain_rad=0.21)
SLOW = LoopResponse(latency_s=0.32, time_constant_s=0.12, tilt_gain_rad=0.21)


def _limit(response: LoopResponse | None) -> float:
    return velocity_gain_limit(
        response, CFG.gain_margin, CFG.estimate_delay_s, CFG.model_drag_per_s
    )


def test_critical_gain_falls_with_the_delay() -> None:
    gains = [
        critical_gain(replace(NOMINAL, latency_s=t), 0.05, 0.58) for t in (0.0, 0.1, 0.2, 0.3, 0.5)
    ]
    assert all(a > b for a, b in itertools.pairwise(gains))
    # A pure first-order lag with no delay never reaches -180 deg.
    assert math.isinf(critical_gain(LoopResponse(0.0, 0.0, 0.21), 0.0, 0.58))


def test_critical_gain_is_where_the_loop_oscillates() -> None:
    # At the critical gain the loop's phase is -180 deg and its magnitude 1: check both
    # from the transfer function at the frequency found by a dense scan.
    r, d = SLOW, 0.58
    delay = r.latency_s + 0.05
    k = critical_gain(r, 0.05, d)
    w = min(
        (x / 1000 for x in range(100, 20000)),
        key=lambda w: abs(
            -math.atan(w / d) - math.atan(r.time_constant_s * w) - delay * w + math.pi
        ),
    )
    magnitude = 9.81 * r.tilt_gain_rad / (math.hypot(w, d) * math.hypot(1.0, r.time_constant_s * w))
    assert k * magnitude == pytest.approx(1.0, rel=0.01)


def test_nominal_response_leaves_the_gains_alone() -> None:
    assert math.isinf(_limit(None))
    assert _limit(NOMINAL) >= CFG.velocity_kp
    assert _limit(NOMINAL) >= 0.95 * CFG.hold_velocity_kp
    # At 300 ms the stiff gust-mode gain is held to about half (it rang into a growing
    # swing on the bench), the ordinary loop gain barely.
    assert 0.7 < _limit(SLOW) < 1.0
    assert math.isinf(velocity_gain_limit(SLOW, 0.0, 0.05, 0.58))


def _gusty_hold(response: LoopResponse | None) -> float:
    est = Estimate(5.0, (0.0, 0.0, 0.8), (0.1, 0.0, 0.0), 0.0, (0.01,) * 3, 4.95)
    o = Observation(time_s=5.0, estimate=est, navdata_time_s=5.0, response=response)
    s = ControllerState(
        phase=Phase.ALIGN,
        start_s=0.0,
        phase_since_s=4.0,
        last_time_s=4.97,
        gusty=True,
        marker_ever_seen=True,
        last_seen_s=4.95,
    )
    cmd, _ = step(s, o, CFG)
    return math.hypot(cmd.roll, cmd.pitch)


def test_step_applies_the_limit() -> None:
    stiff, held = _gusty_hold(None), _gusty_hold(SLOW)
    assert held < 0.7 * stiff
    assert _gusty_hold(NOMINAL) == pytest.approx(stiff, rel=0.05)


def test_landing_point_leads_by_the_measured_delay_plus_the_fall() -> None:
    est = Estimate(5.0, (0.0, 0.0, 0.3), (0.1, 0.0, 0.0), 0.0, (0.01,) * 3, 4.95)
    o = Observation(time_s=5.0, estimate=est, navdata_time_s=5.0)
    assert landing_lead_s(o, CFG) == CFG.gate_lead_s
    slow = replace(o, response=SLOW)
    assert landing_lead_s(slow, CFG) == pytest.approx(SLOW.latency_s + CFG.fall_time_s)
    assert landing_point(slow, CFG)[0] == pytest.approx(0.1 * (0.32 + 0.2))
    # A fast drone never leads less than gate_lead_s.
    assert landing_lead_s(replace(o, response=replace(NOMINAL, latency_s=0.02)), CFG) == (
        CFG.gate_lead_s
    )


def test_outer_loops_slow_down_with_the_delay() -> None:
    from ardrone_autoland.control.robust import delay_scale

    ref, extra = CFG.reference_delay_s, CFG.estimate_delay_s
    assert delay_scale(None, ref, extra) == 1.0
    assert delay_scale(NOMINAL, ref, extra) == 1.0
    slow = delay_scale(SLOW, ref, extra)
    assert slow == pytest.approx(ref / (0.32 + 0.12 + extra))
    # The hold's velocity set-point for the same 4 cm error shrinks by that factor.
    est = Estimate(5.0, (0.04, 0.0, 0.8), (0.0, 0.0, 0.0), 0.0, (0.01,) * 3, 4.95)
    from ardrone_autoland.control.step import _hold

    fast = _hold(Observation(time_s=5.0, estimate=est, navdata_time_s=5.0), CFG)
    held = _hold(Observation(time_s=5.0, estimate=est, navdata_time_s=5.0, response=SLOW), CFG)
    assert held[0] == pytest.approx(fast[0] * slow)
