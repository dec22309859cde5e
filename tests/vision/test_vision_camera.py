"""CameraModel: the paper's calibration, scaling, and both YAML formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ardrone_autoland.errors import CameraFileError
from ardrone_autoland.vision import (
    CameraModel,
    format_ros_camera_info,
    load_camera,
    parse_ros_camera_info,
    save_camera,
)

CAL = CameraModel(
    width_px=640,
    height_px=480,
    fx_px=536.0742,
    fy_px=536.0171,
    cx_px=342.3700,
    cy_px=235.5376,
    distortion=(-0.2651, -0.0467, 0.00183, -0.00031, 0.2523),
)


def test_ardrone2_bottom_is_the_papers_calibration() -> None:
    cam = CameraModel.ardrone2_bottom()
    assert (cam.width_px, cam.height_px) == (640, 360)
    assert (cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px) == (687.6, 687.4, 315.5, 185.5)
    assert not cam.has_distortion
    np.testing.assert_array_equal(cam.matrix, [[687.6, 0, 315.5], [0, 687.4, 185.5], [0, 0, 1]])


def test_scaling_keeps_the_pixel_grid_convention() -> None:
    cam = CameraModel.ardrone2_bottom().scaled(1280, 720)
    assert cam.fx_px == pytest.approx(2 * 687.6)
    assert cam.fy_px == pytest.approx(2 * 687.4)
    # The pixel edge scales, not pixel (0, 0)'s centre: (315.5 + 0.5) * 2 - 0.5.
    assert cam.cx_px == pytest.approx(631.5)
    assert cam.cy_px == pytest.approx(371.5)
    back = cam.scaled(640, 360)
    assert back.cx_px == pytest.approx(315.5) and back.fy_px == pytest.approx(687.4)
    # A point at the same angle lands on the same place of the scaled image.
    x = 0.1
    u_small = 687.6 * x + 315.5
    u_big = cam.fx_px * x + cam.cx_px
    assert (u_big + 0.5) == pytest.approx(2 * (u_small + 0.5))


def test_scaling_to_another_aspect_ratio_is_refused() -> None:
    with pytest.raises(ValueError, match="aspect"):
        CameraModel.ardrone2_bottom().scaled(640, 480)


@pytest.mark.parametrize("file_format", ["opencv", "ros"])
def test_yaml_round_trip(tmp_path: Path, file_format: str) -> None:
    path = tmp_path / f"cam-{file_format}.yaml"
    save_camera(CAL, path, file_format=file_format, avg_reprojection_error_px=0.41)  # type: ignore[arg-type]
    loaded = load_camera(path)
    assert (loaded.width_px, loaded.height_px) == (640, 480)
    np.testing.assert_allclose(loaded.matrix, CAL.matrix, rtol=1e-12)
    np.testing.assert_allclose(loaded.dist_coeffs, CAL.dist_coeffs, rtol=1e-12)


@pytest.mark.parametrize("file_format", ["opencv", "ros"])
def test_rational_model_round_trip(tmp_path: Path, file_format: str) -> None:
    cam = CameraModel(
        640, 360, 500.0, 501.0, 320.0, 180.0, (0.1, -0.2, 0.001, 0.002, 0.03, 0.01, -0.02, 0.005)
    )
    path = tmp_path / "rational.yaml"
    save_camera(cam, path, file_format=file_format)  # type: ignore[arg-type]
    if file_format == "ros":
        assert "distortion_model: rational_polynomial" in path.read_text()
    assert load_camera(path) == cam


def test_opencv_file_has_the_samples_field_names(tmp_path: Path) -> None:
    path = tmp_path / "cam.yml"
    save_camera(CAL, path, avg_reprojection_error_px=0.4088)
    text = path.read_text()
    assert text.startswith("%YAML")  # OpenCV 5 writes "%YAML 1.2", 4.x "%YAML:1.0"
    for key in (
        "camera_matrix",
        "distortion_coefficients",
        "image_width",
        "image_height",
        "avg_reprojection_error",
    ):
        assert f"{key}:" in text
    assert "!!opencv-matrix" in text


OPENCV_SAMPLE = """%YAML:1.0
---
calibration_time: "Mon 14 Dec 2026"
nframes: 13
image_width: 640
image_height: 480
board_width: 9
board_height: 6
square_size: 2.5000000372529030e-02
aspectRatio: 1.
flags: 2
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.3610870809628740e+02, 0., 3.4237363502333280e+02, 0.,
       5.3610870809628740e+02, 2.3559546229418225e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -2.6534929e-01, -4.5306498e-02, 1.8222437e-03,
       -2.9134006e-04, 2.5043052e-01 ]
