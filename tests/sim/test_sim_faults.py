"""Every fault knob of the Scenario changes what it claims, and the click options build it."""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import statistics
import time
from collections.abc import Callable
from typing import Any

import click
import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ardrone_autoland.cli.options import scenario_options
from ardrone_autoland.errors import NavdataError
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.navdata import Time, parse_navdata
from ardrone_autoland.protocol.pave import PaveFrame, PaveFramer
from ardrone_autoland.sim import dynamics, sensors
from ardrone_autoland.sim.dynamics import DynamicsParams, SimState
from ardrone_autoland.sim.fake_drone import FakeDrone, camera_pose, initial_state, markers_of
from ardrone_autoland.sim.render import NO_EFFECTS
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.sensors import SensorParams, SensorState
from ardrone_autoland.sim.video_out import VideoPipeline
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.markers import MarkerDetector, MarkerObservation

FULL = (at.Config("general:navdata_demo", "FALSE"), at.Ctrl(5, 0))


async def _collect(
    scenario: Scenario, raw_client: type, duration_s: float = 0.7
) -> tuple[list[tuple[float, bytes]], int, FakeDrone]:
    """Full-rate navdata for ``duration_s``: (received datagrams, packets built)."""
    async with FakeDrone(scenario=scenario) as drone, raw_client(drone) as client:
        client.subscribe()
        client.send(*FULL)
        await client.keep_alive(0.1)
        client.clear()
        built0 = drone.stats.navdata_built
        await client.keep_alive(duration_s)
        built = drone.stats.navdata_built - built0
        await asyncio.sleep(scenario.navdata_latency_s + scenario.navdata_jitter_s + 0.02)
        return list(client.received), built, drone


# --- navdata faults on the wire ----------------------------------------------------------


async def test_navdata_loss_drops_that_fraction(raw_client: type) -> None:
    received, built, _ = await _collect(Scenario(navdata_loss=0.3, seed=1), raw_client)
    assert built > 100
    ratio = len(received) / built
    assert ratio == pytest.approx(0.7, abs=0.08), (len(received), built)
    seqs = [parse_navdata(d).sequence for _, d in received]
    assert seqs == sorted(seqs)  # lost, not reordered
    gaps = sum(b - a - 1 for a, b in itertools.pairwise(seqs))
    assert gaps > 0.2 * built


async def test_navdata_without_faults_arrives_complete(raw_client: type) -> None:
    received, built, _ = await _collect(Scenario(seed=1), raw_client)
    assert len(received) >= built - 1  # the last one may be in flight
    seqs = [parse_navdata(d).sequence for _, d in received]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))


async def test_navdata_duplication(raw_client: type) -> None:
    received, built, _ = await _collect(Scenario(navdata_duplication=0.4, seed=2), raw_client)
    seqs = [parse_navdata(d).sequence for _, d in received]
    duplicates = len(seqs) - len(set(seqs))
    assert duplicates / built == pytest.approx(0.4, abs=0.1)


async def test_navdata_reordering(raw_client: type) -> None:
    received, built, _ = await _collect(Scenario(navdata_reorder=0.3, seed=3), raw_client)
    seqs = [parse_navdata(d).sequence for _, d in received]
    backwards = sum(b < a for a, b in itertools.pairwise(seqs))
    # A held packet goes out after the next one (which cannot itself be held): each
    # reorder takes two packets and makes one backward step, so p / (1 + p) of them.
    assert backwards / built == pytest.approx(0.3 / 1.3, abs=0.08)
    assert len(set(seqs)) >= built - 2  # nothing lost


async def test_navdata_corruption_breaks_that_fraction(raw_client: type) -> None:
    received, _built, _ = await _collect(Scenario(navdata_corruption=0.25, seed=4), raw_client)
    bad = 0
    for _, datagram in received:
        try:
            parse_navdata(datagram)
        except NavdataError:
            bad += 1
    assert bad / len(received) == pytest.approx(0.25, abs=0.08)


