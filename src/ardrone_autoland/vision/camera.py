"""Pinhole camera model of the bottom camera, and its calibration files.

Two file formats are read and written, because they are what people already have:

* OpenCV FileStorage YAML, as OpenCV's calibration sample writes it (``camera_matrix`` and
  ``distortion_coefficients`` as ``!!opencv-matrix``, ``image_width``, ``image_height``,
  ``avg_reprojection_error``); read and written with ``cv2.FileStorage``.
* ROS ``camera_info`` YAML (what ardrone_autonomy and camera_calibration_parsers read):
  ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix`` / ``distortion_*``
  / ``rectification_matrix`` / ``projection_matrix`` as ``{rows, cols, data}``. PyYAML is
  not a dependency, so the small subset of YAML this format uses is parsed here.

Any missing or malformed file raises :class:`~ardrone_autoland.errors.CameraFileError`
naming the file and the field.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import structlog
from numpy.typing import NDArray

from ardrone_autoland.errors import CameraFileError

log = structlog.get_logger(__name__)

CameraFileFormat = Literal["opencv", "ros"]


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Intrinsics of one camera stream, in pixels of that stream.

    Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0).
    ``distortion`` is OpenCV's coefficient vector (k1, k2, p1, p2[, k3, ...]).
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def ardrone2_bottom(cls) -> CameraModel:
        """The paper's calibration of the AR.Drone 2.0 bottom camera for the 640x360 stream."""
        return cls(width_px=640, height_px=360, fx_px=687.6, fy_px=687.4, cx_px=315.5, cy_px=185.5)

    @classmethod
    def from_matrix(
        cls,
        width_px: int,
        height_px: int,
        matrix: NDArray[np.float64],
        dist_coeffs: NDArray[np.float64] | None = None,
    ) -> CameraModel:
        """Build from OpenCV's 3x3 camera matrix and distortion vector."""
        k = np.asarray(matrix, dtype=np.float64).reshape(3, 3)
        dist = (
            tuple(float(d) for d in np.asarray(dist_coeffs, dtype=np.float64).ravel())
            if dist_coeffs is not None
            else (0.0, 0.0, 0.0, 0.0, 0.0)
        )
        return cls(
            width_px=int(width_px),
            height_px=int(height_px),
            fx_px=float(k[0, 0]),
            fy_px=float(k[1, 1]),
            cx_px=float(k[0, 2]),
            cy_px=float(k[1, 2]),
            distortion=dist,
        )

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        return np.asarray(self.distortion, dtype=np.float64)

    @property
    def has_distortion(self) -> bool:
        return any(d != 0.0 for d in self.distortion)

    @property
    def size_px(self) -> tuple[int, int]:
        """``(width, height)`` as OpenCV's ``imageSize`` arguments want it."""
        return self.width_px, self.height_px

    def scaled(self, width_px: int, height_px: int) -> CameraModel:
        """The same camera delivering another resolution of the same aspect ratio.

        The principal point scales about the pixel *edge* of the image, not the centre of
        pixel (0, 0): ``cx' = (cx + 0.5) * s - 0.5``. Distortion coefficients act on
        normalised coordinates and do not change.
        """
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        # One row of rounding in the target size (640x368 vs 640x360 is not that) is fine.
        if not math.isclose(sx, sy, rel_tol=0.0, abs_tol=1.0 / min(width_px, height_px)):
            raise ValueError(
                f"aspect ratio differs: {self.width_px}x{self.height_px} -> {width_px}x{height_px}"
            )
        return CameraModel(
            width_px=int(width_px),
            height_px=int(height_px),
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=(self.cx_px + 0.5) * sx - 0.5,
            cy_px=(self.cy_px + 0.5) * sy - 0.5,
            distortion=self.distortion,
        )


# --------------------------------------------------------------------------- files


