"""Bad configuration values are refused when the config is built, naming the dotted key.

Issue 10, item 2: every value out of range was found only after connecting (some after
take-off). Each case here is one the issue lists, or one of its kind; the CLI cases in
test_cli_sweep.py check that `autoland fly` turns them into `config error: <key>: <why>`
and exit 2 before any socket opens.
"""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path

import pytest

from ardrone_autoland.config import (
    LandingConfig,
    MissionConfig,
    VisionConfig,
    camera_stream_mismatch,
    config_from_dict,
    dump_config,
    load_camera_of,
    load_config,
    parse_config,
)
from ardrone_autoland.errors import ConfigError

BAD_VALUES: list[tuple[str, str]] = [
    ("[mission]\ntick_hz = 0\n", "mission.tick_hz"),
    ("[mission]\ntick_hz = -30\n", "mission.tick_hz"),
    ("[marker]\nmarker_size_m = 0\n", "marker.marker_size_m"),
    ("[marker]\ndictionary = 'ARUCO_NONSENSE'\n", "marker.dictionary"),
    ("[marker]\nmarker_id = 99999\n", "marker.marker_id"),
    ("[marker]\ndictionary = '4X4_50'\nmarker_id = 50\n", "marker.marker_id"),
    ("[marker]\nmarker_id = -2\n", "marker.marker_id"),
    ("[marker]\nmin_quality = 1.5\n", "marker.min_quality"),
    ("[controller]\ngain_margin = -1\n", "controller.gain_margin"),
    ("[controller]\nground_cut_margin_m = -0.1\n", "controller.ground_cut_margin_m"),
    ("[estimator]\nflow_bias_gain = 1.5\n", "estimator.flow_bias_gain"),
    ("[estimator]\nflow_bias_window_s = 0\n", "estimator.flow_bias_window_s"),
    ("[estimator]\nsonar_jump_m = -1\n", "estimator.sonar_jump_m"),
    ("[mission]\nnavdata_timeout_s = 0\n", "mission.navdata_timeout_s"),
    ("[mission]\nvideo_abort_s = 0.5\nvideo_stall_s = 1.0\n", "mission.video_abort_s"),
    ("[mission]\nmin_battery_pct = -1\n", "mission.min_battery_pct"),
    ("[mission]\ntarget_m = [1e300, 0]\n", "mission.target_m"),
    ("[mission]\ntarget_m = [0, inf]\n", "mission.target_m[1]"),
    ("[controller.yaw_pid]\nkp = -0.5\n", "controller.yaw_pid.kp"),
    ("[controller.altitude_pid]\nki = -1\n", "controller.altitude_pid.ki"),
    ("[controller.xy_pid]\noutput_limit = 0\n", "controller.xy_pid.output_limit"),
    ("[controller]\nvelocity_kp = -0.8\n", "controller.velocity_kp"),
    ("[controller]\ntouchdown_altitude_m = -0.2\n", "controller.touchdown_altitude_m"),
    ("[controller]\ntouchdown_altitude_m = 0\n", "controller.touchdown_altitude_m"),
    ("[controller]\nsearch_altitude_m = 0.1\n", "controller.search_altitude_m"),
    ("[controller]\nmax_tilt = 1.5\n", "controller.max_tilt"),
    ("[controller]\nmax_tilt = 0\n", "controller.max_tilt"),
    ("[controller]\nblind_descent_gaz = 2\n", "controller.blind_descent_gaz"),
    ("[controller]\nbattery_min_pct = -5\n", "controller.battery_min_pct"),
    ("[controller]\nmax_slots = 0\n", "controller.max_slots"),
    ("[controller]\nlink_timeout_s = 3.0\n", "controller.link_timeout_s"),
    ("[controller.slicing]\nmin_speed_m_s = 0.5\n", "controller.slicing.min_speed_m_s"),
    ("[controller.slicing]\nmin_slot_s = 2.0\n", "controller.slicing.min_slot_s"),
    ("[controller.slicing]\nk_time = 0\n", "controller.slicing.k_time"),
    ("[estimator]\nsonar_weight = 1.5\n", "estimator.sonar_weight"),
    (
        "[estimator.kalman]\nnavdata_noise = [0.1, -0.1, 0.05, 0.05]\n",
        "estimator.kalman.navdata_noise",
    ),
    ("[estimator.kalman]\nvision_noise = [0, 1e-4, 4e-4]\n", "estimator.kalman.vision_noise"),
    (
        "[estimator.kalman]\nprocess_noise = [0.1, 0.1, 0.1, -0.3, 0.3, 0.3]\n",
        "estimator.kalman.process_noise",
    ),
    (
        "[estimator.kalman]\ninitial_position_var_m2 = -1\n",
        "estimator.kalman.initial_position_var_m2",
    ),
    ("[vision]\ncorner_refinement_win_px = 0\n", "vision.corner_refinement_win_px"),
    ("[vision]\nreject_reprojection_error_px = 1.0\n", "vision.reject_reprojection_error_px"),
    ("[vision]\nmin_size_px = -1\n", "vision.min_size_px"),
    ("[vision]\ncorner_refinement = 'magic'\n", "vision.corner_refinement"),
    ("[vision]\nfull_frame_every_frames = 0\n", "vision.full_frame_every_frames"),
]


