"""The landing TOML config: every tunable, errors naming the dotted key, defaults as TOML."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import pytest

from ardrone_autoland.config import (
    LandingConfig,
    config_from_dict,
    detector_kwargs,
    dump_config,
    landing_pad,
    load_config,
    parse_config,
)
from ardrone_autoland.control import ControllerConfig
from ardrone_autoland.errors import ConfigError
from ardrone_autoland.estimation import EstimatorParams, KalmanParams


def _leaf_keys(obj: object, prefix: str = "") -> set[str]:
    keys: set[str] = set()
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            keys |= _leaf_keys(value, f"{prefix}{f.name}.")
        else:
            keys.add(f"{prefix}{f.name}")
    return keys


def _flatten(data: dict[str, Any], prefix: str = "") -> set[str]:
    keys: set[str] = set()
    for k, v in data.items():
        if isinstance(v, dict):
            keys |= _flatten(v, f"{prefix}{k}.")
        else:
            keys.add(f"{prefix}{k}")
    return keys


def test_defaults_round_trip_through_printed_toml() -> None:
    text = dump_config()
    assert parse_config(text) == LandingConfig()


def test_printed_defaults_cover_every_field_of_the_owning_dataclasses() -> None:
    printed = _flatten(tomllib.loads(dump_config()))
    # The controller's link timeout is not a key of its own: [mission] navdata_timeout_s.
    expected = _leaf_keys(LandingConfig()) - {"controller.link_timeout_s"}
    # Optional fields left unset are printed as comments, not keys.
    assert printed == expected
    # The sections really are the owners' classes, so new fields appear by themselves.
    config = LandingConfig()
    assert isinstance(config.controller, ControllerConfig)
    assert isinstance(config.estimator, EstimatorParams)
    assert isinstance(config.estimator.kalman, KalmanParams)
    assert "estimator.kalman.process_noise" in printed
    assert "controller.yaw_pid.kp" in printed
    assert "vision.method" in printed


def test_printed_defaults_carry_the_field_documentation() -> None:
    text = dump_config()
    # The doc metadata of MissionConfig.video_abort_s in config.py ...
    assert "# Video still silent after this long: abort the landing" in text
    # ... and a trailing comment in control/phases.py.
    assert "# landing heading in the marker frame" in text


def test_values_are_applied_over_defaults(tmp_path: Path) -> None:
    path = tmp_path / "landing.toml"
    path.write_text(
        """
[mission]
tick_hz = 20
target_m = [0.5, -0.25]

[controller]
strategy = "pid"

[controller.yaw_pid]
kp = 0.7

[estimator.kalman]
process_noise = [0.2, 0.2, 0.2, 0.4, 0.4, 0.4]

