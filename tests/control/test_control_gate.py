"""The gate before the blind end of the descent, the committed descent and the landing
point test at touchdown (robust landing in gusts), and the stiffer hold loop."""

from __future__ import annotations

import math
from dataclasses import replace

from ardrone_autoland.control import ControllerConfig, ControllerState, Observation, Phase, step
from ardrone_autoland.control.phases import enter, gate_open, gate_tolerance, landing_point
from ardrone_autoland.control.step import velocity_to_tilt
from ardrone_autoland.control.types import LoopResponse
from ardrone_autoland.estimation import Estimate

CFG = ControllerConfig()
NO_CLIMB = replace(CFG, climb_back=False)


def obs(
    t: float,
    pos: tuple[float, float, float],
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    fix_s: float | None = None,
) -> Observation:
    est = Estimate(t, pos, vel, yaw, (0.01, 0.01, 0.01), fix_s)
    return Observation(time_s=t, estimate=est, navdata_time_s=t)


def descending(t: float = 4.0, gusty: bool = True, **kw: object) -> ControllerState:
    """DESCEND after gusts have pushed it off the centre (the gate applies), by default."""
    s = ControllerState(start_s=0.0, phase_since_s=t, last_time_s=t, gusty=gusty, **kw)  # type: ignore[arg-type]
    return replace(s, phase=Phase.DESCEND, marker_ever_seen=True, last_seen_s=t)


def test_landing_point_leads_the_position_by_the_velocity() -> None:
    o = obs(5.0, (0.01, -0.02, 0.3), vel=(0.1, 0.0, 0.0))
    px, py = landing_point(o, CFG)
    assert math.isclose(px, 0.01 + 0.1 * CFG.gate_lead_s) and math.isclose(py, -0.02)


def test_gate_waits_until_the_landing_point_is_tight() -> None:
    # 3 cm off: inside the old 5 cm tolerance, outside the 2 cm gate: hold the height.
    cmd, s = step(descending(), obs(5.0, (0.03, 0.0, 0.45), fix_s=4.95), CFG)
    assert s.phase is Phase.DESCEND and cmd.gaz == 0.0
    assert s.gate_since_s == 5.0 and not s.committed
    # Centred but sliding at 6 cm/s: the landing point 0.3 s ahead is 1.8 cm further.
    o = obs(5.1, (0.005, 0.0, 0.45), vel=(0.06, 0.0, 0.0), fix_s=5.05)
    assert not gate_open(o, CFG)
    cmd, s = step(s, o, CFG)
    assert cmd.gaz == 0.0 and not s.committed and s.gate_since_s == 5.0
    # Centred and still, with a fresh fix: commit and descend.
    cmd, s = step(s, obs(5.2, (0.005, 0.0, 0.45), fix_s=5.15), CFG)
    assert s.committed and s.committed_s == 5.2 and cmd.gaz < 0.0
    # Without a fresh fix the gate stays shut, however centred the estimate.
    assert not gate_open(obs(5.2, (0.0, 0.0, 0.45), fix_s=4.0), CFG)


def test_gate_gives_up_waiting_after_gate_max_wait_s() -> None:
    t = 1.0 + CFG.gate_max_wait_s + 0.1
    cmd, s = step(descending(gate_since_s=1.0), obs(t, (0.03, 0.0, 0.45), fix_s=t - 0.05), CFG)
    assert s.committed and cmd.gaz < 0.0
    # Before that, the same pose waits.
    cmd, s = step(descending(gate_since_s=1.0), obs(2.0, (0.03, 0.0, 0.45), fix_s=1.95), CFG)
    assert not s.committed and cmd.gaz == 0.0


def test_committed_descent_goes_through_the_blind_band_without_pausing() -> None:
    s = descending(committed_s=5.0)
    # 4.5 cm off on a coasting estimate (no fix), inside the old tolerance: an uncommitted
    # descent would go on at the PID's rate; committed, at least blind_descent_gaz.
    cmd, s2 = step(s, obs(5.5, (0.045, 0.0, 0.35), fix_s=4.9), CFG)
    assert s2.phase is Phase.DESCEND and cmd.gaz <= -CFG.blind_descent_gaz
    # Pushed 6 cm off: the uncommitted rule paused here (gaz 0) and let the estimate
    # drift; committed, the descent goes on.
    cmd, _ = step(s, obs(5.5, (0.06, 0.0, 0.35), fix_s=4.9), CFG)
    assert cmd.gaz <= -CFG.blind_descent_gaz
    # Uncommitted there it climbs back to the gate (climb_back), or else holds the height.
    cmd, _ = step(descending(), obs(5.5, (0.06, 0.0, 0.35), fix_s=4.9), CFG)
    assert cmd.gaz > 0.0
    cmd, _ = step(descending(), obs(5.5, (0.06, 0.0, 0.35), fix_s=4.9), NO_CLIMB)
    assert cmd.gaz == 0.0


