"""ArUco dictionaries: OpenCV's predefined ones by name, an object, or a YAML file.

Whatever names a dictionary in this package (``MarkerDetector(dictionary=...)``,
``autoland marker --dictionary``, ``[marker] dictionary``, ``autoland fly
--marker-dictionary``) goes through :func:`aruco_dictionary`, so all of them accept:

* every predefined name, case-insensitive, ``DICT_`` optional: ``ARUCO_ORIGINAL``,
  ``4X4_50``, ``DICT_APRILTAG_36h11`` (OpenCV 4.x spells the AprilTag ones with a small
  ``h``, 5.x has both spellings);
* a ``cv2.aruco.Dictionary`` object (``cv2.aruco.extendDictionary`` makes one);
* the path of a dictionary file in OpenCV's YAML format (``nmarkers``, ``markersize``,
  ``marker_0: "0101..."``, as ``Dictionary.writeDictionary`` writes it and OpenCV's
  ``tutorial_dict.yml`` is).

Anything else is a :class:`ValueError` that names what was given.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TypeAlias

import cv2

DictionarySpec: TypeAlias = str | os.PathLike[str] | cv2.aruco.Dictionary

_FILE_SUFFIXES = (".yml", ".yaml", ".json", ".xml", ".gz")


@functools.cache
def _predefined() -> dict[str, int]:
    # Upper-cased name -> OpenCV constant; the AprilTag names differ in case across versions.
    return {
        n.upper(): int(getattr(cv2.aruco, n))
        for n in dir(cv2.aruco)
        if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int)
    }


def predefined_names() -> list[str]:
    """The predefined dictionary names without ``DICT_`` (``4X4_50``, ``APRILTAG_36H11``...)."""
    return sorted({n[5:] for n in _predefined()})


def is_predefined(spec: object) -> bool:
    """Whether ``spec`` is a string naming one of OpenCV's predefined dictionaries."""
    return isinstance(spec, str) and _predefined_key(spec) in _predefined()


def _predefined_key(name: str) -> str:
    key = name.strip().upper()
    return key if key.startswith("DICT_") else "DICT_" + key


def aruco_dictionary(spec: DictionarySpec) -> cv2.aruco.Dictionary:
    """The ArUco dictionary ``spec`` names (see the module docstring for what it may be)."""
    if isinstance(spec, cv2.aruco.Dictionary):
        return spec
    if isinstance(spec, str) and _predefined_key(spec) in _predefined():
        return cv2.aruco.getPredefinedDictionary(_predefined()[_predefined_key(spec)])
    if isinstance(spec, str | os.PathLike):
        path = Path(os.fspath(spec))
        if path.suffix.lower() in _FILE_SUFFIXES or path.is_file():
            if not path.is_file():
                raise ValueError(f"ArUco dictionary file {os.fspath(spec)!r} not found")
            return _read_dictionary_file(str(path.resolve()), path.stat().st_mtime_ns)
        raise ValueError(
            f"unknown ArUco dictionary {os.fspath(spec)!r}: not a predefined name (known: "
            f"{', '.join(predefined_names())}) and not a dictionary file (.yml)"
        )
    raise ValueError(
        f"an ArUco dictionary must be a predefined name, a cv2.aruco.Dictionary or the path "
        f"of a dictionary YAML file; got {type(spec).__name__} {spec!r}"
    )


@functools.lru_cache(maxsize=16)
def _read_dictionary_file(path: str, _mtime_ns: int) -> cv2.aruco.Dictionary:
    # Cached (by path and modification time): the printable sheet and the simulator ask
    # for the bits of every marker.
    try:
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # the binding wraps cv2.error in SystemError
        raise ValueError(f"ArUco dictionary file {path!r} is not OpenCV YAML") from exc
    try:
        if not fs.isOpened():
            raise ValueError(f"ArUco dictionary file {path!r} is not OpenCV YAML")
        root = fs.root()
        n = root.getNode("nmarkers")
        size = root.getNode("markersize")
        if n.empty() or size.empty():
            raise ValueError(
                f"ArUco dictionary file {path!r} has no 'nmarkers'/'markersize' "
                "(OpenCV's dictionary YAML format: nmarkers, markersize, marker_0, ...)"
            )
        nmarkers, bits = int(n.real()), int(size.real())
        for i in range(nmarkers):
            code = root.getNode(f"marker_{i}")
            text = code.string() if code.isString() else ""
            if len(text) != bits * bits or set(text) - {"0", "1"}:
                raise ValueError(
                    f"ArUco dictionary file {path!r}: marker_{i} must be {bits * bits} "
                    f"characters of 0 and 1 (markersize {bits})"
                )
        d = cv2.aruco.Dictionary()
        if not d.readDictionary(root) or d.bytesList.shape[0] != nmarkers or nmarkers == 0:
            raise ValueError(f"ArUco dictionary file {path!r} could not be read")
        return d
    finally:
        fs.release()


def dictionary_label(spec: DictionarySpec) -> str:
    """A short name for captions and logs: ``ARUCO_ORIGINAL``, the file name, or
    ``custom 6x6`` for an object."""
    if isinstance(spec, str) and is_predefined(spec):
        return _predefined_key(spec)[5:]
    if isinstance(spec, str | os.PathLike):
        return Path(os.fspath(spec)).name
    d = aruco_dictionary(spec)
    return f"custom {d.markerSize}x{d.markerSize}"


def dictionary_size(spec: DictionarySpec) -> int:
    """How many markers the dictionary holds (valid ids are 0 .. size - 1)."""
    return int(aruco_dictionary(spec).bytesList.shape[0])