async def test_navdata_latency_and_jitter(raw_client: type) -> None:
    async def offsets(scenario: Scenario) -> list[float]:
        async with FakeDrone(scenario=scenario) as drone, raw_client(drone) as client:
            client.subscribe()
            client.send(*FULL)
            await client.keep_alive(0.6)
            t0 = drone._t0
            out = []
            for received_s, datagram in client.received:
                t = parse_navdata(datagram).option(Time)
                if t is not None:
                    out.append(received_s - t0 - t.time_s)
            return out

    base = await offsets(Scenario())
    late = await offsets(Scenario(navdata_latency_s=0.15))
    jittery = await offsets(Scenario(navdata_jitter_s=0.1))
    # Minima and spreads rather than single values: the shared machine adds its own
    # scheduling delays of a few ms to every packet.
    assert min(late) - min(base) == pytest.approx(0.15, abs=0.02)
    assert statistics.pstdev(base) < 0.015
    # Uniform 0..0.1 s: std 0.029 s, spread about 0.1 s.
    assert statistics.pstdev(jittery) == pytest.approx(0.1 / 12**0.5, abs=0.012)
    spread = np.percentile(jittery, 95) - np.percentile(jittery, 5)
    assert spread == pytest.approx(0.09, abs=0.025)


async def test_same_seed_same_loss_pattern(raw_client: type) -> None:
    def seqs(received: list[tuple[float, bytes]]) -> set[int]:
        return {parse_navdata(d).sequence for _, d in received}

    runs = [
        seqs((await _collect(Scenario(navdata_loss=0.3, seed=seed), raw_client, 0.5))[0])
        for seed in (7, 7, 8)
    ]
    # Packets are numbered from 1 in every run: compare the window all runs observed.
    lo = max(min(r) for r in runs)
    hi = min(max(r) for r in runs)
    assert hi - lo > 50
    window = set(range(lo, hi + 1))
    a, b, c = (window - r for r in runs)
    assert a == b
    assert a != c


# --- AT faults ---------------------------------------------------------------------------


async def test_at_latency_delays_the_ack(raw_client: type) -> None:
    async def ack_delay(scenario: Scenario) -> float:
        async with FakeDrone(scenario=scenario) as drone, raw_client(drone) as client:
            loop = asyncio.get_running_loop()
            start = loop.time()
            client.send(at.Config("general:navdata_demo", "TRUE"))
            while not drone.commands.ack:
                await asyncio.sleep(0.002)
            return loop.time() - start

    assert await ack_delay(Scenario()) < 0.05
    assert await ack_delay(Scenario(at_latency_s=0.2)) == pytest.approx(0.2, abs=0.04)


async def test_at_loss(raw_client: type) -> None:
    async with FakeDrone(scenario=Scenario(at_loss=0.5, seed=5)) as drone:
        async with raw_client(drone) as client:
            await client.keep_alive(0.6)
        await asyncio.sleep(0.02)
        stats = drone.stats
        assert stats.at_datagrams > 10
        assert stats.at_lost / stats.at_datagrams == pytest.approx(0.5, abs=0.2)
        assert drone.commands.stats.received == stats.at_datagrams - stats.at_lost


# --- physics and sensor knobs (no sockets: the pure models the server steps) -------------


def _fly(scenario: Scenario, seconds: float) -> SimState:
    state = initial_state(scenario)
    rng = scenario.rng("dynamics")
    hover = dynamics.ActuatorCommand(progressive=False, fly=True)
    for _ in range(int(seconds * scenario.physics_rate_hz)):
        state = dynamics.step(state, hover, 1.0 / scenario.physics_rate_hz, scenario.dynamics, rng)
    return state


def test_wind_pushes_a_hovering_drone_downwind() -> None:
    calm = Scenario(start_airborne=True, start_position_m=(0.0, 0.0, 1.0))
    windy = dataclasses.replace(calm, dynamics=DynamicsParams(wind_m_s=(1.5, 0.0)))
    x_calm = _fly(calm, 1.0).position_m[0]
    x_windy = _fly(windy, 1.0).position_m[0]
    assert x_windy - x_calm > 0.1


def test_gusts_add_randomness() -> None:
    calm = Scenario(start_airborne=True, start_position_m=(0.0, 0.0, 1.0))
    gusty = dataclasses.replace(calm, dynamics=DynamicsParams(gust_std_m_s=1.0))
    spread_calm = np.hypot(*_fly(calm, 2.0).position_m[:2])
    spread_gusty = np.hypot(*_fly(gusty, 2.0).position_m[:2])
    assert spread_gusty > spread_calm + 0.05


