"""The fake drone's firmware rules (sans-IO) and its behaviour on real loopback sockets."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections.abc import AsyncIterator
from typing import Any

import cv2
import pytest

from ardrone_autoland.drone import Drone
from ardrone_autoland.h264 import H264Decoder
from ardrone_autoland.images import Image
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.navdata import CtrlState, Demo, DroneState, Time
from ardrone_autoland.protocol.pave import PaveFrame, PaveFramer
from ardrone_autoland.sim import video_out
from ardrone_autoland.sim.commands import CommandState
from ardrone_autoland.sim.dynamics import DynamicsParams
from ardrone_autoland.sim.fake_drone import FakeDrone, camera_pose, initial_state
from ardrone_autoland.sim.render import Renderer
from ardrone_autoland.sim.scenario import Scenario

# Faster take-off and landing than the 2.0's, so server tests stay short; the dynamics
# themselves are tested in test_sim_dynamics.py.
QUICK = DynamicsParams(takeoff_vz_m_s=1.5, landing_vz_m_s=1.5, takeoff_spinup_s=0.1)


# --- CommandState: the firmware's AT rules, no sockets --------------------------------


def test_sequence_not_above_last_is_ignored_and_seq_1_resets() -> None:
    cs = CommandState()
    cs.receive([(5, at.TAKEOFF)], 0.0)
    assert cs.motion(0.0).fly
    accepted = cs.receive([(5, at.LAND), (3, at.LAND)], 0.01)
    assert accepted == []
    assert cs.motion(0.01).fly
    assert cs.stats.ignored_sequence == 2
    cs.receive([(1, at.LAND)], 0.02)  # a restarted client counts from 1 again
    assert not cs.motion(0.02).fly
    cs.receive([(2, at.TAKEOFF)], 0.03)
    assert cs.motion(0.03).fly


def test_ref_without_base_bits_still_works() -> None:
    cs = CommandState()
    cs.receive_datagram(b"AT*REF=1,512\r", 0.0)  # bit 9 only, as several clients send
    assert cs.motion(0.0).fly
    cs.receive_datagram(b"AT*REF=2,256\r", 0.01)  # bit 8 only: emergency
    assert cs.motion(0.01).emergency


def test_unknown_or_truncated_commands_do_not_spoil_the_datagram() -> None:
    cs = CommandState()
    accepted = cs.receive_datagram(
        b"AT*REF=1,290718208\rAT*ZAP=2,1\rAT*PCMD=3,1,0,0,0,0\rAT*REF=4,29071", 0.0
    )
    assert accepted == [at.TAKEOFF, at.Pcmd()]
    assert cs.stats.malformed == 2
    assert cs.motion(0.0).fly and cs.motion(0.0).progressive


def test_emergency_bit_toggles_on_each_rising_edge() -> None:
    cs = CommandState()
    cs.receive([(1, at.EMERGENCY), (2, at.LAND)], 0.0)  # a pulse shorter than one step
    assert cs.motion(0.0).emergency
    cs.receive([(3, at.EMERGENCY), (4, at.EMERGENCY)], 0.01)  # held: one edge only
    assert not cs.motion(0.01).emergency
    cs.receive([(5, at.LAND), (6, at.EMERGENCY)], 0.02)
    assert cs.motion(0.02).emergency


def test_config_ack_handshake_and_bootstrap_flag() -> None:
    cs = CommandState()
    assert not cs.navdata_configured and not cs.ack
    cs.receive([(1, at.Config("video:video_channel", "1"))], 0.0)
    assert cs.ack and cs.bottom_camera
    assert not cs.navdata_configured  # only general:navdata_demo leaves bootstrap
    cs.receive([(2, at.Ctrl(5, 0))], 0.01)
    assert not cs.ack
    cs.receive([(3, at.Config("general:navdata_demo", "FALSE"))], 0.02)
    assert cs.navdata_configured and not cs.navdata_demo


def test_multiconfig_needs_config_ids_of_the_session() -> None:
    cs = CommandState()
    session = "1a2b3c4d"
    cs.receive([(1, at.ConfigIds(session, "aaaa0000", "bbbb0000"))], 0.0)
    cs.receive([(2, at.Config("custom:session_id", session))], 0.0)
    assert cs.config["custom:session_id"] == session
    cs.receive([(3, at.Ctrl(5, 0))], 0.0)
    cs.receive([(4, at.Config("video:video_channel", "1"))], 0.0)  # no CONFIG_IDS
    assert not cs.bottom_camera and not cs.ack
    assert cs.stats.ignored_config == 1
    wrong = at.ConfigIds("ffffffff", "aaaa0000", "bbbb0000")
    cs.receive([(5, wrong), (6, at.Config("video:video_channel", "1"))], 0.0)
    assert not cs.bottom_camera
    right = at.ConfigIds(session, "aaaa0000", "bbbb0000")
    cs.receive([(7, right), (8, at.Config("video:video_channel", "1"))], 0.0)
    assert cs.bottom_camera and cs.ack


def test_com_watchdog_bit_after_50_ms_of_silence() -> None:
    cs = CommandState()
    assert cs.com_watchdog(0.0)  # nothing received yet
    cs.receive([(1, at.Comwdg())], 1.0)
    assert not cs.com_watchdog(1.04)
    assert cs.com_watchdog(1.06)


def test_link_loss_hovers_then_lands_and_stays_landed() -> None:
    params = DynamicsParams()  # SDK: 2 s to hover; then land
    cs = CommandState(params=params)
    cs.receive([(1, at.TAKEOFF), (2, at.Pcmd(roll=0.5))], 0.0)
    assert cs.motion(1.9) == dataclasses.replace(cs.motion(1.9), roll=0.5, progressive=True)
    assert not cs.link_lost(1.9)  # navdata bit 13 only once the 2 s have passed
    hover = cs.motion(params.link_loss_timeout_s + 0.1)
    assert hover.fly and not hover.progressive
    assert cs.link_lost(params.link_loss_timeout_s + 0.1)
    landing_s = params.link_loss_timeout_s + params.link_loss_land_after_s + 0.1
    assert not cs.motion(landing_s).fly
    # The link comes back with the client still asking to fly: the drone stays down...
    cs.receive([(3, at.TAKEOFF)], landing_s + 1.0)
    assert not cs.motion(landing_s + 1.0).fly
    # ...until it sees a land REF first, like the real firmware.
    cs.receive([(4, at.LAND), (5, at.TAKEOFF)], landing_s + 1.1)
    assert cs.motion(landing_s + 1.1).fly


def test_camera_is_rigid_to_the_body() -> None:
    level = initial_state(Scenario(start_yaw_rad=0.0))
    _, r = camera_pose(level, bottom=True)
    assert r[:, 2] == pytest.approx([0.0, 0.0, -1.0])  # bottom camera looks down
    pitched = dataclasses.replace(level, theta_rad=0.2)  # nose up
    _, r = camera_pose(pitched, bottom=True)
    # Nose up turns the belly, and the bottom camera, towards the nose (world +y at yaw 0).
    assert r[:, 2] == pytest.approx([0.0, 0.19866933, -0.98006658])
    _, r_front = camera_pose(level, bottom=False)
    assert r_front[:, 2] == pytest.approx([0.0, 1.0, 0.0])  # front camera looks along the nose


# --- the server on loopback sockets ----------------------------------------------------


async def test_bootstrap_until_navdata_demo_then_demo_at_15_hz(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    async with raw_client(fake_drone) as client:
        client.subscribe()
        await client.keep_alive(0.3)
        boot = client.navdata()
        assert boot, "no navdata after subscribing"
        assert all(n.options == () for n in boot)
        assert all(n.state & DroneState.NAVDATA_BOOTSTRAP for n in boot)
        assert all(len(d) == 24 for _, d in client.received)

        client.send(at.Config("general:navdata_demo", "TRUE"))
        assert await client.until(lambda: fake_drone.commands.ack, 1.0)
        await asyncio.sleep(0.1)
        assert client.navdata()[-1].state & DroneState.COMMAND_ACK
        client.send(at.Ctrl(5, 0))
        await client.keep_alive(0.1)
        client.clear()
        await client.keep_alive(1.0)
        packets = client.navdata()
        assert 11 <= len(packets) <= 19, len(packets)  # 15 Hz
        last = packets[-1]
        assert last.state & DroneState.NAVDATA_DEMO
        assert not last.state & DroneState.NAVDATA_BOOTSTRAP
        assert not last.state & DroneState.COMMAND_ACK
        assert not last.state & DroneState.FLYING
        assert last.demo is not None and last.demo.ctrl_state is CtrlState.LANDED
        seqs = [n.sequence for n in packets]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))


async def test_full_navdata_at_200_hz(fake_drone: FakeDrone, raw_client: type) -> None:
    async with raw_client(fake_drone) as client:
        client.subscribe()
        client.send(at.Config("general:navdata_demo", "FALSE"), at.Ctrl(5, 0))
        await client.keep_alive(0.2)
        client.clear()
        await client.keep_alive(1.0)
        packets = client.navdata()
        # 200 Hz on a busy shared machine: allow the loop to be late now and then.
        assert 120 <= len(packets) <= 215, len(packets)
        sizes = {len(d) for _, d in client.received}
        assert sizes == {2120}  # the size of the real full packet of firmware 2.4.8
        n = packets[-1]
        assert not n.state & (DroneState.NAVDATA_DEMO | DroneState.NAVDATA_BOOTSTRAP)
        assert [o.TAG for o in n.options] == list(range(28))
        assert n.option(Demo) is not None
        t = n.option(Time)
        assert t is not None and 0.0 < t.time_s < 10.0


async def test_com_watchdog_bit_when_client_goes_quiet(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    async with raw_client(fake_drone) as client:
        client.subscribe()
        client.send(at.Config("general:navdata_demo", "FALSE"), at.Ctrl(5, 0))
        await client.keep_alive(0.3, at.Comwdg())
        recent = client.navdata()[-10:]
        # Commands every 30 ms: the 50 ms watchdog mostly stays clear.
        assert sum(bool(n.state & DroneState.COM_WATCHDOG) for n in recent) <= 3
        await asyncio.sleep(0.3)
        assert client.navdata()[-1].state & DroneState.COM_WATCHDOG


@pytest.mark.parametrize("fake_drone", [Scenario(dynamics=QUICK)], indirect=True)
async def test_takeoff_hover_at_1_m_and_land(fake_drone: FakeDrone, raw_client: type) -> None:
    async with raw_client(fake_drone) as client:
        client.subscribe()
        client.send(at.Config("general:navdata_demo", "TRUE"), at.Ctrl(5, 0))
        assert await client.until(
            lambda: fake_drone.truth.ctrl_state is CtrlState.HOVERING, 4.0, at.TAKEOFF, at.HOVER
        )
        await client.keep_alive(0.3, at.TAKEOFF, at.HOVER)
        demo = client.navdata()[-1].demo
        assert demo is not None
        assert client.navdata()[-1].state & DroneState.FLYING
        assert demo.altitude_m == pytest.approx(1.0, abs=0.1)
        assert fake_drone.truth.position_m[2] == pytest.approx(1.0, abs=0.1)
        assert await client.until(
            lambda: fake_drone.truth.ctrl_state is CtrlState.LANDED, 4.0, at.LAND
        )
        await client.keep_alive(0.2, at.LAND)
        assert not client.navdata()[-1].state & DroneState.FLYING
        assert fake_drone.truth.position_m[2] == 0.0


LINK = DynamicsParams(
    link_loss_timeout_s=0.3, link_loss_land_after_s=0.3, landing_vz_m_s=1.5, takeoff_spinup_s=0.1
)


def _ctrl_state(drone: FakeDrone) -> CtrlState:
    # A call, not the attribute: mypy would keep an assert's narrowing across the awaits.
    return drone.truth.ctrl_state


@pytest.mark.parametrize(
    "fake_drone",
    [Scenario(dynamics=LINK, start_airborne=True, start_altitude_m=0.8)],
    indirect=True,
)
async def test_link_loss_hovers_then_lands(fake_drone: FakeDrone, raw_client: type) -> None:
    async with raw_client(fake_drone) as client:
        client.subscribe()
        client.send(at.Config("general:navdata_demo", "FALSE"), at.Ctrl(5, 0))
        await client.keep_alive(0.2, at.TAKEOFF, at.Pcmd(roll=0.3))
        assert fake_drone.truth.flying
        assert fake_drone.truth.ctrl_state is CtrlState.FLYING  # progressive PCMD
        client.clear()
        await asyncio.sleep(0.5)  # silence: past the (shortened) link-loss timeout
        states = client.navdata()
        assert any(n.state & DroneState.COM_LOST for n in states)
        demos = [n.demo for n in states if n.demo is not None]
        assert any(d.ctrl_state is CtrlState.HOVERING for d in demos)
        for _ in range(60):
            if _ctrl_state(fake_drone) is CtrlState.LANDED:
                break
            await asyncio.sleep(0.05)
        assert _ctrl_state(fake_drone) is CtrlState.LANDED
        assert fake_drone.truth.position_m[2] == 0.0


async def test_config_feeds_the_flight_model_and_ctrl_4_sends_the_file(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    assert fake_drone.config["control:euler_angle_max"] == "0.21"
    reader, writer = await asyncio.open_connection("127.0.0.1", fake_drone.control_port)
    try:
        async with raw_client(fake_drone) as client:
            client.send(at.Config("control:euler_angle_max", "0.1"), at.Ctrl(5, 0))
            client.send(at.Config("control:altitude_max", "20000"), at.Ctrl(5, 0))
            client.send(at.Config("control:control_vz_max", "1000"), at.Ctrl(5, 0))
            client.send(at.Ctrl(4, 0))
            text = await asyncio.wait_for(reader.readuntil(b"custom:session_desc = \n"), 2.0)
        assert fake_drone.params.euler_angle_max_rad == pytest.approx(0.1)
        assert fake_drone.params.altitude_max_m == pytest.approx(20.0)
        assert fake_drone.params.control_vz_max_m_s == pytest.approx(1.0)
        lines = text.decode().splitlines()
        assert "control:euler_angle_max = 0.1" in lines
        assert "general:navdata_demo = TRUE" in lines
    finally:
        writer.close()


async def test_stale_sequence_numbers_are_ignored_on_the_wire(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    async with raw_client(fake_drone) as client:
        client.send_raw(at.encode(at.Config("video:video_channel", "1"), 100))
        client.send_raw(at.encode(at.Config("video:video_channel", "0"), 50))  # stale
        await asyncio.sleep(0.1)
        assert fake_drone.config["video:video_channel"] == "1"
        assert fake_drone.commands.stats.ignored_sequence == 1


@pytest.mark.parametrize(
    "fake_drone", [Scenario(start_airborne=True, start_altitude_m=1.0)], indirect=True
)
async def test_emergency_cuts_the_motors(fake_drone: FakeDrone, raw_client: type) -> None:
    async with raw_client(fake_drone) as client:
        client.subscribe()
        client.send(at.Config("general:navdata_demo", "TRUE"), at.Ctrl(5, 0))
        await client.keep_alive(0.15, at.TAKEOFF, at.HOVER)
        assert fake_drone.truth.flying
        await client.keep_alive(0.3, at.EMERGENCY)
        assert fake_drone.truth.emergency
        await client.keep_alive(0.3, at.LAND)
        assert client.navdata()[-1].state & DroneState.EMERGENCY
        assert fake_drone.truth.position_m[2] == 0.0  # fell
        # A second rising edge on the ground clears the emergency: landed, ready again.
        await client.keep_alive(0.2, at.EMERGENCY)
        await client.keep_alive(0.2, at.LAND)
        assert not fake_drone.truth.emergency
        assert fake_drone.truth.ctrl_state is CtrlState.LANDED
        assert not client.navdata()[-1].state & DroneState.EMERGENCY


async def test_ports_are_ephemeral_and_distinct() -> None:
    async with FakeDrone() as a, FakeDrone() as b:
        ports = {a.at_port, a.navdata_port, b.at_port, b.navdata_port}
        assert len(ports) == 4 and 0 not in ports
        assert a.video_port != b.video_port


# --- video -------------------------------------------------------------------------------


async def _read_frames(
    reader: asyncio.StreamReader, n: int, timeout_s: float = 5.0
) -> list[PaveFrame]:
    framer = PaveFramer()
    frames: list[PaveFrame] = []
    async with asyncio.timeout(timeout_s):
        while len(frames) < n:
            data = await reader.read(65536)
            if not data:
                break
            frames.extend(framer.feed(data))
    return frames


def _decode(frames: list[PaveFrame]) -> list[Image]:
    decoder = H264Decoder()
    return [image for f in frames for image in decoder.decode(f)]


@contextlib.asynccontextmanager
async def _bottom_video(
    drone: FakeDrone, raw_client: type
) -> AsyncIterator[tuple[asyncio.StreamReader, Any]]:
    """A video client of ``drone`` on the bottom camera, and the AT client that chose it."""
    reader, writer = await asyncio.open_connection("127.0.0.1", drone.video_port)
    try:
        async with raw_client(drone) as client:
            client.send(at.Config("video:video_channel", "1"), at.Ctrl(5, 0))
            yield reader, client
    finally:
        writer.close()


@pytest.mark.parametrize(
    "fake_drone", [Scenario(start_airborne=True, start_position_m=(0.0, 0.0, 1.0))], indirect=True
)
async def test_video_is_the_bottom_or_front_camera_one_client_at_a_time(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    async with _bottom_video(fake_drone, raw_client) as (reader, client):
        first = await _read_frames(reader, 8)
        # A second client is closed at once, as the real drone does.
        r2, w2 = await asyncio.open_connection("127.0.0.1", fake_drone.video_port)
        assert await asyncio.wait_for(r2.read(1024), 2.0) == b""
        w2.close()
        assert fake_drone.stats.video_refused == 1
        assert first[0].is_idr and first[0].header_size == 68
        assert (first[0].display_width, first[0].display_height) == (640, 360)
        nums = [f.frame_number for f in first]
        assert nums == list(range(nums[0], nums[0] + len(nums)))
        bottom = _decode(first)
        assert len(bottom) == len(first) and bottom[0].shape == (360, 640, 3)
        # From 1 m straight above, the marker is in the middle of the bottom view.
        detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
        )
        corners, ids, _ = detector.detectMarkers(bottom[-1])
        assert ids is not None and 0 in ids.ravel()
        centre = corners[ids.ravel().tolist().index(0)][0].mean(axis=0)
        assert centre == pytest.approx([315.5, 185.5], abs=4.0)

        client.send(at.Config("video:video_channel", "0"), at.Ctrl(5, 0))
        await asyncio.sleep(0.3)
        front = _decode(first + await _read_frames(reader, 30))[-1]
        # The front camera sees the horizon: sky on top, floor below, no marker.
        assert front[:60].mean() > bottom[-1][:60].mean() + 40
        front_ids = detector.detectMarkers(front)[1]
        assert front_ids is None or len(front_ids) == 0


async def test_reconnecting_video_client_reuses_the_renderer_and_starts_on_an_idr(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    built: list[Renderer] = []

    class CountingRenderer(Renderer):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            built.append(self)

    monkeypatch.setattr(video_out, "Renderer", CountingRenderer)
    scenario = Scenario(start_airborne=True, start_position_m=(0.0, 0.0, 1.0))
    async with FakeDrone(scenario=scenario) as drone:
        for _ in range(3):
            reader, writer = await asyncio.open_connection("127.0.0.1", drone.video_port)
            frames = await _read_frames(reader, 3)
            writer.close()
            await writer.wait_closed()
            # A new encoder per client: its stream starts with SPS/PPS + IDR, decodable.
            assert frames[0].is_idr and len(_decode(frames)) == len(frames)
            for _ in range(100):  # the server notices the close at its next frame
                if not drone.video_connected:
                    break
                await asyncio.sleep(0.01)
        assert drone.stats.video_clients == 3 and drone.stats.video_refused == 0
    # The textures (0.2-0.3 s) were built once, for the bottom camera only.
    assert len(built) == 1


def _marker_centre_and_side_px(image: Image) -> tuple[tuple[float, float], float]:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(image)
    assert ids is not None and 0 in ids.ravel()
    c = corners[ids.ravel().tolist().index(0)].reshape(4, 2)
    side = sum(float(((c[i] - c[i - 1]) ** 2).sum()) ** 0.5 for i in range(4)) / 4
    return (float(c[:, 0].mean()), float(c[:, 1].mean())), side


@pytest.mark.parametrize(
    "fake_drone",
    [
        Scenario(
            start_airborne=True,
            start_position_m=(0.0, 0.0, 1.0),
            camera_misalignment_rad=(0.1, 0.0),
            camera_focal_error=0.2,
        )
    ],
    indirect=True,
)
async def test_the_servers_camera_has_the_scenarios_calibration_and_mounting_errors(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    # The bench's camera knobs act on `autoland sim` / `fly --sim` too (one VideoPipeline).
    # From 1 m straight above, nominally centred on (315.5, 185.5) and 89 px wide: a
    # 0.1 rad tilt moves the marker 1.2 fy tan(0.1) = 83 px down, +20 % focal length makes
    # it 20 % wider.
    async with _bottom_video(fake_drone, raw_client) as (reader, _):
        image = _decode(await _read_frames(reader, 8))[-1]
    (u, v), side = _marker_centre_and_side_px(image)
    assert u == pytest.approx(315.5, abs=4.0)
    assert v == pytest.approx(185.5 + 1.2 * 687.4 * math.tan(0.1), abs=4.0)
    assert side == pytest.approx(1.2 * 89.4, rel=0.03)


@pytest.mark.parametrize(
    "fake_drone", [Scenario(start_airborne=True, start_altitude_m=1.0)], indirect=True
)
async def test_emergency_drops_the_video_connection(
    fake_drone: FakeDrone, raw_client: type
) -> None:
    reader, writer = await asyncio.open_connection("127.0.0.1", fake_drone.video_port)
    try:
        assert await _read_frames(reader, 2)
        async with raw_client(fake_drone) as client:
            await client.keep_alive(0.3, at.EMERGENCY)
        async with asyncio.timeout(2.0):
            while await reader.read(65536):
                pass  # drain until the server closes
        assert not fake_drone.video_connected
    finally:
        writer.close()


# --- our own client (drone.py) against the fake -----------------------------------------


async def _until_state(drone: Drone, wanted: CtrlState, timeout_s: float) -> bool:
    stream = drone.navdata()
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                sample = await stream.__anext__()
                demo = sample.navdata.demo
                if demo is not None and demo.ctrl_state is wanted:
                    return True
    except TimeoutError:
        return False
    finally:
        await stream.aclose()


@pytest.mark.parametrize("fake_drone", [Scenario(dynamics=QUICK)], indirect=True)
async def test_our_drone_client_handshakes_flies_and_lands(fake_drone: FakeDrone) -> None:
    async with Drone(
        "127.0.0.1",
        at_port=fake_drone.at_port,
        navdata_port=fake_drone.navdata_port,
        video_port=fake_drone.video_port,
        local_host="127.0.0.1",
    ) as drone:
        # Entering did the navdata_demo handshake (CONFIG, ACK bit, CTRL 5, ACK cleared).
        assert fake_drone.commands.navdata_configured
        assert fake_drone.config["general:navdata_demo"] == "TRUE"
        assert not fake_drone.commands.ack
        await drone.use_camera("bottom")  # a session key: multiconfig ids first
        assert fake_drone.config["custom:session_id"] == drone.session_id
        assert fake_drone.commands.bottom_camera
        assert fake_drone.commands.stats.ignored_config == 0

        drone.takeoff()
        assert await _until_state(drone, CtrlState.HOVERING, 5.0)
        assert drone.flying
        sample = drone.navdata_latest
        assert sample is not None and sample.navdata.demo is not None
        assert sample.navdata.demo.altitude_m == pytest.approx(1.0, abs=0.1)

        frames = drone.frames()
        try:
            async with asyncio.timeout(5.0):
                seen = [await frames.__anext__() for _ in range(3)]
        finally:
            await frames.aclose()
        assert all(f.image.shape[:2] == (360, 640) for f in seen)
        assert seen[0].frame_number < seen[1].frame_number < seen[2].frame_number
        assert fake_drone.stats.video_clients >= 1

        drone.land()
        assert await _until_state(drone, CtrlState.LANDED, 5.0)
    assert fake_drone.truth.ctrl_state is CtrlState.LANDED
    assert fake_drone.truth.position_m[2] == 0.0
