"""Sensor fusion around the Kalman filter: navdata, vision fixes, yaw, and the lag buffer.

Pure: time is an argument. Navdata readings and vision fixes are fused in the order of the
time they were *measured*. A video frame reaches us 100-200 ms after it was captured
(encode, Wi-Fi, decode, detection), so a fix is inserted into a short history of events at
its capture time and the events after it are replayed, as ArduPilot's precision-landing
lag buffer and PX4's timestamped target estimator do. Without this, a fix taken while the
drone was still moving would pull the estimate back to where the drone *was*.

World yaw comes from the navdata heading through an offset (``yaw = -psi + offset``,
:func:`geometry.yaw_from_psi`); a marker fix measures the yaw directly, so each fix pulls
the offset towards ``yaw_vision + psi`` at its capture time. This keeps eq. 10's velocity
rotation right when the compass disagrees with the marker's axes.

The optical-flow velocities carry a slowly varying bias (floor texture, trim). Below the
blind altitude the position is dead-reckoned from them, so a bias of 3 cm/s becomes 3-9 cm
of drift there. It is observable while the marker is seen: over a window of fixes, the
slope of the vision positions is the true velocity and the mean navdata velocity minus it
is the bias. Each full window moves the estimate of the bias (in the sensor's own
horizontal frame, where it lives) part of the way there, and every reading is corrected by
it before it is fused.

Between readings the horizontal velocity follows the reported attitude (``attitude_model``:
``a = g tan(tilt) - drag v``, with the acceleration that model misses fitted against the
flow in ``estimation/attitude.py``), so the flow corrects a model instead of being followed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ardrone_autoland.estimation.attitude import Sample, acceleration_bias
from ardrone_autoland.estimation.kalman import (
    KalmanParams,
    KalmanState,
    heading_map,
    predict,
    update_altitude,
    update_navdata,
    update_velocity,
    update_vision,
)
from ardrone_autoland.estimation.trim import GRAVITY_M_S2
from ardrone_autoland.estimation.window import recent
from ardrone_autoland.geometry import (
    body_velocity_to_world,
    heading_to_world,
    world_to_heading,
    wrap_angle,
    yaw_from_psi,
)


@dataclass(frozen=True, slots=True)
class NavReading:
    """One navdata demo sample in SI units, stamped with the time it was received."""

    time_s: float
    altitude_m: float
    vx_m_s: float  # body frame: x forward, y right, z down (Parrot SDK)
    vy_m_s: float
    vz_m_s: float
    theta_rad: float
    phi_rad: float
    psi_rad: float
    battery_pct: float = 100.0
    flying: bool = True
    emergency: bool = False
    ctrl_state: int = 3  # CtrlState.FLYING


@dataclass(frozen=True, slots=True)
class VisionFix:
    """A marker pose: camera centre in the marker frame and world yaw, at capture time."""

    capture_s: float
    position_m: tuple[float, float, float]
    yaw_rad: float


def fuse_altitude(sonar_m: float, vision_m: float, sonar_weight: float = 0.7) -> float:
    """Eq. 27: ``z = w1 z_sonar + w2 z_vision`` with ``w2 = 1 - w1``."""
    return sonar_weight * sonar_m + (1.0 - sonar_weight) * vision_m


LANDING_KALMAN = KalmanParams(
    process_noise=(0.1, 0.1, 1.0, 1.0, 1.0, 1.0), process_noise_per_s=True
)


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    # The paper's filter (KalmanParams()) adds its velocity process noise once per step,
    # and a step is every navdata reading and every fix (45 a second): its velocity is
    # then the last optical-flow reading, noise and all, and with a noisy floor the hold
    # chased it (flow noise x3, the envelope: docs/tuning.md). Per second, 1 (m/s)^2/s
    # lets the fixes and the readings average; the altitude's 1 m^2/s keeps it following
    # the sonar about as fast as the paper's filter at 15 Hz (a real step in half a second).
    kalman: KalmanParams = field(default_factory=lambda: LANDING_KALMAN)
    sonar_weight: float = 0.7  # eq. 27's w1; w2 = 1 - w1 on the vision altitude
    # Long enough to cover the worst video latency we accept; older fixes are dropped.
    history_s: float = 0.6
    # Fraction of the yaw-offset error corrected per fix: smooths vision yaw noise.
    yaw_offset_gain: float = 0.3
    # A fix this far from the estimate is treated as an outlier (wrong marker, bad pose).
    max_innovation_m: float = 1.5
    # The AR.Drone sonar cannot measure below about 20 cm and reports its floor there:
    # readings under this are not altitudes, so only the velocity is fused.
    sonar_min_valid_m: float = 0.22
    # A sonar reading this far from both the previous reading and the estimate is an
    # outlier and is not fused; the next reading decides whether it was a real step.
    sonar_jump_m: float = 0.3
    # The optical-flow bias observer. flow_bias_gain: the fraction of a window's measured
    # bias taken once the first 1 / gain windows have been averaged (0 turns it off);
    # the window of fixes it is measured over; the drone must be slower than
    # flow_bias_max_speed_m_s over the window (the fix and navdata clocks differ by tens
    # of ms, which matters only at speed); the estimate is clamped to flow_bias_limit_m_s.
    flow_bias_gain: float = 0.3
    flow_bias_window_s: float = 1.0
    flow_bias_min_fixes: int = 8
    flow_bias_max_speed_m_s: float = 0.25
    flow_bias_limit_m_s: float = 0.15
    # The attitude model: between readings the horizontal velocity follows the thrust of
    # the reported attitude, a = g tan(tilt) - drag v (tum_ardrone's prediction), instead
    # of staying constant; the optical flow then only corrects the model's error
    # (attitude_model_velocity_noise, (m/s)^2 per s) rather than being followed.
    attitude_model: bool = True
    attitude_model_drag_per_s: float = 0.58
    attitude_model_velocity_noise: float = 0.05
    # The model's missing acceleration (the IMU's zero, the airframe's asymmetry), fitted
    # against the flow over this window once it spans attitude_bias_min_s, and used
    # when its standard error is below attitude_bias_max_std_m_s2 (estimation/attitude.py;
    # window 0 = not fitted). Only slow flight counts: at speed the drag's and the flow
    # scale's errors look like a bias (measured: 0.05 m/s^2 learned from none); faster
    # than attitude_bias_max_speed_m_s, the window starts over.
    attitude_bias_window_s: float = 6.0
    attitude_bias_min_s: float = 3.0
    attitude_bias_max_speed_m_s: float = 0.12
    attitude_bias_max_std_m_s2: float = 0.008
    # Both biases as states of the filter instead (estimation/kalman.py): every fix, every
    # reading and the model weigh them through the covariance, with the priors and random
    # walks of KalmanParams. The window observer and the fit above are then not used.
    bias_states: bool = True
    # The bias states learn only while the filter is locked on the marker (horizontal
    # position std below bias_learn_max_std_m) and slow (below bias_learn_max_speed_m_s):
    # at speed the drag's, the lag's and the flow scale's errors look like a bias, and
    # the first fixes' big correction of the dead-reckoned approach would leak into them.
    bias_learn_max_std_m: float = 0.03
    bias_learn_max_speed_m_s: float = 0.12


@dataclass(frozen=True, slots=True, eq=False)
class _Event:
    time_s: float
    reading: NavReading | None
    fix: VisionFix | None
    kalman_after: KalmanState
    yaw_offset_after: float
    sonar_after: float | None


@dataclass(frozen=True, slots=True, eq=False)
class EstimatorState:
    """The filter at ``time_s`` plus the history that lets late fixes be replayed."""

    kalman: KalmanState
    time_s: float
    yaw_offset_rad: float
    last_reading: NavReading | None = None
    last_fix: VisionFix | None = None
    fixes: int = 0
    dropped_fixes: int = 0
    sonar_m: float | None = None
    # The state just before the first event in ``history``: the replay base.
    base_kalman: KalmanState | None = None
    base_time_s: float = 0.0
    base_yaw_offset_rad: float = 0.0
    base_sonar_m: float | None = None
    base_reading_altitude_m: float | None = None  # raw altitude of the last pruned reading
    history: tuple[_Event, ...] = ()
    # The optical-flow bias (forward, right; m/s) subtracted from every reading, and the
    # window it is being measured over: fixes (capture time, x, y) and the readings'
    # uncorrected world velocities (time, vx, vy, heading yaw).
    flow_bias_m_s: tuple[float, float] = (0.0, 0.0)
    flow_bias_updates: int = 0
    # The attitude model's samples and the acceleration it misses (forward, right; m/s^2).
    model_samples: tuple[Sample, ...] = ()
    accel_bias_m_s2: tuple[float, float] = (0.0, 0.0)
    bias_fixes: tuple[tuple[float, float, float], ...] = ()
    bias_velocities: tuple[tuple[float, float, float, float], ...] = ()


@dataclass(frozen=True, slots=True)
class Estimate:
    """The fused pose at ``time_s``: what the controller sees."""

    time_s: float
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    yaw_rad: float
    position_std_m: tuple[float, float, float]
    last_fix_s: float | None  # capture time of the latest marker fix, None if never seen
    flow_bias_m_s: tuple[float, float] = (0.0, 0.0)  # what the readings are corrected by

    def fix_age_s(self) -> float:
        return math.inf if self.last_fix_s is None else self.time_s - self.last_fix_s


def initial_estimator(
    time_s: float,
    position_m: tuple[float, float, float],
    yaw_offset_rad: float = 0.0,
    params: EstimatorParams | None = None,
) -> EstimatorState:
    """A filter that believes the drone is at ``position_m`` (marker frame), at rest."""
    params = params or EstimatorParams()
    k = KalmanState.create(
        position_m, (0.0, 0.0, 0.0), params.kalman, bias_states=params.bias_states
    )
    return EstimatorState(
        kalman=k,
        time_s=time_s,
        yaw_offset_rad=yaw_offset_rad,
        base_kalman=k,
        base_time_s=time_s,
        base_yaw_offset_rad=yaw_offset_rad,
    )


def world_velocity(reading: NavReading, yaw_offset_rad: float) -> np.ndarray:
    """Eq. 10: the body velocity of ``reading`` in the world frame."""
    yaw = yaw_from_psi(reading.psi_rad, yaw_offset_rad)
    return body_velocity_to_world(
        reading.vx_m_s, reading.vy_m_s, reading.vz_m_s, yaw, reading.theta_rad, reading.phi_rad
    )


def corrected(reading: NavReading, bias_m_s: tuple[float, float]) -> NavReading:
    """``reading`` with the optical-flow bias taken out of its horizontal velocity."""
    if bias_m_s == (0.0, 0.0):
        return reading
    return replace(
        reading, vx_m_s=reading.vx_m_s - bias_m_s[0], vy_m_s=reading.vy_m_s - bias_m_s[1]
    )


def _apply_reading(
    k: KalmanState,
    t0: float,
    offset: float,
    reading: NavReading,
    params: EstimatorParams,
    bias_m_s: tuple[float, float],
    previous_m: float | None,
    before: NavReading | None = None,
    accel_bias_m_s2: tuple[float, float] = (0.0, 0.0),
) -> tuple[KalmanState, float | None]:
    """Predict to the reading and fuse it; also the sonar altitude it gave (None: none).
    ``before`` is the reading before it: the attitude model takes the mean of the two."""
    k = _predict(k, reading.time_s - t0, offset, params, reading, before, accel_bias_m_s2)
    flow_map = None
    if k.has_biases:
        # The state carries the bias: the reading goes in as measured.
        flow_map = heading_map(yaw_from_psi(reading.psi_rad, offset))
        bias_m_s = (0.0, 0.0)
    learn = _learns_biases(k, params)
    v = world_velocity(corrected(reading, bias_m_s), offset)
    alt = reading.altitude_m
    kp = params.kalman
    if previous_m is not None and min(abs(alt - previous_m), abs(alt - k.x[2])) > (
        params.sonar_jump_m
    ):
        # A jump away from both the last reading and the estimate: an echo (carpet, a
        # passing object). A real step (a table edge) is taken at the next reading.
        return update_velocity(k, v, kp, flow_map, learn), None
    if alt < params.sonar_min_valid_m:
        k = update_velocity(k, v, kp, flow_map, learn)
        if k.x[2] > params.sonar_min_valid_m:
            # At the sonar's floor (and not a lone jump there): the drone is lower than
            # that, whatever the filter coasted to. Hovering in the ground effect while
            # believing it is higher would never touch down.
            k = update_altitude(k, params.sonar_min_valid_m, kp, learn)
        return k, None
    return update_navdata(k, alt, v, kp, flow_map, learn), alt


def _learns_biases(k: KalmanState, params: EstimatorParams) -> bool:
    """Whether an update may move the bias states (see ``bias_learn_max_std_m``)."""
    if not k.has_biases:
        return True
    locked = max(float(k.p[0, 0]), float(k.p[1, 1])) < params.bias_learn_max_std_m**2
    return locked and math.hypot(float(k.x[3]), float(k.x[4])) < params.bias_learn_max_speed_m_s


def heading_thrust(reading: NavReading) -> tuple[float, float]:
    """The (forward, right) acceleration the reported attitude gives, without drag."""
    g = GRAVITY_M_S2
    return -g * math.tan(reading.theta_rad), g * math.tan(reading.phi_rad)


def thrust_accel(
    offset: float,
    reading: NavReading,
    other: NavReading | None = None,
    bias_m_s2: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float]:
    """The world-frame horizontal acceleration of the attitude model: the mean of
    ``reading``'s and ``other``'s thrust, plus the measured bias."""
    forward, right = heading_thrust(reading)
    if other is not None:
        f2, r2 = heading_thrust(other)
        forward, right = 0.5 * (forward + f2), 0.5 * (right + r2)
    yaw = yaw_from_psi(reading.psi_rad, offset)
    return heading_to_world(forward + bias_m_s2[0], right + bias_m_s2[1], yaw)


def _predict(
    k: KalmanState,
    dt_s: float,
    offset: float,
    params: EstimatorParams,
    reading: NavReading | None,
    other: NavReading | None = None,
    bias_m_s2: tuple[float, float] = (0.0, 0.0),
) -> KalmanState:
    """The filter's predict, driven by the attitude of ``reading`` (and ``other``) when
    the attitude model is on and there is a reading; else constant velocity."""
    if not params.attitude_model or reading is None or not reading.flying:
        return predict(k, dt_s, params.kalman)
    accel_map = None
    if k.has_biases:
        accel_map = heading_map(yaw_from_psi(reading.psi_rad, offset))
        bias_m_s2 = (0.0, 0.0)  # the state's bias acts through accel_map
    return predict(
        k,
        dt_s,
        params.kalman,
        accel_m_s2=thrust_accel(offset, reading, other, bias_m_s2),
        drag_per_s=params.attitude_model_drag_per_s,
        horizontal_velocity_noise=params.attitude_model_velocity_noise,
        accel_map=accel_map,
    )


def _reading_before(est: EstimatorState, index: int) -> NavReading | None:
    """The latest navdata reading in the history before position ``index``."""
    for ev in reversed(est.history[:index]):
        if ev.reading is not None:
            return ev.reading
    return None


def _previous_altitude(est: EstimatorState, index: int) -> float | None:
    """The raw altitude of the latest navdata reading before history position ``index``."""
    reading = _reading_before(est, index)
    return est.base_reading_altitude_m if reading is None else reading.altitude_m


def _apply_fix(
    k: KalmanState,
    t0: float,
    offset: float,
    sonar_m: float | None,
    psi_rad: float | None,
    fix: VisionFix,
    params: EstimatorParams,
    before: NavReading | None = None,
    accel_bias_m_s2: tuple[float, float] = (0.0, 0.0),
) -> tuple[KalmanState, float, bool]:
    k = _predict(k, fix.capture_s - t0, offset, params, before, None, accel_bias_m_s2)
    x, y, z = fix.position_m
    if sonar_m is not None:
        z = fuse_altitude(sonar_m, z, params.sonar_weight)
    if float(np.linalg.norm(np.array([x, y]) - k.x[:2])) > params.max_innovation_m and (
        float(np.max(np.diag(k.p)[:2])) < params.max_innovation_m**2
    ):
        return k, offset, False
    k = update_vision(k, (x, y, z), params.kalman, _learns_biases(k, params))
    if psi_rad is not None:
        measured = wrap_angle(fix.yaw_rad + psi_rad)
        offset = wrap_angle(offset + params.yaw_offset_gain * wrap_angle(measured - offset))
    return k, offset, True


def _prune(est: EstimatorState, params: EstimatorParams) -> EstimatorState:
    cutoff = est.time_s - params.history_s
    history = est.history
    drop = 0
    while drop < len(history) and history[drop].time_s < cutoff:
        drop += 1
    if drop == 0:
        return est
    last = history[drop - 1]
    readings = [ev.reading for ev in history[:drop] if ev.reading is not None]
    return replace(
        est,
        history=history[drop:],
        base_kalman=last.kalman_after,
        base_time_s=last.time_s,
        base_yaw_offset_rad=last.yaw_offset_after,
        base_sonar_m=last.sonar_after,
        base_reading_altitude_m=(
            readings[-1].altitude_m if readings else est.base_reading_altitude_m
        ),
    )


def fuse_navdata(
    est: EstimatorState, reading: NavReading, params: EstimatorParams
) -> EstimatorState:
    """Predict to the reading's time and fuse its altitude and rotated velocity."""
    if reading.time_s < est.time_s or not _finite_reading(reading):
        return est  # out of order or garbage: the next packet will do
    bias = est.flow_bias_m_s
    previous = _previous_altitude(est, len(est.history))
    k, sonar = _apply_reading(
        est.kalman,
        est.time_s,
        est.yaw_offset_rad,
        reading,
        params,
        bias,
        previous,
        est.last_reading,
        est.accel_bias_m_s2,
    )
    event = _Event(reading.time_s, reading, None, k, est.yaw_offset_rad, sonar)
    velocities = est.bias_velocities
    if params.flow_bias_gain > 0.0 and not k.has_biases:
        v = world_velocity(reading, est.yaw_offset_rad)
        yaw = yaw_from_psi(reading.psi_rad, est.yaw_offset_rad)
        keep_s = params.flow_bias_window_s + params.history_s
        velocities = recent(
            (*velocities, (reading.time_s, float(v[0]), float(v[1]), yaw)), reading.time_s, keep_s
        )
    new = replace(
        est,
        kalman=k,
        time_s=reading.time_s,
        last_reading=reading,
        sonar_m=sonar,
        history=(*est.history, event),
        bias_velocities=velocities,
    )
    if k.has_biases:
        new = _with_state_biases(new)
    elif params.attitude_model and params.attitude_bias_window_s > 0.0:
        new = _measure_accel_bias(new, reading, params)
    return _prune(new, params)