@pytest.mark.parametrize(("text", "key"), BAD_VALUES, ids=[k for _, k in BAD_VALUES])
def test_a_bad_value_is_refused_naming_its_key(text: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    assert info.value.key == key, str(info.value)
    assert str(info.value).startswith(f"{key}: ")


def test_a_config_built_in_python_is_validated_too() -> None:
    with pytest.raises(ConfigError, match=r"mission\.tick_hz: must be positive"):
        LandingConfig(mission=MissionConfig(tick_hz=0.0))
    with pytest.raises(ConfigError, match=r"marker\.marker_id"):
        dataclasses.replace(
            LandingConfig(), marker=dataclasses.replace(LandingConfig().marker, marker_id=5000)
        )


def test_the_defaults_and_good_edge_values_pass() -> None:
    assert parse_config(dump_config()) == LandingConfig()
    config = parse_config(
        "[marker]\ndictionary = '4X4_50'\nmarker_id = 49\nmin_quality = 1.0\n"
        "[controller]\nmax_tilt = 1.0\n[controller.yaw_pid]\nkp = 0\n"
    )
    assert config.marker.marker_id == 49


def test_one_link_timeout_set_from_the_mission_table() -> None:
    config = parse_config("[mission]\nnavdata_timeout_s = 2.5\n")
    assert config.mission.navdata_timeout_s == 2.5
    # The controller's link watchdog is the same value, not a second, shorter one.
    assert config.controller.link_timeout_s == 2.5
    assert LandingConfig().controller.link_timeout_s == LandingConfig().mission.navdata_timeout_s
    # A flight log header repeats both (equal): it reads back.
    from ardrone_autoland.recorder import to_jsonable

    assert config_from_dict(to_jsonable(config)) == config
    assert "link_timeout_s" not in dump_config()


def test_a_binary_or_missing_config_file_is_a_config_error(tmp_path: Path) -> None:
    binary = tmp_path / "c.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match="not a text file"):
        load_config(binary)
    latin = tmp_path / "l.toml"
    latin.write_bytes(b"[mission]\ntick_hz = 30 # \xe9\n")
    with pytest.raises(ConfigError, match="not a text file"):
        load_config(latin)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path)  # a directory


def test_vision_config_mirrors_the_detector_keywords() -> None:
    """VisionConfig is a plain dataclass; this keeps it in step with MarkerDetector."""
    from ardrone_autoland.vision import MarkerDetector

    params = inspect.signature(MarkerDetector.__init__).parameters
    elsewhere = {"self", "camera", "marker_size_m", "dictionary", "marker_id", "pad"}
    detector = {n: p.default for n, p in params.items() if n not in elsewhere}
    config = {f.name: f.default for f in dataclasses.fields(VisionConfig)}
    assert config == detector


def test_every_setting_of_this_module_has_its_doc_as_metadata() -> None:
    from ardrone_autoland import config as config_mod

    for cls in (
        config_mod.MissionConfig,
        config_mod.MarkerConfig,
        config_mod.CameraConfig,
        config_mod.RecorderConfig,
        VisionConfig,
    ):
        for f in dataclasses.fields(cls):
            assert f.metadata.get("doc"), f"{cls.__name__}.{f.name} has no doc"


# ------------------------------------------------------------------- calibration files

OPENCV_HEAD = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 360\n"
K_OK = (
    "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
    "   data: [ 687.6, 0., 315.5, 0., 687.4, 185.5, 0., 0., 1. ]\n"
)
BAD_CALIBRATIONS: dict[str, str] = {
    "wrong-shape": OPENCV_HEAD
    + "camera_matrix: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n"
    "   data: [1., 0., 0., 1.]\n",
    "data-count": OPENCV_HEAD + "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
    "   data: [1., 0., 0., 1.]\n",
    "dist-not-a-matrix": OPENCV_HEAD + K_OK + "distortion_coefficients: [1, 2]\n",
    "dist-wrong-count": OPENCV_HEAD
    + K_OK
    + "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: d\n"
    "   data: [0., 0., 0.]\n",
    "no-size": "%YAML:1.0\n---\n" + K_OK,
    "zero-focal": OPENCV_HEAD + "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
    "   data: [ 0., 0., 315.5, 0., 687.4, 185.5, 0., 0., 1. ]\n",
    "ros-wrong-shape": "image_width: 640\nimage_height: 360\ncamera_matrix:\n  rows: 2\n"
    "  cols: 2\n  data: [1, 0, 0, 1]\n",
    "ros-unterminated": "camera_matrix: [1, 2\n",
    "garbage-text": "hello: [world\n\tkey",
}


@pytest.mark.parametrize("name", sorted(BAD_CALIBRATIONS))
def test_a_bad_calibration_file_is_a_config_error_on_camera_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / f"{name}.yaml"
    path.write_text(BAD_CALIBRATIONS[name], encoding="utf-8")
    config = config_from_dict({"camera": {"file": str(path)}})
    with pytest.raises(ConfigError) as info:
        load_camera_of(config)
    assert info.value.key == "camera.file"
    assert str(path) in str(info.value)


def test_a_binary_or_missing_calibration_file_is_a_config_error(tmp_path: Path) -> None:
    binary = tmp_path / "b.yaml"
    binary.write_bytes(bytes(range(256)))
    for path in (binary, tmp_path / "absent.yaml"):
        with pytest.raises(ConfigError) as info:
            load_camera_of(config_from_dict({"camera": {"file": str(path)}}))
        assert info.value.key == "camera.file"


def test_a_calibration_for_another_image_size_is_refused_for_the_stream(tmp_path: Path) -> None:
    path = tmp_path / "vga.yaml"
    path.write_text(OPENCV_HEAD.replace("360", "480") + K_OK, encoding="utf-8")
    camera = load_camera_of(config_from_dict({"camera": {"file": str(path)}}))
    why = camera_stream_mismatch(camera, 640, 360)
    assert why is not None and "640x480" in why and "640x360" in why
    assert camera_stream_mismatch(camera, 640, 480) is None
    default = load_camera_of(LandingConfig())
    assert camera_stream_mismatch(default, 640, 360) is None
