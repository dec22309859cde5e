"""What the AR.Drone 2.0 does with the commands it receives: a pure flight model.

``step(state, command, dt_s, params, rng) -> state`` advances the *true* state of the drone
by ``dt_s`` seconds. It models the onboard controller as the client sees it, not the
rotors: the client's PCMD sets attitude references (progressive mode) or asks the onboard
optical-flow velocity hold to keep the drone still (hover mode), gaz sets a climb rate,
yaw a turn rate, and REF starts take-off, landing and the emergency cut-off.

Everything here is deterministic given ``rng`` (a :class:`numpy.random.Generator`), so a
seeded run can be repeated exactly. Nothing reads a clock: ``state.time_s`` is virtual time
advanced by ``dt_s``.

Frames and signs are those of :mod:`ardrone_autoland.geometry`: world = marker frame, z up,
world yaw counter-clockwise; Parrot ``theta`` positive nose up, ``phi`` positive right side
down; PCMD pitch < 0 flies forward, roll > 0 flies right, yaw > 0 turns clockwise (world yaw
decreases), gaz > 0 climbs.

The server (sim/fake_drone.py) turns AT commands into one :class:`ActuatorCommand` (the
latest REF bits plus the latest PCMD) and passes it to every ``step``; the command goes
through a latency FIFO inside the state before the onboard controller acts on it. When
the link dies it passes :func:`link_lost_command` instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import structlog

from ardrone_autoland.geometry import heading_to_world, wrap_angle

# The protocol's enum, so that navdata building needs no conversion.
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.latency import (
    LatencyVariation,
    LatencyWander,
    varied_latency_s,
    wander_step,
)

log = structlog.get_logger(__name__)

GRAVITY_M_S2 = 9.80665


Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """The command the onboard controller acts on, as the server decoded it from AT.

    ``roll``, ``pitch``, ``gaz`` and ``yaw`` are the PCMD fractions in [-1, 1] (clipped
    here); ``progressive`` is PCMD flag bit 0 (False = hover: the other PCMD arguments
    are ignored, as the SDK documents for flag 0); ``fly`` is the REF take-off bit (9),
    level-triggered like the firmware (True: take off / stay up, False: land);
    ``emergency`` is the *latched* emergency state of the firmware's command interpreter
    (each rising edge of REF bit 8 toggles it; sim/commands.py does that): True cuts the
    motors at once, False clears the emergency once the drone is on the ground (it is
    then LANDED). :meth:`sim.commands.CommandState.motion` builds it from the latest REF
    and PCMD.
    """

    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    progressive: bool = False
    fly: bool = False
    emergency: bool = False


# The commands the link-loss behaviour substitutes for the client's.
HOVER_COMMAND = ActuatorCommand(progressive=False, fly=True)
LAND_COMMAND = ActuatorCommand(progressive=False, fly=False)


@dataclass(frozen=True, slots=True)
class DynamicsParams:
    """Every knob of the flight model, with where its default comes from.

    Names follow the firmware config keys (``control:euler_angle_max`` ->
    ``euler_angle_max_rad``) where one exists; the SDK values are those of the AR.Drone
    2.0 SDK 2.0.1 developer guide (config key defaults, in SI units here).
    """

    # -- onboard controller limits (firmware config keys, SDK defaults) -----------------
    euler_angle_max_rad: float = 0.21
    """``control:euler_angle_max``: tilt at PCMD roll/pitch = +-1 (SDK default 0.21 rad)."""
    control_vz_max_m_s: float = 0.7
    """``control:control_vz_max``: climb rate at gaz = +-1 (SDK default 700 mm/s)."""
    control_yaw_rad_s: float = 1.75
    """``control:control_yaw``: turn rate at yaw = +-1 (SDK default 1.75 rad/s)."""
    altitude_max_m: float = 3.0
    """``control:altitude_max``: the climb stops here (SDK default 3000 mm on the 2.0)."""
    altitude_min_m: float = 0.05
    """``control:altitude_min`` is 50 mm in the SDK; descents by gaz stop there."""

    # -- response shapes (literature / measured AR.Drone figures) -----------------------
    attitude_time_constant_s: float = 0.12
    """First-order lag of theta/phi to their reference. Engel, Sturm & Cremers (IROS 2012,
    tum_ardrone) fit about 0.1 s for the AR.Drone attitude loop; 0.1-0.2 s in other
    identifications."""
    yaw_rate_time_constant_s: float = 0.1
    """First-order lag of the turn rate (tum_ardrone fit: about 0.1 s)."""
    vz_time_constant_s: float = 0.3
    """First-order lag of the climb rate to gaz (the 2.0 reaches its vz in a few tenths)."""
    drag_per_s: float = 0.58
    """Linear drag k in ``a = g tan(tilt) - k (v - wind)``; 0.58 /s is the tum_ardrone fit,
    giving about 3.6 m/s steady speed at full 0.21 rad tilt (the 2.0 does 3-5 m/s)."""
    hover_gain_per_s: float = 3.2
    """Gain of the onboard optical-flow velocity hold (hover PCMD): tilt reference =
    -gain * velocity error / g. With the attitude lag it stops the drone in about 1 s, the
    behaviour the paper's halting slots rely on."""
    hover_drift_std_m_s: float = 0.01
    """Stationary std of the hover hold's velocity drift per axis (optical-flow error):
    the AR.Drone 2.0 drifts by a few cm/s in hover over a textured floor."""
    hover_drift_time_constant_s: float = 1.0
    """Correlation time of that drift (Ornstein-Uhlenbeck process)."""
    hover_drift_max_m_s: float = 0.03
    """Hard bound on the drift velocity, so hover never runs away."""
    trim_error_std_rad: float = 0.004
    """Std of the per-flight attitude trim error (imbalance, imperfect flat trim) that the
    hover hold compensates but progressive commands do not: why tiny progressive commands
    make the drone slide in a random direction (paper, section 3-2)."""
    command_latency_s: float = 0.1
    """Delay from a command reaching the server to the onboard controller acting on it
    (Wi-Fi + 30 ms firmware loop + command filtering; around 100 ms measured on the 2.0)."""
    command_latency_walk_std_s: float = 0.0
    """Stationary std of a random walk of the command latency within a flight (sim.latency;
    0: constant)."""
    command_latency_step_s: float = 0.0
    """Largest random step of the command latency (redrawn in [0, step] at random times)."""
    latency_walk_time_constant_s: float = 5.0
    """Correlation time of that walk."""
    latency_step_rate_hz: float = 0.2
    """Mean rate of those steps."""

    # -- take-off, landing, ground --------------------------------------------------------
    takeoff_altitude_m: float = 1.0
    """The 2.0 climbs to about 1 m after REF take-off and hovers there."""
    takeoff_vz_m_s: float = 0.5
    """Climb rate during TRANS_TAKEOFF (take-off lasts about 2-3 s on the 2.0)."""
    takeoff_spinup_s: float = 0.5
    """Motor spin-up before the drone leaves the ground."""
    landing_vz_m_s: float = 0.4
    """Descent rate during TRANS_LANDING."""
    ground_effect_height_m: float = 0.2
    """Below this, rotor wash off the ground makes control poor (paper: uncontrollable
    below 20 cm, so it cuts the motors there)."""
    ground_effect_turbulence_m_s2: float = 1.5
    """Std of the random horizontal acceleration at ground level, fading to 0 at
    ``ground_effect_height_m``."""
    ground_effect_authority: float = 0.4
    """Fraction of the tilt authority left at ground level (1 at the ground-effect height)."""

    # -- wind -----------------------------------------------------------------------------
    wind_m_s: Vec2 = (0.0, 0.0)
    """Constant wind in the world frame (x, y); indoor default none."""
    gust_std_m_s: float = 0.0
    """Stationary std of the gust component per axis (OU process); 0 = no gusts."""
    gust_time_constant_s: float = 2.0
    """Correlation time of the gusts."""

    # -- battery --------------------------------------------------------------------------
    battery_drain_flying_pct_s: float = 0.12
    """Drain with motors on: the 1000 mAh pack lasts about 12-14 min of flight."""
    battery_drain_idle_pct_s: float = 0.003
    """Drain on the ground with electronics on."""
    battery_land_pct: float = 0.0
    """At or below this charge the drone lands on its own and refuses take-off."""
    battery_thrust_sag: float = 0.0
    """Fraction of the tilt and climb authority lost at an empty battery (linear in the
    charge used; 0: none). A draining LiPo's voltage sag; Parrot does not publish it."""
    battery_trim_sag_rad: float = 0.0
    """Extra pitch trim error at an empty battery (linear in the charge used; 0: none)."""

    # -- link loss (used by link_lost_command) --------------------------------------------
    link_loss_timeout_s: float = 2.0
    """Without commands for this long the firmware goes to hover (SDK: 2 s)."""
    link_loss_land_after_s: float = 3.0
    """...and after hovering this much longer without commands it lands."""

    max_substep_s: float = 0.005
    """``step`` integrates in sub-steps no longer than this, whatever ``dt_s`` is."""


