"""``step(state, observation, config) -> (Command, ControllerState)``: one controller tick.

Pure: no I/O, no clock, no randomness. It never raises and never returns a value outside
[-1, 1] or NaN; anything it cannot make sense of makes it hover (or land, once landing).
"""

from __future__ import annotations

import math
from dataclasses import replace

from ardrone_autoland.control.phases import (
    ControllerConfig,
    ControllerState,
    bottom_wait_over,
    climbs_back,
    gate_enabled,
    gate_open,
    horizontal_error,
    landing_lead_s,
    landing_point_ok,
    marker_seen,
    over_centre,
    transition,
    yaw_error,
)
from ardrone_autoland.control.pid import PidState, pid_update
from ardrone_autoland.control.predict import SentCommand, keep_s, predict_ahead
from ardrone_autoland.control.robust import delay_scale, velocity_gain_limit
from ardrone_autoland.control.slicing import slicing_update
from ardrone_autoland.control.types import (
    EMERGENCY_COMMAND,
    HOVER_COMMAND,
    LAND_COMMAND,
    Command,
    Observation,
    Phase,
)
from ardrone_autoland.geometry import heading_to_world, world_to_heading


def _clamp(v: float, limit: float) -> float:
    return max(-limit, min(limit, v))


def velocity_to_tilt(
    v_des_world: tuple[float, float],
    v_world: tuple[float, float],
    yaw_rad: float,
    config: ControllerConfig,
    bias_world: tuple[float, float] = (0.0, 0.0),
    kp: float | None = None,
) -> tuple[float, float]:
    """PCMD ``(roll, pitch)`` that drive the world velocity towards ``v_des_world``.

    ``tilt = ff * v_des + kp * (v_des - v) + bias`` per world axis, then rotated into the
    heading frame; ``bias`` is the velocity loop's integral (trim error, wind).
    """
    k = config.velocity_kp if kp is None else kp
    ax = config.velocity_ff * v_des_world[0] + k * (v_des_world[0] - v_world[0]) + bias_world[0]
    ay = config.velocity_ff * v_des_world[1] + k * (v_des_world[1] - v_world[1]) + bias_world[1]
    forward, right = world_to_heading(ax, ay, yaw_rad)
    # PCMD pitch < 0 flies forward, roll > 0 flies right (geometry.py).
    return _clamp(right, config.max_tilt), _clamp(-forward, config.max_tilt)


def _yaw_command(
    state: ControllerState, obs: Observation, config: ControllerConfig
) -> tuple[float, PidState]:
    # The PID drives the world yaw to the target; world yaw grows counter-clockwise but
    # PCMD yaw > 0 turns clockwise, hence the minus.
    omega, pid = pid_update(
        state.yaw_pid, config.target_yaw_rad, obs.estimate.yaw_rad, obs.time_s, config.yaw_pid
    )
    return -omega, pid


def _hold(
    obs: Observation, config: ControllerConfig, max_speed_m_s: float | None = None
) -> tuple[float, float]:
    limit = config.hold_max_speed_m_s if max_speed_m_s is None else max_speed_m_s
    ex, ey = horizontal_error(obs)
    kp = config.hold_kp * _outer_scale(obs, config)
    return _clamp(kp * ex, limit), _clamp(kp * ey, limit)


def _outer_scale(obs: Observation, config: ControllerConfig) -> float:
    return delay_scale(obs.response, config.reference_delay_s, config.estimate_delay_s)