def _readings(params: SensorParams, n: int = 400) -> np.ndarray:
    state = SimState.hovering((0.0, 0.0, 1.0))
    rng = np.random.default_rng(0)
    s_state = SensorState()
    alts = []
    for i in range(n):
        state = dataclasses.replace(state, time_s=i * 0.005)
        reading, s_state = sensors.measure(state, s_state, params, rng)
        alts.append((reading.altitude_m, reading.vx_m_s))
    return np.array(alts)


def test_sensor_noise_and_bias_knobs() -> None:
    quiet = _readings(SensorParams(sonar_noise_m=0.001, flow_noise_m_s=0.001, flow_bias_std_m_s=0))
    noisy = _readings(SensorParams(sonar_noise_m=0.05, flow_noise_m_s=0.001, flow_bias_std_m_s=0))
    assert quiet[:, 0].std() < 0.002
    assert noisy[:, 0].std() == pytest.approx(0.05, rel=0.2)
    biased = _readings(
        SensorParams(
            flow_noise_m_s=0.0,
            flow_bias_std_m_s=0.05,
            flow_bias_time_constant_s=0.2,
            flow_bias_max_m_s=1.0,
        )
    )
    assert np.abs(biased[:, 1]).max() > 0.03  # a hovering drone's flow reads non-zero


def test_marker_out_of_view_at_start() -> None:
    camera = CameraModel.ardrone2_bottom()
    for in_view in (True, False):
        sc = Scenario(marker_in_view=in_view, start_airborne=True, start_altitude_m=1.0)
        position, r_world_cam = camera_pose(initial_state(sc), bottom=True)
        # The marker centre (world origin) in camera coordinates, then pixels.
        p_cam = r_world_cam.T @ (np.zeros(3) - np.asarray(position))
        u, v = (camera.matrix @ (p_cam / p_cam[2]))[:2]
        visible = 0 <= u < camera.width_px and 0 <= v < camera.height_px and p_cam[2] > 0
        assert bool(visible) is in_view


def test_bad_probabilities_are_rejected() -> None:
    with pytest.raises(ValueError, match="navdata_loss"):
        Scenario(navdata_loss=1.5)


# --- click options -----------------------------------------------------------------------


@click.command()
@scenario_options
def _echo(scenario: Scenario) -> None:
    click.echo(repr(scenario))
    _echo.last = scenario  # type: ignore[attr-defined]


def test_options_default_to_the_scenario_defaults() -> None:
    result = CliRunner().invoke(_echo, [])
    assert result.exit_code == 0, result.output
    assert _echo.last == Scenario()  # type: ignore[attr-defined]


def test_options_set_every_kind_of_knob() -> None:
    args = [
        "--seed", "42",
        "--navdata-loss", "0.3",
        "--start-airborne",
        "--start-position-m", "0.5", "-0.5", "1.2",
        "--second-marker-id", "7",
        "--dynamics-wind-m-s", "1.0", "0.0",
        "--dynamics-command-latency-s", "0.2",
        "--sensors-sonar-noise-m", "0.03",
        "--effects-noise-std", "5",
        "--marker-dictionary", "DICT_4X4_50",
    ]  # fmt: skip
    result = CliRunner().invoke(_echo, args)
    assert result.exit_code == 0, result.output
    sc: Scenario = _echo.last  # type: ignore[attr-defined]
    assert sc.seed == 42 and sc.navdata_loss == 0.3 and sc.start_airborne
    assert sc.start_position_m == (0.5, -0.5, 1.2)
    assert sc.second_marker_id == 7
    assert sc.dynamics.wind_m_s == (1.0, 0.0)
    assert sc.dynamics.command_latency_s == 0.2
    assert sc.sensors.sonar_noise_m == 0.03
    assert sc.effects.noise_std == 5.0
    assert sc.marker_dictionary == "DICT_4X4_50"
    assert sc.dynamics.drag_per_s == DynamicsParams().drag_per_s  # untouched


