"""Values <-> plain JSON: dataclasses, enums, numpy arrays and tuples, NaN as null."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "ardrone_autoland.flight"
FORMAT_VERSION = 1
FLIGHT_FILE = "flight.jsonl"
# Fragmented MP4: every fragment is complete on disk, so a crash keeps the video up to it.
VIDEO_FILE = "video.mp4"
SUMMARY_FILE = "summary.json"


def to_jsonable(value: Any) -> Any:
    """Dataclasses, enums, numpy arrays and tuples as plain JSON values (NaN -> null)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.StrEnum):
        return value.value  # a string by design (AbortReason, FlightPhase, Outcome)
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, bool | str) or value is None:
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def from_jsonable(tp: Any, data: Any) -> Any:
    """Inverse of :func:`to_jsonable` for a dataclass (or other) type ``tp``."""
    if data is None:
        if tp is float:
            return math.nan
        return None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        for option in options:
            try:
                return from_jsonable(option, data)
            except (TypeError, ValueError, KeyError):
                continue
        raise ValueError(f"{data!r} fits none of {tp}")
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(data, dict):
            raise TypeError(f"expected an object for {tp.__name__}, got {data!r}")
        hints = typing.get_type_hints(tp)
        kwargs = {
            f.name: from_jsonable(hints[f.name], data[f.name])
            for f in dataclasses.fields(tp)
            if f.name in data and f.init
        }
        return tp(**kwargs)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tp[data] if isinstance(data, str) else tp(data)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_jsonable(args[0], v) for v in data)
        if args:
            return tuple(from_jsonable(a, v) for a, v in zip(args, data, strict=True))
        return tuple(data)
    if tp is float:
        return float(data)
    if tp is int:
        return int(data)
    if tp is np.ndarray or origin is np.ndarray:
        return np.asarray(data, dtype=np.float64)
    if isinstance(data, list):
        # Unannotated sequences (NDArray aliases and the like): arrays of numbers.
        return np.asarray(data, dtype=np.float64)
    return data


def json_line(record: dict[str, Any]) -> str:
    return json.dumps(to_jsonable(record), separators=(",", ":"), allow_nan=False)
