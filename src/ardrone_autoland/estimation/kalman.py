"""The paper's linear Kalman filter (eqs. 1-11), as pure functions over frozen states.

State ``x = [x, y, z, vx, vy, vz]`` in the world (marker) frame, constant-velocity model
``F = [[I3, dt I3], [0, I3]]`` (eq. 4). Two measurement models:

* navdata (eqs. 5-11): ``m = [z, vx, vy, vz]`` with ``H = [0_{4x2} I_4]``: the sonar
  altitude and the body velocities already rotated into the world frame (eq. 10);
* vision: ``m = [x, y, z]`` with ``H = [I_3 0_3]``: the camera centre in the marker frame.
  This is what removes the drift of integrated velocities whenever the marker is seen.

The paper's Q and R are per filter step (it ran at the 24 Hz frame rate), so by default
Q is added once per predict; ``process_noise_per_s=True`` scales it by ``dt`` instead,
which keeps the filter's behaviour independent of the navdata rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

H_NAVDATA = np.hstack([np.zeros((4, 2)), np.eye(4)])
H_VISION = np.hstack([np.eye(3), np.zeros((3, 3))])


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
    ) -> KalmanState:
        params = params or KalmanParams()
        x = np.concatenate([np.asarray(position_m, float), np.asarray(velocity_m_s, float)])
        if p is None:
            p = np.diag([params.initial_position_var_m2] * 3 + [params.initial_velocity_var] * 3)
        return cls(_frozen(x), _frozen(p))

    @property
    def position_m(self) -> FloatArray:
        return self.x[:3]

    @property
    def velocity_m_s(self) -> FloatArray:
        return self.x[3:]


def transition(dt_s: float, drag_per_s: float = 0.0) -> FloatArray:
    """Eq. 4; with ``drag_per_s``, the horizontal velocity also decays linearly."""
    f = np.eye(6)
    f[0, 3] = f[1, 4] = f[2, 5] = dt_s
    if drag_per_s > 0.0:
        f[3, 3] = f[4, 4] = 1.0 - drag_per_s * dt_s
        f[0, 3] = f[1, 4] = dt_s - 0.5 * drag_per_s * dt_s * dt_s
    return f


def predict(
    state: KalmanState,
    dt_s: float,
    params: KalmanParams,
    accel_m_s2: tuple[float, float] | None = None,
    drag_per_s: float = 0.0,
    horizontal_velocity_noise: float | None = None,
) -> KalmanState:
    """Propagate mean and covariance by ``dt_s``: eq. 2 with no control input, or with
    the horizontal thrust acceleration ``accel_m_s2`` (world frame) as the control input
    and a linear drag; ``horizontal_velocity_noise`` then replaces the process noise of
    vx, vy (the model's error, far smaller than "any acceleration")."""
    if dt_s <= 0.0:
        return state
    noise = np.array(params.process_noise, dtype=np.float64)
    if accel_m_s2 is None:
        f = transition(dt_s)
        x = f @ state.x
    else:
        f = transition(dt_s, drag_per_s)
        u = np.zeros(6)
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
    state: KalmanState, measurement: FloatArray, h: FloatArray, r: FloatArray
) -> KalmanState:
    """The standard update with the Joseph form, which keeps P symmetric positive."""
    y = np.asarray(measurement, dtype=np.float64) - h @ state.x
    s = h @ state.p @ h.T + r
    k = np.linalg.solve(s.T, (state.p @ h.T).T).T  # P H^T S^-1 without forming S^-1
    x = state.x + k @ y
    i_kh = np.eye(6) - k @ h
    p = i_kh @ state.p @ i_kh.T + k @ r @ k.T
    return KalmanState(_frozen(x), _frozen(0.5 * (p + p.T)))


def update_navdata(
    state: KalmanState,
    altitude_m: float,
    velocity_world_m_s: tuple[float, float, float] | FloatArray,
    params: KalmanParams,
) -> KalmanState:
    """Eq. 11: fuse the altitude and the world-frame velocity from navdata."""
    m = np.array([altitude_m, *np.asarray(velocity_world_m_s, dtype=np.float64)])
    return update(state, m, H_NAVDATA, np.diag(params.navdata_noise))


def update_velocity(
    state: KalmanState,
    velocity_world_m_s: tuple[float, float, float] | FloatArray,
    params: KalmanParams,
) -> KalmanState:
    """Velocity only (a navdata packet whose altitude is not usable)."""
    h = H_NAVDATA[1:]
    return update(
        state, np.asarray(velocity_world_m_s, float), h, np.diag(params.navdata_noise[1:])
    )


def update_vision(
    state: KalmanState,
    position_m: tuple[float, float, float] | FloatArray,
    params: KalmanParams,
) -> KalmanState:
    """A marker fix of the camera position in the marker frame."""
    return update(state, np.asarray(position_m, float), H_VISION, np.diag(params.vision_noise))


def update_altitude(state: KalmanState, altitude_m: float, params: KalmanParams) -> KalmanState:
    """The altitude alone, with the navdata's altitude noise."""
    h = H_NAVDATA[:1]
    return update(state, np.array([altitude_m]), h, np.diag(params.navdata_noise[:1]))
