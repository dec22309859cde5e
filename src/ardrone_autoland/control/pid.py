"""PID with the derivative on the measurement (the paper's eqs. 20-22, 31, 33).

``u = Kp e - Kd d(measurement)/dt + Ki ∫ e dt``. Differentiating the measurement instead of
the error means a step of the setpoint does not kick the output, and a measured rate (the
Kalman velocity, eq. 20's dx_GIMU/dt) can be used instead of a noisy finite difference.
The integral is clamped and frozen while the output saturates in the same direction, so
it cannot wind up while the drone is held back by a limit or by wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ardrone_autoland.geometry import wrap_angle


@dataclass(frozen=True, slots=True)
class PidConfig:
    kp: float
    ki: float = 0.0
    kd: float = 0.0
    output_limit: float = 1.0  # |u| <= output_limit
    integral_limit: float = 1.0  # |∫ e dt| <= integral_limit (units of error x s)
    angle: bool = False  # wrap errors and measurement differences to [-pi, pi)


# The paper's gains (eqs. 32 and 34).
YAW_PID = PidConfig(kp=0.5, ki=0.001, kd=0.001, angle=True)
ALTITUDE_PID = PidConfig(kp=0.5, ki=0.01, kd=0.001)


@dataclass(frozen=True, slots=True)
class PidState:
    integral: float = 0.0
    last_measurement: float | None = None
    last_time_s: float | None = None
    last_output: float = 0.0


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def pid_update(
    state: PidState,
    setpoint: float,
    measurement: float,
    now_s: float,
    config: PidConfig,
    *,
    measurement_rate: float | None = None,
) -> tuple[float, PidState]:
    """One PID step at ``now_s``; returns ``(output, new_state)``. Never returns NaN.

    ``measurement_rate`` (d measurement / dt, e.g. a filtered velocity) replaces the finite
    difference when given.
    """
    if not (math.isfinite(setpoint) and math.isfinite(measurement) and math.isfinite(now_s)):
        return 0.0, state
    error = setpoint - measurement
    if config.angle:
        error = wrap_angle(error)
    dt = 0.0 if state.last_time_s is None else max(0.0, now_s - state.last_time_s)
    if measurement_rate is not None and math.isfinite(measurement_rate):
        rate = measurement_rate
    elif state.last_measurement is not None and dt > 0.0:
        diff = measurement - state.last_measurement
        rate = (wrap_angle(diff) if config.angle else diff) / dt
    else:
        rate = 0.0
    unsat = config.kp * error - config.kd * rate
    integral = state.integral
    candidate = _clamp(integral + error * dt, config.integral_limit)
    trial = unsat + config.ki * candidate
    # Conditional integration: stop integrating while saturated in the error's direction.
    if abs(trial) < config.output_limit or (trial > 0) != (error > 0):
        integral = candidate
    output = _clamp(unsat + config.ki * integral, config.output_limit)
    if not math.isfinite(output):
        output = 0.0
    return output, PidState(integral, measurement, now_s, output)
