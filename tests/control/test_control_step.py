"""Properties of step(): bounded, finite, never climbing in DESCEND, always ends landing."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_autoland.control import (
    Command,
    ControllerConfig,
    ControllerState,
    Observation,
    Phase,
    step,
)
from ardrone_autoland.estimation import Estimate

anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
sane = st.floats(-3.0, 3.0, allow_nan=False)
small = st.floats(-0.2, 0.2, allow_nan=False)


@st.composite
def observations(draw: st.DrawFn, t: float, wild: bool) -> Observation:
    f = anything if wild else sane
    pos = (draw(f), draw(f), draw(st.floats(0.0, 3.0)) if not wild else draw(anything))
    vel = (draw(f if wild else small), draw(f if wild else small), draw(f if wild else small))
    seen = draw(st.booleans())
    est = Estimate(t, pos, vel, draw(f), (0.01, 0.01, 0.01), t - 0.05 if seen else None)
    return Observation(
        time_s=t,
        estimate=est,
        navdata_time_s=t - draw(st.sampled_from([0.0, 0.01, 0.2, 5.0]))
        if draw(st.integers(0, 20))
        else t,
        battery_pct=draw(st.sampled_from([100.0, 60.0, 5.0]))
        if draw(st.integers(0, 20)) == 0
        else 80.0,
        flying=draw(st.integers(0, 30)) != 0,
        emergency=draw(st.integers(0, 50)) == 0,
    )


def _bounded(cmd: Command) -> bool:
    values = (cmd.roll, cmd.pitch, cmd.gaz, cmd.yaw)
    return all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in values)


@settings(max_examples=60, deadline=None)
@given(st.data(), st.sampled_from(["slicing", "pid"]), st.booleans())
def test_step_is_bounded_finite_and_never_climbs_in_descend(
    data: st.DataObject, strategy: str, wild: bool
) -> None:
    cfg = ControllerConfig(strategy=strategy)  # type: ignore[arg-type]
    state = ControllerState()
    t = 0.0
    for _ in range(40):
        t += data.draw(st.floats(0.0, 0.2))
        obs = data.draw(observations(t, wild))
        before = state.phase
        cmd, state = step(state, obs, cfg)
        assert _bounded(cmd)
        assert sum((cmd.hover, cmd.land, cmd.emergency)) <= 1
        if state.phase is Phase.DESCEND and before is Phase.DESCEND:
            assert cmd.gaz <= 0.0
        if state.phase.terminal:
            assert cmd.land or cmd.emergency


@settings(max_examples=25, deadline=None)
@given(st.data(), st.sampled_from(["slicing", "pid"]))
def test_always_ends_in_land_or_abort(data: st.DataObject, strategy: str) -> None:
    cfg = ControllerConfig(strategy=strategy)  # type: ignore[arg-type]
    steps = data.draw(st.lists(st.floats(0.05, 2.0), min_size=5, max_size=12))
    templates = [data.draw(observations(0.0, False)) for _ in range(len(steps))]
    state = ControllerState()
    t = 0.0
    cmd = Command()
    i = 0
    # Any sequence of sane observations, however unlucky, ends by the mission timeout.
    while t < cfg.timeout_s + 2.0:
        t += steps[i % len(steps)]
        o = templates[i % len(templates)]
        fix = None if o.estimate.last_fix_s is None else t - 0.05
        est = Estimate(
            t,
            o.estimate.position_m,
            o.estimate.velocity_m_s,
            o.estimate.yaw_rad,
            o.estimate.position_std_m,
            fix,
        )
        nav = None if o.navdata_time_s is None else t - (o.time_s - o.navdata_time_s)
        obs = Observation(t, est, nav, o.battery_pct, o.flying, o.emergency)
        cmd, state = step(state, obs, cfg)
        i += 1
    assert state.phase in (Phase.TOUCHDOWN, Phase.ABORT)
    assert cmd.land or cmd.emergency


def test_time_going_backwards_hovers() -> None:
    est = Estimate(1.0, (0.3, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), 0.95)
    cfg = ControllerConfig()
    _, s = step(ControllerState(), Observation(1.0, est, 1.0), cfg)
    cmd, s2 = step(s, Observation(0.5, est, 0.5), cfg)
    assert cmd.hover and s2 is s


def _centre_obs(t: float, x: float, vx: float = 0.0) -> Observation:
    est = Estimate(t, (x, 0.0, 1.0), (vx, 0.0, 0.0), 0.0, (0.01, 0.01, 0.01), t - 0.05)
    return Observation(t, est, t)


def test_slicing_alternates_hover_and_moves_towards_the_marker() -> None:
    cfg = ControllerConfig()
    state = ControllerState()
    kinds = []
    for i in range(40):
        cmd, state = step(state, _centre_obs(i * 0.03, 0.2), cfg)
        kinds.append("H" if cmd.hover else "M")
        if not cmd.hover:
            # The marker is at -x from the drone; at yaw 0, world -x is to the left: roll < 0.
            assert cmd.roll < 0 and abs(cmd.pitch) < 1e-9
    assert state.phase is Phase.CENTER
    assert kinds[0] == "H" and "M" in kinds
    assert "".join(kinds).count("HM") >= 2  # halting, moving, halting, moving ...


def test_wind_mode_after_slots_make_no_headway() -> None:
    # The drone stays 20 cm off, at rest, slot after slot: switch to the active hold,
    # whose velocity integral then builds up against the (unseen) wind.
    cfg = ControllerConfig()
    state = ControllerState()
    t = 0.0
    for _ in range(2000):
        t += 0.03
        cmd, state = step(state, _centre_obs(t, 0.2), cfg)
        if state.active_halt:
            break
    assert state.active_halt and state.slicing.slots > cfg.max_slots
    for _ in range(30):
        t += 0.03
        cmd, state = step(state, _centre_obs(t, 0.2), cfg)
        assert not cmd.hover
    assert state.velocity_integral[0] < -0.05  # pushing towards -x, the marker
    no_wind = ControllerConfig(adaptive_halt=False)
    state = ControllerState()
    for i in range(2000):
        _, state = step(state, _centre_obs(i * 0.03, 0.2), no_wind)
    assert not state.active_halt


def test_stalled_approach_switches_to_wind_mode() -> None:
    cfg = ControllerConfig()
    state = ControllerState()
    t = 0.0
    est = Estimate(0.0, (0.5, 0.0, 1.2), (0.0, 0.0, 0.0), 0.0, (0.1, 0.1, 0.1), None)
    while t < cfg.approach_stall_s - 0.1:
        t += 0.03
        _, state = step(state, Observation(t, est, t), cfg)
    assert state.phase is Phase.APPROACH and not state.active_halt
    assert state.velocity_integral == (0.0, 0.0)  # no integral in still air
    for _ in range(20):
        t += 0.03
        _, state = step(state, Observation(t, est, t), cfg)
    assert state.active_halt and state.velocity_integral[0] < 0.0  # pushes towards -x
