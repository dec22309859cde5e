"""Velocity-loop gains the measured command latency allows.

The velocity loop turns a velocity error into a tilt command. Between the two lie the
drone's delay ``T`` (measured in flight, :mod:`ardrone_autoland.estimation.response`, plus
the filter's own lag), its attitude lag ``tau`` and the drag ``d``:
``G(s) = c e^{-sT} / ((s + d)(tau s + 1))`` with ``c = g * tilt_gain`` (m/s^2 per PCMD
unit). The loop ``kp G`` turns unstable at the gain where its phase reaches -180 deg; the
controller keeps its velocity gains ``gain_margin`` below that. At the nominal 100 ms
command latency this leaves the configured gains as they are; at 300 ms the stiff
gust-mode gain (1.6) would ring into a growing swing of +-8 cm (measured on the bench) and
is held to about 0.8.
"""

from __future__ import annotations

import math

from ardrone_autoland.control.types import LoopResponse

GRAVITY_M_S2 = 9.81


def critical_gain(response: LoopResponse, extra_delay_s: float, drag_per_s: float) -> float:
    """The velocity-loop gain (PCMD per m/s) at which the loop oscillates."""
    delay = max(0.0, response.latency_s + extra_delay_s)
    tau = max(0.0, response.time_constant_s)
    d = max(1e-3, drag_per_s)
    c = GRAVITY_M_S2 * max(1e-3, abs(response.tilt_gain_rad))

    def phase(w: float) -> float:
        return -math.atan(w / d) - math.atan(tau * w) - delay * w

    lo, hi = 1e-3, 200.0
    if phase(hi) > -math.pi:
        return math.inf  # no delay and no lag: never unstable
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if phase(mid) > -math.pi:
            lo = mid
        else:
            hi = mid
    w = 0.5 * (lo + hi)
    magnitude = c / (math.hypot(w, d) * math.hypot(1.0, tau * w))
    return 1.0 / magnitude


def delay_scale(
    response: LoopResponse | None, reference_delay_s: float, extra_delay_s: float
) -> float:
    """The factor for the outer loop (the position hold): its bandwidth must stay well
    below the velocity loop's, which falls as ``1 / delay``. 1 up
    to the delay the gains were tuned at (``reference_delay_s``: latency + attitude lag +
    the filter's lag), ``reference / delay`` beyond it."""
    if response is None or reference_delay_s <= 0.0:
        return 1.0
    delay = response.latency_s + response.time_constant_s + extra_delay_s
    return min(1.0, reference_delay_s / max(delay, 1e-3))


def velocity_gain_limit(
    response: LoopResponse | None, margin: float, extra_delay_s: float, drag_per_s: float
) -> float:
    """The largest velocity gain to use: the critical gain over ``margin`` (inf when the
    response has not been measured yet, or ``margin`` is 0: no limit)."""
    if response is None or margin <= 0.0:
        return math.inf
    return critical_gain(response, extra_delay_s, drag_per_s) / margin
