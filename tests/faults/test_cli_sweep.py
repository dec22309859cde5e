"""Bad input on every CLI entry point: a one-line error and exit 2 (usage) or 1, no traceback.

Issue 10, item 9, and the sweep it asks for. Two parts:

* the sweep: every option of `fly`, `sim`, `bench`, `calibrate`, `replay` and `plot` is
  given bad values of its type (not a number, NaN, infinity, out of range, an unknown
  choice, a missing path), generated from the commands' own option lists so that a new
  option is swept the day it is added;
* the cases the issue names, and their kind, each with the message it must give.

`autoland marker` has its own cases with the marker work (another part of issue 10).
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner, Result

from ardrone_autoland.cli import main
from ardrone_autoland.cli.options import FiniteFloat

SWEPT = ("fly", "sim", "bench", "calibrate", "replay", "plot")
CHESSBOARD = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "chessboard"


@pytest.fixture(scope="module")
def flight_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ardrone_autoland.recorder import FlightRecorder

    directory = tmp_path_factory.mktemp("sweep") / "flight"
    with FlightRecorder(directory, video=False) as rec:
        for i in range(3):
            rec.record("tick", i / 30, estimate={"position_m": [0.0, 0.0, 1.0]}, command={})
    return directory


def _base_args(name: str, tmp: Path, flight: Path) -> list[str]:
    """Valid arguments that make the command do nothing harmful if a bad value got in."""
    if name == "fly":
        return ["fly", "--print-config"]
    if name == "sim":
        ports = ["--at-port", "0", "--navdata-port", "0", "--video-port", "0"]
        return ["sim", *ports, "--control-port", "0", "--duration-s", "0"]
    if name == "bench":
        return ["bench", "--trials", "1", "--no-progress", "--max-time-s", "1"]
    if name == "calibrate":
        return ["calibrate", str(CHESSBOARD / "left01.jpg"), "-o", str(tmp / "c.yaml")]
    if name == "replay":
        return ["replay", str(flight)]
    return ["plot", str(flight), "-o", str(tmp / "p.png")]


def _bad_values(param: click.Option) -> Iterator[str]:
    kind = param.type
    if isinstance(kind, click.Choice):
        yield "no-such-choice"
    elif isinstance(kind, click.types.IntParamType):  # INT and IntRange
        yield from ("abc", "1.5")
        if isinstance(kind, click.IntRange):
            if kind.min is not None:
                yield str(int(kind.min) - 1)
            if kind.max is not None:
                yield str(int(kind.max) + 1)
    elif isinstance(kind, FiniteFloat | click.types.FloatParamType):
        yield from ("abc", "nan", "inf", "-inf")
        if isinstance(kind, FiniteFloat) and (kind.positive or kind.min_value is not None):
            yield "-1"
    elif isinstance(kind, click.Path) and kind.exists:
        yield "/no/such/path/anywhere"


def _sweep_cases() -> list[tuple[str, str, str]]:
    cases = []
    for name in SWEPT:
        command = main.get_command(click.Context(main), name)
        assert command is not None
        for param in command.params:
            if not isinstance(param, click.Option) or param.is_flag:
                continue
            if param.nargs != 1:
                continue  # tuples (start position, wind): swept by their float type below
            for value in _bad_values(param):
                cases.append((name, param.opts[0], value))
    return cases


SWEEP = _sweep_cases()


def _assert_clean_usage_error(result: Result, code: int = 2) -> None:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    # One error line (click prints the usage above it).
    errors = [line for line in result.output.splitlines() if "rror" in line]
    assert len(errors) == 1, result.output


def test_the_sweep_covers_every_command_and_option_type() -> None:
    assert {name for name, _, _ in SWEEP} == set(SWEPT)
    assert len(SWEEP) > 600  # about 200 options, 2-5 bad values each


@pytest.mark.parametrize(("name", "option", "value"), SWEEP)
def test_sweep_bad_option_value(
    tmp_path: Path, flight_dir: Path, name: str, option: str, value: str
) -> None:
    args = [*_base_args(name, tmp_path, flight_dir), option, value]
    _assert_clean_usage_error(CliRunner().invoke(main, args))


def test_tuple_options_refuse_nan_and_words() -> None:
    for args in (
        ["sim", "--start-position-m", "0", "nan", "0"],
        ["sim", "--dynamics-wind-m-s", "inf", "0"],
        ["bench", "--second-marker-position-m", "a", "b"],
    ):
        _assert_clean_usage_error(CliRunner().invoke(main, args))


# ------------------------------------------------------------------ the named cases

SIM = ["sim", "--at-port", "0", "--navdata-port", "0", "--video-port", "0", "--control-port", "0"]
NAMED: list[tuple[list[str], str]] = [
    ([*SIM, "--navdata-loss", "1.5"], "navdata_loss must be a probability in [0, 1]"),
    ([*SIM, "--navdata-loss", "-0.1"], "navdata_loss must be a probability"),
    ([*SIM, "--at-loss", "2"], "at_loss must be a probability"),
    ([*SIM, "--navdata-duplication", "1.01"], "navdata_duplication must be a probability"),
    ([*SIM, "--navdata-reorder", "-1"], "navdata_reorder must be a probability"),
    ([*SIM, "--navdata-corruption", "3"], "navdata_corruption must be a probability"),
    ([*SIM, "--video-corruption", "1.5"], "video_corruption must be a probability"),
    ([*SIM, "--marker-occlusion", "1.1"], "marker_occlusion must be a probability"),
    (["sim", "--navdata-port", "70000"], "70000 is not in the range"),
    (["sim", "--at-port", "-1"], "-1 is not in the range"),
    ([*SIM, "--marker-id", "5000"], "ARUCO_ORIGINAL has ids 0..1023, got 5000"),
    ([*SIM, "--marker-id", "-1"], "has ids 0..1023, got -1"),
    ([*SIM, "--marker-dictionary", "4X4_50", "--marker-id", "50"], "4X4_50 has ids 0..49"),
    ([*SIM, "--second-marker-id", "2000"], "--second-marker-id"),
    ([*SIM, "--marker-dictionary", "NOPE"], "unknown ArUco dictionary"),
    ([*SIM, "--landing-pad", "--pad-first-small-id", "1020"], "do not fit"),
    ([*SIM, "--seed", "-1"], "--seed"),
    ([*SIM, "--video-fps", "0"], "video_fps must be positive"),
    ([*SIM, "--video-gop", "0"], "--video-gop"),
    ([*SIM, "--at-latency-s", "-1"], "must not be negative"),
    ([*SIM, "--dynamics-command-latency-s", "-0.1"], "--dynamics-command-latency-s"),
    ([*SIM, "--sensors-sonar-noise-m", "-1"], "--sensors-sonar-noise-m"),
    ([*SIM, "--start-altitude-m", "1e300"], "within +-100 m"),
    ([*SIM, "--duration-s", "-1"], "--duration-s"),
    (["fly", "--print-config", "--marker-size-m", "0"], "marker.marker_size_m: must be positive"),
    (["fly", "--print-config", "--marker-size-m", "-1"], "marker.marker_size_m"),
    (["fly", "--print-config", "--marker-id", "99999"], "marker.marker_id: ARUCO_ORIGINAL"),
    (["fly", "--print-config", "--target-m", "1e300,0"], "mission.target_m"),
    (["fly", "--print-config", "--target-m", "a,b"], "expected X,Y"),
    (["fly", "--print-config", "--pad-small-size-m", "0"], "marker.pad_small_size_m"),
    (["fly", "--print-config", "--pad-first-small-id", "-1"], "marker.pad_first_small_id"),
    (["fly", "--print-config", "--at-port", "70000"], "70000 is not in the range"),
    (["fly", "--print-config", "--video-port", "0"], "0 is not in the range"),
    (["fly", "--print-config", "--sim", "--navdata-loss", "1.5"], "navdata_loss"),
    (["fly", "--print-config", "--sim", "--at-jitter-s", "nan"], "not a finite number"),
    (["calibrate", "x.png", "-o", "c.yaml"], "does not exist"),
    (["calibrate", "--from-drone", "-o", "c.yaml", "--window", "0"], "0 is not in the range"),
    (["calibrate", "--from-drone", "-o", "c.yaml", "--board", "1x1"], "at least 2x2"),
    (["calibrate", "--from-drone", "-o", "c.yaml", "--board", "nine"], "COLSxROWS"),
    (["calibrate", "--from-drone", "-o", "c.yaml", "--square-m", "0"], "must be positive"),
    (["calibrate", "--from-drone", "-o", "c.yaml", "--views", "0"], "--views"),
    (["calibrate", "--from-drone", "-o", "c.yaml", "--timeout-s", "0"], "--timeout-s"),
    (["calibrate", "-o", "c.yaml"], "give IMAGES or --from-drone"),
    (["bench", "--trials", "0"], "--trials"),
    (["bench", "--workers", "0"], "--workers"),
    (["bench", "--seed", "-1"], "--seed"),
    (["bench", "--min-height-m", "2", "--max-height-m", "1"], "must not exceed --max-height-m"),
    (["bench", "--max-time-s", "0"], "--max-time-s"),
    (["bench", "--wind-mps", "-1"], "--wind-mps"),
    (["bench", "--navdata-loss", "1.5"], "navdata_loss"),
    (["bench", "--json", "/no/such/dir/r.json"], "the folder /no/such/dir does not exist"),
    (["replay", "/no/such/flight"], "does not exist"),
    (["plot", "/no/such/flight"], "does not exist"),
]


@pytest.mark.parametrize(("args", "message"), NAMED, ids=[" ".join(a) for a, _ in NAMED])
def test_named_bad_input(args: list[str], message: str) -> None:
    result = CliRunner().invoke(main, args)
    _assert_clean_usage_error(result)
    assert message in result.output, result.output


def _image(path: Path, size: tuple[int, int]) -> Path:
    import cv2

    cv2.imwrite(str(path), np.zeros(size, np.uint8))
    return path


def test_calibrate_refuses_a_2x2_image(tmp_path: Path) -> None:
    tiny = _image(tmp_path / "tiny.png", (2, 2))
    result = CliRunner().invoke(main, ["calibrate", str(tiny), "-o", str(tmp_path / "c.yaml")])
    _assert_clean_usage_error(result)
    assert "2x2 px is too small for a 9x6 board" in result.output


def test_calibrate_refuses_a_non_image_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG but not really")
    result = CliRunner().invoke(main, ["calibrate", str(junk), "-o", str(tmp_path / "c.yaml")])
    _assert_clean_usage_error(result)
    assert "not an image OpenCV can read" in result.output


def test_calibrate_checks_the_output_folder_before_the_work(tmp_path: Path) -> None:
    images = sorted(str(p) for p in CHESSBOARD.glob("left0*.jpg"))
    assert len(images) >= 5
    result = CliRunner().invoke(
        main, ["calibrate", *images, "-o", str(tmp_path / "missing_dir" / "c.yaml")]
    )
    _assert_clean_usage_error(result)
    assert "missing_dir does not exist" in result.output
    # Refused up front: no chessboard was searched for, nothing reported.
    assert "rms" not in result.output.lower() and "views" not in result.output


def _binary(path: Path) -> Path:
    path.write_bytes(bytes(range(256)) * 8)
    return path


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "not a text file"),
        ("[mission]\ntick_hz = 0\n", "config error: mission.tick_hz: must be positive"),
        ("[mission\n", "not valid TOML"),
        ("[mission]\nwarp = 9\n", "config error: mission.warp: unknown key"),
    ],
)
def test_fly_config_errors_exit_2_before_any_socket_opens(
    tmp_path: Path, content: str | None, message: str
) -> None:
    path = tmp_path / "c.toml"
    if content is None:
        _binary(path)
    else:
        path.write_text(content, encoding="utf-8")
    # A UDP socket standing in for the drone: nothing must reach it.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as drone:
        drone.bind(("127.0.0.1", 0))
        drone.setblocking(False)
        port = str(drone.getsockname()[1])
        args = ["fly", "--host", "127.0.0.1", "--at-port", port, "--navdata-port", port]
        result = CliRunner().invoke(main, [*args, "--config", str(path), "--no-record"])
        time.sleep(0.05)
        with pytest.raises(BlockingIOError):
            drone.recv(2048)
    _assert_clean_usage_error(result)
    assert message in result.output


@pytest.mark.parametrize(
    "content",
    [
        None,
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 360\ncamera_matrix: !!opencv-matrix\n"
        "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0. ]\n",
        "camera_matrix: [1, 2\n",
    ],
)
def test_fly_camera_file_errors_exit_2(tmp_path: Path, content: str | None) -> None:
    path = tmp_path / "cam.yaml"
    if content is None:
        _binary(path)
    else:
        path.write_text(content, encoding="utf-8")
    result = CliRunner().invoke(main, ["fly", "--camera", str(path), "--no-record", "--sim"])
    _assert_clean_usage_error(result)
    assert "config error: camera.file:" in result.output


def test_fly_refuses_a_recording_folder_it_cannot_create(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = CliRunner().invoke(main, ["fly", "--sim", "--record", str(blocker / "flight")])
    _assert_clean_usage_error(result)
    assert "cannot create the recording folder" in result.output


@pytest.mark.parametrize("content", [None, "[controller]\nmax_tilt = 3\n"])
def test_replay_config_errors_are_one_line(
    tmp_path: Path, flight_dir: Path, content: str | None
) -> None:
    path = tmp_path / "c.toml"
    if content is None:
        _binary(path)
    else:
        path.write_text(content, encoding="utf-8")
    result = CliRunner().invoke(main, ["replay", str(flight_dir), "--config", str(path)])
    _assert_clean_usage_error(result, code=1)
    assert "config error:" in result.output


def test_replay_and_plot_refuse_a_folder_that_is_not_a_flight(tmp_path: Path) -> None:
    for command in (["replay", str(tmp_path)], ["plot", str(tmp_path), "-o", "x.png"]):
        result = CliRunner().invoke(main, command)
        _assert_clean_usage_error(result, code=1)
        assert "no flight.jsonl here" in result.output


def _free_ports(n: int) -> list[int]:
    sockets = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.bind(("127.0.0.1", 0))
        sockets.append(s)
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def test_a_second_sim_on_the_same_ports_is_a_one_line_error() -> None:
    at, nav, video, control = _free_ports(4)
    ports = ["--at-port", str(at), "--navdata-port", str(nav), "--video-port", str(video)]
    cmd = [sys.executable, "-m", "ardrone_autoland", "sim", *ports, "--control-port", str(control)]
    first = subprocess.Popen(
        [*cmd, "--duration-s", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert first.stdout is not None
        assert "ready" in first.stdout.readline()
        second = subprocess.run(
            [*cmd, "--duration-s", "1"], capture_output=True, text=True, timeout=60, check=False
        )
    finally:
        first.terminate()
        first.wait(timeout=30)
    assert second.returncode == 1, second.stdout + second.stderr
    assert "Traceback" not in second.stderr
    assert "Address already in use (is another `autoland sim` running?)" in second.stderr
    assert first.returncode == 0  # the first one stopped cleanly on SIGTERM


def test_finite_float_refuses_what_click_float_takes() -> None:
    # click converts the command line's strings; its stub types the value as a number.
    assert math.isnan(click.FLOAT.convert("nan", None, None))  # type: ignore[arg-type]
    with pytest.raises(click.BadParameter):
        FiniteFloat().convert("nan", None, None)
    assert FiniteFloat(0.0).convert("0", None, None) == 0.0
    with pytest.raises(click.BadParameter):
        FiniteFloat(positive=True).convert("0", None, None)
