"""Every fault knob of the Scenario changes what it claims, and the click options build it."""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import statistics

import click
import numpy as np
import pytest
from click.testing import CliRunner

from ardrone_autoland.errors import NavdataError
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.navdata import Time, parse_navdata
from ardrone_autoland.sim import dynamics, sensors
from ardrone_autoland.sim.dynamics import DynamicsParams, SimState
from ardrone_autoland.sim.fake_drone import FakeDrone, camera_pose, initial_state
from ardrone_autoland.sim.options import scenario_options
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.sensors import SensorParams, SensorState
from ardrone_autoland.vision.camera import CameraModel

FULL = (at.Config("general:navdata_demo", "FALSE"), at.Ctrl(5, 0))


async def _collect(scenario: Scenario, raw_client: type, duration_s: float = 1.0) -> tuple:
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
    # A held packet goes out after the next one: each reorder makes one backward step.
    assert backwards / built == pytest.approx(0.3 * 0.7, abs=0.08)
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
    assert statistics.median(late) - statistics.median(base) == pytest.approx(0.15, abs=0.02)
    assert statistics.pstdev(base) < 0.01
    # Uniform 0..0.1 s: std 0.029 s.
    assert statistics.pstdev(jittery) == pytest.approx(0.1 / 12**0.5, abs=0.01)


async def test_same_seed_same_loss_pattern(raw_client: type) -> None:
    def seqs(received: list) -> set[int]:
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
