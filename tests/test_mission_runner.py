"""run_landing in-process against the fake drone, and the pure helpers it runs on."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from pathlib import Path
from typing import Any, cast

import pytest

from ardrone_autoland.config import LandingConfig, config_from_dict
from ardrone_autoland.control import LAND_COMMAND, Phase
from ardrone_autoland.control import pilot as pilot_mod
from ardrone_autoland.drone import Drone
from ardrone_autoland.estimation import NavReading
from ardrone_autoland.groundstation import FrameInfo, GroundStation, attitude_at
from ardrone_autoland.mission import (
    MissionUpdate,
    describe_abort,
    make_detector,
    preflight_problem,
    run_landing,
    select_observation,
)
from ardrone_autoland.recorder import FlightRecorder, read_flight, replay_flight
from ardrone_autoland.sim.fake_drone import FakeDrone, camera_pose, initial_state
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.video_out import VideoPipeline
from ardrone_autoland.vision import MarkerObservation


def _reading(t: float, **kw: Any) -> NavReading:
    base = dict(
        time_s=t,
        altitude_m=1.0,
        vx_m_s=0.0,
        vy_m_s=0.0,
        vz_m_s=0.0,
        theta_rad=0.0,
        phi_rad=0.0,
        psi_rad=0.0,
    )
    base.update(kw)
    return NavReading(**base)  # type: ignore[arg-type]


def _flying(config: LandingConfig | None = None, psi_rad: float = 0.0) -> GroundStation:
    """A core that took over a hovering drone at t = 100 s and started its pilot."""
    core = GroundStation(config or LandingConfig(), 100.0)
    core.on_navdata(_reading(100.0, ctrl_state=4, psi_rad=psi_rad), 100.0)
    core.on_camera_selected(100.0)
    for i in range(5):  # the video must flow before the pilot starts
        t_s = 100.01 + i / 30.0
        assert core.on_frame(FrameInfo(i, t_s, i * 33, 640, 360), t_s) is None
    core.on_navdata(_reading(100.2, ctrl_state=4, psi_rad=psi_rad), 100.2)
    assert core.flying
    return core


def test_capture_time_uses_the_fastest_frame_as_reference() -> None:
    config = config_from_dict({"mission": {"video_latency_s": 0.1}})
    core = GroundStation(config, 0.0)
    # Drone clock 5000 ms at our 10.0 s: the fastest delivery so far.
    assert core.capture_time_s(10.0, 5000) == pytest.approx(9.9)
    # 33 ms later on the drone, but it arrived 80 ms late: moved back by those 80 ms.
    assert core.capture_time_s(10.113, 5033) == pytest.approx(10.033 - 0.1)
    # A frame faster than any before becomes the new reference.
    assert core.capture_time_s(10.03, 5040) == pytest.approx(10.03 - 0.1)
    assert core.capture_time_s(10.2, 5100) == pytest.approx(10.03 + 0.06 - 0.1)


def test_attitude_for_detection_comes_from_the_reading_nearest_the_capture() -> None:
    assert attitude_at([], 1.0) is None
    history = [
        _reading(1.0, theta_rad=0.01, phi_rad=0.02),
        _reading(1.1, theta_rad=0.05, phi_rad=-0.03),
    ]
    # geometry: camera roll = -phi, pitch = theta.
    assert attitude_at(history, 1.02) == (-0.02, 0.01)
    assert attitude_at(history, 1.09) == (0.03, 0.05)


def test_preflight_refuses_emergency_and_low_battery() -> None:
    config = LandingConfig()
    assert preflight_problem(_reading(0.0, battery_pct=80.0), config) is None
    low = preflight_problem(_reading(0.0, battery_pct=12.0), config)
    assert low is not None and "battery 12 %" in low
    emergency = preflight_problem(_reading(0.0, emergency=True), config)
    assert emergency is not None and "emergency" in emergency


def test_abort_reasons_read_as_sentences() -> None:
    config = pilot_mod.PilotConfig()
    pilot = pilot_mod.initial_pilot(0.0, (0.0, 0.0, 1.0), config)
    controller = dataclasses.replace(pilot.controller, start_s=1.0, last_seen_s=4.0)
    pilot = dataclasses.replace(pilot, controller=controller, battery_pct=9.0)
    assert describe_abort("marker_lost", pilot, 9.0) == "marker lost for 5.0 s"
    assert describe_abort("battery_low", pilot, 9.0) == "battery low (9 %)"
    assert describe_abort("timeout", pilot, 61.0) == "timeout after 60.0 s"


# ------------------------------------------------------------- against the fake drone


async def _with_drone(scenario: Scenario, body: Any) -> Any:
    async with (
        FakeDrone("127.0.0.1", scenario=scenario) as fake,
        Drone(
            "127.0.0.1",
            at_port=fake.at_port,
            navdata_port=fake.navdata_port,
            video_port=fake.video_port,
        ) as drone,
    ):
        return await body(fake, drone)


async def test_refuses_to_take_off_below_the_battery_minimum() -> None:
    config = config_from_dict({"mission": {"min_battery_pct": 101.0}})

    async def body(fake: FakeDrone, drone: Drone) -> Any:
        result = await run_landing(drone, config)
        await asyncio.sleep(0.3)
        assert not fake.truth.flying
        return result

    result = await _with_drone(Scenario(), body)
    assert not result.landed and not result.airborne and not result.flew
    assert result.reason.startswith("refused: battery")
    assert result.marker_id is None


@pytest.mark.slow
async def test_a_swapped_in_controller_drives_the_landing(tmp_path: Path) -> None:
    """A user's controller wraps the pilot's tick; here it declares touchdown after 1 s."""
    calls: list[float] = []

    def my_controller(pilot: Any, now_s: float, config: Any) -> Any:
        command, pilot = pilot_mod.tick(pilot, now_s, config)
        calls.append(now_s)
        if now_s - calls[0] > 1.0:
            c = dataclasses.replace(pilot.controller, phase=Phase.TOUCHDOWN)
            return LAND_COMMAND, dataclasses.replace(pilot, controller=c)
        return command, pilot

    updates: list[MissionUpdate] = []
    recorder = FlightRecorder(tmp_path / "f", video=False).open({"config": {}})

    async def body(fake: FakeDrone, drone: Drone) -> Any:
        result = await run_landing(
            drone,
            LandingConfig(),
            controller=my_controller,
            recorder=recorder,
            on_update=updates.append,
        )
        assert not fake.truth.flying and fake.truth.position_m[2] < 0.05
        return result

    try:
        result = await _with_drone(Scenario(start_airborne=True), body)
    finally:
        recorder.close()
    assert result.landed and result.reason == "landed"
    # It flew, and navdata confirmed the landing: nothing is left in the air.
    assert result.flew and not result.airborne
    assert len(calls) >= 10 and result.ticks == len(calls)
    assert updates and updates[-1].phase == "TOUCHDOWN"
    assert result.navdata_samples > 10
    # The recording holds the pilot's inputs in order: the first tick that the swapped-in
    # controller changed is where the plain pilot's replay differs, and not before.
    flight = read_flight(tmp_path / "f")
    report = replay_flight(flight, LandingConfig())
    assert report.ticks == result.ticks
    assert len(report.differences) >= 1
    first_change = next(t for t in calls if t - calls[0] > 1.0)
    assert report.differences[0].t_s == pytest.approx(first_change)


@pytest.mark.slow
async def test_an_exception_in_the_controller_lands_then_propagates() -> None:
    def broken(pilot: Any, now_s: float, config: Any) -> Any:
        raise ZeroDivisionError("bug in a user's controller")

    async def body(fake: FakeDrone, drone: Drone) -> Any:
        with pytest.raises(ZeroDivisionError, match="user's controller"):
            await run_landing(drone, LandingConfig(), controller=broken)
        # land was sent before the error left run_landing: the fake comes down.
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 10.0
        while fake.truth.flying and loop.time() < deadline:
            await asyncio.sleep(0.1)
        assert not fake.truth.flying
        assert not math.isnan(fake.truth.position_m[2])

    await _with_drone(Scenario(start_airborne=True), body)


# ------------------------------------------------------- landing pad and marker choice

ABOVE: dict[str, Any] = dict(
    start_airborne=True, start_position_m=(0.0, 0.0, 1.0), start_yaw_rad=0.0
)


def _render(scenario: Scenario, position_m: tuple[float, float, float]) -> Any:
    rotation = camera_pose(initial_state(scenario), True)[1]
    return VideoPipeline(scenario).render(position_m, rotation, True)


def test_the_detector_with_the_configured_pad_gives_a_pose_at_0_22_m() -> None:
    """At 0.22 m the 13 cm marker does not fit the image: only the pad's ring gives a pose."""
    scenario = Scenario(**ABOVE, landing_pad=True)
    image = _render(scenario, (0.004, -0.003, 0.22))
    single = make_detector(config_from_dict({"marker": {"marker_id": 0}}))
    assert single.detect(image) == []
    detector = make_detector(config_from_dict({"marker": {"marker_id": 0, "pad": "ring"}}))
    assert detector.pad == scenario.pad()
    (obs,) = detector.detect(image)
    assert obs.marker_id == 0 and 0 not in obs.marker_ids and len(obs.marker_ids) >= 2
    assert obs.camera_position_m == pytest.approx((0.004, -0.003, 0.22), abs=0.005)


