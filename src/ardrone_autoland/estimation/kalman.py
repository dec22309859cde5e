"""The paper's linear Kalman filter (eqs. 1-11), as pure functions over frozen states.

State ``x = [x, y, z, vx, vy, vz]`` in the world (marker) frame, constant-velocity model
``F = [[I3, dt I3], [0, I3]]`` (eq. 4). Two measurement models:

* navdata (eqs. 5-11): ``m = [z, vx, vy, vz]`` with ``H = [0_{4x2} I_4]``: the sonar
  altitude and the body velocities already rotated into the world frame (eq. 10);
* vision: ``m = [x, y, z]`` with ``H = [I_3 0_3]``: the camera centre in the marker frame.
  This is what removes the drift of integrated velocities whenever the marker is seen.

Optionally (``KalmanState.create(bias_states=True)``) four more states follow: the
optical-flow bias ``[bf, br]`` and the acceleration the attitude model misses ``[af, ar]``,
both in the drone's level heading frame, where they live; :func:`heading_map` takes them to
the world frame at the current heading. The navdata velocity then measures ``v + M b``,
and the attitude model's ``dv/dt`` gains ``M a``: the fixes, the flow and the model weigh
each other through the covariance instead of being fitted apart.

The paper's Q and R are per filter step (it ran at the 24 Hz frame rate), so by default
Q is added once per predict; ``process_noise_per_s=True`` scales it by ``dt`` instead,
which keeps the filter's behaviour independent of the navdata rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

H_NAVDATA = np.hstack([np.zeros((4, 2)), np.eye(4)])
H_VISION = np.hstack([np.eye(3), np.zeros((3, 3))])
# Where the optional bias states sit after [x, y, z, vx, vy, vz].
_STATES = 6
_FLOW = slice(6, 8)
_ACCEL = slice(8, 10)


def _frozen(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True)
class KalmanParams:
    """Noise model. Defaults are the paper's eq. 8: Q = diag(0.1 I3, 0.3 I3),
    R = diag(0.1 I2, 0.05 I2) over [z, vx, vy, vz]."""

    process_noise: tuple[float, float, float, float, float, float] = (0.1, 0.1, 0.1, 0.3, 0.3, 0.3)
    navdata_noise: tuple[float, float, float, float] = (0.1, 0.1, 0.05, 0.05)
    # Variance of a vision fix of (x, y, z), m^2: the pose of a 13 cm marker from 1 m is
    # good to about a centimetre (the paper's Table 2: 1.8 cm worst case at 30 cm).
    vision_noise: tuple[float, float, float] = (1e-4, 1e-4, 4e-4)
    process_noise_per_s: bool = False
    initial_position_var_m2: float = 0.09
    initial_velocity_var: float = 0.01
    # The bias states' priors and random walks ((m/s)^2 and (m/s^2)^2, and the same per
    # second): the flow's bias is a few cm/s and wanders over tens of seconds; the model's
    # missing acceleration is g times a tilt error of up to ~10 mrad, constant in a flight.
    flow_bias_var: float = 9e-4
    accel_bias_var: float = 0.01
    flow_bias_noise: float = 4e-5
    accel_bias_noise: float = 1e-5
    # With the bias states, the horizontal position's process noise: a position that
    # wanders freely (process_noise) lets each fix reset it, and the fixes then say
    # nothing about the velocity, so nothing about the biases either.
    biased_position_noise: float = 1e-3


@dataclass(frozen=True, slots=True, eq=False)
class KalmanState:
    """Mean ``x`` (6,) and covariance ``p`` (6, 6); arrays are read-only."""

    x: FloatArray
    p: FloatArray

    @classmethod
    def create(
        cls,
        position_m: tuple[float, float, float] | FloatArray,
        velocity_m_s: tuple[float, float, float] | FloatArray = (0.0, 0.0, 0.0),
        params: KalmanParams | None = None,
        p: FloatArray | None = None,
        bias_states: bool = False,
    ) -> KalmanState:
        params = params or KalmanParams()
        bias = np.zeros(_ACCEL.stop - _STATES if bias_states else 0)
        x = np.concatenate([np.asarray(position_m, float), np.asarray(velocity_m_s, float), bias])
        if p is None:
            var = [params.initial_position_var_m2] * 3 + [params.initial_velocity_var] * 3
            if bias_states:
                var += [params.flow_bias_var] * 2 + [params.accel_bias_var] * 2
            p = np.diag(var)
        return cls(_frozen(x), _frozen(p))

    @property
    def has_biases(self) -> bool:
        return self.x.size > _STATES

    @property
    def flow_bias_m_s(self) -> tuple[float, float]:
        """(forward, right); zero without the bias states."""
        return _pair(self.x[_FLOW]) if self.has_biases else (0.0, 0.0)

    @property
    def accel_bias_m_s2(self) -> tuple[float, float]:
        """(forward, right); zero without the bias states."""
        return _pair(self.x[_ACCEL]) if self.has_biases else (0.0, 0.0)

    @property
    def position_m(self) -> FloatArray:
        return self.x[:3]

    @property
    def velocity_m_s(self) -> FloatArray:
        return self.x[3:6]


def _pair(a: FloatArray) -> tuple[float, float]:
    return float(a[0]), float(a[1])


def heading_map(yaw_rad: float) -> FloatArray:
    """The matrix taking a (forward, right) heading-frame vector to world (x, y)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[-s, c], [c, s]])


