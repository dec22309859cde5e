"""The simulated world a landing config flies in: one rule for ``fly --sim`` and the bench."""

from __future__ import annotations

import dataclasses
from typing import Any

from ardrone_autoland.config import LandingConfig, config_from_dict, landing_pad
from ardrone_autoland.errors import ConfigError
from ardrone_autoland.sim.scenario import Scenario


def sim_config_and_scenario(
    config: LandingConfig, scenario: Scenario
) -> tuple[LandingConfig, Scenario]:
    """The simulated world holds the marker (and pad) the config lands on.

    The config is the one source: the scenario takes its marker id, size, dictionary and
    pad parameters. A pad needs its main marker's id; without ``--marker-id`` that is the
    simulator's marker. Raises ConfigError when the simulator cannot draw the pad the
    detector would look for (e.g. a nested pad on a marker with no room for the nested one).
    """
    marker = config.marker
    if marker.pad != "none" and marker.marker_id < 0:
        config = config_from_dict({"marker": {"marker_id": scenario.marker_id}}, base=config)
        marker = config.marker
    changes: dict[str, Any] = {
        "marker_size_m": marker.marker_size_m,
        "marker_dictionary": marker.dictionary,
        "landing_pad": marker.pad != "none",
        "pad_nested": marker.pad == "nested",
        "pad_small_size_m": marker.pad_small_size_m,
        "pad_first_small_id": marker.pad_first_small_id,
    }
    if marker.marker_id >= 0:
        changes["marker_id"] = marker.marker_id
    try:
        scenario = dataclasses.replace(scenario, **changes)
    except ValueError as exc:  # the Scenario's own checks (pad ids, decoy on the pad)
        raise ConfigError("marker", str(exc)) from exc
    if landing_pad(config) != scenario.pad():
        raise ConfigError(
            "marker.pad",
            f"the simulator cannot render the {marker.pad!r} pad the detector would look for",
        )
    return config, scenario


def with_video_latency(config: LandingConfig, latency_s: float) -> LandingConfig:
    """``config`` assuming a capture-to-receive video delay of ``latency_s``."""
    return config_from_dict({"mission": {"video_latency_s": latency_s}}, base=config)


def config_for_scenario(config: LandingConfig, scenario: Scenario) -> LandingConfig:
    """The ground station's marker config for the world of ``scenario`` (the bench's rule:
    its scenario options say what is on the floor, and the config must describe it).

    Without a pad the marker id stays "any", as ``fly --sim`` without ``--marker-id``.
    """
    marker: dict[str, Any] = {
        "marker_size_m": scenario.marker_size_m,
        "dictionary": scenario.marker_dictionary,
        "pad": ("nested" if scenario.pad_nested else "ring") if scenario.landing_pad else "none",
        "pad_small_size_m": scenario.pad_small_size_m,
        "pad_first_small_id": scenario.pad_first_small_id,
    }
    if scenario.landing_pad:
        marker["marker_id"] = scenario.marker_id
    config = config_from_dict({"marker": marker}, base=config)
    if landing_pad(config) != scenario.pad():
        raise ConfigError("marker.pad", "the detector's pad differs from the one rendered")
    return config