avg_reprojection_error: 4.0878751869728980e-01
"""


def test_reads_a_file_as_opencvs_calibration_sample_writes_it(tmp_path: Path) -> None:
    path = tmp_path / "out_camera_data.yml"
    path.write_text(OPENCV_SAMPLE)
    cam = load_camera(path)
    assert cam.fx_px == pytest.approx(536.1087080962874)
    assert cam.cy_px == pytest.approx(235.59546229418225)
    assert cam.distortion[4] == pytest.approx(0.25043052)


ROS_FILE = """# ardrone_autonomy bottom camera (as camera_calibration_parsers writes it)
image_width: 640
image_height: 360
camera_name: ardrone_bottom
camera_matrix:
  rows: 3
  cols: 3
  data: [687.6, 0, 315.5,
         0, 687.4, 185.5,
         0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [687.6, 0, 315.5, 0, 0, 687.4, 185.5, 0, 0, 0, 1, 0]
"""


def test_reads_ros_camera_info_with_multiline_lists(tmp_path: Path) -> None:
    path = tmp_path / "ardrone_bottom.yaml"
    path.write_text(ROS_FILE)
    assert load_camera(path) == CameraModel.ardrone2_bottom()


def test_ros_text_has_every_camera_info_field() -> None:
    text = format_ros_camera_info(CameraModel.ardrone2_bottom())
    for key in (
        "image_width: 640",
        "image_height: 360",
        "camera_name: ardrone_bottom",
        "camera_matrix:",
        "distortion_model: plumb_bob",
        "distortion_coefficients:",
        "rectification_matrix:",
        "projection_matrix:",
    ):
        assert key in text
    assert parse_ros_camera_info(text) == CameraModel.ardrone2_bottom()


def test_missing_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(CameraFileError) as err:
        load_camera(path)
    assert str(path) in str(err.value)
    assert err.value.path == str(path)


@pytest.mark.parametrize(
    ("broken", "field"),
    [
        (ROS_FILE.replace("image_width: 640\n", ""), "image_width"),
        (ROS_FILE.replace("image_height: 360", "image_height: tall"), "image_height"),
        (ROS_FILE.replace("         0, 0, 1]", "         0, 0]"), "camera_matrix.data"),
        (ROS_FILE.replace("687.4", "abc"), "camera_matrix.data"),
        (
            ROS_FILE.replace(
                "  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]",
                "  rows: 1\n  cols: 3\n  data: [0, 0, 0]",
            ),
            "distortion_coefficients",
        ),
        (
            ROS_FILE.replace("distortion_model: plumb_bob", "distortion_model: fisheye"),
            "distortion_model",
        ),
        (ROS_FILE.replace("687.6, 0, 315.5,", "-687.6, 0, 315.5,"), "camera_matrix"),
        (ROS_FILE.split("camera_matrix:")[0], "camera_matrix"),
    ],
)
def test_malformed_ros_file_names_file_and_field(tmp_path: Path, broken: str, field: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(broken)
    with pytest.raises(CameraFileError) as err:
        load_camera(path)
    assert err.value.field == field
    assert str(path) in str(err.value) and field in str(err.value)


@pytest.mark.parametrize(
    ("broken", "field"),
    [
        (OPENCV_SAMPLE.replace("image_width: 640\n", ""), "image_width"),
        (OPENCV_SAMPLE.replace("camera_matrix:", "camera_matrixx:"), "camera_matrix"),
        (
            OPENCV_SAMPLE.replace("   rows: 3\n   cols: 3", "   rows: 1\n   cols: 9"),
            "camera_matrix",
        ),
    ],
)
def test_malformed_opencv_file_names_file_and_field(
    tmp_path: Path, broken: str, field: str
) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(broken)
    with pytest.raises(CameraFileError) as err:
        load_camera(path)
    assert err.value.field == field
    assert str(path) in str(err.value)


def test_garbage_opencv_file_is_a_camera_file_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.yml"
    path.write_text("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: [\n")
    with pytest.raises(CameraFileError) as err:
        load_camera(path)
    assert str(path) in str(err.value)


def test_garbage_text_is_a_camera_file_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.yaml"
    path.write_bytes(b"\x00\x01 this: is: not {yaml\n")
    with pytest.raises(CameraFileError):
        load_camera(path)
