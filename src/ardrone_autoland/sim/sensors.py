"""What the AR.Drone 2.0's sensors report about the true state: a pure measurement model.

``measure(state, sensor_state, params, rng) -> (reading, sensor_state)`` turns the true
:class:`~ardrone_autoland.sim.dynamics.SimState` into the values navdata carries (the
server builds the packets and decides their rates): ultrasound altitude, optical-flow
velocities in the drone's heading frame, attitude angles and battery. ``SensorState``
carries the slowly varying errors (optical-flow bias, heading drift) from one call to the
next; the time step between calls is taken from ``state.time_s``, so the model does not
depend on how often the server samples it.

Units are SI; the navdata codec converts to mm, mm/s and millidegrees on the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import structlog

from ardrone_autoland.geometry import wrap_angle
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.dynamics import SimState, bounded_ou_step

log = structlog.get_logger(__name__)


@dataclass(frozen=True, slots=True)
class SensorParams:
    """Every knob of the sensor models, with where its default comes from."""

    sonar_noise_m: float = 0.01
    """Std of the ultrasound altitude noise (the 2.0's 40 kHz sonar: about 1 cm)."""
    sonar_min_m: float = 0.2
    """Minimum range of the sonar. Below it, in flight, the echo merges with the transmit
    pulse and the firmware keeps reporting about this value (an assumption: Parrot does
    not document it); on the ground, landed, navdata reports 0 (as the real capture
    ``navdata.bin`` of a landed drone shows)."""
    sonar_max_m: float = 6.0
    """Maximum range (SDK: about 6 m); above it the reading saturates here."""
    flow_noise_m_s: float = 0.02
    """Std of the optical-flow velocity noise per axis (a few cm/s at 1 m over a
    textured floor)."""
    flow_bias_std_m_s: float = 0.01
    """Stationary std of the slow optical-flow bias per axis (OU random walk)."""
    flow_bias_time_constant_s: float = 20.0
    """Correlation time of that bias."""
    flow_bias_max_m_s: float = 0.05
    """Hard bound on the bias."""
    flow_bias_offset_m_s: tuple[float, float] = (0.0, 0.0)
    """A constant part of the optical-flow bias (forward, right), on top of the random
    walk: a floor texture or a misalignment that stays all flight."""
    attitude_noise_rad: float = 0.002
    """Std of the theta/phi noise (the IMU attitude is good to about 0.1 degree)."""
    attitude_offset_rad: tuple[float, float] = (0.0, 0.0)
    """A constant (theta, phi) error of the reported attitude: the IMU's zero after a flat
    trim on a floor that was not level (default none: the navdata shows the true tilt)."""
    attitude_offset_std_rad: float = 0.0
    """Std of a per-flight (theta, phi) error of the reported attitude, drawn at the first
    reading and added to ``attitude_offset_rad`` (0: none, and nothing drawn)."""
    psi_noise_rad: float = 0.003
    """Std of the psi (heading) noise."""
    psi_drift_rad_s: float = 0.0
    """Gyro heading drift rate (default none: tests align yaw exactly)."""
    psi_offset_rad: float = 0.0
    """Navdata psi = -(world yaw) + psi_offset_rad, the inverse of
    ``geometry.yaw_from_psi(psi, offset)``: the compass's heading of the marker frame."""
    velocity_frame: str = "heading"
    """Frame of the navdata vx, vy: "heading" (level, as the SDK guide's figures imply) or
    "body" (tilted with the drone; the SDK does not say which, see docs/envelope.md)."""
    velocity_scale: float = 1.0
    """Scale error of the optical-flow velocities (vx, vy are multiplied by it)."""
    sonar_outlier_prob: float = 0.0
    """Probability a sonar reading is a spurious echo (uniform between min and max range)."""
    sonar_dropout_prob: float = 0.0
    """Probability a sonar reading is lost (the firmware repeats the last one; carpet)."""
    velocity_lag_s: float = 0.0
    """Time constant of a first-order lag on the optical-flow vx, vy (the firmware filters
    its flow onboard; 0: none). It delays the true velocity; the noise and bias are added
    after it, so the reported noise stays ``flow_noise_m_s`` whatever the lag."""

    def __post_init__(self) -> None:
        if self.velocity_frame not in ("heading", "body"):
            raise ValueError(
                f"velocity_frame must be 'heading' or 'body', got {self.velocity_frame!r}"
            )
        for name in ("sonar_outlier_prob", "sonar_dropout_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1]")
        for name in ("attitude_offset_std_rad", "velocity_lag_s"):
            value = getattr(self, name)
            if not value >= 0.0:  # NaN too
                raise ValueError(f"{name} must not be negative, got {value}")


@dataclass(frozen=True, slots=True)
class SensorState:
    """Slowly varying sensor errors, carried between :func:`measure` calls."""

    flow_bias_m_s: tuple[float, float] = (0.0, 0.0)
    """(forward, right) optical-flow bias."""
    psi_drift_rad: float = 0.0
    last_time_s: float | None = None
    """``state.time_s`` of the previous call (None: first call, no bias update)."""
    last_altitude_m: float = 0.0
    """The previous sonar reading (what a dropout repeats)."""
    lagged_velocity_m_s: tuple[float, float] | None = None
    """The (forward, right) true velocity through ``velocity_lag_s`` (None: not started)."""
    attitude_offset_rad: tuple[float, float] | None = None
    """This flight's draw of ``attitude_offset_std_rad`` (None: not drawn yet)."""


@dataclass(frozen=True, slots=True)
class SensorReading:
    """What navdata reports, in SI units (before wire conversion).

    ``vx_m_s`` / ``vy_m_s`` are the optical-flow velocities in the heading frame (x
    forward, y right) as the SDK reports them; ``vz_m_s`` is along body z (down positive);
    ``altitude_m`` is the sonar height; ``psi_rad`` follows the Parrot convention
    (clockwise), see :attr:`SensorParams.psi_offset_rad`.
    """

    time_s: float
    altitude_m: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    theta_rad: float
    phi_rad: float
    psi_rad: float
    battery_pct: int
    ctrl_state: CtrlState
    flying: bool
    emergency: bool


def sonar_altitude(
    true_altitude_m: float, flying: bool, params: SensorParams, noise_m: float
) -> float:
    """The ultrasound reading for a true height (noise already drawn), with range limits.

    A drone that is not flying reports 0, as the landed capture does.
    """
    if not flying:
        return 0.0
    reading = true_altitude_m + noise_m
    return min(max(reading, params.sonar_min_m), params.sonar_max_m)


def measure(
    state: SimState,
    sensor_state: SensorState,
    params: SensorParams,
    rng: np.random.Generator,
) -> tuple[SensorReading, SensorState]:
    """One reading of every sensor for the true ``state``; returns the new sensor state.

    Pure; the randomness comes from ``rng`` only. Call it whenever navdata is due (15 Hz
    demo, 200 Hz full): the bias random walk uses the time since the previous call.
    """
    dt_s = (
        0.0
        if sensor_state.last_time_s is None
        else max(0.0, state.time_s - sensor_state.last_time_s)
    )
    bias = (params.flow_bias_std_m_s, params.flow_bias_time_constant_s, params.flow_bias_max_m_s)
    bf = bounded_ou_step(sensor_state.flow_bias_m_s[0], *bias, dt_s, rng)
    br = bounded_ou_step(sensor_state.flow_bias_m_s[1], *bias, dt_s, rng)
    psi_drift = sensor_state.psi_drift_rad + params.psi_drift_rad_s * dt_s
    noise = rng.standard_normal(6)

    flying = state.is_flying
    altitude = sonar_altitude(
        state.altitude_m, flying, params, params.sonar_noise_m * float(noise[0])
    )

    if flying and (params.sonar_outlier_prob > 0.0 or params.sonar_dropout_prob > 0.0):
        # Drawn only when enabled, so the default stream of draws is unchanged.
        u_drop, u_out, u_value = rng.random(3)
        if u_drop < params.sonar_dropout_prob:
            altitude = sensor_state.last_altitude_m
        elif u_out < params.sonar_outlier_prob:
            altitude = params.sonar_min_m + float(u_value) * (
                params.sonar_max_m - params.sonar_min_m
            )

    vx_w, vy_w, vz_w = state.velocity_m_s
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    # Heading frame as in geometry.world_to_heading: forward = (-s, c), right = (c, s).
    v_fwd = -s * vx_w + c * vy_w
    v_right = c * vx_w + s * vy_w
    lagged = sensor_state.lagged_velocity_m_s
    if params.velocity_lag_s > 0.0:
        if lagged is not None:
            # Discretised over the time since the last reading: the same lag whether
            # navdata samples it at 15 Hz (demo) or 200 Hz (full).
            a = 1.0 - math.exp(-dt_s / params.velocity_lag_s)
            v_fwd = lagged[0] + a * (v_fwd - lagged[0])
            v_right = lagged[1] + a * (v_right - lagged[1])
        lagged = (v_fwd, v_right)
    on_ground = state.altitude_m <= 0.0 and not flying
    if on_ground:
        # Landed: the firmware's velocity estimate reads ~0 (flow is not integrated).
        vx, vy, vz = 0.0, 0.0, 0.0
    else:
        off_f, off_r = params.flow_bias_offset_m_s
        vx = v_fwd + bf + off_f + params.flow_noise_m_s * float(noise[1])
        vy = v_right + br + off_r + params.flow_noise_m_s * float(noise[2])
        vz = -vz_w + params.flow_noise_m_s * float(noise[3])
        if params.velocity_frame == "body":
            vx, vy = _heading_to_body(vx, vy, -vz_w, state.theta_rad, state.phi_rad)
        vx, vy = vx * params.velocity_scale, vy * params.velocity_scale

    drawn = sensor_state.attitude_offset_rad
    if drawn is None and params.attitude_offset_std_rad > 0.0:
        # Drawn only when enabled, so the default stream of draws is unchanged.
        d = rng.standard_normal(2) * params.attitude_offset_std_rad
        drawn = (float(d[0]), float(d[1]))
    off_theta, off_phi = params.attitude_offset_rad
    if drawn is not None:
        off_theta, off_phi = off_theta + drawn[0], off_phi + drawn[1]
    theta = state.theta_rad + off_theta + params.attitude_noise_rad * float(noise[4])
    phi = state.phi_rad + off_phi + params.attitude_noise_rad * float(noise[5])
    psi = wrap_angle(
        -state.yaw_rad
        + params.psi_offset_rad
        + psi_drift
        + params.psi_noise_rad * float(rng.standard_normal())
    )
    reading = SensorReading(
        time_s=state.time_s,
        altitude_m=altitude,
        vx_m_s=vx,
        vy_m_s=vy,
        vz_m_s=vz,
        theta_rad=theta,
        phi_rad=phi,
        psi_rad=psi,
        battery_pct=int(max(0.0, min(100.0, state.battery_pct))),
        ctrl_state=state.ctrl_state,
        flying=flying,
        emergency=state.emergency,
    )
    new_sensor_state = SensorState(
        flow_bias_m_s=(bf, br),
        psi_drift_rad=psi_drift,
        last_time_s=state.time_s,
        last_altitude_m=altitude,
        lagged_velocity_m_s=lagged,
        attitude_offset_rad=drawn,
    )
    return reading, new_sensor_state


def _heading_to_body(
    v_fwd: float, v_right: float, v_down: float, theta_rad: float, phi_rad: float
) -> tuple[float, float]:
    """The body-frame x, y of a heading-frame (forward, right, down) velocity.

    Body = heading rotated by pitch (theta, nose up) then roll (phi, right side down):
    ``v_body = Rx(phi)^T Ry(theta)^T v_heading``.
    """
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    cp, sp = math.cos(phi_rad), math.sin(phi_rad)
    # Ry(theta)^T: undo the pitch.
    x1 = ct * v_fwd - st * v_down
    z1 = st * v_fwd + ct * v_down
    # Rx(phi)^T: undo the roll.
    y2 = cp * v_right + sp * z1
    return x1, y2
