"""Any ArUco dictionary: predefined names (AprilTag too), objects, OpenCV YAML files.

The custom-dictionary photo is OpenCV's grid-board tutorial image (``real-aruco/
gboriginal.png``, 35 markers of ``tutorial_dict.yml``); see ../shared/fixtures/README.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.config import config_from_dict
from ardrone_autoland.errors import ConfigError
from ardrone_autoland.images import Image
from ardrone_autoland.vision import CameraModel, LandingPad, MarkerDetector, aruco_dictionary
from ardrone_autoland.vision.dictionaries import dictionary_label, predefined_names
from ardrone_autoland.vision.printable import marker_sheet, sheet_raster


@pytest.fixture(scope="module")
def real(fixtures_dir: Path) -> Path:
    return fixtures_dir / "real-aruco"


@pytest.mark.parametrize(
    ("name", "bits"),
    [
        ("ARUCO_ORIGINAL", 5),
        ("4x4_50", 4),
        ("DICT_6X6_250", 6),
        ("DICT_APRILTAG_36h11", 6),
        ("apriltag_16h5", 4),
        ("APRILTAG_25H9", 5),
        ("ARUCO_MIP_36h12", 6),
    ],
)
def test_predefined_names_any_case(name: str, bits: int) -> None:
    assert aruco_dictionary(name).markerSize == bits


def test_every_predefined_name_resolves_and_detects_its_own_marker() -> None:
    cam = CameraModel(width_px=200, height_px=200, fx_px=200, fy_px=200, cx_px=99.5, cy_px=99.5)
    for name in predefined_names():
        d = aruco_dictionary(name)
        img = np.full((200, 200), 255, np.uint8)
        img[40:160, 40:160] = cv2.aruco.generateImageMarker(d, 1, 120)
        found = MarkerDetector(cam, dictionary=name, marker_size_m=0.1).detect_corners(img)
        assert [i for i, _ in found] == [1], name


def test_a_dictionary_object_is_accepted() -> None:
    d = cv2.aruco.extendDictionary(10, 5)
    assert aruco_dictionary(d) is d
    assert dictionary_label(d) == "custom 5x5"
    cam = CameraModel.ardrone2_bottom()
    det = MarkerDetector(cam, dictionary=d)
    img = np.full((360, 640), 255, np.uint8)
    img[100:240, 250:390] = cv2.aruco.generateImageMarker(d, 4, 140)
    assert [i for i, _ in det.detect_corners(img)] == [4]


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("DICT_9X9_10", ["'DICT_9X9_10'", "APRILTAG_36H11"]),
        ("missing.yml", ["missing.yml", "not found"]),
        (42, ["int", "42"]),
        (None, ["NoneType"]),
    ],
)
def test_anything_else_is_a_value_error_naming_it(spec: object, words: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        aruco_dictionary(spec)  # type: ignore[arg-type]
    for w in words:
        assert w in str(info.value)


def test_files_that_are_not_dictionaries(real: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="nmarkers"):
        aruco_dictionary(real / "tutorial_camera_charuco.yml")
    with pytest.raises(ValueError, match="not OpenCV YAML"):
        aruco_dictionary(real / "img_00.jpg")
    bad = tmp_path / "bad.yml"
    bad.write_text('%YAML:1.0\n---\nnmarkers: 1\nmarkersize: 4\nmarker_0: "0101"\n')
    with pytest.raises(ValueError, match="marker_0 must be 16 characters"):
        aruco_dictionary(bad)


def test_yaml_file_poses_all_35_markers_of_the_grid_board(real: Path) -> None:
    path = real / "tutorial_dict.yml"
    d = aruco_dictionary(path)
    assert (d.markerSize, d.bytesList.shape[0]) == (6, 35)
    assert aruco_dictionary(str(path)).bytesList.tobytes() == d.bytesList.tobytes()
    img = cast(Image, cv2.imread(str(real / "gboriginal.png")))  # a PNG: 8-bit BGR
    # The camera's calibration is not known: a plausible pinhole (the poses are checked
    # against each other, not against a ground truth).
    cam = CameraModel(width_px=640, height_px=480, fx_px=600, fy_px=600, cx_px=319.5, cy_px=239.5)
    for spec in (path, str(path), d):
        obs = MarkerDetector(cam, dictionary=spec, marker_size_m=0.04).detect(img)
        assert sorted(o.marker_id for o in obs) == list(range(35))
    # The printed geometry holds: neighbours 50 mm apart (40 mm markers, 10 mm gaps).
    by_id = {o.marker_id: o for o in obs}

    def centre_cam(o: object) -> np.ndarray:
        r = o.r_world_cam  # type: ignore[attr-defined]
        return np.asarray(-r.T @ np.asarray(o.camera_position_m))  # type: ignore[attr-defined]

    gaps = [
        np.linalg.norm(centre_cam(by_id[i]) - centre_cam(by_id[i + 1]))
        for i in range(35)
        if i % 5 != 4
    ]
    assert np.median(gaps) == pytest.approx(0.05, rel=0.1)


def test_marker_cli_prints_a_custom_dictionary_marker_that_decodes(
    real: Path, tmp_path: Path
) -> None:
    path = real / "tutorial_dict.yml"
    out = tmp_path / "m.png"
    args = ["marker", "--dictionary", str(path), "--id", "12", "--size-m", "0.05", "-o", str(out)]
    res = CliRunner().invoke(main, [*args, "--dpi", "200"])
    assert res.exit_code == 0, res.output
    img = cast(Image, cv2.imread(str(out), cv2.IMREAD_GRAYSCALE))
    det = cv2.aruco.ArucoDetector(aruco_dictionary(path), cv2.aruco.DetectorParameters())
    _, ids, _ = det.detectMarkers(img)
    assert ids is not None and ids.ravel().tolist() == [12]
    # The caption says which dictionary it is.
    assert "tutorial_dict.yml id 12" in marker_sheet(12, 0.05, path).captions[0][3]
    assert sheet_raster(marker_sheet(12, 0.05, path), 100).shape[0] > 0


def test_marker_cli_rejects_an_unknown_dictionary(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        main, ["marker", "--dictionary", "NOPE", "-o", str(tmp_path / "m.svg")]
    )
    assert res.exit_code == 2 and "'NOPE'" in res.output
    assert not (tmp_path / "m.svg").exists()


def test_config_marker_dictionary(real: Path) -> None:
    path = str(real / "tutorial_dict.yml")
    cfg = config_from_dict({"marker": {"dictionary": path}})
    assert cfg.marker.dictionary == path
    cfg = config_from_dict({"marker": {"dictionary": "DICT_APRILTAG_36h11"}})
    assert cfg.marker.dictionary == "DICT_APRILTAG_36h11"
    with pytest.raises(ConfigError) as info:
        config_from_dict({"marker": {"dictionary": "APRILTAG_99h1"}})
    assert "marker.dictionary" in str(info.value) and "APRILTAG_99h1" in str(info.value)
    with pytest.raises(ConfigError, match=r"marker\.dictionary"):
        config_from_dict({"marker": {"dictionary": str(real / "nothing.yml")}})


def test_pad_of_a_custom_dictionary(real: Path) -> None:
    path = real / "tutorial_dict.yml"
    pad = LandingPad.default(main_id=3, first_small_id=10, dictionary=path)
    assert pad.ids[0] == 3 and max(pad.ids) == 25


def test_fly_marker_dictionary_option(real: Path) -> None:
    path = str(real / "tutorial_dict.yml")
    res = CliRunner().invoke(main, ["fly", "--print-config", "--marker-dictionary", path])
    assert res.exit_code == 0, res.output
    assert f'dictionary = "{path}"' in res.output
    res = CliRunner().invoke(main, ["fly", "--print-config", "--marker-dictionary", "NOPE"])
    assert res.exit_code == 2
    assert "marker.dictionary" in res.output and "'NOPE'" in res.output