def test_optional_knob_takes_none_and_bad_values_fail() -> None:
    result = CliRunner().invoke(_echo, ["--second-marker-id", "none"])
    assert result.exit_code == 0
    assert _echo.last.second_marker_id is None  # type: ignore[attr-defined]
    result = CliRunner().invoke(_echo, ["--navdata-loss", "2"])
    assert result.exit_code != 0


# --- video faults ------------------------------------------------------------------------

ABOVE: dict[str, Any] = dict(
    start_airborne=True, start_position_m=(0.0, 0.0, 1.0), start_yaw_rad=0.0
)


# A drone hovering perfectly still over the marker with no image noise: every run renders
# the same pictures, so x264 produces the same bytes and runs can be compared byte by byte.
STILL = Scenario(
    **ABOVE,
    effects=NO_EFFECTS,
    dynamics=DynamicsParams(hover_drift_std_m_s=0.0, trim_error_std_rad=0.0),
)


@dataclasses.dataclass
class _Video:
    frames: list[PaveFrame]
    arrival_s: list[float]  # the drone's clock at each frame's arrival
    stalled: list[int]  # the drone's count of stalled frame periods at each arrival
    live: int  # frames that arrived while the drone ran (the rest: read after it closed)
    eof_s: float | None  # when the server closed the connection, same clock
    resyncs: int
    drone: FakeDrone


# Runs wait for frames, never count them in a time window: at load 8 on 2 cores the fake
# drone renders 5-8 frames a second instead of 30, so the timeout is generous.
VIDEO_TIMEOUT_S = 120.0


async def _video(
    scenario: Scenario, until: Callable[[_Video], bool], timeout_s: float = VIDEO_TIMEOUT_S
) -> _Video:
    """Read the fake drone's video until ``until(video)`` holds or the server hangs up.

    Then the drone is closed and what it had written is read to the end, so its counters
    and the frames received describe the same stream (nothing left in flight)."""
    drone = FakeDrone(scenario=scenario)
    v = _Video([], [], [], 0, None, 0, drone)
    framer = PaveFramer()

    def take(data: bytes) -> None:
        new = framer.feed(data)
        v.frames.extend(new)
        v.arrival_s.extend([drone.now_s()] * len(new))
        v.stalled.extend([drone.stats.video_frames_stalled] * len(new))
        v.resyncs = framer.resyncs

    async with drone:
        reader, writer = await asyncio.open_connection("127.0.0.1", drone.video_port)
        try:
            async with asyncio.timeout(timeout_s):
                while not until(v):
                    data = await reader.read(65536)
                    if not data:
                        v.eof_s = drone.now_s()
                        break
                    take(data)
        except TimeoutError:
            writer.close()
            pytest.fail(f"{len(v.frames)} frames in {timeout_s:g} s: {drone.stats}")
        v.live = len(v.frames)
    try:
        async with asyncio.timeout(10.0):
            while data := await reader.read(65536):
                take(data)
    finally:
        writer.close()
    return v


def _frames(n: int) -> Callable[[_Video], bool]:
    return lambda v: len(v.frames) >= n


@pytest.fixture
def encoded_s(monkeypatch: pytest.MonkeyPatch) -> dict[int, float]:
    """When each frame left the fake drone's encoder, by its PaVE timestamp (loop clock).

    The latency knobs act after that: measured from there, the machine's render + encode
    time (tens of ms idle, over 100 ms at load 8) is not part of the delay measured."""
    times: dict[int, float] = {}
    frame = VideoPipeline.frame

    def timed(self: VideoPipeline, *args: Any, **kwargs: Any) -> bytes:
        data = frame(self, *args, **kwargs)
        times[int(args[3])] = time.monotonic()  # zerolatency x264: this call's frame
        return data

    monkeypatch.setattr(VideoPipeline, "frame", timed)
    return times


