"""``autoland fly``: take off, find the marker, land on it.

Exit status: 0 landed on the marker; 1 landed (or aborted) elsewhere, or refused to take
off; 2 bad options or config; 3 navdata lost (the drone's watchdog lands it);
4 emergency motor cut (second Ctrl-C); 130 stopped by Ctrl-C, 143 by SIGTERM (landed, or
never took off: the message says which). summary.json's ``exit_code`` is always the
status the process exits with, a third signal included.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import sys
import tomllib
import traceback
from collections.abc import Awaitable, Callable
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import click
import structlog

from ardrone_autoland.cli._logging import STATUS_LINE, configure_logging
from ardrone_autoland.cli.options import PORT
from ardrone_autoland.config import (
    LandingConfig,
    config_from_dict,
    dump_config,
    load_camera_of,
    load_config,
)
from ardrone_autoland.config import landing_pad as pad_from_config
from ardrone_autoland.errors import ArdroneError, ConfigError, DroneRebootedError, LinkLostError
from ardrone_autoland.protocol.navdata import DroneState

if TYPE_CHECKING:
    # Types only: the client, the mission and the simulator are imported when flying, so
    # `--help` and `--print-config` stay quick.
    from ardrone_autoland.drone import Drone
    from ardrone_autoland.mission import LandingDrone, MissionUpdate, RecorderLike
    from ardrone_autoland.sim.fake_drone import FakeDrone
    from ardrone_autoland.sim.scenario import Scenario
    from ardrone_autoland.view import ViewOptions

F = TypeVar("F", bound=Callable[..., Any])

# What AsyncExitStack.push_async_exit takes: __aexit__'s signature.
AsyncExit = Callable[
    [type[BaseException] | None, BaseException | None, TracebackType | None], Awaitable[bool]
]

log = structlog.get_logger(__name__)

EXIT_LANDED = 0
EXIT_NOT_ON_MARKER = 1
EXIT_CONFIG = 2
EXIT_LINK_LOST = 3
EXIT_EMERGENCY = 4
EXIT_INTERRUPTED = 130  # 128 + SIGINT; a SIGTERM exits 128 + 15

# Closing the client normally takes milliseconds (plus the land burst when airborne).
DRONE_CLOSE_TIMEOUT_S = 5.0

# Scenario knobs that `fly` sets from its own options, so the simulated marker (and pad)
# is the one the detector looks for (and click does not see the same option twice). The
# pad options are fly's own because they configure the detector for a real drone too.
_SHARED_WITH_SCENARIO = {
    "--marker-id",
    "--marker-size-m",
    "--marker-dictionary",
    "--landing-pad",
    "--pad-nested",
    "--pad-small-size-m",
    "--pad-first-small-id",
}


def _scenario_options(func: F) -> F:
    from ardrone_autoland.cli.options import scenario_options

    decorated = scenario_options(func)
    # click keeps the options of a not-yet-built command on the function; the getattr
    # and setattr are that (untyped) click protocol.
    params: list[click.Parameter] = getattr(decorated, "__click_params__", [])
    shared = [p for p in params if not (set(p.opts) & _SHARED_WITH_SCENARIO)]
    setattr(decorated, "__click_params__", shared)  # noqa: B010
    return decorated


def _parse_target(
    ctx: click.Context, param: click.Parameter, value: str | None
) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        x_text, y_text = value.split(",")
        x, y = float(x_text), float(y_text)
    except ValueError:
        raise click.BadParameter("expected X,Y in metres, e.g. 0.5,-0.2") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise click.BadParameter("expected finite numbers")
    return (x, y)


@click.command("fly")
@click.option("--host", default="192.168.1.1", show_default=True, help="the drone's address")
@click.option("--sim", is_flag=True, help="fly the built-in fake drone on 127.0.0.1")
@click.option("--at-port", type=PORT, default=5556, show_default=True, help="drone's AT port")
@click.option("--navdata-port", type=PORT, default=5554, show_default=True)
@click.option("--video-port", type=PORT, default=5555, show_default=True)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="landing TOML file (see --print-config)",
)
@click.option(
    "--camera",
    "camera_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="camera calibration YAML (OpenCV or ROS); default: the paper's calibration",
)
@click.option("--marker-id", type=int, help="land only on this marker id (default: any)")
@click.option("--marker-size-m", type=float, help="side of the marker's black square, metres")
@click.option(
    "--marker-dictionary",
    help="ArUco dictionary: a predefined name (ARUCO_ORIGINAL, 4X4_50, APRILTAG_36h11, ...) "
    "or an OpenCV dictionary YAML file ([marker] dictionary)",
)
@click.option(
    "--landing-pad",
    is_flag=True,
    help="land on the multi-marker pad of `autoland marker --pad` ([marker] pad = ring; with "
    "--sim the simulator renders it too)",
)
@click.option(
    "--nested-pad",
    is_flag=True,
    help="the pad with a marker nested in the main one (`autoland marker --pad --nested`; "
    "[marker] pad = nested)",
)
@click.option("--pad-small-size-m", type=float, help="side of the pad's small markers, metres")
@click.option("--pad-first-small-id", type=int, help="id of the pad's first small marker")
@click.option(
    "--target-m",
    callback=_parse_target,
    help="approximate marker position from the take-off point: FORWARD,RIGHT metres",
)
@click.option(
    "--record",
    "record_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="flight recording folder (default: ./flights/<date-time>/)",
)
@click.option("--no-record", is_flag=True, help="do not record the flight")
@click.option("--log-json", is_flag=True, help="structlog JSON lines instead of a status line")
@click.option("--print-config", is_flag=True, help="print the configuration as TOML and exit")
@click.option("--view", "view", is_flag=True, help="serve the live view page (docs/view.md)")
@click.option("--view-port", type=click.IntRange(0, 65535), help="view port [default: 8765]")
@click.option("--view-host", help="address the view binds [default: 127.0.0.1]")
@click.option("--view-control", is_flag=True, help="the view's Land now / Emergency buttons")
@_scenario_options
def command(
    host: str,
    sim: bool,
    at_port: int,
    navdata_port: int,
    video_port: int,
    config_path: Path | None,
    camera_path: Path | None,
    marker_id: int | None,
    marker_size_m: float | None,
    marker_dictionary: str | None,
    landing_pad: bool,
    nested_pad: bool,
    pad_small_size_m: float | None,
    pad_first_small_id: int | None,
    target_m: tuple[float, float] | None,
    record_dir: Path | None,
    no_record: bool,
    log_json: bool,
    print_config: bool,
    view: bool,
    view_port: int | None,
    view_host: str | None,
    view_control: bool,
    scenario: Scenario,
) -> None:
    """Take off, find the marker and land on it (Ctrl-C lands, twice cuts the motors)."""
    pad_kind = "nested" if nested_pad else ("ring" if landing_pad else None)
    try:
        config = build_config(
            config_path,
            camera_path,
            marker_id,
            marker_size_m,
            target_m,
            pad=pad_kind,
            pad_small_size_m=pad_small_size_m,
            pad_first_small_id=pad_first_small_id,
            dictionary=marker_dictionary,
        )
        if sim:
            from ardrone_autoland.bench.world import sim_config_and_scenario

            config, scenario = sim_config_and_scenario(config, scenario)
            config = _sim_video_latency(config, config_path, scenario)
        else:
            pad_from_config(config)  # a pad without its main marker id: say so before flying
        load_camera_of(config)  # a bad calibration file stops here, before any socket
    except ConfigError as exc:
        click.echo(f"config error: {exc}", err=True)
        sys.exit(EXIT_CONFIG)
    if not sim and not print_config and config.marker.marker_id < 0:
        click.echo(
            "warning: no --marker-id: landing on the first marker seen (the one nearest to "
            "--target-m when several are in view); set it when other markers are around",
            err=True,
        )
    if print_config:
        click.echo(dump_config(config), nl=False)
        return
    view_options = _view_options(view, view_port, view_host, view_control)
    status_line = sys.stderr.isatty() and not log_json
    # On a terminal the status line replaces the info logs; warnings still show.
    configure_logging(json_lines=not status_line, level=30 if status_line else 20)
    recording = None
    if not no_record:
        from ardrone_autoland.recorder import default_flight_dir

        recording = record_dir or default_flight_dir(Path("flights"))
        try:  # before anything connects: a flight must not start unrecordable
            recording.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            click.echo(f"error: cannot create the recording folder {recording}: {exc}", err=True)
            sys.exit(EXIT_CONFIG)
    try:
        code = _run(
            host=host,
            ports={"at_port": at_port, "navdata_port": navdata_port, "video_port": video_port},
            sim_scenario=scenario if sim else None,
            config=config,
            record_dir=recording,
            status_line=status_line,
            view=view_options,
        )
    except (KeyboardInterrupt, asyncio.CancelledError):
        click.echo("interrupted before take-off")
        code = EXIT_INTERRUPTED
    # The outcome is decided and in summary.json: a late signal must not change the status.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    sys.exit(code)


def _run(
    *,
    host: str,
    ports: dict[str, int],
    sim_scenario: Scenario | None,
    config: LandingConfig,
    record_dir: Path | None,
    status_line: bool,
    view: ViewOptions | None = None,
) -> int:
    return asyncio.run(
        _fly(
            host=host,
            ports=ports,
            sim_scenario=sim_scenario,
            config=config,
            record_dir=record_dir,
            status_line=status_line,
            view=view,
        )
    )


def _view_options(
    view: bool, port: int | None, host: str | None, control: bool
) -> ViewOptions | None:
    """--view's options; each of them without --view is a mistake, said before flying."""
    if not view:
        given = [n for n, v in (("--view-port", port), ("--view-host", host)) if v is not None]
        given += ["--view-control"] if control else []
        if given:
            click.echo(f"error: {', '.join(given)} needs --view", err=True)
            sys.exit(EXIT_CONFIG)
        return None
    from ardrone_autoland.view import DEFAULT_PORT, ViewOptions, missing_dependency

    problem = missing_dependency()
    if problem is not None:
        click.echo(f"error: {problem}", err=True)
        sys.exit(EXIT_CONFIG)
    options = ViewOptions(host or "127.0.0.1", DEFAULT_PORT if port is None else port, control)
    from ardrone_autoland.view.server import is_loopback

    if not is_loopback(options.host):
        what = "and command the drone" if control else "the flight"
        click.echo(f"warning: others on the network can see {what}: {options.host}", err=True)
    return options