@dataclass(frozen=True, slots=True)
class SimState:
    """The true state of the simulated drone (ground truth for tests).

    Positions and velocities in the world (marker) frame, z up, the floor at z = 0.
    ``yaw_rad`` is the world yaw (CCW); ``theta_rad`` / ``phi_rad`` are Parrot's pitch
    (nose up) and roll (right down). ``pending`` is the latency FIFO of
    ``(due_s, command)``; ``active`` the command the onboard controller acts on now.
    """

    position_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    theta_rad: float = 0.0
    phi_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    ctrl_state: CtrlState = CtrlState.LANDED
    emergency: bool = False
    battery_pct: float = 100.0
    time_s: float = 0.0
    state_since_s: float = 0.0
    """When ``ctrl_state`` (or the emergency flag) last changed."""
    active: ActuatorCommand = ActuatorCommand()
    pending: tuple[tuple[float, ActuatorCommand], ...] = ()
    hover_drift_m_s: Vec2 = (0.0, 0.0)
    gust_m_s: Vec2 = (0.0, 0.0)
    trim_error_rad: Vec2 = (0.0, 0.0)
    """(theta, phi) trim error of this flight, drawn at take-off."""
    command_latency_wander: LatencyWander = LatencyWander()  # noqa: RUF009 (frozen value)
    """The command latency's variation now (sim.latency)."""

    @classmethod
    def initial(
        cls,
        position_m: Vec3 = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        *,
        battery_pct: float = 100.0,
        time_s: float = 0.0,
    ) -> SimState:
        """A landed drone at ``position_m`` (z is clamped to the floor)."""
        x, y, _ = position_m
        return cls(
            position_m=(float(x), float(y), 0.0),
            yaw_rad=wrap_angle(yaw_rad),
            battery_pct=battery_pct,
            time_s=time_s,
            state_since_s=time_s,
        )

    @classmethod
    def hovering(
        cls,
        position_m: Vec3,
        yaw_rad: float = 0.0,
        *,
        battery_pct: float = 100.0,
        time_s: float = 0.0,
        trim_error_rad: Vec2 = (0.0, 0.0),
    ) -> SimState:
        """A drone already hovering at ``position_m`` (scenarios that start in the air).

        A real drone in the air has taken off with some trim error: pass one from
        :func:`draw_trim_error` so an airborne start flies like one that took off.
        """
        return cls(
            position_m=(float(position_m[0]), float(position_m[1]), float(position_m[2])),
            yaw_rad=wrap_angle(yaw_rad),
            ctrl_state=CtrlState.HOVERING,
            battery_pct=battery_pct,
            time_s=time_s,
            state_since_s=time_s,
            active=HOVER_COMMAND,
            trim_error_rad=trim_error_rad,
        )

    @property
    def altitude_m(self) -> float:
        """Height of the body above the floor (the floor is the marker plane, z = 0)."""
        return self.position_m[2]

    @property
    def motors_on(self) -> bool:
        return not self.emergency and self.ctrl_state in _AIRBORNE_STATES

    @property
    def is_flying(self) -> bool:
        """The navdata FLYING state bit: set from take-off until landed or emergency."""
        return self.motors_on

    @property
    def speed_m_s(self) -> float:
        vx, vy, vz = self.velocity_m_s
        return math.sqrt(vx * vx + vy * vy + vz * vz)


