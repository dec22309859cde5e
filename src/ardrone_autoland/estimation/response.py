"""The drone's response to our own commands, measured in flight: its command latency.

A progressive PCMD asks for a tilt; the firmware's attitude loop reaches it with a lag,
and the navdata reports the attitude (theta, phi). Between the two lie the command's trip
over Wi-Fi, the firmware's scheduling, the attitude lag and the navdata's trip back: the
delay that the ground station's control loop really has. tum_ardrone identifies the same
model (a delayed first-order attitude response) from the commands it sent and the navdata
that followed; this does it continuously, on the last few seconds of the flight.

The model, per axis: ``a(t) = gain * y(t - L) + offset``, with ``y`` the command passed
through a first-order lag of time constant ``tau``. ``gain`` (the firmware's
``euler_angle_max`` and the sign) and ``offset`` (trim) are solved by least squares for
each candidate ``(L, tau)`` on a grid, and the best pair is the estimate. Samples whose
command was a hover (PCMD flag 0: the firmware then flies its own attitude) within the
response's reach are left out. An estimate is reported only when the commands varied
enough for the fit to tell latencies apart (``min_contrast``, as in
:mod:`ardrone_autoland.estimation.latency`).

``L`` is measured against the navdata's *receive* time, so it includes the navdata's own
trip: which is what the controller, which acts on received navdata, must compensate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ardrone_autoland.estimation.window import recent


@dataclass(frozen=True, slots=True)
class ResponseParams:
    min_latency_s: float = -0.04  # below 0 only so that 0 is not at the grid's edge
    max_latency_s: float = 0.6
    step_s: float = 0.01
    time_constants_s: tuple[float, ...] = (0.06, 0.1, 0.14, 0.2, 0.28)
    window_s: float = 5.0
    grid_s: float = 0.01  # the command signal is resampled on this grid
    # The commands must have varied: the variance of the commanded tilt over the used
    # samples (PCMD units^2), and the fit's contrast (relative cost rise resolution_s away).
    min_command_var: float = 1e-4
    min_samples: int = 30
    min_contrast: float = 0.02
    resolution_s: float = 0.04
    # Roll and pitch share the firmware's euler_angle_max: axes whose gains differ by more
    # than this factor are a fit to noise (seen: 0.03 against 0.2 rad per unit), not a drone.
    max_gain_ratio: float = 1.5


@dataclass(frozen=True, slots=True)
class ResponseSamples:
    """Commands sent (time, roll, pitch, progressive 1.0 / hover 0.0) and navdata attitudes
    (receive time, phi, theta), both oldest first."""

    commands: tuple[tuple[float, float, float, float], ...] = ()
    attitudes: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True, slots=True)
class ResponseEstimate:
    latency_s: float
    time_constant_s: float
    gain_rad: tuple[float, float]  # attitude per PCMD unit: (roll, pitch)
    contrast: float
    samples: int


def add_command(
    samples: ResponseSamples,
    time_s: float,
    roll: float,
    pitch: float,
    progressive: bool,
    params: ResponseParams,
) -> ResponseSamples:
    keep_s = params.window_s + params.max_latency_s + 1.0
    commands = recent(samples.commands, time_s, keep_s)
    return ResponseSamples(
        (*commands, (time_s, roll, pitch, 1.0 if progressive else 0.0)), samples.attitudes
    )


def add_attitude(
    samples: ResponseSamples,
    time_s: float,
    phi_rad: float,
    theta_rad: float,
    params: ResponseParams,
) -> ResponseSamples:
    attitudes = recent(samples.attitudes, time_s, params.window_s)
    return ResponseSamples(samples.commands, (*attitudes, (time_s, phi_rad, theta_rad)))


def _lagged(u: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """``u`` (rows: grid samples) through a first-order lag, exact for a held input."""
    a = math.exp(-dt_s / tau_s)
    y = np.empty_like(u)
    acc = u[0].copy()
    for k in range(len(u)):
        y[k] = acc
        acc = a * acc + (1.0 - a) * u[k]
    return y


def hover_reach(tau_s: float, grid_s: float) -> int:
    """Grid steps a hover spoils after it: 3 attitude time constants (the firmware's own
    attitude has decayed by then)."""
    return max(1, round(3.0 * tau_s / grid_s))


def clean_of_hovers(progressive: np.ndarray, reach: int) -> np.ndarray:
    """Per grid step, 1.0 where the command and the ``reach`` steps before it were all
    progressive (``progressive`` is 1.0 / 0.0 per step), else 0.0."""
    padded = np.concatenate([np.zeros(reach), progressive])
    window = np.lib.stride_tricks.sliding_window_view(padded, reach + 1)
    return np.asarray(window.min(axis=1))


def _residual(pred: np.ndarray, meas: np.ndarray, ok: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Per row, the mean squared residual of ``meas ~ gain * pred + offset`` over ``ok``."""
    w = ok.astype(np.float64)
    m = np.maximum(n, 1)
    mp = (w * pred).sum(axis=1) / m
    mm = (w * meas).sum(axis=1) / m
    dp = (pred - mp[:, None]) * w
    dm = (meas - mm[:, None]) * w
    vp = (dp**2).sum(axis=1)
    cov = (dp * dm).sum(axis=1)
    vm = (dm**2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        res = np.where(vp > 0.0, vm - cov**2 / vp, np.inf)
    return np.asarray(res / m)


def estimate_response(samples: ResponseSamples, params: ResponseParams) -> ResponseEstimate | None:
    """The best-fitting command latency and attitude lag, or None while the flight cannot
    tell them (too few samples, commands too steady, or a minimum at the grid's edge)."""
    if len(samples.commands) < 4 or len(samples.attitudes) < params.min_samples:
        return None
    cmd = np.asarray(samples.commands)
    att = np.asarray(samples.attitudes)
    t0, t1 = cmd[0, 0], cmd[-1, 0]
    grid = np.arange(t0, t1 + params.grid_s / 2, params.grid_s)
    if len(grid) < 10:
        return None
    # The command held from each send until the next (zero-order hold).
    idx = np.searchsorted(cmd[:, 0], grid, side="right") - 1
    u = cmd[idx, 1:3]
    progressive = cmd[idx, 3]
    lags = np.arange(params.min_latency_s, params.max_latency_s + 1e-9, params.step_s)
    t_att = att[:, 0]
    measured = att[:, 1:3]
    at = t_att[None, :] - lags[:, None]  # (lags, samples): when each sample's command left
    costs = np.full((len(params.time_constants_s), len(lags)), np.inf)
    fits = []
    for ti, tau in enumerate(params.time_constants_s):
        y = _lagged(u, params.grid_s, tau)
        # A hover within the response's reach (3 tau) spoils a sample.
        reach = hover_reach(tau, params.grid_s)
        clean = clean_of_hovers(progressive, reach)
        ok = (at >= grid[min(reach, len(grid) - 1)]) & (at <= grid[-1])
        ok &= np.interp(at, grid, clean) > 0.999
        n = ok.sum(axis=1)
        preds = [np.interp(at, grid, y[:, axis]) for axis in (0, 1)]
        cost = _residual(preds[0], np.broadcast_to(measured[:, 0], at.shape), ok, n)
        cost = cost + _residual(preds[1], np.broadcast_to(measured[:, 1], at.shape), ok, n)
        cost[n < params.min_samples] = np.inf
        costs[ti] = cost
        fits.append((ok, preds))
    if not np.isfinite(costs).any():
        return None
    ti, li = (int(v) for v in np.unravel_index(int(np.argmin(costs)), costs.shape))
    row = costs[ti]
    if li in (0, len(lags) - 1) or row[li] <= 0.0:
        return None
    reach_l = max(1, round(params.resolution_s / params.step_s))
    neighbours = [row[k] for k in (li - reach_l, li + reach_l) if 0 <= k < len(lags)]
    contrast = float(min(neighbours) / row[li] - 1.0)
    if not math.isfinite(contrast) or contrast < params.min_contrast:
        return None
    ok_row, preds = fits[ti][0][li], fits[ti][1]
    # The commands (as the drone would follow them) must have varied over the samples used.
    if float(np.var(np.stack([p[li, ok_row] for p in preds]), axis=1).sum()) < (
        params.min_command_var
    ):
        return None
    gains = []
    for axis in (0, 1):
        a_mat = np.stack([preds[axis][li, ok_row], np.ones(int(ok_row.sum()))], axis=1)
        sol, *_ = np.linalg.lstsq(a_mat, measured[ok_row, axis], rcond=None)
        gains.append(float(sol[0]))
    low, high = sorted(abs(g) for g in gains)
    if high <= 0.0 or low * params.max_gain_ratio < high:
        return None
    tau = params.time_constants_s[ti]
    lag = float(lags[li])
    return ResponseEstimate(max(0.0, lag), tau, (gains[0], gains[1]), contrast, int(ok_row.sum()))