def _with_state_biases(est: EstimatorState) -> EstimatorState:
    """``est`` reporting the biases of its filter's state (what the readings are, in
    effect, corrected by)."""
    k = est.kalman
    return replace(est, flow_bias_m_s=k.flow_bias_m_s, accel_bias_m_s2=k.accel_bias_m_s2)


def _measure_accel_bias(
    est: EstimatorState, reading: NavReading, params: EstimatorParams
) -> EstimatorState:
    """Add ``reading`` to the attitude model's window and refit its bias."""
    speed = math.hypot(float(est.kalman.x[3]), float(est.kalman.x[4]))
    if not reading.flying or speed > params.attitude_bias_max_speed_m_s:
        return replace(est, model_samples=())
    bf, br = est.flow_bias_m_s
    fwd, right = heading_thrust(reading)
    sample = (reading.time_s, reading.vx_m_s - bf, reading.vy_m_s - br, fwd, right)
    samples = recent((*est.model_samples, sample), reading.time_s, params.attitude_bias_window_s)
    fitted = acceleration_bias(
        samples, params.attitude_model_drag_per_s, params.attitude_bias_min_s
    )
    bias = est.accel_bias_m_s2
    if fitted is not None and fitted[2] < params.attitude_bias_max_std_m_s2:
        bias = (fitted[0], fitted[1])
    return replace(est, model_samples=samples, accel_bias_m_s2=bias)