def test_touchdown_waits_for_the_landing_point() -> None:
    s = descending(committed_s=5.0)
    # Near the touchdown height, 2 cm off but sliding outwards at 7 cm/s: it would land 4.1 cm off.
    cmd, s2 = step(s, obs(5.8, (0.02, 0.0, 0.19), vel=(0.07, 0.0, 0.0)), CFG)
    assert s2.phase is Phase.DESCEND and cmd.gaz == 0.0 and not cmd.emergency
    # ...while the hold loop brakes the slide (the opposite roll to the one a +x slide needs).
    push, _ = step(s, obs(5.8, (-0.02, 0.0, 0.19), vel=(-0.07, 0.0, 0.0)), CFG)
    assert cmd.roll * push.roll < 0.0 and push.gaz == 0.0
    # Braked: the landing point is inside the tolerance, cut the motors.
    cmd, s3 = step(s2, obs(5.9, (0.02, 0.0, 0.19), vel=(0.0, 0.0, 0.0)), CFG)
    assert s3.phase is Phase.TOUCHDOWN and cmd.emergency
    # After touchdown_max_wait_s the old 5 cm over-centre test is enough.
    late = 5.0 + CFG.touchdown_max_wait_s + 0.1
    _, s4 = step(s, obs(late, (0.04, 0.0, 0.19)), CFG)
    assert s4.phase is Phase.TOUCHDOWN


def test_gate_in_calm_air_is_a_choice() -> None:
    # Default: the gate applies in calm air too (the hold integral removes the trim offset).
    cmd, s = step(descending(gusty=False), obs(5.0, (0.03, 0.0, 0.45), fix_s=4.95), CFG)
    assert cmd.gaz == 0.0 and not s.gusty and s.gate_since_s == 5.0
    # gate_in_calm=False: never pushed off the centre, the previous descent (no wait at
    # 3 cm, touchdown anywhere inside 5 cm).
    calm = ControllerConfig(gate_in_calm=False)
    cmd, s = step(descending(gusty=False), obs(5.0, (0.03, 0.0, 0.45), fix_s=4.95), calm)
    assert cmd.gaz < 0.0 and not s.gusty and s.gate_since_s is None
    _, s = step(descending(gusty=False), obs(5.0, (0.04, 0.0, 0.19)), calm)
    assert s.phase is Phase.TOUCHDOWN
    # ...until the descent is pushed off the centre: gusty, and the gate from then on.
    _, s = step(descending(gusty=False), obs(5.0, (0.07, 0.0, 0.45), fix_s=4.95), calm)
    assert s.gusty
    cmd, s = step(s, obs(5.1, (0.03, 0.0, 0.45), fix_s=5.05), calm)
    assert cmd.gaz == 0.0 and s.gate_since_s == 5.1


def test_hold_integral_learns_the_trim_while_descending() -> None:
    # A steady slide the P hold cannot remove: the integral grows against it, tick by tick.
    s = descending(gusty=False, gate_since_s=None)
    s = replace(s, last_time_s=4.97)
    o = obs(5.0, (0.0, 0.0, 1.0), vel=(0.03, 0.0, 0.0), fix_s=4.95)
    _, s1 = step(s, o, CFG)
    bx1 = s1.velocity_integral[0]
    assert bx1 < 0.0
    o2 = obs(5.03, (0.0, 0.0, 1.0), vel=(0.03, 0.0, 0.0), fix_s=4.98)
    _, s2 = step(s1, o2, CFG)
    assert s2.velocity_integral[0] < bx1
    off = ControllerConfig(hold_integral=False, gate_integral=False)
    _, s3 = step(s, o, off)
    assert s3.velocity_integral == (0.0, 0.0)


def test_gate_disabled_restores_the_previous_descent() -> None:
    old = ControllerConfig(gate_altitude_m=0.0)
    cmd, s = step(descending(), obs(5.0, (0.03, 0.0, 0.45), fix_s=4.95), old)
    assert cmd.gaz < 0.0 and not s.committed and s.gate_since_s is None
    _, s = step(descending(), obs(5.0, (0.03, 0.0, 0.19), vel=(0.07, 0.0, 0.0)), old)
    assert s.phase is Phase.TOUCHDOWN


def test_leaving_descend_resets_the_gate() -> None:
    s = descending(committed_s=5.0, gate_since_s=4.5)
    s = enter(s, Phase.CENTER, 6.0)
    assert not s.committed and s.gate_since_s is None


