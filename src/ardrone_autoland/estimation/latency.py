"""The video latency, measured in flight: how long ago a frame was taken when it arrives.

A frame's PaVE timestamp is on the drone's clock, so the receive-minus-timestamp offset of
the fastest frame tells the *extra* delay of every slower one, but not the base delay of
the fastest (encoding, Wi-Fi, decoding). Fusing a fix at the wrong capture time puts it
where the drone was ``error x speed`` away, so the base delay matters while moving.

It is observable from the flight itself: the marker fixes and the navdata velocities
measure the same motion. Over a window of pairs of fixes ``(i, j)`` about 0.25 s apart,
the vision displacement ``p_j - p_i`` must equal the navdata velocity integrated between
the two capture times ``r_i - L`` and ``r_j - L`` (``r`` = the frame's receive time
corrected by its timestamp, ``L`` = the base latency). The ``L`` that fits best, on a grid,
is the estimate; it is reported only when the drone moved enough for the fit to tell the
candidates apart (the cost rises by ``min_contrast`` from its minimum within
``resolution_s`` around it). The navdata itself is the time reference, so ``L`` is the
video delay relative to navdata, which is what the lag-compensated fusion needs.

The fixes themselves were posed with the IMU attitude looked up at the capture time the
ground station assumed, so a wrong assumption tilts them a little, in step with the
motion: the fit is biased towards overshooting (measured on the bench: assumed 0.1 s,
true 0.2 s, fitted 0.27 s; assumed 0.2 s, fitted 0.175 s). Applied with a gain of one
half, the assumption converges to within about 15 ms of the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ardrone_autoland.estimation.window import recent


@dataclass(frozen=True, slots=True)
class LatencyParams:
    # The grid; below 0 only so that 0 is not at its edge (a minimum at an edge is not a
    # measurement). Estimates are clamped to >= 0.
    min_latency_s: float = -0.1
    max_latency_s: float = 0.5  # the fusion's history holds 0.6 s
    step_s: float = 0.005
    window_s: float = 4.0  # the samples used
    pair_gap_s: float = 0.25  # displacement over this much time
    min_pairs: int = 20
    # The drone must have moved: the summed squared vision displacement (m^2) over the
    # window's pairs, and the fit's contrast (relative cost rise ``resolution_s`` away).
    min_motion_m2: float = 0.002
    min_contrast: float = 0.01
    # At 30 ms, noisy flow flattened the cost so much that 17 of 200 envelope flights
    # (seed 5151), all with 0.17-0.30 s of latency, never passed: the cost is about
    # quadratic, so 60 ms away its rise is four times larger for the same minimum.
    resolution_s: float = 0.06


@dataclass(frozen=True, slots=True)
class LatencySamples:
    """Recent fixes (receive time, x, y; marker frame) and navdata velocities (time, vx,
    vy) in the compass frame: the world frame with a zero yaw offset, so that the fit can
    use the offset known then (it converges over the first fixes)."""

    fixes: tuple[tuple[float, float, float], ...] = ()
    velocities: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True, slots=True)
class LatencyEstimate:
    latency_s: float
    contrast: float  # how sharply the fit picks it (see LatencyParams.min_contrast)
    pairs: int


def add_fix(
    samples: LatencySamples, received_s: float, x_m: float, y_m: float, params: LatencyParams
) -> LatencySamples:
    fixes = (*recent(samples.fixes, received_s, params.window_s), (received_s, x_m, y_m))
    return LatencySamples(fixes, samples.velocities)


def add_velocity(
    samples: LatencySamples, time_s: float, vx_m_s: float, vy_m_s: float, params: LatencyParams
) -> LatencySamples:
    # Navdata must reach back past the oldest fix's capture: keep the latency bound more.
    keep_s = params.window_s + params.max_latency_s + 0.1
    velocities = (*recent(samples.velocities, time_s, keep_s), (time_s, vx_m_s, vy_m_s))
    return LatencySamples(samples.fixes, velocities)


def estimate_latency(
    samples: LatencySamples, params: LatencyParams, yaw_offset_rad: float = 0.0
) -> LatencyEstimate | None:
    """The best-fitting base video latency, or None while the flight cannot tell it.

    ``yaw_offset_rad`` turns the compass-frame velocities into the marker frame.
    """
    if len(samples.fixes) < params.min_pairs + 2 or len(samples.velocities) < 4:
        return None
    fixes = np.asarray(samples.fixes)
    nav = np.asarray(samples.velocities)
    t_fix = fixes[:, 0]
    # Pairs (i, j): j the first fix at least pair_gap_s after i.
    j = np.searchsorted(t_fix, t_fix + params.pair_gap_s)
    i = np.nonzero(j < len(t_fix))[0]
    if len(i) < params.min_pairs:
        return None
    j = j[i]
    d_vis = fixes[j, 1:3] - fixes[i, 1:3]
    if float(np.sum(d_vis**2)) < params.min_motion_m2:
        return None
    # The integral of the navdata velocity, F(t), at the navdata times (trapezoids).
    t_nav = nav[:, 0]
    c, s_ = math.cos(yaw_offset_rad), math.sin(yaw_offset_rad)
    v = nav[:, 1:3] @ np.array([[c, s_], [-s_, c]])  # rows rotated by +yaw_offset_rad
    dt = np.diff(t_nav)
    steps = 0.5 * (v[1:] + v[:-1]) * dt[:, None]
    integral = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    lags = np.arange(params.min_latency_s, params.max_latency_s + 1e-9, params.step_s)
    start = t_fix[i][None, :] - lags[:, None]
    end = t_fix[j][None, :] - lags[:, None]
    # Only pairs whose whole interval has navdata under every candidate lag.
    ok = (start.min(axis=0) >= t_nav[0]) & (end.max(axis=0) <= t_nav[-1])
    if int(ok.sum()) < params.min_pairs:
        return None
    d_nav = np.stack(
        [
            np.interp(end[:, ok], t_nav, integral[:, axis])
            - np.interp(start[:, ok], t_nav, integral[:, axis])
            for axis in (0, 1)
        ],
        axis=-1,
    )
    cost = np.sum((d_nav - d_vis[ok][None, :, :]) ** 2, axis=(1, 2))
    best = int(np.argmin(cost))
    if best in (0, len(lags) - 1) or cost[best] <= 0.0:
        return None  # at the edge of the grid: outside the range, not a measurement
    reach = max(1, round(params.resolution_s / params.step_s))
    neighbours = [cost[k] for k in (best - reach, best + reach) if 0 <= k < len(lags)]
    contrast = float(min(neighbours) / cost[best] - 1.0)
    if not math.isfinite(contrast) or contrast < params.min_contrast:
        return None
    return LatencyEstimate(max(0.0, float(lags[best])), contrast, int(ok.sum()))