def _move(
    v_des: tuple[float, float],
    obs: Observation,
    config: ControllerConfig,
    gaz: float,
    yaw: float,
    state: ControllerState,
    *,
    integrate: bool = True,
    feedback_m_s: tuple[float, float] | None = None,
) -> tuple[Command, ControllerState]:
    """Progressive command tracking ``v_des`` (world) with the PI velocity loop.

    The integral learns only while holding still (``integrate``): while accelerating
    into a slot or an approach, the velocity error is the manoeuvre, not a bias. The
    proportional term acts on ``feedback_m_s`` when given (the velocity predicted over
    the delay), the integral on the estimate: it learns what the drone really does.
    """
    vx, vy, _ = obs.estimate.velocity_m_s
    trim = _trim_world(obs, config)
    measured = obs.response.trim_rad if obs.response is not None else None
    if trim is not None and measured is not None and _refitted(measured, state, config):
        # A new fit of the trim: it replaces what the integral had learned of it (the fit
        # sees the same velocities over seconds; kept, the integral's old residual would
        # be counted twice: a 4 cm/s/s drift into the descent, traced on the bench).
        state = replace(state, velocity_integral=(0.0, 0.0), trim_applied=measured)
    bx, by = state.velocity_integral
    # Only once the wind has been detected (see adaptive_halt): without wind, the
    # integral would mostly learn the optical-flow bias of the velocity estimate.
    holding = state.phase in (Phase.ALIGN, Phase.DESCEND) and config.hold_integral
    # Waiting at the gate: a P hold settles off the centre by trim / kp (measured: 4.5 cm
    # for 3 s in still air), which a 2 cm gate never accepts; the integral removes it.
    waiting = (
        state.phase is Phase.DESCEND
        and config.gate_integral
        and state.gate_since_s is not None
        and state.committed_s is None
    )
    holding = holding or waiting
    integrate = integrate and (state.active_halt or holding)
    if integrate and state.last_time_s is not None and config.velocity_ki > 0.0:
        dt = min(0.1, max(0.0, obs.time_s - state.last_time_s))
        lim = config.velocity_integral_limit
        bx = _clamp(bx + config.velocity_ki * (v_des[0] - vx) * dt, lim)
        by = _clamp(by + config.velocity_ki * (v_des[1] - vy) * dt, lim)
    holding_centre = state.phase in (Phase.ALIGN, Phase.DESCEND)
    kp = config.hold_velocity_kp if holding_centre and state.gusty else config.velocity_kp
    limit = velocity_gain_limit(
        obs.response, config.gain_margin, config.estimate_delay_s, config.model_drag_per_s
    )
    kp = min(kp, limit)
    feedback = (vx, vy) if feedback_m_s is None else feedback_m_s
    tx, ty = (0.0, 0.0) if trim is None else trim
    bias = (bx + tx, by + ty)
    roll, pitch = velocity_to_tilt(v_des, feedback, obs.estimate.yaw_rad, config, bias, kp)
    return Command.move(roll, pitch, gaz, yaw), replace(state, velocity_integral=(bx, by))


def _refitted(
    measured: tuple[float, float], state: ControllerState, config: ControllerConfig
) -> bool:
    """The first trim fit, or one that moved by ``trim_refit_rad`` since the integral
    last started over."""
    applied = state.trim_applied
    if applied is None:
        return True
    return max(abs(measured[0] - applied[0]), abs(measured[1] - applied[1])) >= (
        config.trim_refit_rad
    )


def _trim_world(obs: Observation, config: ControllerConfig) -> tuple[float, float] | None:
    """The world-frame PCMD tilt that cancels the measured trim error (None: not known)."""
    r = obs.response
    if not config.learn_trim or r is None or r.trim_rad is None or r.tilt_gain_rad <= 0.0:
        return None
    forward, right = r.trim_rad
    # Forward acceleration is -g gain pitch + g trim: pitch = trim / gain cancels it. No
    # more authority than the integral has, whatever the fit says.
    lim = config.velocity_integral_limit
    roll = _clamp(-right / r.tilt_gain_rad, lim)
    pitch = _clamp(forward / r.tilt_gain_rad, lim)
    return heading_to_world(-pitch, roll, obs.estimate.yaw_rad)


def _predicted(state: ControllerState, obs: Observation, config: ControllerConfig) -> Observation:
    """``obs`` with the horizontal estimate predicted to when a command sent now acts
    (unchanged until the drone's response has been measured, or with ``predict_delay``
    off)."""
    if not config.predict_delay or obs.response is None:
        return obs
    e = obs.estimate
    (x, y), (vx, vy) = predict_ahead(
        (e.position_m[0], e.position_m[1]),
        (e.velocity_m_s[0], e.velocity_m_s[1]),
        obs.time_s,
        state.sent,
        obs.response,
        extra_delay_s=config.estimate_delay_s,
        drag_per_s=config.model_drag_per_s,
        hover_gain_per_s=config.model_hover_gain_per_s,
    )
    estimate = replace(
        e, position_m=(x, y, e.position_m[2]), velocity_m_s=(vx, vy, e.velocity_m_s[2])
    )
    return replace(obs, estimate=estimate)


def _remember(
    state: ControllerState, obs: Observation, command: Command, config: ControllerConfig
) -> ControllerState:
    """Keep the commands sent over the last delay, for :func:`_predicted`."""
    if not config.predict_delay:
        return state
    if command.land or command.emergency:
        return replace(state, sent=())
    if command.hover:
        sent = SentCommand(obs.time_s, (0.0, 0.0), hover=True)
    else:
        wx, wy = heading_to_world(-command.pitch, command.roll, obs.estimate.yaw_rad)
        bx, by = state.velocity_integral
        tx, ty = _trim_world(obs, config) or (0.0, 0.0)
        sent = SentCommand(obs.time_s, (wx - bx - tx, wy - by - ty))
    cutoff = obs.time_s - keep_s(obs.response, config.estimate_delay_s)
    kept = state.sent
    # The newest command older than the cutoff still acts at the cutoff: keep it.
    while len(kept) > 1 and kept[1].time_s <= cutoff:
        kept = kept[1:]
    return replace(state, sent=(*kept, sent))