def transition(
    dt_s: float, drag_per_s: float = 0.0, size: int = 6, accel_map: FloatArray | None = None
) -> FloatArray:
    """Eq. 4; with ``drag_per_s``, the horizontal velocity also decays linearly; with
    ``accel_map`` (and the bias states), the acceleration bias drives the velocity."""
    f = np.eye(size)
    f[0, 3] = f[1, 4] = f[2, 5] = dt_s
    if drag_per_s > 0.0:
        f[3, 3] = f[4, 4] = 1.0 - drag_per_s * dt_s
        f[0, 3] = f[1, 4] = dt_s - 0.5 * drag_per_s * dt_s * dt_s
    if accel_map is not None and size > _STATES:
        f[3:5, _ACCEL] = accel_map * dt_s
        f[0:2, _ACCEL] = accel_map * (0.5 * dt_s * dt_s)
    return f


def _pad(h: FloatArray, size: int) -> FloatArray:
    return h if size == h.shape[1] else np.hstack([h, np.zeros((h.shape[0], size - h.shape[1]))])


def predict(
    state: KalmanState,
    dt_s: float,
    params: KalmanParams,
    accel_m_s2: tuple[float, float] | None = None,
    drag_per_s: float = 0.0,
    horizontal_velocity_noise: float | None = None,
    accel_map: FloatArray | None = None,
) -> KalmanState:
    """Propagate mean and covariance by ``dt_s``: eq. 2 with no control input, or with
    the horizontal thrust acceleration ``accel_m_s2`` (world frame) as the control input
    and a linear drag; ``horizontal_velocity_noise`` then replaces the process noise of
    vx, vy (the model's error, far smaller than "any acceleration"). ``accel_map``
    (:func:`heading_map`) lets the acceleration bias state act, with the model only."""
    if dt_s <= 0.0:
        return state
    size = state.x.size
    noise = np.array(params.process_noise, dtype=np.float64)
    if size > _STATES:
        noise[0] = noise[1] = params.biased_position_noise
        extra = [params.flow_bias_noise] * 2 + [params.accel_bias_noise] * 2
        noise = np.concatenate([noise, extra])
    if accel_m_s2 is None:
        f = transition(dt_s, size=size)
        x = f @ state.x
    else:
        f = transition(dt_s, drag_per_s, size, accel_map)
        u = np.zeros(size)
        ax, ay = accel_m_s2
        u[0], u[1], u[3], u[4] = 0.5 * ax * dt_s**2, 0.5 * ay * dt_s**2, ax * dt_s, ay * dt_s
        x = f @ state.x + u
        if horizontal_velocity_noise is not None:
            noise[3] = noise[4] = horizontal_velocity_noise
    q = np.diag(noise)
    if params.process_noise_per_s:
        q = q * dt_s
    return KalmanState(_frozen(x), _frozen(f @ state.p @ f.T + q))


def update(
    state: KalmanState,
    measurement: FloatArray,
    h: FloatArray,
    r: FloatArray,
    learn_biases: bool = True,
) -> KalmanState:
    """The standard update with the Joseph form, which keeps P symmetric positive.
    ``learn_biases=False`` leaves the bias states as they are (a Schmidt "consider"
    update: their gain is zero, and the Joseph form stays right for that gain)."""
    y = np.asarray(measurement, dtype=np.float64) - h @ state.x
    s = h @ state.p @ h.T + r
    k = np.linalg.solve(s.T, (state.p @ h.T).T).T  # P H^T S^-1 without forming S^-1
    if not learn_biases:
        k[_STATES:] = 0.0
    x = state.x + k @ y
    i_kh = np.eye(state.x.size) - k @ h
    p = i_kh @ state.p @ i_kh.T + k @ r @ k.T
    return KalmanState(_frozen(x), _frozen(0.5 * (p + p.T)))


def update_navdata(
    state: KalmanState,
    altitude_m: float,
    velocity_world_m_s: tuple[float, float, float] | FloatArray,
    params: KalmanParams,
    flow_map: FloatArray | None = None,
    learn_biases: bool = True,
) -> KalmanState:
    """Eq. 11: fuse the altitude and the world-frame velocity from navdata. With the
    bias states, ``flow_map`` (:func:`heading_map` at the reading's heading) says how the
    flow's bias enters the world-frame velocity."""
    m = np.array([altitude_m, *np.asarray(velocity_world_m_s, dtype=np.float64)])
    h = _navdata_h(state.x.size, flow_map)
    return update(state, m, h, np.diag(params.navdata_noise), learn_biases)


def update_velocity(
    state: KalmanState,
    velocity_world_m_s: tuple[float, float, float] | FloatArray,
    params: KalmanParams,
    flow_map: FloatArray | None = None,
    learn_biases: bool = True,
) -> KalmanState:
    """Velocity only (a navdata packet whose altitude is not usable)."""
    h = _navdata_h(state.x.size, flow_map)[1:]
    r = np.diag(params.navdata_noise[1:])
    return update(state, np.asarray(velocity_world_m_s, float), h, r, learn_biases)


def _navdata_h(size: int, flow_map: FloatArray | None) -> FloatArray:
    h = _pad(H_NAVDATA, size)
    if flow_map is not None and size > _STATES:
        h = h.copy()
        h[1:3, _FLOW] = flow_map
    return h


def update_vision(
    state: KalmanState,
    position_m: tuple[float, float, float] | FloatArray,
    params: KalmanParams,
    learn_biases: bool = True,
) -> KalmanState:
    """A marker fix of the camera position in the marker frame."""
    h = _pad(H_VISION, state.x.size)
    r = np.diag(params.vision_noise)
    return update(state, np.asarray(position_m, float), h, r, learn_biases)


def update_altitude(
    state: KalmanState, altitude_m: float, params: KalmanParams, learn_biases: bool = True
) -> KalmanState:
    """The altitude alone, with the navdata's altitude noise."""
    h = _pad(H_NAVDATA, state.x.size)[:1]
    r = np.diag(params.navdata_noise[:1])
    return update(state, np.array([altitude_m]), h, r, learn_biases)
