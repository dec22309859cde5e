"""The landing phases as data: configuration, controller state and the transitions.

Transitions are decided first, from the observation alone; the command for the resulting
phase is then computed by :mod:`control.step`. Global aborts (emergency, link, battery,
timeout) are checked before anything else and win over every non-terminal phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from ardrone_autoland.control.pid import ALTITUDE_PID, YAW_PID, PidConfig, PidState
from ardrone_autoland.control.predict import SentCommand
from ardrone_autoland.control.slicing import SlicingConfig, SlicingState
from ardrone_autoland.control.types import AbortReason, Observation, Phase
from ardrone_autoland.geometry import wrap_angle

Strategy = Literal["slicing", "pid"]
STRATEGIES: tuple[str, ...] = ("slicing", "pid")

# APPROACH's position PID: outputs a velocity set-point in m/s for the velocity loop.
APPROACH_PID = PidConfig(kp=0.8, ki=0.0, kd=0.0, output_limit=0.5)
# The "pid" strategy's position PID: PCMD tilt per metre (eqs. 20-21), derivative on the
# filtered velocity. Tuned like a hand-tuned PID would be: brisk, lightly damped. These
# gains and the integral clamp are ours (the paper's are not in the text we have). The
# clamp lets the integral reach ki * 2.0 = 0.1 of PCMD (0.02 rad): a trim error of up to
# 3x the nominal (the envelope's 0.012 rad std). At 0.3 it reached 0.015, and over the
# envelope the PID timed out in CENTER, 9-17 cm off (seed 4242: 14/20 with 4 timeouts;
# 17/20 and none with 2.0).
XY_PID = PidConfig(kp=0.5, ki=0.05, kd=0.25, output_limit=0.35, integral_limit=2.0)
# The landing's yaw PID: the paper's kp 0.5 (YAW_PID) turns at 0.9 rad/s per rad of error
# and spent 1.5-2.5 s of every landing in ALIGN (seed 4242, 20 trials: 9.9 s mean landing);
# kp 1.0 lands 0.7 s sooner on the same trials, and its loop (1.75 rad/s per rad through
# the yaw-rate lag) keeps about 45 deg of phase margin at 300 ms command latency.
LANDING_YAW_PID = replace(YAW_PID, kp=1.0)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    strategy: Strategy = "slicing"
    target_yaw_rad: float = 0.0  # landing heading in the marker frame
    # The paper's thresholds (Fig. 9).
    center_tolerance_m: float = 0.05
    settle_speed_m_s: float = 0.04
    align_tolerance_rad: float = 0.05
    touchdown_altitude_m: float = 0.2
    # Hysteresis: ALIGN / DESCEND go back to CENTER only beyond this (not at 5.01 cm).
    recenter_tolerance_m: float = 0.09
    # A marker fix younger than this counts as "marker seen" (covers the video latency).
    marker_fresh_s: float = 0.5
    marker_lost_s: float = 2.0  # unseen this long while centring/descending: SEARCH
    link_timeout_s: float = 1.0
    battery_min_pct: float = 10.0
    timeout_s: float = 60.0
    # APPROACH: a PID on the estimated position gives a velocity set-point.
    approach_pid: PidConfig = APPROACH_PID
    arrive_radius_m: float = 0.15
    # SEARCH: climb, then a square around the given position, then give up.
    search_altitude_m: float = 1.8
    search_radius_m: float = 0.4
    search_leg_s: float = 2.5
    search_timeout_s: float = 20.0
    # CENTER: the paper's motion slicing, or a plain PID for comparison.
    slicing: SlicingConfig = field(default_factory=SlicingConfig)
    xy_pid: PidConfig = XY_PID
    # ALIGN / DESCEND hold the centre with a gentle proportional velocity set-point.
    hold_kp: float = 1.0
    hold_max_speed_m_s: float = 0.08
    # The velocity integral also runs while holding the centre in ALIGN / DESCEND: it
    # learns the per-flight trim error, which a P hold turns into a 2-4 cm steady offset.
    hold_integral: bool = True
    # Gusts: once the descent has been pushed off the centre (ControllerState.gusty), the
    # hold's velocity loop uses this gain instead of velocity_kp (stiffer from the start
    # rings with the command latency in still air).
    hold_velocity_kp: float = 1.6
    yaw_pid: PidConfig = LANDING_YAW_PID
    altitude_pid: PidConfig = ALTITUDE_PID
    # The paper descends towards z = 0, which slows down to a crawl near the floor; aiming
    # below it keeps the PID (and its gains) but arrives in about half the time.
    descend_setpoint_m: float = -0.4
    # DESCEND starts once the yaw error is below this (the paper waits for the 0.05 rad
    # alignment; turning about the centred camera keeps the marker in view, so descending
    # while the yaw PID finishes is safe). Touchdown still waits for alignment.
    descend_yaw_tolerance_rad: float = 0.35
    # Below this the marker no longer fits in the image (13 cm at 0.3 m fills the 360 px
    # height): keep descending on the filter instead of searching.
    blind_altitude_m: float = 0.4
    min_descent_gaz: float = 0.0  # 0 = the paper's pure PID; e.g. 0.25 = at least 25 %
    # The gate before the blind end of the descent: the descent waits at gate_altitude_m,
    # where the marker is still seen, until the position predicted gate_lead_s ahead (the
    # command latency plus the 0.2 s fall) is within gate_tolerance_m; then it commits:
    # it goes through the blind band at blind_descent_gaz or faster without pausing (a
    # pause only lets the estimate drift) and cuts the motors at the touchdown height.
    # After gate_max_wait_s the gate falls back to the loose over-centre test.
    # gate_altitude_m = 0 disables the gate (the motors are cut anywhere inside the
    # touchdown tolerance). Why it exists, with the measurements: docs/tuning.md.
    gate_altitude_m: float = 0.55
    gate_tolerance_m: float = 0.02
    gate_lead_s: float = 0.3
    # The gate opens the first moment the landing point is inside it, so commits sit at
    # its edge, and the longer the drone's delay the further it drifts from there before
    # its hold acts: the tolerance shrinks in proportion as the landing lead grows past
    # gate_lead_s (2 cm at 0.3 s, 1.2 cm at 0.5 s: 300 ms of command latency). Measured
    # in docs/tuning.md ("The gate's tolerance").
    gate_tolerance_per_lead: bool = True
    gate_max_wait_s: float = 8.0
    # The gate opens only slower than this (0: twice settle_speed_m_s): the landing point
    # leads by the delay, but the blind band takes a second to cross.
    gate_max_speed_m_s: float = 0.0
    # Committed, the motors are cut only when the landing point (the position predicted
    # gate_lead_s ahead) is within touchdown_tolerance_m; else the descent holds just
    # above the touchdown height, for up to touchdown_max_wait_s after the gate (then
    # it lands anyway: hovering blind only lets the estimate drift).
    touchdown_tolerance_m: float = 0.035
    touchdown_max_wait_s: float = 3.0
    # The hold happens this far above the touchdown height: the climb rate lags gaz by
    # ~0.3 s, so a hold started lower sinks towards the ground effect.
    touchdown_hold_margin_m: float = 0.05
    # Sunk this far below the touchdown height (in the ground effect, where the hold has
    # little authority and only swings): cut now, aligned, wherever the landing point is.
    ground_cut_margin_m: float = 0.07
    gate_integral: bool = True  # the velocity integral runs while waiting at the gate
    # Uncommitted below the gate altitude where the gate cannot open (sunk past it into
    # the blind band, or the marker out of sight), before gate_max_wait_s: climb back
    # towards the gate altitude, where a fix can open it, instead of landing blind.
    climb_back: bool = True
    # The descent stops for the gate where it will have sunk to after the measured
    # command latency plus this, the climb rate's lag behind gaz (the envelope's
    # 0.2-0.6 s; 0: the landing lead instead, which ignores that lag).
    gate_climb_lag_s: float = 0.45
    gate_in_calm: bool = True  # False: the gate only once gusts pushed the descent off
    blind_descent_gaz: float = 0.6
    # Velocity loop turning a world velocity set-point into PCMD tilt:
    # tilt = ff * v_des + kp * (v_des - v), in PCMD units per m/s, limited to max_tilt.
    velocity_ff: float = 0.25
    velocity_kp: float = 0.8
    # Integral of the velocity error (PCMD per m/s per s): learns the trim error and the
    # wind, which a progressive command does not compensate by itself.
    velocity_ki: float = 0.4
    velocity_integral_limit: float = 0.2
    max_tilt: float = 0.35
    # Once the drone's response to commands has been measured in flight
    # (Observation.response), the velocity gains are held gain_margin below the gain at
    # which the loop would oscillate with that delay (control/robust.py; 0 = no limit).
    # The model adds estimate_delay_s (the filter's velocity lags the navdata) and the
    # drag model_drag_per_s; the landing point leads by the measured delay plus
    # fall_time_s (the 0.2 s drop after the cut), or gate_lead_s if that is longer.
    gain_margin: float = 2.2
    # The position hold (hold_kp) is scaled by reference_delay_s / measured delay (latency
    # + attitude lag + estimate_delay_s) once that delay is longer than the one it was
    # tuned at (0 = never scaled). The velocity integral is not: it learns the trim error,
    # slowly, and a weaker one let a 300 ms drone slide 5 cm off during the descent.
    reference_delay_s: float = 0.3
    estimate_delay_s: float = 0.05
    model_drag_per_s: float = 0.58
    fall_time_s: float = 0.2
    # The hold acts on the estimate predicted over the measured delay from the commands
    # already sent (control/predict.py); the model's hover is the firmware's velocity
    # hold at model_hover_gain_per_s.
    predict_delay: bool = True
    model_hover_gain_per_s: float = 3.2
    # Progressive commands add the tilt that cancels the trim error once the flight has
    # measured it (Observation.response.trim_rad); the velocity integral starts over then.
    # Both measured over the envelope: docs/tuning.md, seed 2718.
    learn_trim: bool = True
    trim_refit_rad: float = 0.001  # a fit this far from the last one restarts the integral
    # Wind: when a halting slot times out (the drone's own hover cannot stop it) or more
    # than max_slots slots have not centred the drone, centre and hold with the velocity
    # loop and its integral (which learns the wind) for the rest of the landing.
    adaptive_halt: bool = True
    max_slots: int = 8
    approach_stall_s: float = 6.0  # APPROACH / SEARCH legs longer than this: wind mode
    wind_center_speed_m_s: float = 0.15  # hold-loop speed limit for centring in wind
    # The paper turns the motors off below the touchdown height (the AR.Drone is built to
    # drop 20 cm): the firmware's landing manoeuvre would drift for half a second in the
    # ground effect first. False sends a normal land command instead.
    touchdown_cut_motors: bool = True

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, not {self.strategy!r}")


@dataclass(frozen=True, slots=True)
class ControllerState:
    phase: Phase = Phase.APPROACH
    phase_since_s: float | None = None
    start_s: float | None = None
    last_time_s: float | None = None
    reason: str | None = None
    marker_ever_seen: bool = False
    last_seen_s: float | None = None
    slicing: SlicingState = field(default_factory=SlicingState)
    x_pid: PidState = field(default_factory=PidState)
    y_pid: PidState = field(default_factory=PidState)
    yaw_pid: PidState = field(default_factory=PidState)
    altitude_pid: PidState = field(default_factory=PidState)
    transitions: int = 0
    velocity_integral: tuple[float, float] = (0.0, 0.0)  # world-frame PCMD bias
    active_halt: bool = False
    gate_since_s: float | None = None  # DESCEND reached the gate altitude at this time
    gusty: bool = False  # the descent was pushed off the centre: stiffer hold from now on
    committed_s: float | None = None  # passed the gate then: the descent goes on to touchdown
    sent: tuple[SentCommand, ...] = ()  # the commands of the last delay, oldest first
    trim_applied: tuple[float, float] | None = None  # the measured trim in the commands

    @property
    def done(self) -> bool:
        return self.phase.terminal

    @property
    def committed(self) -> bool:
        return self.committed_s is not None


def marker_seen(obs: Observation, config: ControllerConfig) -> bool:
    age = obs.estimate.fix_age_s()
    return math.isfinite(age) and age <= config.marker_fresh_s


def horizontal_error(obs: Observation) -> tuple[float, float]:
    """World-frame error target - position; the target is the marker centre (0, 0)."""
    x, y, _ = obs.estimate.position_m
    return -x, -y


def yaw_error(obs: Observation, config: ControllerConfig) -> float:
    return wrap_angle(config.target_yaw_rad - obs.estimate.yaw_rad)


def is_centred(obs: Observation, config: ControllerConfig, tolerance_m: float) -> bool:
    ex, ey = horizontal_error(obs)
    vx, vy, _ = obs.estimate.velocity_m_s
    return (
        abs(ex) < tolerance_m
        and abs(ey) < tolerance_m
        and abs(vx) < config.settle_speed_m_s
        and abs(vy) < config.settle_speed_m_s
    )


def enter(
    state: ControllerState, phase: Phase, now_s: float, reason: str | None = None
) -> ControllerState:
    """Change phase, resetting what must not leak from one phase into the next."""
    if phase is state.phase and state.phase_since_s is not None:
        return state
    return replace(
        state,
        phase=phase,
        phase_since_s=now_s,
        reason=reason,
        slicing=SlicingState(),  # a new CENTER starts with a halting slot: stop first
        x_pid=PidState(),
        y_pid=PidState(),
        yaw_pid=PidState() if phase is not state.phase else state.yaw_pid,
        altitude_pid=PidState(),
        transitions=state.transitions + 1,
        gate_since_s=None,
        committed_s=None,
    )


def global_abort(state: ControllerState, obs: Observation, config: ControllerConfig) -> str | None:
    """The abort reason that applies whatever the phase, or None."""
    if obs.emergency:
        return AbortReason.EMERGENCY
    # No navdata yet counts from the first tick (the first packets may be lost).
    since = obs.navdata_time_s if obs.navdata_time_s is not None else state.start_s
    if since is not None and obs.time_s - since > config.link_timeout_s:
        return AbortReason.LINK_LOST
    if obs.battery_pct < config.battery_min_pct:
        return AbortReason.BATTERY_LOW
    if state.start_s is not None and obs.time_s - state.start_s > config.timeout_s:
        return AbortReason.TIMEOUT
    if not obs.flying:
        return AbortReason.NOT_FLYING
    return None


def transition(
    state: ControllerState, obs: Observation, config: ControllerConfig
) -> ControllerState:
    """The phase for this tick (and the bookkeeping of when the marker was seen)."""
    now = obs.time_s
    if state.start_s is None:
        state = replace(state, start_s=now, phase_since_s=now)
    seen = marker_seen(obs, config)
    if seen:
        state = replace(state, marker_ever_seen=True, last_seen_s=now)
    if state.phase.terminal:
        return state
    reason = global_abort(state, obs, config)
    if reason is not None:
        return enter(state, Phase.ABORT, now, reason)
    phase = state.phase
    since = state.phase_since_s if state.phase_since_s is not None else now
    unseen_s = math.inf if state.last_seen_s is None else now - state.last_seen_s
    z = obs.estimate.position_m[2]
    if phase in (Phase.APPROACH, Phase.SEARCH):
        if seen:
            return enter(state, Phase.CENTER, now)
        if phase is Phase.APPROACH:
            ex, ey = horizontal_error(obs)
            if math.hypot(ex, ey) < config.arrive_radius_m:
                return enter(state, Phase.SEARCH, now)
            return state
        if now - since > config.search_timeout_s:
            why = (
                AbortReason.MARKER_LOST if state.marker_ever_seen else AbortReason.MARKER_NOT_FOUND
            )
            return enter(state, Phase.ABORT, now, why)
        return state
    # CENTER, ALIGN, DESCEND need the marker, except at the end of a descent.
    blind = phase is Phase.DESCEND and z < config.blind_altitude_m
    aligned = abs(yaw_error(obs, config)) < config.align_tolerance_rad
    if blind:
        # Committed at the gate: the position was checked where it could still be seen;
        # waiting down here for a blind estimate to agree would only let it drift.
        placed = over_centre(obs, config)
        if gate_enabled(config, state):
            # After touchdown_max_wait_s blind, land anyway: hovering blind only drifts.
            placed = landing_point_ok(obs, config) or bottom_wait_over(state, obs, config)
        if z < config.touchdown_altitude_m and aligned and placed:
            return enter(state, Phase.TOUCHDOWN, now)
        if z < config.touchdown_altitude_m - config.ground_cut_margin_m and aligned:
            return enter(state, Phase.TOUCHDOWN, now)
        return state
    if unseen_s > config.marker_lost_s:
        return enter(state, Phase.SEARCH, now)
    if not seen:
        return state  # coast on the filter a little; the command hovers
    may_descend = abs(yaw_error(obs, config)) < max(
        config.descend_yaw_tolerance_rad, config.align_tolerance_rad
    )
    if phase is Phase.CENTER:
        if is_centred(obs, config, config.center_tolerance_m):
            return enter(state, Phase.DESCEND if may_descend else Phase.ALIGN, now)
        return state
    if not is_centred_loose(obs, config):
        return enter(state, Phase.CENTER, now)
    if phase is Phase.ALIGN:
        return enter(state, Phase.DESCEND, now) if may_descend else state
    # DESCEND
    if z < config.touchdown_altitude_m and aligned and over_centre(obs, config):
        return enter(state, Phase.TOUCHDOWN, now)
    if abs(yaw_error(obs, config)) > 1.5 * max(
        config.descend_yaw_tolerance_rad, config.align_tolerance_rad
    ):
        return enter(state, Phase.ALIGN, now)
    return state


def over_centre(obs: Observation, config: ControllerConfig) -> bool:
    """Within the centring tolerance and not sliding off: the descent goes on only then."""
    ex, ey = horizontal_error(obs)
    vx, vy, _ = obs.estimate.velocity_m_s
    slow = math.hypot(vx, vy) < 2.0 * config.settle_speed_m_s
    return abs(ex) < config.center_tolerance_m and abs(ey) < config.center_tolerance_m and slow


def gate_enabled(config: ControllerConfig, state: ControllerState) -> bool:
    """The gate applies once gusts have pushed the descent off the centre (``gusty``): in
    calm air the P hold settles off the centre by the trim error over / kp (2-4 cm in
    a few tenths of a second, measured), so a wait at the gate cost accuracy there
    (0.9 -> 1.5-2 cm mean over 20 trials) while the old descent lands within ~1 cm."""
    wanted = state.gusty or config.gate_in_calm
    return wanted and config.gate_altitude_m > config.blind_altitude_m


def climbs_back(state: ControllerState, obs: Observation, config: ControllerConfig) -> bool:
    """Uncommitted below the gate where it cannot open (blind, or the marker out of
    sight), and the gate's wait not over: the descent climbs back to the gate
    (``climb_back``)."""
    z = obs.estimate.position_m[2]
    if not (config.climb_back and gate_enabled(config, state)):
        return False
    if state.committed_s is not None or z >= config.gate_altitude_m:
        return False
    since = state.gate_since_s if state.gate_since_s is not None else state.phase_since_s
    if since is not None and obs.time_s - since > config.gate_max_wait_s:
        return False
    return z < config.blind_altitude_m or not marker_seen(obs, config)


def bottom_wait_over(state: ControllerState, obs: Observation, config: ControllerConfig) -> bool:
    """Waited ``touchdown_max_wait_s`` since the gate (committed, or reached) for a good
    landing point: from then on a blind descent no longer waits (it lands)."""
    since = state.committed_s if state.committed_s is not None else state.gate_since_s
    if since is None:
        since = state.phase_since_s  # DESCEND began below the gate (recentred down low)
    return since is None or obs.time_s - since > config.touchdown_max_wait_s


def landing_point(obs: Observation, config: ControllerConfig) -> tuple[float, float]:
    """Where the drone would land if the motors were cut now: the estimate ``gate_lead_s``
    ahead (the command latency plus the 0.2 s fall) at the current velocity."""
    x, y, _ = obs.estimate.position_m
    vx, vy, _ = obs.estimate.velocity_m_s
    lead = landing_lead_s(obs, config)
    return x + vx * lead, y + vy * lead


def landing_lead_s(obs: Observation, config: ControllerConfig) -> float:
    """How far ahead the landing point is predicted: the measured delay plus the fall."""
    if obs.response is None:
        return config.gate_lead_s
    return max(config.gate_lead_s, obs.response.latency_s + config.fall_time_s)


def landing_point_ok(obs: Observation, config: ControllerConfig) -> bool:
    """The landing point within ``touchdown_tolerance_m``, and not sliding (the lead is a
    straight-line guess: at speed it is not worth much)."""
    vx, vy, _ = obs.estimate.velocity_m_s
    slow = math.hypot(vx, vy) < 2.0 * config.settle_speed_m_s
    return slow and math.hypot(*landing_point(obs, config)) < config.touchdown_tolerance_m


def gate_tolerance(obs: Observation, config: ControllerConfig) -> float:
    """``gate_tolerance_m`` at a landing lead of ``gate_lead_s``, smaller in proportion to
    a longer lead (a longer measured delay), with ``gate_tolerance_per_lead``."""
    if not config.gate_tolerance_per_lead:
        return config.gate_tolerance_m
    return config.gate_tolerance_m * config.gate_lead_s / landing_lead_s(obs, config)


def gate_open(obs: Observation, config: ControllerConfig) -> bool:
    """Tightly over the centre where it will land: the position predicted the landing
    lead ahead within ``gate_tolerance``, slow, aligned, with a fresh marker fix."""
    x, y, _ = obs.estimate.position_m
    vx, vy, _ = obs.estimate.velocity_m_s
    px, py = landing_point(obs, config)
    limit = (
        config.gate_max_speed_m_s
        if config.gate_max_speed_m_s > 0.0
        else (2.0 * config.settle_speed_m_s)
    )
    slow = math.hypot(vx, vy) < limit
    aligned = abs(yaw_error(obs, config)) < config.align_tolerance_rad
    tolerance = gate_tolerance(obs, config)
    return (
        marker_seen(obs, config)
        and slow
        and aligned
        and math.hypot(x, y) < tolerance
        and math.hypot(px, py) < tolerance
    )


def is_centred_loose(obs: Observation, config: ControllerConfig) -> bool:
    """Still over the marker (position only, with hysteresis): the test ALIGN/DESCEND use."""
    ex, ey = horizontal_error(obs)
    return abs(ex) < config.recenter_tolerance_m and abs(ey) < config.recenter_tolerance_m
