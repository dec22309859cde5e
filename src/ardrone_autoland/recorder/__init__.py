"""The flight recorder: everything a landing saw and did, for replay and plots.

A flight folder holds three files (the format is described in docs/recorder.md):

* ``flight.jsonl``: one JSON object per line, in the order the mission runner did things,
  each with ``kind`` and ``t_s`` (seconds on the mission's monotonic clock). The first line
  is the ``header`` (format version, start time, the whole landing config); then
  ``navdata``, ``detection``, ``tick`` (estimate, controller state, command and the age of
  the data used), ``phase`` and ``event`` records.
* ``video.mp4``: the camera stream as received (H.264 via PyAV, fragmented so that it is
  readable up to a crash), optionally with the detected marker drawn on it.
* ``summary.json``: the landing result, counts and timing (absent after a crash).

One room per concern: :mod:`.codec` (values <-> JSON), :mod:`.writer` and :mod:`.video`
(the log and the encoder thread), :mod:`.reader` (reading back what is intact) and
:mod:`.replay` (feeding a recording back through the pilot).
"""

from ardrone_autoland.recorder.codec import (
    FLIGHT_FILE,
    FORMAT,
    FORMAT_VERSION,
    SUMMARY_FILE,
    VIDEO_FILE,
    from_jsonable,
    to_jsonable,
)
from ardrone_autoland.recorder.reader import Flight, iter_records, read_flight
from ardrone_autoland.recorder.replay import CommandDifference, ReplayReport, replay_flight
from ardrone_autoland.recorder.video import draw_observation
from ardrone_autoland.recorder.writer import FlightRecorder, default_flight_dir

__all__ = [
    "FLIGHT_FILE",
    "FORMAT",
    "FORMAT_VERSION",
    "SUMMARY_FILE",
    "VIDEO_FILE",
    "CommandDifference",
    "Flight",
    "FlightRecorder",
    "ReplayReport",
    "default_flight_dir",
    "draw_observation",
    "from_jsonable",
    "iter_records",
    "read_flight",
    "replay_flight",
    "to_jsonable",
]