def _measure_flow_bias(est: EstimatorState, params: EstimatorParams) -> EstimatorState:
    """Close the bias window once its fixes span ``flow_bias_window_s``: the mean navdata
    velocity minus the slope of the vision positions over it, in the sensor's frame."""
    fixes = est.bias_fixes
    if len(fixes) < 2 or fixes[-1][0] - fixes[0][0] < params.flow_bias_window_s:
        return est
    t0, t1 = fixes[0][0], fixes[-1][0]
    nav = [v for v in est.bias_velocities if t0 <= v[0] <= t1]
    restart = replace(est, bias_fixes=fixes[-1:])
    if len(fixes) < params.flow_bias_min_fixes or len(nav) < 3:
        return restart
    f = np.asarray(fixes)
    t = f[:, 0] - f[:, 0].mean()
    slope = (t @ (f[:, 1:3] - f[:, 1:3].mean(axis=0))) / float(t @ t)
    n = np.asarray(nav)
    if max(float(np.hypot(*slope)), float(np.max(np.hypot(n[:, 1], n[:, 2])))) > (
        params.flow_bias_max_speed_m_s
    ):
        return restart
    bx, by = (n[:, 1:3].mean(axis=0) - slope).tolist()
    # Into the sensor's frame at the window's mean heading.
    yaw = math.atan2(float(np.mean(np.sin(n[:, 3]))), float(np.mean(np.cos(n[:, 3]))))
    forward, right = world_to_heading(bx, by, yaw)
    # A running mean over the first windows, then an exponential average.
    g = max(params.flow_bias_gain, 1.0 / (est.flow_bias_updates + 1))
    lim = params.flow_bias_limit_m_s
    old_f, old_r = est.flow_bias_m_s
    new_f = max(-lim, min(lim, old_f + g * (forward - old_f)))
    new_r = max(-lim, min(lim, old_r + g * (right - old_r)))
    return replace(
        restart, flow_bias_m_s=(new_f, new_r), flow_bias_updates=est.flow_bias_updates + 1
    )


