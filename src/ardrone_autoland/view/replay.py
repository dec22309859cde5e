"""A recorded flight as the view shows it: the same model fed from ``flight.jsonl``.

The records are folded into a :class:`~ardrone_autoland.view.model.ViewModel` in file
order, exactly as the live view folds them during the flight, and the page's state is
kept after every tick; each recorded video frame is matched to its detection record by
receive time (``video.mp4`` presentation times are receive times, in ms from the first
frame), which gives it the overlay it had live.
"""

from __future__ import annotations

import bisect
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ardrone_autoland.recorder import Flight, to_jsonable
from ardrone_autoland.view.model import ViewModel

# A frame and a detection record belong together when their receive times agree to
# within this (the MP4 keeps them to the millisecond).
_MATCH_S = 0.002


@dataclass(frozen=True, slots=True)
class ReplayData:
    """Everything the replay page needs: JSON timeline and JPEG frames."""

    timeline: dict[str, Any]
    frames_jpeg: tuple[bytes, ...]


def build_timeline(flight: Flight, model: ViewModel) -> tuple[dict[str, Any], dict[float, Any]]:
    """(timeline JSON, overlay by detection receive time) from the records."""
    snapshots: list[dict[str, Any]] = []
    overlays: dict[float, Any] = {}
    for record in flight.records:
        kind = str(record.get("kind"))
        t_s = record.get("t_s")
        fields = {k: v for k, v in record.items() if k not in ("kind", "t_s")}
        model.feed(kind, t_s, fields)
        if kind == "detection":
            overlays[float(record["received_s"])] = (
                model.rel(float(record["capture_s"])),
                model.frame_overlay(record.get("observation")),
            )
        elif kind == "tick" and model.t0_s is not None:
            snapshots.append(model.snapshot())
    series = {name: list(s.points) for name, s in model.series.items()}
    timeline = {
        "snapshots": snapshots,
        "series": series,
        "events": [{**e, "t_s": model.rel(e["t_s"] or 0.0)} for e in model.events],
        "summary": flight.summary,
        "directory": str(flight.directory),
    }
    return timeline, overlays


def decode_frames(video: Path, first_received_s: float) -> list[tuple[float, Any]]:
    """(receive time, BGR image) of each frame of a recorded ``video.mp4``."""
    import av

    frames: list[tuple[float, Any]] = []
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            if frame.pts is None or frame.time_base is None:
                continue
            t = first_received_s + float(frame.pts * frame.time_base)
            frames.append((t, frame.to_ndarray(format="bgr24")))
    return frames


def load_replay(flight: Flight, model: ViewModel, *, jpeg_quality: int = 75) -> ReplayData:
    """A read flight as the replay page's data (blocking: decodes the video)."""
    from ardrone_autoland.view.hub import encode_jpeg

    timeline, overlays = build_timeline(flight, model)
    received = sorted(overlays)
    frames_meta: list[dict[str, Any]] = []
    jpegs: list[bytes] = []
    video = flight.video_path
    if video is not None and received:
        for t, image in decode_frames(video, received[0]):
            i = bisect.bisect_left(received, t)
            near = [j for j in (i - 1, i) if 0 <= j < len(received)]
            j = min(near, key=lambda k: abs(received[k] - t))
            t_rel, overlay = overlays[received[j]]
            if abs(received[j] - t) > _MATCH_S:
                t_rel, overlay = model.rel(t), {"marker": None, "estimate_px": None}
            frames_meta.append(
                {
                    "t_rel_s": round(t_rel, 4),
                    "overlay": overlay,
                    "width": int(image.shape[1]),
                    "height": int(image.shape[0]),
                }
            )
            jpegs.append(encode_jpeg(image, jpeg_quality))
    timeline["frames"] = frames_meta
    # One JSON text for the page; to_jsonable makes NaN null like the live messages.
    timeline = json.loads(json.dumps(to_jsonable(timeline)))
    return ReplayData(timeline=timeline, frames_jpeg=tuple(jpegs))
