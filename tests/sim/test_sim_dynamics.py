"""Step responses of the flight model: each test shows one trait of the AR.Drone 2.0."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ardrone_autoland.geometry import world_to_heading
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.dynamics import (
    GRAVITY_M_S2,
    HOVER_COMMAND,
    LAND_COMMAND,
    ActuatorCommand,
    DynamicsParams,
    SimState,
    link_lost_command,
    step,
)

DT = 0.005
QUIET = DynamicsParams(hover_drift_std_m_s=0.0, trim_error_std_rad=0.0)


def run(
    state: SimState,
    command: ActuatorCommand,
    seconds: float,
    params: DynamicsParams,
    rng: np.random.Generator,
    dt_s: float = DT,
) -> list[SimState]:
    out = []
    for _ in range(round(seconds / dt_s)):
        state = step(state, command, dt_s, params, rng)
        out.append(state)
    return out


def fwd_right(state: SimState) -> tuple[float, float]:
    return world_to_heading(state.velocity_m_s[0], state.velocity_m_s[1], state.yaw_rad)


def hovering(params: DynamicsParams, z: float = 1.0, yaw: float = 0.0) -> SimState:
    return SimState.hovering((0.0, 0.0, z), yaw)


def test_takeoff_climbs_to_about_one_metre_and_hovers() -> None:
    rng = np.random.default_rng(1)
    states = run(SimState.initial(), HOVER_COMMAND, 6.0, DynamicsParams(), rng)
    seen = [states[0].ctrl_state]
    for s in states:
        if s.ctrl_state != seen[-1]:
            seen.append(s.ctrl_state)
    assert seen == [CtrlState.LANDED, CtrlState.TRANS_TAKEOFF, CtrlState.HOVERING]
    final = states[-1]
    assert 0.9 < final.altitude_m < 1.1
    assert max(s.altitude_m for s in states) < 1.15
    assert final.is_flying and final.motors_on
    # Nothing moves during the motor spin-up after the latency.
    assert all(s.altitude_m == 0.0 for s in states if s.time_s < 0.55)


def test_landed_drone_ignores_pcmd_without_takeoff() -> None:
    rng = np.random.default_rng(2)
    cmd = ActuatorCommand(pitch=-1.0, gaz=1.0, progressive=True, fly=False)
    final = run(SimState.initial(), cmd, 2.0, DynamicsParams(), rng)[-1]
    assert final.ctrl_state is CtrlState.LANDED
    assert final.position_m == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("latency_s", [0.1, 0.3])
def test_command_latency_delays_the_attitude_and_velocity_change(latency_s: float) -> None:
    params = dataclasses.replace(QUIET, command_latency_s=latency_s)
    rng = np.random.default_rng(3)
    start = hovering(params)
    cmd = ActuatorCommand(pitch=-1.0, progressive=True, fly=True)
    states = run(start, cmd, 1.5, params, rng)
    tilt_t = next(s.time_s for s in states if s.theta_rad < -0.01)
    move_t = next(s.time_s for s in states if fwd_right(s)[0] > 0.05)
    # Nothing happens before the latency; the tilt starts just after it; the speed follows
    # once the attitude (tau 0.12 s) has built up.
    assert latency_s < tilt_t < latency_s + 0.03
    assert latency_s + 0.05 < move_t < latency_s + 0.3
    assert all(abs(s.theta_rad) < 1e-9 for s in states if s.time_s < latency_s - 1e-6)


def test_progressive_full_tilt_reaches_a_few_metres_per_second_forward() -> None:
    rng = np.random.default_rng(4)
    for yaw in (0.0, math.pi / 2, -2.0):
        states = run(
            hovering(QUIET, yaw=yaw),
            ActuatorCommand(pitch=-1.0, progressive=True, fly=True),
            10.0,
            QUIET,
            rng,
        )
        final = states[-1]
        fwd, right = fwd_right(final)
        expected = GRAVITY_M_S2 * math.tan(QUIET.euler_angle_max_rad) / QUIET.drag_per_s
        assert 3.0 < expected < 4.5
        assert fwd == pytest.approx(expected, rel=0.03)
        assert abs(right) < 0.05
        assert final.theta_rad == pytest.approx(-QUIET.euler_angle_max_rad, abs=1e-3)
        assert final.ctrl_state is CtrlState.FLYING


def test_roll_right_moves_along_world_x_at_yaw_zero() -> None:
    rng = np.random.default_rng(5)
    final = run(
        hovering(QUIET), ActuatorCommand(roll=0.5, progressive=True, fly=True), 3.0, QUIET, rng
    )[-1]
    vx, vy, _ = final.velocity_m_s
    assert vx > 1.0
    assert abs(vy) < 0.05
    assert final.phi_rad > 0.0  # right side down
    assert final.position_m[0] > 1.0


def test_yaw_positive_turns_clockwise_at_control_yaw() -> None:
    rng = np.random.default_rng(6)
    states = run(
        hovering(QUIET), ActuatorCommand(yaw=0.5, progressive=True, fly=True), 1.0, QUIET, rng
    )
    final = states[-1]
    assert final.yaw_rate_rad_s == pytest.approx(-0.5 * QUIET.control_yaw_rad_s, rel=0.02)
    assert final.yaw_rad < -0.5


def test_gaz_climbs_at_vz_max_and_stops_at_altitude_max() -> None:
    rng = np.random.default_rng(7)
    cmd = ActuatorCommand(gaz=1.0, progressive=True, fly=True)
    states = run(hovering(QUIET), cmd, 2.0, QUIET, rng)
    assert states[-1].velocity_m_s[2] == pytest.approx(QUIET.control_vz_max_m_s, rel=0.02)
    states = run(states[-1], cmd, 6.0, QUIET, rng)
    assert max(s.altitude_m for s in states) < QUIET.altitude_max_m + 0.15
    assert states[-1].velocity_m_s[2] == pytest.approx(0.0, abs=0.01)


def test_hover_brings_the_drone_to_rest_in_about_a_second() -> None:
    rng = np.random.default_rng(8)
    moving = run(
        hovering(QUIET), ActuatorCommand(pitch=-1.0, progressive=True, fly=True), 4.0, QUIET, rng
    )[-1]
    assert fwd_right(moving)[0] > 2.0
    t0 = moving.time_s
    states = run(moving, HOVER_COMMAND, 3.0, QUIET, rng)
    speed_at = {round(s.time_s - t0, 3): math.hypot(*fwd_right(s)) for s in states}
    assert speed_at[0.5] > 0.5  # latency plus tilting back: not instant
    assert speed_at[1.5] < 0.1
    assert max(v for t, v in speed_at.items() if t >= 2.0) < 0.03
    assert states[-1].ctrl_state is CtrlState.HOVERING


@pytest.mark.parametrize("seed", [10, 11, 12, 13])
def test_hover_drift_stays_bounded_over_30_s(seed: int) -> None:
    params = DynamicsParams()
    rng = np.random.default_rng(seed)
    states = run(hovering(params), HOVER_COMMAND, 30.0, params, rng)
    xy = np.array([s.position_m[:2] for s in states])
    speeds = np.hypot(*np.array([s.velocity_m_s[:2] for s in states]).T)
    assert np.max(np.hypot(xy[:, 0], xy[:, 1])) < 0.5
    # Slow enough for the paper's halting-slot test (|v| < 0.04 m/s per axis) most of the time.
    assert np.mean(speeds < 0.04) > 0.9
    assert np.max(speeds) < 0.06
    # But it does drift: not a frozen drone.
    assert np.max(np.hypot(xy[:, 0], xy[:, 1])) > 0.005


def test_zero_progressive_command_slides_more_than_hover() -> None:
    params = DynamicsParams(max_substep_s=0.01)
    hover_d, slide_d = [], []
    for seed in range(6):
        s_hover = run(
            hovering(params), HOVER_COMMAND, 10.0, params, np.random.default_rng(seed), dt_s=0.01
        )
        # A drone that has taken off has its trim error drawn; reuse that state.
        taken_off = run(
            SimState.initial(), HOVER_COMMAND, 4.0, params, np.random.default_rng(seed), dt_s=0.01
        )
        start = dataclasses.replace(taken_off[-1], position_m=(0.0, 0.0, 1.0))
        s_slide = run(
            start,
            ActuatorCommand(progressive=True, fly=True),
            10.0,
            params,
            np.random.default_rng(seed),
        )
        hover_d.append(math.hypot(*s_hover[-1].position_m[:2]))
        slide_d.append(math.hypot(*s_slide[-1].position_m[:2]))
    assert np.median(slide_d) > 3.0 * np.median(hover_d)
    assert np.median(slide_d) > 0.15


def test_emergency_cuts_the_motors_and_the_drone_falls() -> None:
    rng = np.random.default_rng(20)
    params = DynamicsParams()
    cmd = ActuatorCommand(progressive=False, fly=True, emergency=True)
    states = run(hovering(params, z=1.0), cmd, 1.5, params, rng)
    cut = next(s for s in states if s.emergency)
    assert cut.time_s == pytest.approx(params.command_latency_s, abs=0.01)
    assert cut.ctrl_state is CtrlState.DEFAULT and not cut.is_flying
    landed = next(s for s in states if s.altitude_m == 0.0)
    fall_s = landed.time_s - cut.time_s
    assert fall_s == pytest.approx(math.sqrt(2 * 1.0 / GRAVITY_M_S2), abs=0.03)
    assert min(s.velocity_m_s[2] for s in states) < -4.0  # a fall, not a descent
    # Still in emergency on the ground; clearing it leaves the drone LANDED, not flying.
    assert states[-1].emergency
    cleared = run(states[-1], ActuatorCommand(fly=False), 0.5, params, rng)[-1]
    assert not cleared.emergency and cleared.ctrl_state is CtrlState.LANDED


def test_landing_descends_and_lands() -> None:
    rng = np.random.default_rng(21)
    params = DynamicsParams()
    states = run(hovering(params, z=1.0), LAND_COMMAND, 5.0, params, rng)
    assert states[40].ctrl_state is CtrlState.TRANS_LANDING
    down = next(s for s in states if s.ctrl_state is CtrlState.LANDED)
    assert down.altitude_m == 0.0
    assert 1.0 / params.landing_vz_m_s < down.time_s < 1.0 / params.landing_vz_m_s + 1.0
    assert states[-1].ctrl_state is CtrlState.LANDED and not states[-1].is_flying
    # No vertical free fall: the descent rate stays near landing_vz.
    assert min(s.velocity_m_s[2] for s in states) > -params.landing_vz_m_s - 0.05


def test_wind_pushes_the_drone_downwind() -> None:
    params = dataclasses.replace(QUIET, wind_m_s=(1.0, 0.0))
    rng = np.random.default_rng(22)
    hover = run(hovering(params), HOVER_COMMAND, 10.0, params, rng)[-1]
    free = run(hovering(params), ActuatorCommand(progressive=True, fly=True), 10.0, params, rng)[-1]
    # The optical-flow hold fights the wind but does not cancel it (P-only hold).
    assert 0.05 < hover.velocity_m_s[0] < 0.5
    assert abs(hover.velocity_m_s[1]) < 0.02
    # Without the hold the drone drifts with the wind.
    assert free.velocity_m_s[0] > 0.9
    assert free.position_m[0] > 3.0 * hover.position_m[0] > 0.0


def test_gusts_make_hover_wander_more() -> None:
    calm = DynamicsParams()
    gusty = dataclasses.replace(calm, gust_std_m_s=1.0)
    d_calm = [
        np.std(
            [
                s.velocity_m_s[0]
                for s in run(hovering(calm), HOVER_COMMAND, 10.0, calm, np.random.default_rng(k))
            ]
        )
        for k in range(3)
    ]
    d_gusty = [
        np.std(
            [
                s.velocity_m_s[0]
                for s in run(hovering(gusty), HOVER_COMMAND, 10.0, gusty, np.random.default_rng(k))
            ]
        )
        for k in range(3)
    ]
    assert np.median(d_gusty) > 3.0 * np.median(d_calm)


def test_ground_effect_makes_low_hover_shaky() -> None:
    params = DynamicsParams()
    high = run(hovering(params, z=1.0), HOVER_COMMAND, 10.0, params, np.random.default_rng(30))
    low = run(hovering(params, z=0.08), HOVER_COMMAND, 10.0, params, np.random.default_rng(30))
    std_high = np.std([s.velocity_m_s[0] for s in high])
    std_low = np.std([s.velocity_m_s[0] for s in low])
    assert std_low > 3.0 * std_high


def test_battery_drains_faster_when_flying() -> None:
    params = DynamicsParams(max_substep_s=0.05)
    rng = np.random.default_rng(31)
    flown = run(hovering(params), HOVER_COMMAND, 60.0, params, rng, dt_s=0.05)[-1]
    idle = run(SimState.initial(), ActuatorCommand(), 60.0, params, rng, dt_s=0.05)[-1]
    assert 100.0 - flown.battery_pct == pytest.approx(60.0 * params.battery_drain_flying_pct_s)
    assert 100.0 - idle.battery_pct == pytest.approx(60.0 * params.battery_drain_idle_pct_s)


def test_empty_battery_lands_and_refuses_takeoff() -> None:
    params = dataclasses.replace(DynamicsParams(), battery_land_pct=10.0)
    rng = np.random.default_rng(32)
    low = dataclasses.replace(hovering(params), battery_pct=10.5)
    states = run(low, HOVER_COMMAND, 10.0, params, rng, dt_s=0.02)
    assert states[-1].ctrl_state is CtrlState.LANDED
    again = run(states[-1], HOVER_COMMAND, 3.0, params, rng)[-1]
    assert again.ctrl_state is CtrlState.LANDED and again.altitude_m == 0.0


def test_link_lost_command_hovers_then_lands() -> None:
    params = DynamicsParams()
    last = ActuatorCommand(pitch=-0.3, progressive=True, fly=True)
    assert link_lost_command(last, 1.0, params) == last
    assert link_lost_command(last, 2.5, params) == HOVER_COMMAND
    assert link_lost_command(last, 6.0, params) == LAND_COMMAND
    # Driven through step, a silent link ends on the ground.
    rng = np.random.default_rng(33)
    state = hovering(params)
    for i in range(round(10.0 / 0.02)):
        state = step(state, link_lost_command(last, i * 0.02, params), 0.02, params, rng)
    assert state.ctrl_state is CtrlState.LANDED


def test_same_seed_same_flight_and_long_steps_are_substepped() -> None:
    params = DynamicsParams()
    cmd = ActuatorCommand(pitch=-0.5, roll=0.2, progressive=True, fly=True)
    a = run(SimState.initial(), cmd, 5.0, params, np.random.default_rng(40))[-1]
    b = run(SimState.initial(), cmd, 5.0, params, np.random.default_rng(40))[-1]
    assert a == b
    # One 1 s step behaves like many small ones (same physics, different noise draws).
    small = run(hovering(QUIET), cmd, 1.0, QUIET, np.random.default_rng(41))[-1]
    big = step(hovering(QUIET), cmd, 1.0, QUIET, np.random.default_rng(41))
    assert big.time_s == pytest.approx(1.0)
    assert np.allclose(big.velocity_m_s, small.velocity_m_s, atol=0.02)


def test_step_rejects_negative_dt() -> None:
    with pytest.raises(ValueError):
        step(
            SimState.initial(), ActuatorCommand(), -0.01, DynamicsParams(), np.random.default_rng(0)
        )


def _airborne_one_metre_short(seed: int) -> tuple[SimState, np.random.Generator]:
    """Taken off for real (so the trim error is drawn), then placed 1 m behind the target."""
    rng = np.random.default_rng(seed)
    state = run(SimState.initial(), HOVER_COMMAND, 4.0, DynamicsParams(), rng, dt_s=0.01)[-1]
    return dataclasses.replace(state, position_m=(0.0, -1.0, state.altitude_m)), rng


def _fly_to_origin(seed: int, controller: str) -> tuple[float, float]:
    """Fly to (0, 0) with true-position feedback; returns (overshoot_m, final error_m)."""
    params = DynamicsParams()
    state, rng = _airborne_one_metre_short(seed)
    cmd, moving_until_s = HOVER_COMMAND, -1.0
    ys, errs = [], []
    for i in range(3000):  # 30 s at 100 Hz
        t = i * 0.01
        x, y, _ = state.position_m
        fwd, right = world_to_heading(-x, -y, state.yaw_rad)
        err = math.hypot(fwd, right)
        if controller == "p":
            # A plain proportional PCMD on the position error, always progressive.
            cmd = ActuatorCommand(
                pitch=float(np.clip(-0.5 * fwd, -1, 1)),
                roll=float(np.clip(0.5 * right, -1, 1)),
                progressive=True,
                fly=True,
            )
        elif t >= moving_until_s:
            # Move-then-halt (the paper's motion slicing): a short move, then hover until
            # the drone has stopped, then look again.
            cmd = HOVER_COMMAND
            vx, vy, _ = state.velocity_m_s
            if abs(vx) < 0.04 and abs(vy) < 0.04 and err >= 0.05:
                moving_until_s = t + min(1.5, max(0.2, math.sqrt(err)))
                cmd = ActuatorCommand(
                    pitch=-0.1 * fwd / err, roll=0.1 * right / err, progressive=True, fly=True
                )
        state = step(state, cmd, 0.01, params, rng)
        ys.append(state.position_m[1])
        errs.append(math.hypot(*state.position_m[:2]))
    return max(ys), float(np.mean(errs[-300:]))


@pytest.mark.parametrize("seed", [50, 51, 52])
def test_latency_and_lag_make_a_plain_p_controller_overshoot_but_slicing_converges(
    seed: int,
) -> None:
    p_overshoot, _ = _fly_to_origin(seed, "p")
    sliced_overshoot, sliced_error = _fly_to_origin(seed, "slicing")
    assert p_overshoot > 0.3  # sails well past the target (lag + latency + light drag)
    assert sliced_overshoot < 0.08
    assert sliced_error < 0.06  # ends within the paper's 5 cm box, give or take drift


def test_an_airborne_start_carries_a_take_off_trim_error() -> None:
    # A scenario that starts in the air must fly like a drone that took off: with the
    # per-flight trim error, the same for the fake drone and the harness (seeded).
    import statistics

    from ardrone_autoland.sim.fake_drone import initial_state
    from ardrone_autoland.sim.scenario import Scenario

    states = [initial_state(Scenario(seed=s, start_airborne=True)) for s in range(200)]
    pitch = [st.trim_error_rad[0] for st in states]
    roll = [st.trim_error_rad[1] for st in states]
    std = Scenario().dynamics.trim_error_std_rad
    assert statistics.pstdev(pitch) == pytest.approx(std, rel=0.2)
    assert statistics.pstdev(roll) == pytest.approx(std, rel=0.2)
    again = initial_state(Scenario(seed=7, start_airborne=True))
    assert again.trim_error_rad == states[7].trim_error_rad
