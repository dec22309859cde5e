"""Every phase transition of the landing controller, including each abort reason."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ardrone_autoland.control import (
    AbortReason,
    Command,
    ControllerConfig,
    ControllerState,
    Observation,
    Phase,
    step,
)
from ardrone_autoland.control.phases import enter
from ardrone_autoland.estimation import Estimate

CFG = ControllerConfig()


def obs(
    t: float,
    pos: tuple[float, float, float] = (0.0, 0.0, 1.0),
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    fix_s: float | None = None,
    **kw: object,
) -> Observation:
    est = Estimate(t, pos, vel, yaw, (0.01, 0.01, 0.01), fix_s)
    return Observation(time_s=t, estimate=est, navdata_time_s=kw.pop("nav_s", t), **kw)  # type: ignore[arg-type]


def at(phase: Phase, t: float = 0.0, **kw: object) -> ControllerState:
    s = ControllerState(start_s=0.0, phase_since_s=t, last_time_s=t, **kw)  # type: ignore[arg-type]
    return replace(s, phase=phase)


def test_approach_flies_towards_the_marker_then_searches() -> None:
    s = ControllerState()
    cmd, s = step(s, obs(0.0, pos=(0.0, -1.0, 1.2)), CFG)
    assert s.phase is Phase.APPROACH and s.start_s == 0.0
    # The marker is along world +y; at yaw 0 that is straight ahead: pitch < 0.
    assert cmd.pitch < 0 and abs(cmd.roll) < 1e-9 and not cmd.hover
    cmd, s = step(s, obs(0.1, pos=(-0.5, 0.0, 1.2), yaw=math.pi / 2), CFG)
    # Facing world -x (yaw 90 deg), the marker (+x) is behind: pitch > 0.
    assert cmd.pitch > 0
    cmd, s = step(s, obs(0.2, pos=(0.05, 0.05, 1.2)), CFG)
    assert s.phase is Phase.SEARCH


def test_approach_to_center_when_the_marker_is_seen() -> None:
    cmd, s = step(at(Phase.APPROACH), obs(1.0, pos=(0.4, 0.4, 1.2), fix_s=0.9), CFG)
    assert s.phase is Phase.CENTER and s.marker_ever_seen
    assert cmd.hover  # slicing halts first


def test_search_finds_or_gives_up() -> None:
    cmd, s = step(at(Phase.SEARCH, 0.0), obs(1.0, pos=(0.0, 0.0, 1.0)), CFG)
    assert s.phase is Phase.SEARCH and cmd.gaz > 0  # climbs to see more of the floor
    _, found = step(s, obs(2.0, fix_s=1.95), CFG)
    assert found.phase is Phase.CENTER
    _, gave_up = step(s, obs(CFG.search_timeout_s + 0.5), CFG)
    assert gave_up.phase is Phase.ABORT and gave_up.reason == AbortReason.MARKER_NOT_FOUND
    seen_before = replace(s, marker_ever_seen=True, last_seen_s=0.0)
    _, lost = step(seen_before, obs(CFG.search_timeout_s + 0.5), CFG)
    assert lost.reason == AbortReason.MARKER_LOST


def test_center_to_align_or_descend() -> None:
    centred = obs(5.0, pos=(0.02, -0.03, 1.0), vel=(0.01, 0.0, 0.0), yaw=1.0, fix_s=4.95)
    _, s = step(at(Phase.CENTER, 4.0), centred, CFG)
    assert s.phase is Phase.ALIGN
    aligned = replace(centred, estimate=replace(centred.estimate, yaw_rad=0.01))
    _, s = step(at(Phase.CENTER, 4.0), aligned, CFG)
    assert s.phase is Phase.DESCEND
    # Nearly aligned (within descend_yaw_tolerance_rad) also descends; the paper's strict
    # order (align to 0.05 rad first) is descend_yaw_tolerance_rad = 0.
    nearly = replace(centred, estimate=replace(centred.estimate, yaw_rad=0.2))
    _, s = step(at(Phase.CENTER, 4.0), nearly, CFG)
    assert s.phase is Phase.DESCEND
    strict = ControllerConfig(descend_yaw_tolerance_rad=0.0)
    _, s = step(at(Phase.CENTER, 4.0), nearly, strict)
    assert s.phase is Phase.ALIGN
    # Centred in position but still moving: stay in CENTER.
    moving = replace(aligned, estimate=replace(aligned.estimate, velocity_m_s=(0.06, 0.0, 0.0)))
    _, s = step(at(Phase.CENTER, 4.0), moving, CFG)
    assert s.phase is Phase.CENTER


def test_align_turns_the_right_way_and_hands_over() -> None:
    # World yaw +0.8 (CCW of target): turn clockwise = PCMD yaw > 0.
    cmd, s = step(at(Phase.ALIGN, 4.0), obs(5.0, yaw=0.8, fix_s=4.95), CFG)
    assert s.phase is Phase.ALIGN and cmd.yaw > 0 and cmd.gaz == 0.0
    cmd, s = step(at(Phase.ALIGN, 4.0), obs(5.0, yaw=-0.8, fix_s=4.95), CFG)
    assert cmd.yaw < 0
    _, s = step(at(Phase.ALIGN, 4.0), obs(5.0, yaw=0.01, fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND
    _, s = step(at(Phase.ALIGN, 4.0), obs(5.0, pos=(0.15, 0.0, 1.0), yaw=0.8, fix_s=4.95), CFG)
    assert s.phase is Phase.CENTER


def test_descend_goes_down_recenters_and_touches_down() -> None:
    cmd, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.0, 0.0, 1.0), fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND and cmd.gaz < 0
    # Within the hysteresis band it keeps descending...
    _, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.07, 0.0, 1.0), fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND
    # ...beyond it, back to CENTER.
    _, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.12, 0.0, 1.0), fix_s=4.95), CFG)
    assert s.phase is Phase.CENTER
    # A yaw error within descend_yaw_tolerance keeps descending while the yaw PID turns.
    cmd, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.0, 0.0, 0.8), yaw=0.3, fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND and cmd.gaz < 0 and cmd.yaw > 0
    _, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.0, 0.0, 0.5), yaw=0.6, fix_s=4.95), CFG)
    assert s.phase is Phase.ALIGN
    # The default, as in the paper: motors off below 0.2 m.
    cmd, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.0, 0.0, 0.19), fix_s=4.95), CFG)
    assert s.phase is Phase.TOUCHDOWN and cmd.emergency
    cmd, s = step(s, obs(5.1, pos=(0.0, 0.0, 0.1)), CFG)
    assert s.phase is Phase.TOUCHDOWN and cmd.emergency and s.done
    soft = ControllerConfig(touchdown_cut_motors=False)
    cmd, _ = step(s, obs(5.2), soft)
    assert cmd.land


def test_blind_end_of_descent() -> None:
    # Below blind_altitude_m the marker no longer fits in the image: committed at the
    # gate, keep descending on the filter, do not search.
    s = at(Phase.DESCEND, 4.0, last_seen_s=4.0, marker_ever_seen=True, committed_s=4.0)
    cmd, s2 = step(s, obs(4.0 + CFG.marker_lost_s + 1.0, pos=(0.01, 0.0, 0.3), fix_s=4.0), CFG)
    assert s2.phase is Phase.DESCEND and cmd.gaz < 0 and not cmd.hover
    _, s3 = step(s2, obs(7.5, pos=(0.01, 0.0, 0.15), fix_s=4.0), CFG)
    assert s3.phase is Phase.TOUCHDOWN
    # Misaligned near the floor: stop descending until the yaw PID has finished.
    cmd, s4 = step(s, obs(5.0, pos=(0.0, 0.0, 0.3), yaw=0.2, fix_s=4.0), CFG)
    assert s4.phase is Phase.DESCEND and cmd.gaz == 0.0 and cmd.yaw > 0
    _, s5 = step(s, obs(5.0, pos=(0.0, 0.0, 0.15), yaw=0.2, fix_s=4.0), CFG)
    assert s5.phase is Phase.DESCEND


def test_marker_lost_hovers_then_searches() -> None:
    s = at(Phase.CENTER, 4.0, last_seen_s=5.0, marker_ever_seen=True)
    cmd, s2 = step(s, obs(5.5, fix_s=4.9), CFG)  # fix 0.6 s old: stale, not yet lost
    assert s2.phase is Phase.CENTER and cmd.hover
    _, s3 = step(s2, obs(5.0 + CFG.marker_lost_s + 0.1, fix_s=4.9), CFG)
    assert s3.phase is Phase.SEARCH


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"emergency": True}, AbortReason.EMERGENCY),
        ({"nav_s": 3.0}, AbortReason.LINK_LOST),
        ({"battery_pct": 5.0}, AbortReason.BATTERY_LOW),
        ({"flying": False}, AbortReason.NOT_FLYING),
    ],
)
@pytest.mark.parametrize(
    "phase", [Phase.APPROACH, Phase.SEARCH, Phase.CENTER, Phase.ALIGN, Phase.DESCEND]
)
def test_global_aborts(phase: Phase, kw: dict[str, object], reason: str) -> None:
    cmd, s = step(at(phase, 4.0), obs(5.0, fix_s=4.95, **kw), CFG)  # type: ignore[arg-type]
    assert s.phase is Phase.ABORT and s.reason == reason
    assert cmd == Command(land=True)


def test_timeout_abort_and_abort_is_terminal() -> None:
    _, s = step(at(Phase.CENTER, 4.0), obs(CFG.timeout_s + 1.0, fix_s=CFG.timeout_s + 0.9), CFG)
    assert s.reason == AbortReason.TIMEOUT
    cmd, s2 = step(s, obs(CFG.timeout_s + 2.0, fix_s=CFG.timeout_s + 1.9), CFG)
    assert s2.phase is Phase.ABORT and cmd.land and s2.reason == AbortReason.TIMEOUT


def test_enter_resets_and_counts() -> None:
    s = at(Phase.CENTER, 1.0)
    s2 = enter(s, Phase.DESCEND, 2.0)
    assert s2.phase is Phase.DESCEND and s2.phase_since_s == 2.0 and s2.transitions == 1
    assert enter(s2, Phase.DESCEND, 3.0) is s2


def test_unknown_strategy_is_refused() -> None:
    with pytest.raises(ValueError, match="strategy"):
        ControllerConfig(strategy="bang-bang")  # type: ignore[arg-type]


def test_no_navdata_yet_counts_from_the_first_tick() -> None:
    # The first navdata packets may be lost: that is not a lost link at once...
    first = Observation(time_s=10.0, estimate=obs(10.0, pos=(0.5, 0.0, 1.0)).estimate)
    _, s = step(ControllerState(), first, CFG)
    assert s.phase is Phase.APPROACH
    # ...but no navdata at all for longer than the link timeout is.
    later = Observation(10.0 + CFG.link_timeout_s + 0.1, obs(11.2, pos=(0.5, 0.0, 1.0)).estimate)
    _, s = step(s, later, CFG)
    assert s.phase is Phase.ABORT and s.reason == AbortReason.LINK_LOST


def test_descent_pauses_off_centre_and_touchdown_waits() -> None:
    # 7 cm off (inside the 9 cm hysteresis, outside the 5 cm tolerance): hold the height.
    cmd, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.07, 0.0, 0.8), fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND and cmd.gaz == 0.0 and cmd.roll < 0
    # Low and off the centre: no touchdown yet.
    _, s = step(at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.07, 0.0, 0.15), fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND
    # Low, centred but sliding: no touchdown yet either.
    _, s = step(
        at(Phase.DESCEND, 4.0), obs(5.0, pos=(0.0, 0.0, 0.15), vel=(0.1, 0.0, 0.0), fix_s=4.95), CFG
    )
    assert s.phase is Phase.DESCEND