def test_hold_velocity_gain_is_used_only_while_holding_the_centre() -> None:
    stiff = ControllerConfig(hold_velocity_kp=2.4, velocity_ff=0.0)
    roll, _ = velocity_to_tilt((0.0, 0.0), (0.05, 0.0), 0.0, stiff, kp=stiff.hold_velocity_kp)
    assert math.isclose(roll, -0.12)
    roll, _ = velocity_to_tilt((0.0, 0.0), (0.05, 0.0), 0.0, stiff)
    assert math.isclose(roll, -stiff.velocity_kp * 0.05)
    # In DESCEND the command uses the hold gain; the slots of CENTER keep velocity_kp.
    # In DESCEND, once gusts pushed it off the centre, the command uses the hold gain.
    o = obs(5.0, (0.0, 0.0, 1.0), vel=(0.05, 0.0, 0.0), fix_s=4.95)
    cmd_calm, s = step(descending(gusty=False), o, stiff)
    assert not s.gusty
    cmd_gusty, s = step(descending(gusty=True), o, stiff)
    assert cmd_gusty.roll < cmd_calm.roll < 0.0
    # Pushed 7 cm off while descending: gusty from then on (kept across phases).
    _, s = step(descending(gusty=False), obs(5.0, (0.07, 0.0, 1.0), fix_s=4.95), stiff)
    assert s.gusty and enter(s, Phase.CENTER, 5.1).gusty


def test_a_blind_wait_is_bounded_then_it_lands() -> None:
    # Blind at 0.22 m, the estimate 6 cm off (outside even the 5 cm test): it holds...
    s = descending(committed_s=5.0)
    o = obs(6.0, (0.06, 0.0, 0.22))
    cmd, s2 = step(s, o, CFG)
    assert s2.phase is Phase.DESCEND and cmd.gaz == 0.0
    # ...but not for ever: hovering blind only lets the estimate drift (measured at 300 ms
    # command latency: 50 s, 35-45 cm, timeout). After touchdown_max_wait_s it descends...
    late = 5.0 + CFG.touchdown_max_wait_s + 0.1
    cmd, s3 = step(s, obs(late, (0.06, 0.0, 0.3)), CFG)
    assert s3.phase is Phase.DESCEND and cmd.gaz < 0.0
    # ...and touches down below the touchdown height.
    _, s4 = step(s3, obs(late + 0.1, (0.06, 0.0, 0.19)), CFG)
    assert s4.phase is Phase.TOUCHDOWN
    # Uncommitted, pushed off the centre in the blind band (not climbing back to the
    # gate): the pause is bounded too.
    u = descending(gate_since_s=5.0)
    cmd, _ = step(u, obs(6.0, (0.07, 0.0, 0.3)), NO_CLIMB)
    assert cmd.gaz == 0.0
    cmd, _ = step(u, obs(late, (0.07, 0.0, 0.3)), NO_CLIMB)
    assert cmd.gaz < 0.0


def test_sunk_into_the_ground_effect_it_cuts_wherever_the_landing_point_is() -> None:
    # Committed, blind, 4.5 cm off (the landing point is not good enough to cut at 0.19 m)
    s = replace(descending(gate_since_s=9.0), committed_s=9.0)
    _, s2 = step(s, obs(10.0, (0.045, 0.0, 0.19), fix_s=8.0), CFG)
    assert s2.phase is Phase.DESCEND
    # ... but sunk to 0.12 m the hold only swings there: cut.
    _, s3 = step(s2, obs(10.1, (0.045, 0.0, 0.12), fix_s=8.0), CFG)
    assert s3.phase is Phase.TOUCHDOWN


def test_the_gate_can_ask_for_a_still_drone() -> None:
    # Centred, the landing point tight, but moving at 4 cm/s: open at the default (twice
    # the settle speed), shut with gate_max_speed_m_s = 3 cm/s.
    o = obs(5.0, (0.004, 0.0, 0.45), vel=(-0.04, 0.0, 0.0), fix_s=4.95)
    assert gate_open(o, CFG)
    assert not gate_open(o, replace(CFG, gate_max_speed_m_s=0.03))
    assert gate_open(
        replace(o, estimate=replace(o.estimate, velocity_m_s=(-0.02, 0.0, 0.0))),
        replace(CFG, gate_max_speed_m_s=0.03),
    )


