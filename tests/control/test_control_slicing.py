"""Motion slicing timeline: moving slot length proportional to error, halting until settled."""

from __future__ import annotations

import pytest

from ardrone_autoland.control import SlicingConfig, SlicingState, plan_slot, slicing_update

CFG = SlicingConfig(k_velocity=1.0, k_time=2.5, max_speed_m_s=0.35, min_slot_s=0.1, max_slot_s=1.2)


def test_slot_length_proportional_to_error() -> None:
    t1, vx1, vy1 = plan_slot(0.1, 0.02, CFG)
    t2, vx2, vy2 = plan_slot(0.2, 0.04, CFG)
    assert t1 == pytest.approx(0.25)  # T = max(|Tx|, |Ty|) = 2.5 * 0.1
    assert t2 == pytest.approx(2 * t1)
    assert (vx1, vy1) == pytest.approx((0.1, 0.02))  # V = Kp * e
    assert (vx2, vy2) == pytest.approx((0.2, 0.04))
    t3, _, _ = plan_slot(0.01, -0.3, CFG)  # the larger axis sets T
    assert t3 == pytest.approx(0.75)


def test_slot_limits() -> None:
    t, vx, vy = plan_slot(2.0, 0.0, CFG)
    assert t == CFG.max_slot_s and (vx, vy) == pytest.approx((0.35, 0.0))
    t, vx, _ = plan_slot(0.001, 0.0, CFG)
    assert t == CFG.min_slot_s and vx == pytest.approx(CFG.min_speed_m_s)


def _run(speeds: list[float], error: tuple[float, float], dt: float = 0.05):  # type: ignore[no-untyped-def]
    s = SlicingState()
    out = []
    for i, v in enumerate(speeds):
        cmd, s = slicing_update(s, error[0], error[1], v, i * dt, CFG)
        out.append(cmd)
    return out, s


def test_timeline_halts_first_then_moves_for_T_then_halts_until_settled() -> None:
    # speed: settled at first, then moving (0.2) until tick 20, settled again after tick 26.
    speeds = [0.0] * 2 + [0.2] * 24 + [0.01] * 6
    out, s = _run(speeds, (0.1, 0.0))
    assert out[0] is None  # the first tick always halts: stop before measuring
    assert out[1] == pytest.approx((0.1, 0.0))  # settled: a moving slot starts at t=0.05
    # T = 0.25 s = 5 ticks of 0.05 s: ticks 1..5 move, tick 6 halts.
    moving = [i for i, c in enumerate(out) if c is not None]
    assert moving[:5] == [1, 2, 3, 4, 5]
    assert out[6] is None
    # While the drone is still moving (speed 0.2 > 0.04) it keeps halting ...
    assert all(c is None for c in out[6:26])
    # ... and the next slot starts on the first settled tick.
    assert out[26] is not None
    assert s.slots == 2


def test_halting_slot_gives_up_waiting() -> None:
    # Noisy speed that never settles: after max_halt_s a slot starts anyway.
    n = int(CFG.max_halt_s / 0.05) + 3
    out, s = _run([0.1] * n, (0.1, 0.0))
    assert out[-1] is not None and s.slots == 1