def build_config(
    config_path: Path | None,
    camera_path: Path | None,
    marker_id: int | None,
    marker_size_m: float | None,
    target_m: tuple[float, float] | None,
    *,
    pad: str | None = None,
    pad_small_size_m: float | None = None,
    pad_first_small_id: int | None = None,
    dictionary: str | None = None,
) -> LandingConfig:
    """The file's config with the command-line options on top (options win)."""
    config = load_config(config_path) if config_path is not None else LandingConfig()
    overrides: dict[str, dict[str, Any]] = {}
    if camera_path is not None:
        overrides.setdefault("camera", {})["file"] = str(camera_path)
    if marker_id is not None:
        overrides.setdefault("marker", {})["marker_id"] = marker_id
    if marker_size_m is not None:
        if marker_size_m <= 0:
            raise ConfigError("marker.marker_size_m", "must be positive")
        overrides.setdefault("marker", {})["marker_size_m"] = marker_size_m
    if target_m is not None:
        overrides.setdefault("mission", {})["target_m"] = list(target_m)
    # --landing-pad keeps a nested pad the config file asks for.
    if pad is not None and not (pad == "ring" and config.marker.pad == "nested"):
        overrides.setdefault("marker", {})["pad"] = pad
    if pad_small_size_m is not None:
        overrides.setdefault("marker", {})["pad_small_size_m"] = pad_small_size_m
    if pad_first_small_id is not None:
        overrides.setdefault("marker", {})["pad_first_small_id"] = pad_first_small_id
    if dictionary is not None:
        overrides.setdefault("marker", {})["dictionary"] = dictionary
    return config_from_dict(overrides, base=config) if overrides else config


