"""The live status line, the JSON status lines, and plot's optional dependency."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.cli.fly import _status_fields, _StatusLine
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
