"""The live status line, the JSON status lines, and plot's optional dependency."""

from __future__ import annotations

import io
import re
import sys
from pathlib import Path

import pytest
import structlog
import structlog.testing
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.cli._logging import configure_logging
from ardrone_autoland.cli.fly import _status_fields, _StatusLine, _StatusLog
from ardrone_autoland.control import HOVER_COMMAND
from ardrone_autoland.mission import MissionUpdate


def _update(t_s: float, phase: str = "CENTER", stalled: bool = False) -> MissionUpdate:
    return MissionUpdate(
        t_s=t_s,
        phase=phase,
        position_m=(0.031, -0.012, 0.84),
        distance_m=0.0332,
        fps=24.6,
        battery_pct=71.0,
        link_pct=93.0,
        nav_age_s=0.05,
        frame_age_s=0.03,
        command=HOVER_COMMAND,
        video_stalled=stalled,
    )


def test_status_line_shows_phase_position_distance_fps_battery_link(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    line = _StatusLine()
    line(_update(1.0))
    text = err.getvalue()
    assert "phase CENTER" in text  # the phase change gets a line of its own
    status = text.rsplit("\r", 1)[-1]
    for part in (
        "CENTER",
        "x   +3.1 y   -1.2 cm",
        "h 0.84 m",
        "3.3 cm",
        "24.6 fps",
        "71 %",
        "93 %",
    ):
        assert part in status, status
    line(_update(1.05))  # within 0.1 s: not redrawn
    assert err.getvalue().count("\r") == text.count("\r")
    line(_update(1.2, stalled=True))
    assert "VIDEO STALLED" in err.getvalue().rsplit("\r", 1)[-1]
    line.clear()
    assert err.getvalue().endswith("\r")


def test_status_fields_carry_units_in_their_names() -> None:
    fields = _status_fields(_update(2.0))
    assert fields["distance_cm"] == 3.3
    assert fields["height_m"] == 0.84
    assert fields["battery_pct"] == 71.0
    assert fields["link_pct"] == 93


def test_plot_without_matplotlib_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import raises ImportError
    result = CliRunner().invoke(main, ["plot", str(tmp_path), "-o", str(tmp_path / "x.png")])
    assert result.exit_code == 1
    assert "pip install 'ardrone-autoland[plot]'" in result.output


def test_a_log_line_goes_above_the_status_line_which_is_drawn_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    configure_logging(json_lines=False, level=20)
    line = _StatusLine()
    line(_update(7.4, phase="DESCEND"))
    status = err.getvalue().rsplit("\r", 1)[-1]
    assert "fps" in status
    structlog.get_logger("test").warning("something_happened", was_emergency=False)
    text = err.getvalue()
    logged = next(row for row in text.split("\n") if "something_happened" in row)
    # The log line has a row of its own: the status line was erased before it ...
    assert "fps" not in logged.rsplit("\r", 1)[-1]
    assert re.match(r"(\x1b\[[0-9;]*m)*\d{4}-\d\d-\d\dT", logged.rsplit("\r", 1)[-1])
    # ... and drawn again after it, on the last row.
    assert text.rsplit("\n", 1)[-1].strip() == status.strip()
    line.clear()
    assert err.getvalue().endswith("\r")
    structlog.get_logger("test").warning("after_clear")
    assert err.getvalue().endswith("\n")  # no status line to draw again


def test_the_take_off_has_a_status_line_until_the_mission_updates(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    line = _StatusLine()
    line.takeoff(0.8, 0.42, 99.0)
    text = err.getvalue()
    assert "phase takeoff" in text
    status = text.rsplit("\r", 1)[-1]
    for part in ("TAKEOFF", "h 0.42 m", "battery  99 %", "0.8 s"):
        assert part in status, status
    line.takeoff(0.85, 0.5, 99.0)  # within 0.1 s: not redrawn
    assert err.getvalue() == text
    line(_update(3.0))
    drawn = err.getvalue()
    line.takeoff(3.5, 0.9, 99.0)  # the mission's updates have started: take-off is over
    assert err.getvalue() == drawn
    line.clear()


def test_the_json_status_log_reports_take_off() -> None:
    status = _StatusLog()
    with structlog.testing.capture_logs() as logs:
        status.takeoff(0.5, 0.3, 90.0)
        status.takeoff(0.9, 0.4, 90.0)  # once a second
        status.takeoff(1.6, 0.6, 90.0)
    rows = [r for r in logs if r["event"] == "status"]
    assert [r["phase"] for r in rows] == ["takeoff", "takeoff"]
    assert rows[1]["height_m"] == 0.6