def _altitude(
    state: ControllerState, obs: Observation, setpoint_m: float, config: ControllerConfig
) -> tuple[float, PidState]:
    return pid_update(
        state.altitude_pid,
        setpoint_m,
        obs.estimate.position_m[2],
        obs.time_s,
        config.altitude_pid,
        measurement_rate=obs.estimate.velocity_m_s[2],
    )


def _search_waypoint(
    state: ControllerState, obs: Observation, config: ControllerConfig
) -> tuple[float, float]:
    r = config.search_radius_m
    pattern = ((0.0, 0.0), (r, 0.0), (r, r), (-r, r), (-r, -r), (r, -r), (r, 0.0), (0.0, 0.0))
    since = state.phase_since_s if state.phase_since_s is not None else obs.time_s
    i = int(max(0.0, obs.time_s - since) / config.search_leg_s)
    return pattern[min(i, len(pattern) - 1)]


def _command(
    state: ControllerState, obs: Observation, config: ControllerConfig
) -> tuple[Command, ControllerState]:
    phase = state.phase
    now = obs.time_s
    if phase is Phase.ABORT:
        return LAND_COMMAND, state
    if phase is Phase.TOUCHDOWN:
        return (EMERGENCY_COMMAND if config.touchdown_cut_motors else LAND_COMMAND), state
    x, y, _ = obs.estimate.position_m
    vx, vy, _ = obs.estimate.velocity_m_s
    if phase is Phase.APPROACH or phase is Phase.SEARCH:
        tx, ty = (0.0, 0.0) if phase is Phase.APPROACH else _search_waypoint(state, obs, config)
        ux, xp = pid_update(state.x_pid, tx, x, now, config.approach_pid, measurement_rate=vx)
        uy, yp = pid_update(state.y_pid, ty, y, now, config.approach_pid, measurement_rate=vy)
        gaz = 0.0
        ap = state.altitude_pid
        if phase is Phase.SEARCH:
            gaz, ap = _altitude(state, obs, config.search_altitude_m, config)
        state = replace(state, x_pid=xp, y_pid=yp, altitude_pid=ap)
        since = state.phase_since_s if state.phase_since_s is not None else now
        if config.adaptive_halt and now - since > config.approach_stall_s:
            # Far longer than a 1 m approach takes: a wind is holding the drone back.
            state = replace(state, active_halt=True)
        # The integral runs only in wind mode (see _move).
        return _move((ux, uy), obs, config, gaz, 0.0, state)
    blind = phase is Phase.DESCEND and obs.estimate.position_m[2] < config.blind_altitude_m
    climb_back = phase is Phase.DESCEND and climbs_back(state, obs, config)
    if not marker_seen(obs, config) and not blind and not climb_back:
        return HOVER_COMMAND, state  # briefly unseen: let the drone's own loop hold still
    if phase is Phase.CENTER:
        ex, ey = horizontal_error(obs)
        if config.strategy == "pid":
            # The paper's plain PID (eqs. 20-21): its output is the tilt command itself,
            # with the filtered velocity as the derivative, and no halting.
            ux, xp = pid_update(state.x_pid, 0.0, x, now, config.xy_pid, measurement_rate=vx)
            uy, yp = pid_update(state.y_pid, 0.0, y, now, config.xy_pid, measurement_rate=vy)
            state = replace(state, x_pid=xp, y_pid=yp)
            forward, right = world_to_heading(ux, uy, obs.estimate.yaw_rad)
            return Command.move(right, -forward, 0.0, 0.0), state
        if state.active_halt:
            # Wind: hover mode cannot stop the drone, so slots would not be planned from
            # rest. Centre with the hold loop, whose velocity integral learns the wind.
            return _move(
                _hold(obs, config, config.wind_center_speed_m_s), obs, config, 0.0, 0.0, state
            )
        v_cmd, sl = slicing_update(state.slicing, ex, ey, math.hypot(vx, vy), now, config.slicing)
        stuck = sl.halt_timeouts > state.slicing.halt_timeouts or sl.slots > config.max_slots
        if stuck and config.adaptive_halt:
            # The drone's own hover cannot stop it, or the slots make no headway: wind.
            # From now on centre and hold with the velocity loop's integral.
            state = replace(state, active_halt=True)
        state = replace(state, slicing=sl)
        if v_cmd is None:
            return HOVER_COMMAND, state
        return _move(v_cmd, obs, config, 0.0, 0.0, state, integrate=False)
    yaw, yp = _yaw_command(state, obs, config)
    state = replace(state, yaw_pid=yp)
    ahead = _predicted(state, obs, config)
    feedback = (ahead.estimate.velocity_m_s[0], ahead.estimate.velocity_m_s[1])
    if phase is Phase.ALIGN:
        return _move(_hold(ahead, config), obs, config, 0.0, yaw, state, feedback_m_s=feedback)
    # DESCEND: never climbs.
    gaz, ap = _altitude(state, obs, config.descend_setpoint_m, config)
    gaz = min(0.0, gaz, -config.min_descent_gaz)
    state = replace(state, altitude_pid=ap)
    aligned = abs(yaw_error(obs, config)) < config.align_tolerance_rad
    if not aligned and obs.estimate.position_m[2] < config.blind_altitude_m:
        gaz = 0.0  # do not touch down misaligned: wait for the yaw PID
    z = obs.estimate.position_m[2]
    if not state.gusty and not over_centre(obs, config):
        # Pushed off the centre after having been centred: gusts. Hold it stiffer, and
        # land through the gate from now on.
        state = replace(state, gusty=True)
    gate = gate_enabled(config, state)
    low = z < config.touchdown_altitude_m + config.touchdown_hold_margin_m
    # Blind, a wait is bounded: measured at 300 ms command latency, an unbounded one
    # hovered blind for 50 s while the estimate drifted 35-45 cm (timeout).
    late = gate and bottom_wait_over(state, obs, config)
    if gate and low and not landing_point_ok(obs, config):
        # Would land off the centre: hold just above the ground effect while the hold
        # loop recentres, up to touchdown_max_wait_s (then it lands anyway).
        if not late:
            gaz = 0.0
    elif state.committed_s is not None:
        if z < config.blind_altitude_m and aligned:
            gaz = min(gaz, -config.blind_descent_gaz)  # through the blind band quickly
    elif climb_back:
        # Back up to the gate, where a fix can say where the drone really is.
        gaz, ap = _altitude(state, obs, config.gate_altitude_m, config)
        state = replace(state, altitude_pid=ap)
        gaz = max(0.0, gaz)
    elif not over_centre(obs, config):
        if not (late and z < config.blind_altitude_m):
            gaz = 0.0  # pushed off the centre (a gust): hold the height until back over it
    elif gate and config.blind_altitude_m <= z and _sunk_to(obs, config) < config.gate_altitude_m:
        # The gate is reached where the drone will be once a stop acts: a slow drone
        # (300 ms command latency, a lagging climb rate) sank 15 cm past a 0.55 m gate
        # after its gaz 0, out of the band where the marker is seen.
        # (Below the blind altitude uncommitted, e.g. overshooting the gate, the gate
        # could never open on a fresh fix: the over-centre test above decides there.)
        since = now if state.gate_since_s is None else state.gate_since_s
        late = now - since > config.gate_max_wait_s
        if gate_open(obs, config) or late:
            state = replace(state, gate_since_s=since, committed_s=now)
        else:
            state = replace(state, gate_since_s=since)
            gaz = 0.0  # wait at the gate until the landing point is tight
    if aligned:
        yaw = 0.0
    return _move(_hold(ahead, config), obs, config, gaz, yaw, state, feedback_m_s=feedback)