_AIRBORNE_STATES = frozenset(
    {CtrlState.TRANS_TAKEOFF, CtrlState.HOVERING, CtrlState.FLYING, CtrlState.TRANS_LANDING}
)


def link_lost_command(
    last_command: ActuatorCommand, silence_s: float, params: DynamicsParams
) -> ActuatorCommand:
    """The command the firmware acts on after ``silence_s`` seconds without any AT command.

    Below ``link_loss_timeout_s`` it keeps acting on the last command; then it hovers
    (if it was flying); ``link_loss_land_after_s`` later it lands. The server calls this
    every step with the time since the last AT command it received and passes the result
    to :func:`step`. Bits that are not about flying (emergency) are kept.
    """
    if silence_s < params.link_loss_timeout_s:
        return last_command
    if not last_command.fly:
        return replace(LAND_COMMAND, emergency=last_command.emergency)
    if silence_s < params.link_loss_timeout_s + params.link_loss_land_after_s:
        return replace(HOVER_COMMAND, emergency=last_command.emergency)
    return replace(LAND_COMMAND, emergency=last_command.emergency)


def _clip(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def _lag(value: float, target: float, dt_s: float, tau_s: float) -> float:
    """Exact first-order lag update (stable for any dt)."""
    if tau_s <= 0.0:
        return target
    return target + (value - target) * math.exp(-dt_s / tau_s)


def ou_step(value: float, std: float, tau_s: float, dt_s: float, rng: np.random.Generator) -> float:
    """Exact Ornstein-Uhlenbeck update with stationary std ``std`` (0 when ``std`` <= 0;
    unchanged, and nothing drawn, when ``dt_s`` <= 0). Gusts, hover drift, sensor bias."""
    if std <= 0.0:
        return 0.0
    if dt_s <= 0.0:
        return value
    a = math.exp(-dt_s / tau_s)
    return value * a + std * math.sqrt(1.0 - a * a) * float(rng.standard_normal())


def bounded_ou_step(
    value: float,
    std: float,
    tau_s: float,
    bound: float,
    dt_s: float,
    rng: np.random.Generator,
) -> float:
    """:func:`ou_step` clipped to ``[-bound, bound]``: a slow error that never runs away."""
    return _clip(ou_step(value, std, tau_s, dt_s, rng), -bound, bound)


_HOVER_SWITCH = {CtrlState.FLYING, CtrlState.HOVERING}


def _set_state(state: SimState, ctrl_state: CtrlState, now_s: float) -> SimState:
    if ctrl_state is state.ctrl_state:
        return state
    # FLYING <-> HOVERING follows the PCMD hover flag, i.e. every motion-slicing slot: not
    # worth a log line (it flooded debug logs); the other switches (take-off, landing) are.
    if {state.ctrl_state, ctrl_state} != _HOVER_SWITCH:
        log.debug("sim_ctrl_state", old=state.ctrl_state.name, new=ctrl_state.name, time_s=now_s)
    return replace(state, ctrl_state=ctrl_state, state_since_s=now_s)


def _enqueue(state: SimState, command: ActuatorCommand, params: DynamicsParams) -> SimState:
    """Put ``command`` in the latency FIFO (only when it differs from the newest entry)."""
    newest = state.pending[-1][1] if state.pending else state.active
    if command == newest:
        return state
    due_s = state.time_s + varied_latency_s(params.command_latency_s, state.command_latency_wander)
    if state.pending:  # a varying latency must not let a command overtake the one before
        due_s = max(due_s, state.pending[-1][0])
    return replace(state, pending=(*state.pending, (due_s, command)))


def _dequeue(state: SimState) -> SimState:
    """Make the latest command whose latency has elapsed the active one."""
    pending = state.pending
    if not pending or pending[0][0] > state.time_s + 1e-12:
        return state
    active = state.active
    i = 0
    while i < len(pending) and pending[i][0] <= state.time_s + 1e-12:
        active = pending[i][1]
        i += 1
    return replace(state, active=active, pending=pending[i:])


def _transitions(state: SimState, params: DynamicsParams, rng: np.random.Generator) -> SimState:
    """The flight state machine, driven by the active command's REF bits."""
    cmd = state.active
    now = state.time_s
    if cmd.emergency and not state.emergency:
        log.info("sim_emergency", altitude_m=state.altitude_m, time_s=now)
        state = replace(state, emergency=True, state_since_s=now)
        return _set_state(state, CtrlState.DEFAULT, now)
    if not cmd.emergency and state.emergency and state.altitude_m <= 0.0:
        # Cleared: a drone that fell stays down, LANDED, until the next take-off.
        log.info("sim_emergency_cleared", time_s=now)
        state = replace(state, emergency=False, state_since_s=now)
        return _set_state(state, CtrlState.LANDED, now)
    if state.emergency:
        return state

    cs = state.ctrl_state
    low_battery = state.battery_pct <= params.battery_land_pct
    if cs is CtrlState.LANDED:
        if cmd.fly and not low_battery:
            state = replace(state, trim_error_rad=draw_trim_error(params, rng))
            return _set_state(state, CtrlState.TRANS_TAKEOFF, now)
        return state
    if cs in (CtrlState.HOVERING, CtrlState.FLYING):
        if not cmd.fly or low_battery:
            return _set_state(state, CtrlState.TRANS_LANDING, now)
        return _set_state(state, CtrlState.FLYING if cmd.progressive else CtrlState.HOVERING, now)
    if cs is CtrlState.TRANS_TAKEOFF:
        if not cmd.fly or low_battery:
            return _set_state(state, CtrlState.TRANS_LANDING, now)
        if state.altitude_m >= params.takeoff_altitude_m - 0.03:
            return _set_state(state, CtrlState.HOVERING, now)
        return state
    if cs is CtrlState.TRANS_LANDING:
        if state.altitude_m <= 0.0:
            return _set_state(state, CtrlState.LANDED, now)
        return state
    return state


def _integrate_unpowered(
    state: SimState,
    dt_s: float,
    params: DynamicsParams,
    wind_m_s: Vec2,
    gust_m_s: Vec2,
    hover_drift_m_s: Vec2,
) -> SimState:
    """Motors off: free fall with drag, attitude settles; on the ground everything stops."""
    x, y, z = state.position_m
    vx, vy, vz = state.velocity_m_s
    theta, phi, yaw, yaw_rate = state.theta_rad, state.phi_rad, state.yaw_rad, state.yaw_rate_rad_s
    battery = max(0.0, state.battery_pct - params.battery_drain_idle_pct_s * dt_s)
    if z > 0.0 or vz > 0.0:
        ax = -params.drag_per_s * (vx - wind_m_s[0])
        ay = -params.drag_per_s * (vy - wind_m_s[1])
        vz -= GRAVITY_M_S2 * dt_s
        vx += ax * dt_s
        vy += ay * dt_s
        x += vx * dt_s
        y += vy * dt_s
        z += vz * dt_s
    if z <= 0.0:
        z, vx, vy, vz = 0.0, 0.0, 0.0, 0.0
        theta = _lag(theta, 0.0, dt_s, params.attitude_time_constant_s)
        phi = _lag(phi, 0.0, dt_s, params.attitude_time_constant_s)
    yaw_rate = 0.0 if z <= 0.0 else yaw_rate
    yaw = wrap_angle(yaw + yaw_rate * dt_s)
    return replace(
        state,
        position_m=(x, y, z),
        velocity_m_s=(vx, vy, vz),
        theta_rad=theta,
        phi_rad=phi,
        yaw_rad=yaw,
        yaw_rate_rad_s=yaw_rate,
        battery_pct=battery,
        gust_m_s=gust_m_s,
        hover_drift_m_s=hover_drift_m_s,
    )


def _attitude_reference(
    state: SimState, params: DynamicsParams, battery_pct: float, hover_drift_m_s: Vec2
) -> tuple[float, float, float]:
    """The (theta, phi, yaw rate) the firmware steers to: its own optical-flow hover hold,
    or the progressive command plus the flight's trim error."""
    cs, cmd, g = state.ctrl_state, state.active, GRAVITY_M_S2
    emax = params.euler_angle_max_rad
    hover_hold = cs in (CtrlState.HOVERING, CtrlState.TRANS_TAKEOFF, CtrlState.TRANS_LANDING) or (
        cs is CtrlState.FLYING and not cmd.progressive
    )
    if hover_hold:
        # Optical-flow velocity hold: drive the (drift-corrupted) ground velocity to 0.
        vx, vy, _ = state.velocity_m_s
        dx, dy = hover_drift_m_s
        c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
        # Velocity in the level heading frame (forward, right); see geometry.world_to_heading.
        v_fwd = -s * vx + c * vy
        v_right = c * vx + s * vy
        d_fwd = -s * dx + c * dy
        d_right = c * dx + s * dy
        theta_ref = _clip(params.hover_gain_per_s * (v_fwd - d_fwd) / g, -emax, emax)
        phi_ref = _clip(-params.hover_gain_per_s * (v_right - d_right) / g, -emax, emax)
        return theta_ref, phi_ref, 0.0
    used = 1.0 - battery_pct / 100.0
    theta_ref = (
        _clip(cmd.pitch, -1.0, 1.0) * emax
        + state.trim_error_rad[0]
        + params.battery_trim_sag_rad * used
    )
    phi_ref = _clip(cmd.roll, -1.0, 1.0) * emax + state.trim_error_rad[1]
    return theta_ref, phi_ref, -_clip(cmd.yaw, -1.0, 1.0) * params.control_yaw_rad_s


def _vz_reference(state: SimState, params: DynamicsParams, on_ground: bool) -> float:
    """The climb rate the firmware steers to in this control state."""
    cs, cmd, z = state.ctrl_state, state.active, state.position_m[2]
    if cs is CtrlState.TRANS_TAKEOFF:
        vz_ref = (
            0.0
            if on_ground and state.time_s - state.state_since_s < params.takeoff_spinup_s
            else params.takeoff_vz_m_s
        )
        # Ease into the hover altitude rather than overshoot it.
        vz_ref = min(vz_ref, 2.0 * max(0.0, params.takeoff_altitude_m - z) + 0.02)
    elif cs is CtrlState.TRANS_LANDING:
        vz_ref = -params.landing_vz_m_s
    elif cmd.progressive:
        vz_ref = _clip(cmd.gaz, -1.0, 1.0) * params.control_vz_max_m_s
    else:
        vz_ref = 0.0
    if vz_ref > 0.0:
        # The firmware's altitude limit is a soft ceiling: the climb rate fades near it.
        vz_ref = min(vz_ref, max(0.0, 2.0 * (params.altitude_max_m - z)))
    if vz_ref < 0.0 and z <= params.altitude_min_m and cs is not CtrlState.TRANS_LANDING:
        vz_ref = 0.0
    return vz_ref


def _integrate(
    state: SimState, dt_s: float, params: DynamicsParams, rng: np.random.Generator
) -> SimState:
    """One sub-step of the physics for the current ctrl_state and active command."""
    x, y, z = state.position_m
    vx, vy, vz = state.velocity_m_s
    cs = state.ctrl_state
    g = GRAVITY_M_S2

    # Wind: constant plus OU gusts.
    gust = (params.gust_std_m_s, params.gust_time_constant_s)
    gx = ou_step(state.gust_m_s[0], *gust, dt_s, rng)
    gy = ou_step(state.gust_m_s[1], *gust, dt_s, rng)
    wind_x = params.wind_m_s[0] + gx
    wind_y = params.wind_m_s[1] + gy

    # Hover-hold drift: a bounded OU random walk of the velocity the hold believes is 0.
    drift = (
        params.hover_drift_std_m_s,
        params.hover_drift_time_constant_s,
        params.hover_drift_max_m_s,
    )
    dx = bounded_ou_step(state.hover_drift_m_s[0], *drift, dt_s, rng)
    dy = bounded_ou_step(state.hover_drift_m_s[1], *drift, dt_s, rng)

    theta, phi, yaw, yaw_rate = state.theta_rad, state.phi_rad, state.yaw_rad, state.yaw_rate_rad_s
    battery = state.battery_pct

    if state.emergency or cs not in _AIRBORNE_STATES:
        return _integrate_unpowered(state, dt_s, params, (wind_x, wind_y), (gx, gy), (dx, dy))

    battery = max(0.0, battery - params.battery_drain_flying_pct_s * dt_s)
    on_ground = z <= 0.0
    if (
        cs is CtrlState.TRANS_TAKEOFF
        and state.time_s - state.state_since_s < params.takeoff_spinup_s
    ):
        # Spinning up on the ground.
        on_ground = True
    theta_ref, phi_ref, yaw_rate_ref = _attitude_reference(state, params, battery, (dx, dy))
    vz_ref = _vz_reference(state, params, on_ground)

    theta = _lag(theta, theta_ref, dt_s, params.attitude_time_constant_s)
    phi = _lag(phi, phi_ref, dt_s, params.attitude_time_constant_s)
    yaw_rate = _lag(yaw_rate, yaw_rate_ref, dt_s, params.yaw_rate_time_constant_s)
    if vz_ref > 0.0:  # a sagging battery climbs slower
        vz_ref *= 1.0 - params.battery_thrust_sag * (1.0 - battery / 100.0)
    vz = _lag(vz, vz_ref, dt_s, params.vz_time_constant_s)

    if on_ground and vz <= 0.0:
        # Sitting on the floor with the motors on: no horizontal motion.
        return replace(
            state,
            position_m=(x, y, 0.0),
            velocity_m_s=(0.0, 0.0, 0.0),
            theta_rad=theta,
            phi_rad=phi,
            yaw_rad=yaw,
            yaw_rate_rad_s=0.0,
            battery_pct=battery,
            gust_m_s=(gx, gy),
            hover_drift_m_s=(dx, dy),
        )

    # Ground effect: less authority, more turbulence close to the floor.
    ge = params.ground_effect_height_m
    closeness = _clip(1.0 - z / ge, 0.0, 1.0) if ge > 0.0 else 0.0
    authority = 1.0 - closeness * (1.0 - params.ground_effect_authority)
    authority *= 1.0 - params.battery_thrust_sag * (1.0 - battery / 100.0)
    a_fwd = -g * math.tan(theta) * authority
    a_right = g * math.tan(phi) * authority
    ax_thrust, ay_thrust = heading_to_world(a_fwd, a_right, yaw)
    ax = ax_thrust - params.drag_per_s * (vx - wind_x)
    ay = ay_thrust - params.drag_per_s * (vy - wind_y)
    if closeness > 0.0 and params.ground_effect_turbulence_m_s2 > 0.0:
        # White acceleration noise, scaled so its effect does not depend on dt.
        k = params.ground_effect_turbulence_m_s2 * closeness * math.sqrt(0.02 / dt_s)
        ax += k * float(rng.standard_normal())
        ay += k * float(rng.standard_normal())

    vx += ax * dt_s
    vy += ay * dt_s
    x += vx * dt_s
    y += vy * dt_s
    z += vz * dt_s
    yaw = wrap_angle(yaw + yaw_rate * dt_s)
    if z <= 0.0:
        z, vz = 0.0, 0.0
        vx, vy = 0.0, 0.0
    return replace(
        state,
        position_m=(x, y, z),
        velocity_m_s=(vx, vy, vz),
        theta_rad=theta,
        phi_rad=phi,
        yaw_rad=yaw,
        yaw_rate_rad_s=yaw_rate,
        battery_pct=battery,
        gust_m_s=(gx, gy),
        hover_drift_m_s=(dx, dy),
    )


def draw_trim_error(params: DynamicsParams, rng: np.random.Generator) -> Vec2:
    """The per-flight attitude trim error (theta, phi) a take-off leaves the drone with."""
    return (
        params.trim_error_std_rad * float(rng.standard_normal()),
        params.trim_error_std_rad * float(rng.standard_normal()),
    )


def step(
    state: SimState,
    command: ActuatorCommand,
    dt_s: float,
    params: DynamicsParams,
    rng: np.random.Generator,
) -> SimState:
    """Advance the true state by ``dt_s`` seconds with ``command`` arriving now.

    ``command`` is what the server currently holds from the client (latest REF bits and
    latest PCMD; or :func:`link_lost_command`'s substitute). It enters the latency FIFO
    and acts ``params.command_latency_s`` later. Pure: returns a new state; the only
    randomness comes from ``rng``. Long ``dt_s`` values are split into sub-steps of at
    most ``params.max_substep_s``.
    """
    if dt_s < 0.0:
        raise ValueError(f"dt_s must be >= 0, got {dt_s}")
    variation = LatencyVariation(
        params.command_latency_walk_std_s,
        params.latency_walk_time_constant_s,
        params.command_latency_step_s,
        params.latency_step_rate_hz,
    )
    if variation.active:
        wander = wander_step(state.command_latency_wander, variation, dt_s, rng)
        state = replace(state, command_latency_wander=wander)
    state = _enqueue(state, command, params)
    n = max(1, math.ceil(dt_s / params.max_substep_s - 1e-9)) if dt_s > 0.0 else 0
    h = dt_s / n if n else 0.0
    for _ in range(n):
        state = replace(state, time_s=state.time_s + h)
        state = _dequeue(state)
        state = _transitions(state, params, rng)
        state = _integrate(state, h, params, rng)
    if n == 0:
        state = _transitions(_dequeue(state), params, rng)
    return state