def fuse_vision(est: EstimatorState, fix: VisionFix, params: EstimatorParams) -> EstimatorState:
    """Insert a marker fix at its capture time and replay the navdata received after it."""
    if not (all(math.isfinite(v) for v in fix.position_m) and math.isfinite(fix.yaw_rad)):
        return replace(est, dropped_fixes=est.dropped_fixes + 1)
    base = est.base_kalman if est.base_kalman is not None else est.kalman
    if fix.capture_s < est.base_time_s:
        return replace(est, dropped_fixes=est.dropped_fixes + 1)  # older than the buffer
    # Events up to the capture time stay; the fix goes after them; the rest are replayed.
    split = 0
    while split < len(est.history) and est.history[split].time_s <= fix.capture_s:
        split += 1
    if split:
        prev = est.history[split - 1]
        k, t, off, sonar = prev.kalman_after, prev.time_s, prev.yaw_offset_after, prev.sonar_after
    else:
        k, t, off, sonar = base, est.base_time_s, est.base_yaw_offset_rad, est.base_sonar_m
    psi = _psi_at(est, split)
    last = _reading_before(est, split)
    ab = est.accel_bias_m_s2
    k, off, accepted = _apply_fix(k, t, off, sonar, psi, fix, params, last, ab)
    if not accepted:
        return replace(est, dropped_fixes=est.dropped_fixes + 1)
    events = [*est.history[:split], _Event(fix.capture_s, None, fix, k, off, sonar)]
    t = fix.capture_s
    previous = _previous_altitude(est, split)
    for ev in est.history[split:]:
        if ev.reading is not None:
            k, sonar = _apply_reading(
                k, t, off, ev.reading, params, est.flow_bias_m_s, previous, last, ab
            )
            previous = ev.reading.altitude_m
            last = ev.reading
        elif ev.fix is not None:
            psi = _psi_at(est, len(events))
            k, off, _ = _apply_fix(k, t, off, sonar, psi, ev.fix, params, last, ab)
        t = ev.time_s
        events.append(_Event(ev.time_s, ev.reading, ev.fix, k, off, sonar))
    last_fix = (
        fix if est.last_fix is None or fix.capture_s >= est.last_fix.capture_s else est.last_fix
    )
    new = replace(
        est,
        kalman=k,
        time_s=max(t, est.time_s),
        yaw_offset_rad=off,
        last_fix=last_fix,
        fixes=est.fixes + 1,
        history=tuple(events),
    )
    if k.has_biases:
        return _with_state_biases(new)
    if params.flow_bias_gain <= 0.0 or (est.bias_fixes and fix.capture_s <= est.bias_fixes[-1][0]):
        return new
    x, y, _ = fix.position_m
    return _measure_flow_bias(
        replace(new, bias_fixes=(*est.bias_fixes, (fix.capture_s, x, y))), params
    )