def _sunk_to(obs: Observation, config: ControllerConfig) -> float:
    """The altitude the drone will have sunk to when a command sent now acts."""
    vz = min(0.0, obs.estimate.velocity_m_s[2])
    lead = landing_lead_s(obs, config)
    if config.gate_climb_lag_s > 0.0:
        latency = config.gate_lead_s - config.fall_time_s
        if obs.response is not None:
            latency = obs.response.latency_s
        lead = max(lead, latency + config.gate_climb_lag_s)
    return obs.estimate.position_m[2] + vz * lead


def _finite_observation(obs: Observation) -> bool:
    e = obs.estimate
    values = (obs.time_s, *e.position_m, *e.velocity_m_s, e.yaw_rad)
    return all(math.isfinite(v) for v in values)


def step(
    state: ControllerState, observation: Observation, config: ControllerConfig
) -> tuple[Command, ControllerState]:
    """One tick of the landing controller."""
    if not _finite_observation(observation):
        if state.phase.terminal:
            return LAND_COMMAND, state
        return HOVER_COMMAND, state
    if state.last_time_s is not None and observation.time_s < state.last_time_s:
        # Time went backwards (a caller bug): do not integrate negative time.
        return (LAND_COMMAND if state.phase.terminal else HOVER_COMMAND), state
    state = transition(state, observation, config)
    command, state = _command(state, observation, config)
    state = _remember(state, observation, command, config)
    return command, replace(state, last_time_s=observation.time_s)
