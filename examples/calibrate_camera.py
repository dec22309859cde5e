"""Calibrate a camera from chessboard photos and save the camera file `autoland fly
--camera` reads.

By default it uses OpenCV's sample photos shipped in the project's shared fixtures
(a 9x6 board, 25 mm squares). For the AR.Drone's bottom camera, take 10-20 photos of a
printed board from the drone's own stream (`autoland calibrate --from-drone` does that).

    python examples/calibrate_camera.py [IMAGES...] -o camera.yaml [--format ros]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from ardrone_autoland.vision import save_camera
from ardrone_autoland.vision.calibration import calibrate_chessboard

DEFAULT_IMAGES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "chessboard"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("images", nargs="*", type=Path)
    parser.add_argument("-o", "--output", type=Path, default=Path("camera.yaml"))
    parser.add_argument("--format", choices=("opencv", "ros"), default="opencv")
    args = parser.parse_args()
    paths = args.images or sorted(DEFAULT_IMAGES.glob("*.jpg"))
    if not paths:
        parser.error("no images given and no sample photos found")
    images: list[tuple[str, np.ndarray]] = []
    for path in paths:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            parser.error(f"{path}: not an image")
        images.append((path.name, np.asarray(image, dtype=np.uint8)))
    result = calibrate_chessboard(images, board=(9, 6), square_m=0.025)
    cam = result.camera
    print(f"{len(result.views)} views, RMS reprojection error {result.rms_px:.3f} px")
    print(f"fx {cam.fx_px:.1f} fy {cam.fy_px:.1f} cx {cam.cx_px:.1f} cy {cam.cy_px:.1f} px")
    for view in result.outliers:
        print(f"outlier view {view.name}: {view.reason}")
    save_camera(cam, args.output, file_format=args.format, avg_reprojection_error_px=result.rms_px)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