async def test_video_latency_delays_the_frames(encoded_s: dict[int, float]) -> None:
    def delays(v: _Video) -> list[float]:
        # From the encoder to the client; asyncio's clock is time.monotonic.
        t0 = v.drone._t0
        return [
            t + t0 - encoded_s[f.timestamp_ms]
            for f, t in zip(v.frames[: v.live], v.arrival_s[: v.live], strict=True)
        ]

    base = delays(await _video(Scenario(**ABOVE), _frames(15)))
    late = delays(await _video(Scenario(**ABOVE, video_latency_s=0.3), _frames(15)))
    # Every frame waits at least the latency; the fastest of each run differ by it.
    assert min(late) >= 0.3
    assert min(late) - min(base) == pytest.approx(0.3, abs=0.03)
    jittery = delays(await _video(Scenario(**ABOVE, video_jitter_s=0.3, seed=3), _frames(30)))

    def spread(xs: list[float]) -> float:
        return float(np.percentile(xs, 90) - np.percentile(xs, 10))

    # Uniform 0..0.3 s, kept in order: the 10-90 % spread grows by about 0.2 s.
    assert spread(jittery) > spread(base) + 0.1


def _stalled_between_frames(v: _Video) -> bool:
    return any(b > a for a, b in itertools.pairwise(v.stalled))


async def test_video_stalls_leave_gaps() -> None:
    scenario = Scenario(**ABOVE, video_stall_rate_hz=3.0, seed=1)
    # Until a frame arrived after a stall, and a few more.
    v = await _video(scenario, lambda v: _stalled_between_frames(v) and v.stalled[-1] > 5)
    assert v.drone.stats.video_frames_stalled > 5
    # A 0.5 s stall: no frame was rendered for that long (the server's PaVE timestamps,
    # whole ms) and none arrived.
    rendered_ms = np.diff([f.timestamp_ms for f in v.frames])
    assert rendered_ms.max() >= 1000.0 * scenario.video_stall_s - 2
    assert np.diff(v.arrival_s[: v.live]).max() > 0.4
    nums = [f.frame_number for f in v.frames]
    assert nums == list(range(nums[0], nums[0] + len(nums)))  # stalled, not dropped mid-way


async def test_video_disconnects_close_the_connection() -> None:
    v = await _video(Scenario(**ABOVE, video_disconnect_rate_hz=4.0), lambda v: False)
    assert v.drone.stats.video_disconnects == 1
    assert v.eof_s is not None  # the server hung up; we did not
    assert not v.drone.video_connected
    # Within a few frame periods (4 Hz of 30), and every frame sent arrived before the end.
    assert len(v.frames) == v.drone.stats.video_frames_sent < 60


def _still_reference(n: int) -> dict[int, bytes]:
    """The H.264 payload of each frame number of STILL's stream, made without sockets."""
    pipeline = VideoPipeline(STILL)
    position_m, r = camera_pose(initial_state(STILL), False)  # no client: front camera
    data = b"".join(pipeline.frame(position_m, r, False, 33 * i) for i in range(n))
    return {f.frame_number: f.payload for f in PaveFramer().feed(data)}


async def test_video_corruption_damages_that_fraction_of_frames() -> None:
    # Compared by frame number with a reference built offline: x264's later P frames
    # differ from the earlier ones of the same picture, so two runs cannot be compared as
    # sets. Each run stops after a number of frames, and the frames in flight are read
    # after the drone closed, so every frame counted as sent was received or lost.
    clean = await _video(STILL, _frames(20))
    corrupt = await _video(
        dataclasses.replace(STILL, video_corruption=0.5, seed=2),
        lambda v: v.drone.stats.video_frames_sent >= 30,
    )
    built = corrupt.drone.stats.video_frames_sent
    reference = _still_reference(max(built, clean.drone.stats.video_frames_sent) + 1)
    assert len(clean.frames) == clean.drone.stats.video_frames_sent >= 20
    # Byte-identical to the socketless render: nothing random in a clean, still run.
    assert all(reference.get(f.frame_number) == f.payload for f in clean.frames)
    damaged = sum(reference.get(f.frame_number) != f.payload for f in corrupt.frames)
    damaged += corrupt.resyncs
    assert corrupt.drone.stats.video_bytes_corrupted > 0
    assert damaged / built == pytest.approx(0.5, abs=0.2)
    # A flip in a header's payload_size can spoil the next frame too, until resync.
    assert damaged >= corrupt.drone.stats.video_bytes_corrupted


# --- scene knobs (rendering, no sockets) -------------------------------------------------