[vision]
method = "epnp"
""",
        encoding="utf-8",
    )
    config = load_config(path)
    assert config.mission.tick_hz == 20.0 and isinstance(config.mission.tick_hz, float)
    assert config.mission.target_m == (0.5, -0.25)
    assert config.controller.strategy == "pid"
    assert config.controller.yaw_pid.kp == 0.7
    # Untouched neighbours keep their defaults.
    assert config.controller.yaw_pid.ki == ControllerConfig().yaw_pid.ki
    assert config.estimator.kalman.process_noise == (0.2, 0.2, 0.2, 0.4, 0.4, 0.4)
    assert config.estimator.sonar_weight == EstimatorParams().sonar_weight
    assert detector_kwargs(config)["method"] == "epnp"


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[mission]\ntick_hzz = 3\n", "mission.tick_hzz"),
        ("[nonsense]\na = 1\n", "nonsense"),
        ("[controller.yaw_pid]\nkpp = 1.0\n", "controller.yaw_pid.kpp"),
        ("[controller.yaw_pid]\nkp = 'fast'\n", "controller.yaw_pid.kp"),
        ("[mission]\nvideo_abort_s = -1.0\n", "mission.video_abort_s"),
        ("[mission]\nflat_trim = 1\n", "mission.flat_trim"),
        ("[mission]\ntarget_m = [1.0]\n", "mission.target_m"),
        ("[mission]\ntarget_m = [1.0, 'x']\n", "mission.target_m[1]"),
        ("[mission]\ntick_hz = nan\n", "mission.tick_hz"),
        ("[controller]\nstrategy = 'fuzzy'\n", "controller.strategy"),
        ("[estimator.kalman]\nprocess_noise = [1.0, 2.0]\n", "estimator.kalman.process_noise"),
        ("[vision]\nmethod = 'magic'\n", "vision.method"),
        ("mission = 3\n", "mission"),
        ("[marker]\nmarker_id = 1.5\n", "marker.marker_id"),
        ("[marker]\npad = 'square'\n", "marker.pad"),
        ("[marker]\npad_small_size_m = 0.0\n", "marker.pad_small_size_m"),
        ("[marker]\npad_first_small_id = -3\n", "marker.pad_first_small_id"),
    ],
)
def test_bad_keys_and_values_name_the_dotted_key(text: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    assert info.value.key == key
    assert str(info.value).startswith(f"{key}: ")


def test_invalid_toml_and_missing_file_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_config("[mission\n", source="x.toml")
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "absent.toml")
    assert "absent.toml" in info.value.key


def test_config_from_dict_over_a_base() -> None:
    base = config_from_dict({"mission": {"tick_hz": 10.0}})
    config = config_from_dict({"marker": {"marker_id": 7}}, base=base)
    assert config.mission.tick_hz == 10.0
    assert config.marker.marker_id == 7


def test_a_flight_log_header_config_reads_back() -> None:
    from ardrone_autoland.recorder import to_jsonable

    config = config_from_dict({"controller": {"strategy": "pid"}, "marker": {"marker_id": 3}})
    assert config_from_dict(to_jsonable(config)) == config


# ------------------------------------------------------------------------ landing pad


def test_a_pad_config_round_trips_through_toml_and_builds_the_vision_pad() -> None:
    from ardrone_autoland.vision.markers import LandingPad

    config = parse_config(
        "[marker]\nmarker_id = 7\npad = 'nested'\npad_small_size_m = 0.025\n"
        "pad_first_small_id = 200\n"
    )
    assert config.marker.pad == "nested"
    assert parse_config(dump_config(config)) == config
    pad = landing_pad(config)
    assert pad == LandingPad.default(main_id=7, small_size_m=0.025, first_small_id=200, nested=True)
    assert pad is not None and pad.main.marker_id == 7 and len(pad.markers) == 18
    ring = landing_pad(
        dataclasses.replace(config, marker=dataclasses.replace(config.marker, pad="ring"))
    )
    assert ring is not None and len(ring.markers) == 17
    assert landing_pad(LandingConfig()) is None


def test_pad_defaults_are_the_vision_and_simulator_defaults() -> None:
    """The config repeats LandingPad.default's numbers (importing vision here would load
    OpenCV for every config read); this keeps them from drifting apart."""
    import inspect

    from ardrone_autoland.sim.scenario import Scenario
    from ardrone_autoland.vision.markers import LandingPad

    params = inspect.signature(LandingPad.default).parameters
    marker = LandingConfig().marker
    assert marker.pad_small_size_m == params["small_size_m"].default == Scenario().pad_small_size_m
    assert marker.pad_first_small_id == params["first_small_id"].default
    assert marker.pad_first_small_id == Scenario().pad_first_small_id
    assert marker.marker_size_m == params["main_size_m"].default


@pytest.mark.parametrize(
    ("marker", "key", "message"),
    [
        ({"pad": "ring"}, "marker.marker_id", "needs its main marker's id"),
        ({"pad": "ring", "marker_id": 105}, "marker.pad_first_small_id", "also one of"),
        (
            {"pad": "ring", "marker_id": 3, "dictionary": "4X4_50"},
            "marker.pad_first_small_id",
            "do not fit",
        ),
        ({"pad": "nested", "marker_id": 0}, "marker.pad", "no 2x2 square"),
    ],
)
def test_a_pad_that_cannot_be_built_names_the_key(
    marker: dict[str, Any], key: str, message: str
) -> None:
    config = config_from_dict({"marker": marker})
    with pytest.raises(ConfigError, match=message) as info:
        landing_pad(config)
    assert info.value.key == key
