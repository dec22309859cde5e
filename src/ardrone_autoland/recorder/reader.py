"""Reading a flight folder back, keeping every intact part of a damaged one.

A flight may end in a crash, a SIGKILL or a full disk: the last log line cut short, no
summary, a summary that is garbage or has fields of the wrong type, a line damaged in the
middle. Each of those becomes a warning on :attr:`Flight.warnings` (and in the log), and
what is intact is used; only a folder without a readable header is refused.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from ardrone_autoland.recorder.codec import (
    FLIGHT_FILE,
    FORMAT,
    FORMAT_VERSION,
    SUMMARY_FILE,
    VIDEO_FILE,
)

log = structlog.get_logger(__name__)

# The summary keys this program reads, and the JSON types they must have; a key of
# another type is dropped with a warning (None is always allowed: "unknown").
SUMMARY_TYPES: dict[str, tuple[type, ...]] = {
    "host": (str,),
    "sim": (bool,),
    "outcome": (str,),
    "reason": (str,),
    "landed": (bool,),
    "on_marker": (bool,),
    "distance_m": (int, float),
    "distance_source": (str,),
    "result": (dict,),
    "exit_code": (int,),
    "signal": (str,),
    "records": (int,),
    "video_frames": (int,),
    "video_frames_dropped": (int,),
}


@dataclass(frozen=True, slots=True)
class Flight:
    """A recorded flight as read back: header, records in order, and the summary.

    ``summary`` is None when summary.json is missing or unreadable (a crash);
    ``truncated`` says the last log line was cut short; ``warnings`` lists what was
    damaged and skipped.
    """

    directory: Path
    header: dict[str, Any]
    records: tuple[dict[str, Any], ...]
    summary: dict[str, Any] | None
    truncated: bool
    warnings: tuple[str, ...] = ()

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("kind") == kind]

    @property
    def video_path(self) -> Path | None:
        path = self.directory / VIDEO_FILE
        return path if path.exists() else None


def iter_records(path: Path) -> Iterator[dict[str, Any]]:
    with path.open(encoding="utf-8") as f:
        yield from (json.loads(line) for line in f if line.strip())


def read_flight(directory: str | Path) -> Flight:
    """Read a flight folder; damaged parts are skipped with a warning (``Flight.warnings``).

    Raises FileNotFoundError without a flight.jsonl, ValueError when its first line is
    not an ardrone_autoland header (or one of a newer format version).
    """
    d = Path(directory)
    path = d / FLIGHT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{d}: no {FLIGHT_FILE} here; is this a flight folder?")
    warnings: list[str] = []
    records: list[dict[str, Any]] = []
    truncated = False
    with path.open("rb") as f:
        lines = f.read().split(b"\n")
    while lines and not lines[-1].strip():
        lines.pop()
    for i, raw in enumerate(lines):
        if not raw.strip():
            continue
        try:
            record = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            if i == len(lines) - 1 and records:
                truncated = True
                break
            if not records:
                raise ValueError(f"{path}: not an ardrone_autoland flight log ({exc})") from None
            warnings.append(f"{path.name}:{i + 1}: not a JSON line, skipped ({exc})")
            continue
        if not isinstance(record, dict) or not isinstance(record.get("kind"), str):
            if not records:
                break
            warnings.append(f"{path.name}:{i + 1}: not a record (no kind), skipped")
            continue
        records.append(record)
    header = records[0] if records else {}
    if header.get("kind") != "header" or header.get("format") != FORMAT:
        raise ValueError(f"{path}: not an ardrone_autoland flight log (no header line)")
    version = header.get("version", 0)
    if not isinstance(version, int) or isinstance(version, bool):
        raise ValueError(f"{path}: the header's version is {version!r}, not a number")
    if version > FORMAT_VERSION:
        raise ValueError(
            f"{path}: flight log version {version} is newer than this "
            f"program reads ({FORMAT_VERSION})"
        )
    summary = _read_summary(d / SUMMARY_FILE, warnings)
    for warning in warnings:
        log.warning("flight_damaged", directory=str(d), problem=warning)
    return Flight(d, header, tuple(records[1:]), summary, truncated, tuple(warnings))


def _read_summary(path: Path, warnings: list[str]) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        warnings.append(f"{path.name}: unreadable, ignored ({exc})")
        return None
    if not isinstance(data, dict):
        warnings.append(f"{path.name}: not a JSON object, ignored")
        return None
    summary: dict[str, Any] = {}
    for key, value in data.items():
        types = SUMMARY_TYPES.get(key)
        ok = (
            value is None
            or types is None
            or (isinstance(value, types) and not (isinstance(value, bool) and bool not in types))
        )
        if ok:
            summary[key] = value
        else:
            expected = " or ".join(t.__name__ for t in types or ())
            warnings.append(f"{path.name}: {key} is {value!r}, not {expected}; ignored")
    return summary
