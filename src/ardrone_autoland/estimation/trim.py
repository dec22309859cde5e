"""The drone's trim error, measured in flight from its velocity response to our commands.

A drone that took off carries a trim error: with a level progressive command it does not
hover but accelerates, by a few cm/s^2 per milliradian. Its own hover hold absorbs that,
so the motion slicing's halts do not see it, but the progressive hold over the marker
does: a P hold settles 2-4 cm off the centre, and the velocity integral takes seconds to
learn the tilt that cancels it (docs/tuning.md). The navdata attitude does not always show
it: after a flat trim on an uneven floor the IMU's zero is off by as much as the drone.

The velocity does. Per heading axis, over every stretch flown on progressive commands:

    dv/dt = g * gain * y(t) + g * trim - drag * v

with ``y`` the command sent ``latency`` earlier through the attitude lag ``tau`` (both,
and ``gain``, measured by :mod:`ardrone_autoland.estimation.response`). Integrated over a
stretch from its start, ``v(t) = v0 + g gain Y(t) + g trim t - drag V(t)`` is linear in
``v0`` (one per stretch), the two trims and the drag, and is solved by least squares over
the last seconds of the flight. An estimate is given only once enough progressive flight
has been seen (``min_clean_s``) and the drag it fits is physical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ardrone_autoland.estimation.response import clean_of_hovers, hover_reach
from ardrone_autoland.estimation.window import recent

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True, slots=True)
class TrimParams:
    window_s: float = 6.0  # velocities kept (the commands: the response fit's window)
    grid_s: float = 0.01
    min_segment_s: float = 0.3  # shorter progressive stretches are left out
    min_clean_s: float = 2.5  # total progressive flight needed for an estimate
    sample_every: int = 5  # grid points per regression row
    max_trim_rad: float = 0.05  # a larger fit is not a trim error
    # The fit's own standard error of each trim (from its residuals): a fit on a short or
    # noisy stretch that is less sure than this is not used (a wrong trim is worse than
    # the integral's slow learning).
    max_std_rad: float = 0.002
    drag_range_per_s: tuple[float, float] = (0.05, 3.0)


@dataclass(frozen=True, slots=True)
class TrimEstimate:
    """``tilt_rad``: (forward, right) tilt-equivalent of the unexplained acceleration,
    ``g * tilt`` m/s^2 along the heading frame's forward and right axes."""

    tilt_rad: tuple[float, float]
    drag_per_s: float
    clean_s: float
    std_rad: tuple[float, float] = (0.0, 0.0)


def add_velocity(
    samples: tuple[tuple[float, float, float], ...],
    time_s: float,
    forward_m_s: float,
    right_m_s: float,
    params: TrimParams,
) -> tuple[tuple[float, float, float], ...]:
    """Keep a heading-frame velocity reading (the last ``window_s``)."""
    return (*recent(samples, time_s, params.window_s), (time_s, forward_m_s, right_m_s))


def _segments(clean: np.ndarray, min_points: int) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], clean.astype(np.int8), [0]])))
    pairs = zip(edges[::2], edges[1::2], strict=True)
    return [(int(a), int(b)) for a, b in pairs if b - a >= min_points]


