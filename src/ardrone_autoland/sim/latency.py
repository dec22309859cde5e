"""Latency that varies within a flight: a bounded random walk plus random steps.

A real AR.Drone 2.0 link does not hold one latency: Wi-Fi retries, channel congestion and
the encoder's rate control move it by tens of milliseconds, sometimes in steps. The model
is the constant base latency plus an extra ``wander`` made of two parts:

* a bounded Ornstein-Uhlenbeck walk (stationary std ``walk_std_s``, correlation time
  ``walk_time_constant_s``, bounded to +-3 std);
* a step offset redrawn uniformly in ``[0, step_s]`` at random times (Poisson, rate
  ``step_rate_hz``).

The sum never makes the latency negative (:func:`varied_latency_s`). With both knobs at 0
nothing is drawn, so a scenario that does not use it repeats exactly what it did before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class LatencyVariation:
    walk_std_s: float = 0.0
    walk_time_constant_s: float = 5.0
    step_s: float = 0.0
    step_rate_hz: float = 0.2

    @property
    def active(self) -> bool:
        return self.walk_std_s > 0.0 or self.step_s > 0.0


@dataclass(frozen=True, slots=True)
class LatencyWander:
    walk_s: float = 0.0
    step_s: float = 0.0


def wander_step(
    wander: LatencyWander, variation: LatencyVariation, dt_s: float, rng: np.random.Generator
) -> LatencyWander:
    """Advance the wander by ``dt_s``; draws from ``rng`` only when the variation is active."""
    if not variation.active or dt_s <= 0.0:
        return wander
    from ardrone_autoland.sim.dynamics import bounded_ou_step  # dynamics imports this module

    walk = wander.walk_s
    if variation.walk_std_s > 0.0:
        walk = bounded_ou_step(
            walk,
            variation.walk_std_s,
            variation.walk_time_constant_s,
            3.0 * variation.walk_std_s,
            dt_s,
            rng,
        )
    step = wander.step_s
    if variation.step_s > 0.0 and rng.random() < variation.step_rate_hz * dt_s:
        step = variation.step_s * float(rng.random())
    return LatencyWander(walk, step)


def varied_latency_s(base_s: float, wander: LatencyWander) -> float:
    return max(0.0, base_s + wander.walk_s + wander.step_s)
