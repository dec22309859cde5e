"""Where the drone will be when a command sent now acts: the estimate predicted over the delay.

A command acts ``latency_s`` after it is sent (Wi-Fi, the firmware, and the navdata's
trip back, measured in flight: :mod:`ardrone_autoland.estimation.response`). A loop fed
the current estimate corrects where the drone was, and at 200-300 ms the hold rings
(docs/tuning.md). The commands sent during that delay are known, so this integrates the
drone's model over them, from the estimate now to the time the next command acts: a Smith
predictor, as tum_ardrone predicts its state over the delay from the commands it sent.

The model, per world axis: the acting command (the one sent ``latency_s`` earlier)
through a first-order attitude lag, times ``g * tilt_gain``, minus a linear drag. A hover
command is the firmware's own velocity hold: its tilt drives the velocity to zero at
``hover_gain_per_s``. The velocity integral's and the measured trim's parts of each
command are left out: they cancel disturbances (trim, wind) the model does not have.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

from ardrone_autoland.control.robust import GRAVITY_M_S2
from ardrone_autoland.control.types import LoopResponse

STEP_S = 0.01


@dataclass(frozen=True, slots=True)
class SentCommand:
    """A command as the drone will fly it: its tilt in world PCMD units (roll / pitch
    rotated by the heading it was sent at, less the integral and the trim), or a hover."""

    time_s: float
    tilt_world: tuple[float, float]
    hover: bool = False


def keep_s(response: LoopResponse | None, extra_delay_s: float) -> float:
    """How much command history a prediction needs: the delay plus the attitude lag's
    memory (5 time constants), with room for the fit to change."""
    if response is None:
        return 1.0
    return response.latency_s + extra_delay_s + 5.0 * response.time_constant_s + 0.2


def predict_ahead(
    position_m: tuple[float, float],
    velocity_m_s: tuple[float, float],
    now_s: float,
    sent: tuple[SentCommand, ...],
    response: LoopResponse,
    *,
    extra_delay_s: float,
    drag_per_s: float,
    hover_gain_per_s: float,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """World ``(position, velocity)`` predicted to when a command sent at ``now_s`` acts."""
    delay = max(0.0, response.latency_s + extra_delay_s)
    if delay <= 0.0 or not sent:
        return position_m, velocity_m_s
    tau = max(1e-3, response.time_constant_s)
    k = GRAVITY_M_S2 * abs(response.tilt_gain_rad)
    a = math.exp(-STEP_S / tau)
    vx, vy = velocity_m_s
    times = [c.time_s for c in sent]

    def target(t_s: float, vx: float, vy: float) -> tuple[float, float]:
        """The tilt the command acting at ``t_s`` asks for (sent ``delay`` earlier)."""
        i = bisect_right(times, t_s - delay) - 1
        c = sent[i] if i >= 0 else None
        if c is None or c.hover:
            if k <= 0.0:
                return 0.0, 0.0
            return -hover_gain_per_s * vx / k, -hover_gain_per_s * vy / k
        return c.tilt_world

    # The attitude now: the commands that have acted so far, through the lag (the
    # velocity estimate already holds what they did).
    t = now_s - 5.0 * tau
    ux, uy = target(t, vx, vy)
    while t < now_s:
        tx, ty = target(t, vx, vy)
        ux = a * ux + (1.0 - a) * tx
        uy = a * uy + (1.0 - a) * ty
        t += STEP_S
    # Then the commands already sent and not yet acting.
    x, y = position_m
    steps = max(1, round(delay / STEP_S))
    dt = delay / steps
    a = math.exp(-dt / tau)
    for i in range(steps):
        tx, ty = target(now_s + i * dt, vx, vy)
        ux = a * ux + (1.0 - a) * tx
        uy = a * uy + (1.0 - a) * ty
        ax = k * ux - drag_per_s * vx
        ay = k * uy - drag_per_s * vy
        x += vx * dt + 0.5 * ax * dt * dt
        y += vy * dt + 0.5 * ay * dt * dt
        vx += ax * dt
        vy += ay * dt
    return (x, y), (vx, vy)