def _psi_at(est: EstimatorState, index: int) -> float | None:
    """The heading of the latest navdata reading before history position ``index``."""
    reading = _reading_before(est, index)
    if reading is not None:
        return reading.psi_rad
    if est.last_reading is not None and not est.history:
        return est.last_reading.psi_rad
    for ev in est.history[index:]:  # nothing earlier in the buffer: the nearest later one
        if ev.reading is not None:
            return ev.reading.psi_rad
    return None


def estimate_at(est: EstimatorState, now_s: float, params: EstimatorParams) -> Estimate:
    """The estimate propagated to ``now_s`` (never backwards), for the controller."""
    k = _predict(
        est.kalman,
        now_s - est.time_s,
        est.yaw_offset_rad,
        params,
        est.last_reading,
        bias_m_s2=est.accel_bias_m_s2,
    )
    psi = est.last_reading.psi_rad if est.last_reading is not None else 0.0
    std = np.sqrt(np.maximum(np.diag(k.p)[:3], 0.0))
    return Estimate(
        time_s=max(now_s, est.time_s),
        position_m=(float(k.x[0]), float(k.x[1]), float(k.x[2])),
        velocity_m_s=(float(k.x[3]), float(k.x[4]), float(k.x[5])),
        yaw_rad=yaw_from_psi(psi, est.yaw_offset_rad),
        position_std_m=(float(std[0]), float(std[1]), float(std[2])),
        last_fix_s=None if est.last_fix is None else est.last_fix.capture_s,
        flow_bias_m_s=est.flow_bias_m_s,
    )


def _finite_reading(r: NavReading) -> bool:
    return all(
        math.isfinite(v)
        for v in (
            r.time_s,
            r.altitude_m,
            r.vx_m_s,
            r.vy_m_s,
            r.vz_m_s,
            r.theta_rad,
            r.phi_rad,
            r.psi_rad,
        )
    )