# A view with the landing marker (id 0) and a decoy (id 7) both in the picture.
DECOY = Scenario(
    start_airborne=True,
    start_position_m=(0.1, 0.0, 1.0),
    start_yaw_rad=0.4,
    second_marker_id=7,
    second_marker_position_m=(0.3, 0.0),
    second_marker_yaw_rad=0.6,
)


def _decoy_observations() -> list[Any]:
    image = _render(DECOY, DECOY.start_position())
    observations = make_detector(LandingConfig()).detect(image, attitude_rad=(0.0, 0.0))
    assert sorted(o.marker_id for o in observations) == [0, 7]
    return observations


def test_without_a_marker_id_the_marker_where_the_estimate_expects_it_is_chosen() -> None:
    observations = _decoy_observations()
    # From the drone (yaw 0.4), marker 0 is 4 cm ahead and 9 cm left, the decoy 8 cm
    # behind and 18 cm right: the same image gives whichever the estimate points at.
    near_0 = cast(
        MarkerObservation,
        select_observation(observations, marker_id=None, expected_fr_m=(0.0, -0.05)),
    )
    near_7 = cast(
        MarkerObservation,
        select_observation(observations, marker_id=None, expected_fr_m=(-0.1, 0.2)),
    )
    assert near_0.marker_id == 0 and near_7.marker_id == 7
    assert near_0.camera_position_m == pytest.approx((0.1, 0.0, 1.0), abs=0.01)
    # A configured (or locked) id wins over any estimate; an absent one gives nothing.
    locked = select_observation(observations, marker_id=7, expected_fr_m=(0.0, 0.0))
    assert cast(MarkerObservation, locked).marker_id == 7
    assert select_observation(observations, marker_id=3, expected_fr_m=None) is None
    assert select_observation([], marker_id=None, expected_fr_m=None) is None


