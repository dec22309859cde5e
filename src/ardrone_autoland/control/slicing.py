"""Motion slicing (the paper's eqs. 24-29 and its Fig. 9 pseudo-code).

Near the marker the drone does not chase the target continuously: a PID would stop
commanding when the error reaches zero, but with ~100 ms of command latency and the
drone's inertia it overshoots and oscillates (the paper's Fig. 18). Instead the motion is
cut into slots:

* a **moving slot** of duration ``T = max(|Tx|, |Ty|)`` with ``T = Kpt * error`` (eqs. 28,
  29), flown at the constant velocity ``V = Kp * error`` (eqs. 24, 25) computed at its
  start;
* a **halting slot** in hover mode (PCMD flag 0, so the drone's own optical-flow loop
  brakes it) that lasts until the measured horizontal speed is below ``settle_speed``;
  only then is the error measured again and the next moving slot planned.

Each slot is planned from a pose measured at rest, so latency cannot accumulate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True, slots=True)
class SlicingConfig:
    k_velocity: float = 1.0  # eqs. 24-25: (m/s) per m of error
    k_time: float = 4.0  # eqs. 28-29: s per m of error
    max_speed_m_s: float = 0.3
    # Below this a slot barely moves the drone before the halting slot brakes it: the last
    # few centimetres would take many slots.
    min_speed_m_s: float = 0.1
    min_slot_s: float = 0.15
    max_slot_s: float = 1.0
    settle_speed_m_s: float = 0.04  # the paper's halting threshold
    # A halting slot ends anyway after this long: noisy velocity must not freeze the drone.
    max_halt_s: float = 2.0


@dataclass(frozen=True, slots=True)
class SlicingState:
    moving: bool = False
    slot_start_s: float | None = None  # None: no slot yet, halt first
    slot_s: float = 0.0
    vx_cmd_m_s: float = 0.0
    vy_cmd_m_s: float = 0.0
    slots: int = 0
    halt_timeouts: int = 0  # halting slots that ended at max_halt_s, not settled


def plan_slot(
    error_x_m: float, error_y_m: float, config: SlicingConfig
) -> tuple[float, float, float]:
    """``(T_s, vx, vy)`` for a moving slot from a world-frame error (target - position)."""
    tx = config.k_time * error_x_m
    ty = config.k_time * error_y_m
    t = min(config.max_slot_s, max(config.min_slot_s, max(abs(tx), abs(ty))))
    vx = config.k_velocity * error_x_m
    vy = config.k_velocity * error_y_m
    speed = math.hypot(vx, vy)
    if speed > config.max_speed_m_s:
        vx, vy = vx * config.max_speed_m_s / speed, vy * config.max_speed_m_s / speed
    elif 0.0 < speed < config.min_speed_m_s:
        vx, vy = vx * config.min_speed_m_s / speed, vy * config.min_speed_m_s / speed
    return t, vx, vy


def slicing_update(
    state: SlicingState,
    error_x_m: float,
    error_y_m: float,
    speed_m_s: float,
    now_s: float,
    config: SlicingConfig,
) -> tuple[tuple[float, float] | None, SlicingState]:
    """One tick: a world-frame velocity command for a moving slot, or None to hover."""
    if state.slot_start_s is None:
        return None, replace(state, moving=False, slot_start_s=now_s, slot_s=0.0)
    elapsed = now_s - state.slot_start_s
    if state.moving:
        if elapsed < state.slot_s:
            return (state.vx_cmd_m_s, state.vy_cmd_m_s), state
        return None, replace(state, moving=False, slot_start_s=now_s, slot_s=0.0)
    settled = speed_m_s < config.settle_speed_m_s
    if settled or elapsed >= config.max_halt_s:
        t, vx, vy = plan_slot(error_x_m, error_y_m, config)
        return (vx, vy), SlicingState(
            True, now_s, t, vx, vy, state.slots + 1, state.halt_timeouts + (not settled)
        )
    return None, state