# Capture-to-receive delay of the fake drone's video over loopback without injected latency
# (render and encode in a worker thread, then TCP): measured about 6 ms.
SIM_BASE_VIDEO_LATENCY_S = 0.006


def _sim_video_latency(
    config: LandingConfig, config_path: Path | None, scenario: Scenario
) -> LandingConfig:
    """With --sim the video latency is known: use it unless the config file sets one.

    The default ``[mission] video_latency_s`` is a guess for a real drone over Wi-Fi;
    fusing simulated fixes 0.1 s too early would be a self-inflicted error.
    """
    from ardrone_autoland.bench.world import with_video_latency

    if config_path is not None:
        with contextlib.suppress(OSError, ValueError):
            data = tomllib.loads(config_path.read_text(encoding="utf-8"))
            if "video_latency_s" in data.get("mission", {}):
                return config
    return with_video_latency(config, SIM_BASE_VIDEO_LATENCY_S + float(scenario.video_latency_s))


def _signal_word(signum: int) -> str:
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


class _Interrupts:
    """Ctrl-C (or SIGTERM) once: land now. Again: emergency motor cut. A third: leave.

    Only while the drone is airborne (or told to take off); before that a signal just
    stops the command, and nothing is sent that could make it fly or cut motors.
    """

    def __init__(self, main_task: asyncio.Task[Any] | None) -> None:
        self.count = 0
        self.main_task = main_task
        self.landing_task: asyncio.Task[Any] | None = None
        self.drone: Drone | None = None
        self.signum = int(signal.SIGINT)  # the first signal: names it, sets the exit status
        self.airborne = False  # airborne when a signal came: it was a landing, not a stop
        self.emergency_sent = False
        self.exit_code: int | None = None  # decided, and written to summary.json
        self.on_forced_exit: Callable[[int], None] | None = None

    @property
    def word(self) -> str:
        return _signal_word(self.signum)

    @property
    def interrupted_code(self) -> int:
        return 128 + self.signum

    def __call__(self, signum: int = signal.SIGINT) -> None:
        self.count += 1
        if self.count == 1:
            self.signum = int(signum)
        word = _signal_word(signum)
        if self.count >= 3:
            self._leave_now(word)
            return
        landing = self.landing_task is not None and not self.landing_task.done()
        airborne = self.drone is not None and self.drone.airborne
        self.airborne = self.airborne or airborne
        if not (landing and airborne):
            # Connecting, on the ground, or the landing is over and we are shutting down.
            click.echo(f"\n{word}: stopping", err=True)
            task = self.landing_task if landing else self.main_task
            if task is not None:
                task.cancel()
            return
        if self.count == 1:
            click.echo(f"\n{word}: landing now ({word} again cuts the motors)", err=True)
            log.warning("interrupted", action="land", signal=word)
            self._command("land")
        elif not self.emergency_sent:
            click.echo(f"\n{word} again: EMERGENCY motor cut", err=True)
            log.warning("interrupted", action="emergency", signal=word)
            self._command("emergency")
            self.emergency_sent = True
        if self.landing_task is not None:
            self.landing_task.cancel()

    def _leave_now(self, word: str) -> None:
        code = self.exit_code if self.exit_code is not None else self.interrupted_code
        if self.exit_code is None and self.on_forced_exit is not None:
            # summary.json must say the status the process really ends with.
            with contextlib.suppress(Exception):
                self.on_forced_exit(code)
        click.echo(f"\n{word} a third time: leaving now (exit {code})", err=True)
        os._exit(code)

    def request(self, action: Literal["land", "emergency"]) -> None:
        """The view's Land now / Emergency: exactly a first / second Ctrl-C."""
        if self.landing_task is None or self.landing_task.done():
            return  # not flying (connecting, or over): nothing to land
        while self.count < (1 if action == "land" else 2):
            self()

    def _command(self, name: Literal["land", "emergency"]) -> None:
        if self.drone is not None:
            # The drone's channels may already be closing; the exit path lands anyway.
            with contextlib.suppress(RuntimeError):
                if name == "land":
                    self.drone.land()
                else:
                    self.drone.emergency()