def test_the_core_locks_onto_the_first_marker_it_fuses() -> None:
    observations = _decoy_observations()
    # The user's hint: the marker is right below the take-off point.
    core = _flying(config_from_dict({"mission": {"target_m": [0.0, 0.0]}}), psi_rad=0.4)
    assert core.marker_id is None
    assert cast(MarkerObservation, core._choose(observations, 101.0)).marker_id == 0
    assert core.marker_id == 0
    # The decoy alone (the landing marker out of view) is not steered on.
    assert core._choose([o for o in observations if o.marker_id == 7], 101.1) is None
    # A configured id is used from the start.
    core7 = _flying(config_from_dict({"marker": {"marker_id": 7}}))
    assert core7.marker_id == 7
    assert cast(MarkerObservation, core7._choose(observations, 101.0)).marker_id == 7


@pytest.mark.slow
async def test_without_a_marker_id_it_lands_on_the_marker_not_the_decoy() -> None:
    async def body(fake: FakeDrone, drone: Drone) -> Any:
        result = await run_landing(drone, LandingConfig())
        x, y, _ = fake.truth.position_m
        return result, math.hypot(x, y)

    result, distance_m = await _with_drone(DECOY, body)
    assert result.landed, result.reason
    assert result.marker_id == 0
    assert distance_m < 0.065  # on the 13 cm landing marker, 30 cm from the decoy


@pytest.mark.slow
async def test_airborne_stays_true_when_the_landing_is_not_confirmed() -> None:
    """The pilot declares touchdown at once, but with no time to wait for navdata to say
    landed, the result must not claim the drone is down."""

    def touchdown(pilot: Any, now_s: float, config: Any) -> Any:
        _, pilot = pilot_mod.tick(pilot, now_s, config)
        c = dataclasses.replace(pilot.controller, phase=Phase.TOUCHDOWN)
        return LAND_COMMAND, dataclasses.replace(pilot, controller=c)

    config = config_from_dict({"mission": {"land_timeout_s": 0.0}})

    async def body(fake: FakeDrone, drone: Drone) -> Any:
        return await run_landing(drone, config, controller=touchdown)

    result = await _with_drone(Scenario(start_airborne=True), body)
    assert result.flew and result.airborne
    assert not result.landed and "did not report landed" in result.reason


def test_an_ambiguous_fix_is_recorded_but_never_fused() -> None:
    """Two planar poses fit equally well (no prior): the core steers on neither."""
    observations = _decoy_observations()
    marker = next(o for o in observations if o.marker_id == 0)
    ambiguous = dataclasses.replace(marker, ambiguous=True)
    core = _flying(config_from_dict({"mission": {"target_m": [0.0, 0.0]}}), psi_rad=0.4)
    frame = FrameInfo(9, 101.0, 1000, 640, 360)
    request = core.on_frame(frame, 101.0)
    assert request is not None
    before = core.pilot
    assert core.on_detections(request, [ambiguous], 101.03) is ambiguous  # recorded as seen
    assert core.pilot is not None and before is not None
    assert core.pilot.frames_with_marker == before.frames_with_marker  # but not fused
    assert core.ambiguous_skipped == 1
    events = [r.fields.get("event") for r in core.take_records() if r.kind == "event"]
    assert "ambiguous_fix_skipped" in events
    # The same pose without the flag is fused.
    request = core.on_frame(FrameInfo(10, 101.04, 1033, 640, 360), 101.04)
    assert request is not None
    core.on_detections(request, [marker], 101.07)
    assert core.pilot.frames_with_marker == before.frames_with_marker + 1