def _ids_seen(scenario: Scenario, position_m: tuple[float, float, float]) -> set[int]:
    pipeline = VideoPipeline(scenario)
    image = pipeline.render(position_m, camera_pose(initial_state(scenario), True)[1], True)
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    )
    _, ids, _ = detector.detectMarkers(image)
    return set() if ids is None else {int(i) for i in ids.ravel()}


def test_marker_occlusion_hides_the_marker() -> None:
    clear = Scenario(**ABOVE)
    assert _ids_seen(clear, (0.0, 0.0, 1.0)) == {0}
    covered = Scenario(**ABOVE, marker_occlusion=0.4)
    assert _ids_seen(covered, (0.0, 0.0, 1.0)) == set()


def test_second_marker_is_in_the_scene() -> None:
    sc = Scenario(**ABOVE, second_marker_id=7, second_marker_position_m=(0.25, 0.1))
    assert _ids_seen(sc, (0.1, 0.05, 1.0)) == {0, 7}
    assert len(markers_of(sc)) == 2 and markers_of(sc)[1].position_m == (0.25, 0.1, 0.0)


def test_marker_id_and_size_knobs() -> None:
    sc = Scenario(**ABOVE, marker_id=23, marker_size_m=0.2)
    assert _ids_seen(sc, (0.0, 0.0, 1.0)) == {23}
    assert markers_of(sc)[0].size_m == 0.2


def test_landing_pad_knob_renders_the_vision_pad_where_the_truth_puts_it() -> None:
    sc = Scenario(**ABOVE, landing_pad=True)
    pad = sc.pad()
    assert pad is not None and pad.main.marker_id == sc.marker_id
    # Truth and picture come from one scene: the main marker first, then the 16 small ones.
    truth = markers_of(sc)
    assert [m.marker_id for m in truth] == list(pad.ids)
    for m, p in zip(truth, pad.markers, strict=True):
        assert m.position_m[:2] == pytest.approx(p.center_xy_m) and m.size_m == p.size_m
    # The project's own pad detector (OpenCV's default minMarkerDistanceRate drops id 0's
    # large inner black quad, see vision.markers).
    detector = MarkerDetector(CameraModel.ardrone2_bottom(), pad=pad)
    pipeline = VideoPipeline(sc)
    r = camera_pose(initial_state(sc), True)[1]

    def seen(z: float) -> tuple[set[int], list[MarkerObservation]]:
        image = pipeline.render((0.004, -0.003, z), r, True)
        return {i for i, _ in detector.detect_corners(image)}, detector.detect(image)

    assert seen(0.6)[0] == set(pad.ids)
    assert _ids_seen(Scenario(**ABOVE), (0.0, 0.0, 0.8)) == {0}  # off by default
    # Below 0.25 m the 13 cm marker no longer fits the image; the ring still gives the
    # pose, within a few mm of the truth.
    for z in (0.22, 0.5):
        ids, observations = seen(z)
        assert (0 in ids) == (z > 0.25)
        (obs,) = observations
        assert obs.camera_position_m == pytest.approx((0.004, -0.003, z), abs=0.005)


def test_landing_pad_ids_must_fit_and_stay_distinct() -> None:
    with pytest.raises(ValueError, match="do not fit"):
        Scenario(landing_pad=True, marker_dictionary="4X4_50")
    with pytest.raises(ValueError, match="also a small pad marker"):
        Scenario(landing_pad=True, marker_id=105)
    with pytest.raises(ValueError, match="on the pad"):
        Scenario(landing_pad=True, second_marker_id=100)
    assert Scenario(landing_pad=True, marker_dictionary="4X4_50", pad_first_small_id=20).pad()


def test_landing_pad_option_on_the_command_line() -> None:
    @click.command()
    @scenario_options
    def cmd(scenario: Scenario) -> None:
        pad = scenario.pad()
        click.echo(f"{scenario.landing_pad} {None if pad is None else len(pad.markers)}")

    assert CliRunner().invoke(cmd, []).output.strip() == "False None"
    out = CliRunner().invoke(cmd, ["--landing-pad", "--pad-first-small-id", "200"])
    assert out.output.strip() == "True 17"