def load_camera(path: str | os.PathLike[str]) -> CameraModel:
    """Read a camera file in either format (recognised by its content)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CameraFileError(str(p), None, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CameraFileError(str(p), None, f"cannot read: {exc}") from exc
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        return _load_opencv(p)
    return parse_ros_camera_info(text, str(p))


def save_camera(
    camera: CameraModel,
    path: str | os.PathLike[str],
    *,
    file_format: CameraFileFormat = "opencv",
    avg_reprojection_error_px: float | None = None,
    camera_name: str = "ardrone_bottom",
) -> None:
    """Write ``camera`` as OpenCV FileStorage YAML or ROS ``camera_info`` YAML."""
    p = Path(path)
    if file_format == "opencv":
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        if not fs.isOpened():
            raise CameraFileError(str(p), None, "cannot open for writing")
        try:
            fs.write("image_width", camera.width_px)
            fs.write("image_height", camera.height_px)
            fs.write("camera_matrix", camera.matrix)
            fs.write("distortion_coefficients", camera.dist_coeffs.reshape(-1, 1))
            if avg_reprojection_error_px is not None:
                fs.write("avg_reprojection_error", float(avg_reprojection_error_px))
        finally:
            fs.release()
    elif file_format == "ros":
        p.write_text(format_ros_camera_info(camera, camera_name=camera_name), encoding="utf-8")
    else:
        raise ValueError(f"unknown camera file format {file_format!r}")
    log.info("camera_file_written", path=str(p), file_format=file_format)


def _load_opencv(p: Path) -> CameraModel:
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # the binding wraps parse errors in SystemError
        raise CameraFileError(str(p), None, f"not valid OpenCV YAML: {exc}") from None
    if not fs.isOpened():
        raise CameraFileError(str(p), None, "not valid OpenCV YAML")
    try:
        k = _fs_matrix(fs, p, "camera_matrix", (3, 3))
        dist_node = fs.getNode("distortion_coefficients")
        if dist_node.empty():
            dist = np.zeros(5)
        else:
            d = _node_mat(dist_node, p, "distortion_coefficients")
            if d is None or d.size not in (4, 5, 8, 12, 14):
                raise CameraFileError(
                    str(p), "distortion_coefficients", "expected 4, 5, 8, 12 or 14 values"
                )
            dist = np.asarray(d, dtype=np.float64).ravel()
        width = _fs_int(fs, p, "image_width")
        height = _fs_int(fs, p, "image_height")
    finally:
        fs.release()
    return _checked(CameraModel.from_matrix(width, height, k, dist), str(p))


def _fs_matrix(fs: cv2.FileStorage, p: Path, name: str, shape: tuple[int, int]) -> np.ndarray:
    node = fs.getNode(name)
    if node.empty():
        raise CameraFileError(str(p), name, "missing")
    m = _node_mat(node, p, name)
    if m is None or m.shape != shape:
        got = "not a matrix" if m is None else f"shape {m.shape}"
        raise CameraFileError(str(p), name, f"expected a {shape[0]}x{shape[1]} matrix, got {got}")
    return np.asarray(m, dtype=np.float64)


def _node_mat(node: cv2.FileNode, p: Path, name: str) -> np.ndarray | None:
    # A matrix whose data count does not match rows x cols, or a plain list where a
    # matrix belongs, fails an OpenCV assertion inside mat(): say which field it was.
    try:
        m = node.mat()
    except cv2.error:
        raise CameraFileError(
            str(p), name, "not a well-formed !!opencv-matrix (rows, cols, dt, data)"
        ) from None
    return None if m is None else np.asarray(m)


def _fs_int(fs: cv2.FileStorage, p: Path, name: str) -> int:
    node = fs.getNode(name)
    if node.empty() or not (node.isInt() or node.isReal()):
        raise CameraFileError(str(p), name, "missing or not a number")
    value = node.real()
    if value != int(value) or value <= 0:
        raise CameraFileError(str(p), name, f"expected a positive integer, got {value}")
    return int(value)


def _checked(camera: CameraModel, where: str) -> CameraModel:
    values = (camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px, *camera.distortion)
    if not all(math.isfinite(v) for v in values):
        raise CameraFileError(where, "camera_matrix", "values must be finite")
    if camera.fx_px <= 0 or camera.fy_px <= 0:
        raise CameraFileError(where, "camera_matrix", "focal lengths must be positive")
    if camera.width_px <= 0 or camera.height_px <= 0:
        raise CameraFileError(where, "image_width", "image size must be positive")
    return camera


# ----------------------------------------------------------------- ROS camera_info


def format_ros_camera_info(camera: CameraModel, *, camera_name: str = "ardrone_bottom") -> str:
    """The ROS ``camera_info`` YAML text for ``camera`` (as camera_calibration_parsers writes)."""

    def block(name: str, rows: int, cols: int, values: NDArray[np.float64]) -> str:
        data = ", ".join(_fmt(v) for v in np.asarray(values, dtype=np.float64).ravel())
        return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"

    dist = camera.dist_coeffs
    model = "rational_polynomial" if dist.size >= 8 else "plumb_bob"
    if model == "plumb_bob":
        dist = np.concatenate([dist, np.zeros(5)])[:5]
    projection = np.hstack([camera.matrix, np.zeros((3, 1))])
    return (
        f"image_width: {camera.width_px}\n"
        f"image_height: {camera.height_px}\n"
        f"camera_name: {camera_name}\n"
        + block("camera_matrix", 3, 3, camera.matrix)
        + f"distortion_model: {model}\n"
        + block("distortion_coefficients", 1, dist.size, dist)
        + block("rectification_matrix", 3, 3, np.eye(3))
        + block("projection_matrix", 3, 4, projection)
    )


def _fmt(v: float) -> str:
    return repr(float(v)) if v != int(v) else str(int(v))


_KEY = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][A-Za-z0-9_]*)\s*:\s*(?P<value>.*)$")


def _parse_yaml_subset(text: str, where: str) -> dict[str, object]:
    """Two-level ``key: value`` YAML with flow lists ``[...]`` (possibly over several lines)
    and block lists (``- x``): exactly what camera_info files use."""
    root: dict[str, object] = {}
    current: dict[str, object] | None = None
    pending: tuple[dict[str, object], str, str] | None = None  # an unterminated flow list
    block_list: list[object] | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip() or line.strip() in ("---", "..."):
            continue
        if pending is not None:
            target, key, acc = pending
            acc += " " + line.strip()
            if "]" in acc:
                target[key] = _scalar(acc, where, key)
                pending = None
            else:
                pending = (target, key, acc)
            continue
        stripped = line.lstrip()
        if stripped.startswith("- ") or stripped == "-":
            if block_list is None:
                raise CameraFileError(where, None, f"line {lineno}: unexpected list item")
            block_list.append(_scalar(stripped[1:].strip(), where, "data"))
            continue
        m = _KEY.match(line)
        if m is None:
            raise CameraFileError(where, None, f"line {lineno}: cannot parse {raw.strip()!r}")
        indent, key, value = len(m["indent"]), m["key"], m["value"].strip()
        if indent == 0:
            target = root
            current = None
        elif current is not None:
            target = current
        else:
            raise CameraFileError(where, key, f"line {lineno}: unexpected indentation")
        block_list = None
        if value == "":
            if indent == 0:
                current = {}
                root[key] = current
            else:
                block_list = []
                target[key] = block_list
        elif value.startswith("[") and "]" not in value:
            pending = (target, key, value)
        else:
            target[key] = _scalar(value, where, key)
    if pending is not None:
        raise CameraFileError(where, pending[1], "unterminated list")
    return root


def _scalar(value: str, where: str, key: str) -> object:
    value = value.strip()
    if value.startswith("["):
        if not value.endswith("]"):
            raise CameraFileError(where, key, "malformed list")
        inner = value[1:-1].strip()
        return [_scalar(v, where, key) for v in inner.split(",")] if inner else []
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value


def parse_ros_camera_info(text: str, where: str = "<string>") -> CameraModel:
    """Parse ROS ``camera_info`` YAML text; ``where`` names the file in errors."""
    doc = _parse_yaml_subset(text, where)
    width = _ros_int(doc, "image_width", where)
    height = _ros_int(doc, "image_height", where)
    k = _ros_matrix(doc, "camera_matrix", where, fixed=(3, 3))
    dist: NDArray[np.float64] = np.zeros(5)
    if "distortion_coefficients" in doc:
        dist = _ros_matrix(doc, "distortion_coefficients", where, fixed=None).ravel()
        if dist.size not in (0, 4, 5, 8, 12, 14):
            raise CameraFileError(
                where, "distortion_coefficients", f"unexpected number of values ({dist.size})"
            )
        if dist.size == 0:
            dist = np.zeros(5)
    model = doc.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        raise CameraFileError(where, "distortion_model", f"unsupported model {model!r}")
    return _checked(CameraModel.from_matrix(width, height, k, dist), where)


def _ros_int(doc: dict[str, object], key: str, where: str) -> int:
    if key not in doc:
        raise CameraFileError(where, key, "missing")
    value = doc[key]
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise CameraFileError(where, key, f"expected a positive integer, got {value!r}")
    return value


def _ros_matrix(
    doc: dict[str, object], key: str, where: str, fixed: tuple[int, int] | None
) -> NDArray[np.float64]:
    node = doc.get(key)
    if node is None:
        raise CameraFileError(where, key, "missing")
    if not isinstance(node, dict):
        raise CameraFileError(where, key, "expected a mapping with rows, cols and data")
    rows, cols, data = node.get("rows"), node.get("cols"), node.get("data")
    if not isinstance(rows, int) or not isinstance(cols, int):
        raise CameraFileError(where, f"{key}.rows", "rows and cols must be integers")
    if not isinstance(data, list):
        raise CameraFileError(where, f"{key}.data", "missing or not a list")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in data):
        raise CameraFileError(where, f"{key}.data", "values must be numbers")
    if len(data) != rows * cols:
        raise CameraFileError(
            where, f"{key}.data", f"{len(data)} values for a {rows}x{cols} matrix"
        )
    if fixed is not None and (rows, cols) != fixed:
        raise CameraFileError(where, key, f"expected {fixed[0]}x{fixed[1]}, got {rows}x{cols}")
    return np.asarray(data, dtype=np.float64).reshape(rows, cols)