def estimate_trim(
    commands: tuple[tuple[float, float, float, float], ...],
    velocities: tuple[tuple[float, float, float], ...],
    latency_s: float,
    time_constant_s: float,
    tilt_gain_rad: float,
    params: TrimParams,
) -> TrimEstimate | None:
    """The trim fitted on ``commands`` (time, roll, pitch, progressive 1 / hover 0) and
    ``velocities`` (time, forward, right), both oldest first; None while too little of the
    flight was progressive or the fit is not physical."""
    if len(commands) < 2 or len(velocities) < 10 or tilt_gain_rad <= 0.0:
        return None
    cmd = np.asarray(commands)
    vel = np.asarray(velocities)
    t0 = max(cmd[0, 0], vel[0, 0])
    t1 = vel[-1, 0]
    grid = np.arange(t0, t1, params.grid_s)
    if len(grid) < 10:
        return None
    # The command acting at each grid time was sent latency_s earlier (zero-order hold).
    idx = np.searchsorted(cmd[:, 0], grid - latency_s, side="right") - 1
    sent = idx >= 0
    idx = np.maximum(idx, 0)
    forward_cmd = np.where(sent, -cmd[idx, 2], 0.0)  # PCMD pitch < 0 flies forward
    right_cmd = np.where(sent, cmd[idx, 1], 0.0)
    progressive = np.where(sent, cmd[idx, 3], 0.0)
    # The attitude lag, exact for a held input; a stretch starts only 3 tau after a hover
    # (the firmware's own attitude has decayed by then).
    tau = max(1e-3, time_constant_s)
    a = math.exp(-params.grid_s / tau)
    y = np.empty((len(grid), 2))
    acc = np.array([forward_cmd[0], right_cmd[0]])
    for k in range(len(grid)):
        acc = a * acc + (1.0 - a) * np.array([forward_cmd[k], right_cmd[k]])
        y[k] = acc
    clean = clean_of_hovers(progressive, hover_reach(tau, params.grid_s)) > 0.5
    segments = _segments(clean, round(params.min_segment_s / params.grid_s))
    clean_s = sum(b - s for s, b in segments) * params.grid_s
    if clean_s < params.min_clean_s:
        return None
    v = np.stack([np.interp(grid, vel[:, 0], vel[:, 1]), np.interp(grid, vel[:, 0], vel[:, 2])], 1)
    k_gain = GRAVITY_M_S2 * tilt_gain_rad
    n_seg = len(segments)
    rows: list[np.ndarray] = []
    rhs: list[float] = []
    for si, (s, e) in enumerate(segments):
        big_y = np.cumsum(y[s:e], axis=0) * params.grid_s
        big_v = np.cumsum(v[s:e], axis=0) * params.grid_s
        elapsed = grid[s:e] - grid[s]
        for axis in (0, 1):
            for m in range(0, e - s, params.sample_every):
                row = np.zeros(2 * n_seg + 3)
                row[2 * si + axis] = 1.0  # this stretch's initial velocity
                row[2 * n_seg + axis] = elapsed[m]  # g * trim
                row[-1] = -big_v[m, axis]  # drag
                rows.append(row)
                rhs.append(float(v[s + m, axis] - k_gain * big_y[m, axis]))
    a_mat, b_vec = np.asarray(rows), np.asarray(rhs)
    sol, _, rank, _ = np.linalg.lstsq(a_mat, b_vec, rcond=None)
    dof = len(b_vec) - a_mat.shape[1]
    if rank < a_mat.shape[1] or dof <= 0:
        return None
    drag = float(sol[-1])
    trim = (float(sol[2 * n_seg]) / GRAVITY_M_S2, float(sol[2 * n_seg + 1]) / GRAVITY_M_S2)
    # Rows a few grid points apart are not independent (the readings come at 15 Hz and
    # are interpolated): the residual variance is taken per reading, not per row.
    rows_per_reading = max(1.0, len(b_vec) / (2.0 * max(1, len(vel))))
    sigma2 = float(np.sum((a_mat @ sol - b_vec) ** 2)) / dof * rows_per_reading
    cov = np.linalg.inv(a_mat.T @ a_mat) * sigma2
    std = (
        math.sqrt(max(0.0, cov[2 * n_seg, 2 * n_seg])) / GRAVITY_M_S2,
        math.sqrt(max(0.0, cov[2 * n_seg + 1, 2 * n_seg + 1])) / GRAVITY_M_S2,
    )
    low, high = params.drag_range_per_s
    if not low <= drag <= high or max(abs(trim[0]), abs(trim[1])) > params.max_trim_rad:
        return None
    if max(std) > params.max_std_rad:
        return None
    return TrimEstimate(trim, drag, clean_s, std)