async def _fly(
    *,
    host: str,
    ports: dict[str, int],
    sim_scenario: Scenario | None,
    config: LandingConfig,
    record_dir: Path | None,
    status_line: bool,
    view: ViewOptions | None = None,
) -> int:
    from ardrone_autoland.drone import Drone
    from ardrone_autoland.mission import land_and_wait, run_landing
    from ardrone_autoland.recorder import FlightRecorder, to_jsonable

    loop = asyncio.get_running_loop()
    interrupts = _Interrupts(asyncio.current_task())
    with contextlib.suppress(NotImplementedError):  # not on Windows' default loop
        loop.add_signal_handler(signal.SIGINT, interrupts, signal.SIGINT)
        loop.add_signal_handler(signal.SIGTERM, interrupts, signal.SIGTERM)

    async with contextlib.AsyncExitStack() as stack:
        fake = None
        if sim_scenario is not None:
            from ardrone_autoland.sim.fake_drone import FakeDrone

            fake = await stack.enter_async_context(FakeDrone("127.0.0.1", scenario=sim_scenario))
            host = "127.0.0.1"
            ports = {
                "at_port": fake.at_port,
                "navdata_port": fake.navdata_port,
                "video_port": fake.video_port,
            }
            log.info("fake_drone_started", **ports)
        recorder = None
        if record_dir is not None:
            recorder = FlightRecorder(
                record_dir,
                video=config.recorder.video,
                draw_detection=config.recorder.draw_detection,
            )
            recorder.open(
                {
                    "config": to_jsonable(config),
                    "host": host,
                    "sim": sim_scenario is not None,
                    "scenario": to_jsonable(sim_scenario) if sim_scenario is not None else None,
                    "argv": sys.argv[1:],
                }
            )
            stack.callback(recorder.close)
        live = None
        if view is not None:
            from ardrone_autoland.view import start_live_view

            try:
                page = {"sim": sim_scenario is not None, "record_dir": str(record_dir or "")}
                live = await start_live_view(
                    config, view, on_command=interrupts.request, page_info=page
                )
            except OSError as exc:
                _echo_result(f"error: cannot serve the view on {view.host}:{view.port}: {exc}")
                return EXIT_CONFIG
            stack.push_async_callback(live.close)
            click.echo(f"view: {live.url}", err=True)
        client = Drone(
            host,
            at_port=ports["at_port"],
            navdata_port=ports["navdata_port"],
            video_port=ports["video_port"],
            navdata_timeout_s=config.mission.navdata_timeout_s,
        )
        try:
            drone = await client.__aenter__()
            stack.push_async_exit(_bounded_exit(client, DRONE_CLOSE_TIMEOUT_S))
        except asyncio.CancelledError:
            if interrupts.count == 0:
                raise
            # A signal while connecting: nothing was sent that flies.
            current = asyncio.current_task()
            if current is not None:
                current.uncancel()
            stopped = interrupts.interrupted_code
            _echo_result(f"interrupted before take-off ({interrupts.word}): the drone did not fly")
            if recorder is not None:
                recorder.write_summary(
                    {
                        "outcome": "interrupted",
                        "reason": f"{interrupts.word} while connecting",
                        "signal": interrupts.word,
                        "exit_code": stopped,
                    }
                )
            interrupts.exit_code = stopped
            return stopped
        except (ArdroneError, OSError) as exc:
            _echo_result(
                f"error: cannot reach the drone at {host}: {exc}. Is this computer on the "
                "drone's Wi-Fi (ardrone2_...), and does the drone answer ping?"
            )
            if recorder is not None:
                recorder.write_summary(
                    {"outcome": "no_connection", "reason": str(exc), "exit_code": EXIT_LINK_LOST}
                )
            interrupts.exit_code = EXIT_LINK_LOST
            return EXIT_LINK_LOST
        interrupts.drone = drone
        status: _StatusLine | _StatusLog = _StatusLine() if status_line else _StatusLog()
        sink: RecorderLike | None = recorder
        on_update: Callable[[MissionUpdate], object] = status
        if live is not None:
            sink, on_update = live.recorder(recorder), live.on_update(status)
        task = asyncio.create_task(run_landing(drone, config, recorder=sink, on_update=on_update))
        # The mission's updates start once airborne; until then show take-off from navdata.
        takeoff_status = asyncio.create_task(_watch_takeoff(drone, status))
        task.add_done_callback(lambda _: takeoff_status.cancel())
        interrupts.landing_task = task
        summary: dict[str, Any] = {"host": host, "sim": sim_scenario is not None}
        if recorder is not None:
            interrupts.on_forced_exit = lambda forced: recorder.write_summary(
                {
                    **summary,
                    "outcome": "interrupted",
                    "reason": f"{interrupts.word} three times: left at once",
                    "signal": interrupts.word,
                    "exit_code": forced,
                }
            )
        code: int
        try:
            result = await task
        except asyncio.CancelledError:
            status.clear()
            word = interrupts.word
            summary["signal"] = word
            landed = False
            if not interrupts.airborne and not drone.airborne:
                _echo_result(f"interrupted before take-off ({word}): the drone did not fly")
                summary.update(outcome="interrupted", reason=f"{word} before take-off")
                code = interrupts.interrupted_code
            elif not interrupts.emergency_sent:
                landed = await _land_interruptible(drone, interrupts, config, land_and_wait)
            if interrupts.emergency_sent:
                _echo_result(f"emergency: motors cut by a second {word}")
                summary.update(outcome="emergency", reason=f"second {word}")
                code = EXIT_EMERGENCY
            elif interrupts.airborne or drone.airborne:
                what = "landed" if landed else "land sent; landing not confirmed"
                _echo_result(f"interrupted: {what} ({word})")
                summary.update(outcome="interrupted", reason=word, landed=landed)
                code = interrupts.interrupted_code
        except LinkLostError as exc:
            status.clear()
            rebooted = isinstance(exc, DroneRebootedError)
            why = str(exc) if rebooted else _link_lost_reason(exc)
            _echo_result(
                f"{why}. The client stopped asking it to take off, so it stays on the "
                "ground; go and check on it."
                if rebooted
                else f"link lost: {why}. The drone's own watchdog hovers and then lands it "
                "when it stops hearing commands; go and check on it."
            )
            summary.update(outcome="drone_rebooted" if rebooted else "link_lost", reason=why)
            code = EXIT_LINK_LOST
        except ArdroneError as exc:
            status.clear()
            _echo_result(f"error: {exc} (land was sent)")
            summary.update(outcome="error", reason=str(exc))
            code = EXIT_NOT_ON_MARKER
        except Exception as exc:
            # A bug, not a flight condition: land was sent by run_landing; keep the
            # traceback with the flight for the bug report instead of on the screen.
            status.clear()
            where = ""
            if record_dir is not None:
                (record_dir / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
                where = f"; traceback in {record_dir / 'error.txt'}"
            _echo_result(f"error: unexpected {type(exc).__name__}: {exc} (land was sent){where}")
            summary.update(outcome="error", reason=repr(exc))
            code = EXIT_NOT_ON_MARKER
        else:
            status.clear()
            truth_distance = _truth_distance_m(fake)
            distance = truth_distance if truth_distance is not None else result.distance_m
            source = "simulator ground truth" if truth_distance is not None else "vision"
            on_marker = (
                result.landed
                and distance is not None
                and distance <= config.marker.marker_size_m / 2.0
            )
            if result.landed and distance is not None:
                _echo_result(
                    f"landed {distance * 100:.1f} cm from the marker centre in "
                    f"{result.duration_s:.1f} s ({source})"
                )
                if not on_marker:
                    _echo_result("not on the marker: more than half its size from the centre")
            elif result.landed:
                _echo_result(f"landed in {result.duration_s:.1f} s (distance unknown)")
            else:
                _echo_result(f"aborted: {result.reason}")
            latest = drone.navdata_latest
            if latest is not None and latest.state & DroneState.EMERGENCY and not result.airborne:
                _echo_result(
                    "the drone is in emergency (motors cut): once it is on the ground and "
                    f"safe, clear it with `{_reset_command(host, ports)}`"
                )
            elif result.landed:
                _echo_result("on the ground, out of emergency: ready for the next flight")
            if result.airborne:
                _echo_result("warning: the drone has not reported landed; go and check on it")
            summary.update(
                outcome="landed" if result.landed else "aborted",
                on_marker=on_marker,
                distance_m=distance,
                distance_source=source,
                result=to_jsonable(result),
            )
            code = EXIT_LANDED if on_marker else EXIT_NOT_ON_MARKER
        if fake is not None:
            truth = fake.truth
            summary["sim_truth"] = {
                "position_m": list(truth.position_m),
                "marker_position_m": list(truth.marker.position_m),
                "ctrl_state": truth.ctrl_state.name,
            }
        if live is not None:
            live.final = {**summary, "exit_code": code}
        if recorder is not None:
            try:
                recorder.write_summary({**summary, "exit_code": code})
                click.echo(f"recording: {record_dir}", err=True)
            except OSError as exc:  # a full disk must not hide how the flight ended
                log.warning("summary_not_written", error=str(exc))
        interrupts.exit_code = code
        return code


def _link_lost_reason(exc: LinkLostError) -> str:
    """The mission's words for the link loss, without what the message adds itself."""
    text = str(exc).removeprefix("link lost: ")
    return text.split("; the drone's watchdog", 1)[0]


def _bounded_exit(client: Drone, timeout_s: float) -> AsyncExit:
    """``client.__aexit__`` that gives up after ``timeout_s``.

    The Drone lands (if airborne) and closes its channels on exit. A channel task that
    swallowed its cancellation (Python 3.11's ``wait_for`` can, when the awaited call
    completes at the same moment) would otherwise keep the process alive forever after
    the drone is already down; asyncio.run cancels what is left.
    """

    async def exit_(
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        try:
            async with asyncio.timeout(timeout_s):
                await client.__aexit__(exc_type, exc, tb)
            return False  # the Drone's exit never swallows the exception
        except TimeoutError:
            log.warning("drone_close_timeout", timeout_s=timeout_s)
            return False

    return exit_


async def _land_interruptible(
    drone: Drone,
    interrupts: _Interrupts,
    config: LandingConfig,
    land_and_wait: Callable[[LandingDrone, float], Awaitable[bool]],
) -> bool:
    """Land after the first Ctrl-C; a second one cancels this wait (emergency was sent)."""
    current = asyncio.current_task()
    interrupts.landing_task = current
    try:
        return bool(await land_and_wait(drone, config.mission.land_timeout_s))
    except asyncio.CancelledError:
        if current is not None:
            current.uncancel()
        return False


def _truth_distance_m(fake: FakeDrone | None) -> float | None:
    """Horizontal distance of the drone from the marker centre, from the simulator."""
    if fake is None:
        return None
    truth = fake.truth
    position = truth.position_m
    marker = truth.marker.position_m
    return math.hypot(float(position[0]) - float(marker[0]), float(position[1]) - float(marker[1]))


def _echo_result(text: str) -> None:
    click.echo(text)


def _reset_command(host: str, ports: dict[str, int]) -> str:
    """The `autoland reset` line for this drone (ports only where not the drone's own)."""
    parts = ["autoland reset", f"--host {host}"]
    for name, default in (("at_port", 5556), ("navdata_port", 5554)):
        if ports.get(name, default) != default:
            parts.append(f"--{name.replace('_', '-')} {ports[name]}")
    return " ".join(parts)


class _StatusLog:
    """Off a terminal: one structlog ``status`` line per second."""

    def __init__(self) -> None:
        self.last_s = -math.inf
        self.updates = 0

    def __call__(self, update: MissionUpdate) -> None:
        self.updates += 1
        if update.t_s - self.last_s < 1.0:
            return
        self.last_s = update.t_s
        log.info("status", **_status_fields(update))

    def clear(self) -> None:
        pass

    def takeoff(self, t_s: float, altitude_m: float, battery_pct: float) -> None:
        if self.updates or t_s - self.last_s < 1.0:
            return
        self.last_s = t_s
        log.info(
            "status",
            t_s=round(t_s, 2),
            phase="takeoff",
            height_m=round(altitude_m, 3),
            battery_pct=battery_pct,
        )


class _StatusLine:
    """On a terminal: one line rewritten in place, at most 10 times a second."""

    def __init__(self) -> None:
        self.last_s = -math.inf
        self.phase = ""
        self.updates = 0

    def __call__(self, update: MissionUpdate) -> None:
        self.updates += 1
        if update.phase != self.phase:
            self.clear()
            click.echo(f"{update.t_s:6.1f} s  phase {update.phase}", err=True)
            self.phase = update.phase
        if update.t_s - self.last_s < 0.1:
            return
        self.last_s = update.t_s
        f = _status_fields(update)
        pos = update.position_m
        if pos:
            where = f"x {pos[0] * 100:+6.1f} y {pos[1] * 100:+6.1f} cm  h {pos[2]:4.2f} m"
        elif update.altitude_m is not None:  # preflight and take-off: the sonar height
            where = f"{'':25}h {update.altitude_m:4.2f} m"
        else:
            where = "position ?"
        dist = f"{f['distance_cm']:5.1f} cm" if f["distance_cm"] is not None else "   ? cm"
        battery = f"{f['battery_pct']:3.0f} %" if f["battery_pct"] is not None else "? %"
        video = "VIDEO STALLED" if update.video_stalled else f"{update.fps:4.1f} fps"
        text = (
            f"{update.t_s:6.1f} s {update.phase:<9} {where}  to marker {dist}  {video}  "
            f"battery {battery}  link {update.link_pct:3.0f} %"
        )
        STATUS_LINE.draw(text)

    def clear(self) -> None:
        STATUS_LINE.clear()

    def takeoff(self, t_s: float, altitude_m: float, battery_pct: float) -> None:
        """The take-off, before the mission's first update: time, height, battery."""
        if self.updates or t_s - self.last_s < 0.1:
            return
        self.last_s = t_s
        if self.phase != "takeoff":
            self.clear()
            click.echo(f"{t_s:6.1f} s  phase takeoff", err=True)
            self.phase = "takeoff"
        STATUS_LINE.draw(
            f"{t_s:6.1f} s {'TAKEOFF':<9} h {altitude_m:4.2f} m  battery {battery_pct:3.0f} %"
        )


async def _watch_takeoff(drone: Drone, status: _StatusLine | _StatusLog) -> None:
    """Feed `status.takeoff` from navdata until the mission sends its first update."""
    start_s: float | None = None  # the first flying packet: about when take-off was sent
    stream = drone.navdata()
    try:
        async for sample in stream:
            demo = sample.demo
            if status.updates:
                return
            if demo is not None and sample.state & DroneState.FLYING:
                start_s = sample.received_s if start_s is None else start_s
                status.takeoff(sample.received_s - start_s, demo.altitude_m, demo.battery_pct)
    except ArdroneError:
        return  # the mission reports a lost link itself
    finally:
        await stream.aclose()


def _status_fields(update: MissionUpdate) -> dict[str, Any]:
    pos = update.position_m
    return {
        "t_s": round(update.t_s, 2),
        "phase": update.phase,
        "x_m": round(pos[0], 3) if pos else None,
        "y_m": round(pos[1], 3) if pos else None,
        "height_m": round(pos[2], 3) if pos else None,
        "distance_cm": round(update.distance_m * 100, 1) if update.distance_m is not None else None,
        "fps": round(update.fps, 1),
        "battery_pct": update.battery_pct,
        "link_pct": round(update.link_pct),
        "video_stalled": update.video_stalled,
    }
