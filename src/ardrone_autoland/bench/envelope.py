"""Named distributions over what we do not know about a real AR.Drone 2.0.

``autoland bench --randomize envelope`` draws each trial's drone from :data:`ENVELOPE`
(independent uniform draws, one per parameter, seeded by the trial's seed, so a trial
repeats); ``--randomize pessimistic`` flies every trial at :data:`PESSIMISTIC`, the bad
end of every range at once. The source of each range is in docs/envelope.md; the
``source`` strings here are its short form.

Parameters are named by their path in :class:`~ardrone_autoland.sim.scenario.Scenario`
(``dynamics.drag_per_s``), as ``--sweep`` names them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ardrone_autoland.sim.scenario import Scenario, replace_paths


@dataclass(frozen=True, slots=True)
class Range:
    path: str  # Scenario field path, "dynamics.drag_per_s"
    low: float
    high: float
    bad: float  # the pessimistic corner's value
    source: str
    choices: tuple[Any, ...] = ()  # a discrete parameter: drawn uniformly from these
    integer: bool = False


# The 2.0's bottom camera is a QVGA sensor (SDK guide; the paper used QVGA): not uncertain,
# so both named distributions fly it.
FIXED: dict[str, Any] = {"camera_native_width_px": 320, "camera_native_height_px": 240}

ENVELOPE: tuple[Range, ...] = (
    Range("dynamics.command_latency_s", 0.06, 0.30, 0.30, "tum_ardrone ~100 ms; Wi-Fi tail"),
    Range("dynamics.command_latency_walk_std_s", 0.0, 0.03, 0.03, "none: assumed Wi-Fi wander"),
    Range("video_latency_s", 0.06, 0.30, 0.30, "tum_ardrone 100-130 ms; Wi-Fi tail"),
    Range("video_latency_walk_std_s", 0.0, 0.03, 0.03, "none: assumed Wi-Fi wander"),
    Range("video_fps", 15.0, 30.0, 15.0, "SDK 30 fps; paper 24; ardrone_autonomy #197 20"),
    Range("dynamics.attitude_time_constant_s", 0.08, 0.24, 0.24, "tum_ardrone fit 0.1-0.2 s"),
    Range("dynamics.vz_time_constant_s", 0.2, 0.6, 0.6, "none: x0.7-x2 of the model's 0.3 s"),
    Range("dynamics.drag_per_s", 0.29, 1.16, 0.87, "tum_ardrone 0.58 /s, x0.5-x2"),
    Range("dynamics.hover_gain_per_s", 1.6, 6.4, 1.6, "none: x0.5-x2 of the model's"),
    Range("dynamics.trim_error_std_rad", 0.004, 0.012, 0.012, "none: x1-x3; paper 3-2"),
    Range("dynamics.battery_thrust_sag", 0.0, 0.15, 0.15, "none: LiPo sag, assumed"),
    Range("start_battery_pct", 30.0, 100.0, 30.0, "the flight's charge; 2.0 lands at ~0-10 %"),
    Range("sensors.flow_noise_m_s", 0.01, 0.06, 0.06, "none: x0.5-x3, floor texture"),
    Range("sensors.flow_bias_std_m_s", 0.005, 0.03, 0.03, "none: x0.5-x3, floor texture"),
    Range("sensors.velocity_scale", 0.9, 1.1, 0.9, "none: +-10 % flow scale, assumed"),
    Range("sensors.velocity_frame", 0, 0, 0, "SDK does not say", choices=("heading", "body")),
    Range("sensors.sonar_noise_m", 0.005, 0.03, 0.03, "SDK: ~1 cm resolution; x0.5-x3"),
    Range("sensors.sonar_outlier_prob", 0.0, 0.02, 0.02, "none: carpet, assumed"),
    Range("sensors.sonar_dropout_prob", 0.0, 0.05, 0.05, "none: carpet, assumed"),
    Range("navdata_loss", 0.0, 0.05, 0.05, "none: Wi-Fi UDP loss, assumed"),
    # Last, so that the draws above stay those of the envelope before it.
    Range("sensors.attitude_offset_std_rad", 0.0, 0.01, 0.01, "none: flat trim, uneven floor"),
)


def _pessimistic_value(r: Range) -> Any:
    return "body" if r.choices else r.bad


ENVELOPES = ("envelope", "pessimistic")


def draw(name: str, seed: int) -> dict[str, Any]:
    """The parameters trial ``seed`` flies under the named distribution (path -> value)."""
    if name not in ENVELOPES:
        raise ValueError(f"unknown envelope {name!r}: choose one of {', '.join(ENVELOPES)}")
    values: dict[str, Any] = dict(FIXED)
    if name == "pessimistic":
        values.update({r.path: _pessimistic_value(r) for r in ENVELOPE})
        return values
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xE7E10]))
    for r in ENVELOPE:
        u = float(rng.random())  # one draw per range whatever its kind: the order is fixed
        if r.choices:
            values[r.path] = r.choices[min(int(u * len(r.choices)), len(r.choices) - 1)]
        else:
            values[r.path] = r.low + u * (r.high - r.low)
    return values


def apply_paths(base: Scenario, values: dict[str, Any]) -> Scenario:
    """``base`` with the dotted-path fields in ``values`` replaced."""
    replaced: Scenario = replace_paths(
        base, {tuple(path.split(".")): v for path, v in values.items()}
    )
    return replaced


def draw_envelope(name: str, base: Scenario, seed: int) -> tuple[Scenario, dict[str, Any]]:
    """``base`` with trial ``seed``'s drone drawn from the named distribution, and the draw."""
    values = draw(name, seed)
    return apply_paths(base, values), values