def test_off_the_centre_below_the_marker_band_it_climbs_back_to_the_gate() -> None:
    # Uncommitted at 0.33 m (under the blind altitude), the estimate 6 cm off: with
    # climb_back it climbs towards the gate altitude; without, it holds the height.
    o = obs(5.0, (0.06, 0.0, 0.33), fix_s=4.0)
    cmd, s = step(descending(), o, CFG)
    assert s.phase is Phase.DESCEND and cmd.gaz > 0.0
    cmd, _ = step(descending(), o, NO_CLIMB)
    assert cmd.gaz == 0.0
    # Committed, it does not: the gate cleared it to land.
    cmd, _ = step(descending(committed_s=4.5), o, CFG)
    assert cmd.gaz <= 0.0


def test_the_gate_tightens_with_the_measured_delay() -> None:
    quick = LoopResponse(latency_s=0.1, time_constant_s=0.12, tilt_gain_rad=0.21)
    slow = LoopResponse(latency_s=0.3, time_constant_s=0.12, tilt_gain_rad=0.21)
    o = obs(5.0, (0.015, 0.0, 0.45), fix_s=4.95)
    assert gate_tolerance(o, CFG) == CFG.gate_tolerance_m  # not measured yet: the lead is 0.3 s
    quick_o, slow_o = replace(o, response=quick), replace(o, response=slow)
    assert math.isclose(gate_tolerance(quick_o, CFG), 0.02)  # 0.1 + 0.2 s of fall
    assert math.isclose(gate_tolerance(slow_o, CFG), 0.02 * 0.3 / 0.5)
    # 1.5 cm off and still: through the gate at 100 ms of delay, held at 300 ms.
    assert gate_open(quick_o, CFG) and not gate_open(slow_o, CFG)
    cmd, s = step(descending(gate_since_s=4.5), slow_o, CFG)
    assert not s.committed and cmd.gaz == 0.0
    cmd, s = step(descending(gate_since_s=4.5), quick_o, CFG)
    assert s.committed and cmd.gaz < 0.0
    # Switched off, the tolerance is gate_tolerance_m whatever the delay.
    fixed = replace(CFG, gate_tolerance_per_lead=False)
    assert gate_tolerance(slow_o, fixed) == 0.02 and gate_open(slow_o, fixed)


def test_uncommitted_where_the_gate_cannot_open_it_climbs_back_to_it() -> None:
    back, stay = CFG, NO_CLIMB
    # Sunk past the gate to 0.35 m, 2 cm off (over the centre): the gate can never open
    # down there. Climbing back, it goes up; without, it descends blind on the estimate.
    blind = obs(5.0, (0.02, 0.0, 0.35), fix_s=4.0)
    cmd, s = step(descending(gate_since_s=4.5), blind, back)
    assert s.phase is Phase.DESCEND and cmd.gaz > 0.0 and not s.committed
    cmd, _ = step(descending(gate_since_s=4.5), blind, stay)
    assert cmd.gaz < 0.0
    # In the band where the marker should be seen, but it is not (4 cm off at 0.45 m):
    # up until it is; with a fresh fix it waits at the gate instead.
    unseen = obs(5.0, (0.04, 0.0, 0.45), fix_s=4.0)
    cmd, _ = step(descending(gate_since_s=4.5), unseen, back)
    assert cmd.gaz > 0.0
    cmd, _ = step(
        descending(gate_since_s=4.5),
        replace(unseen, estimate=replace(unseen.estimate, last_fix_s=4.98)),
        back,
    )
    assert cmd.gaz == 0.0
    # Committed, or once the gate's wait is over, it does not climb.
    cmd, _ = step(descending(gate_since_s=4.5, committed_s=4.8), blind, back)
    assert cmd.gaz <= 0.0
    late = obs(4.5 + CFG.gate_max_wait_s + 0.1, (0.02, 0.0, 0.35), fix_s=4.0)
    cmd, _ = step(descending(gate_since_s=4.5), late, back)
    assert cmd.gaz <= 0.0


def test_the_descent_stops_for_the_gate_earlier_with_the_climb_lag() -> None:
    # 0.8 m up, sinking at 0.45 m/s, 270 ms of measured latency: the landing lead (0.47 s)
    # says it would stop at 0.59 m, above the gate; with the climb rate's 0.45 s lag the
    # stop ends at 0.48 m, so the stop starts now (3 cm off: the gate stays shut).
    slow = LoopResponse(latency_s=0.27, time_constant_s=0.12, tilt_gain_rad=0.21)
    o = replace(obs(5.0, (0.03, 0.0, 0.8), vel=(0.0, 0.0, -0.45), fix_s=4.95), response=slow)
    cmd, s = step(descending(), o, replace(CFG, gate_climb_lag_s=0.45))
    assert cmd.gaz == 0.0 and s.gate_since_s == 5.0
    cmd, s = step(descending(), o, replace(CFG, gate_climb_lag_s=0.0))
    assert cmd.gaz < 0.0 and s.gate_since_s is None
