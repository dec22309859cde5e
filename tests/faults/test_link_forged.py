"""Issue 10, item 4: forged navdata is not believed.

Before the fix one packet from the drone's address but another port, with the emergency
bit or a landed state, aborted the landing within 30 ms; one packet numbered 10,000,000
made every later genuine packet "old" until the link was declared lost. Now only the
drone's navdata port counts, the counter may move ahead only as fast as a drone can send,
and a surprising state change needs a second packet.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections.abc import AsyncIterator
from typing import Any

from ardrone_autoland.control import LAND_COMMAND, Phase
from ardrone_autoland.control import pilot as pilot_mod
from ardrone_autoland.drone import Drone
from ardrone_autoland.mission import run_landing
from ardrone_autoland.protocol.navdata import CtrlState, Demo, DroneState, Navdata, build_navdata
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario

LANDED_DEMO = Demo(ctrl_state=CtrlState.LANDED, battery_pct=80, altitude_m=0.0)


@contextlib.asynccontextmanager
async def _flying(**drone_kwargs: Any) -> AsyncIterator[tuple[FakeDrone, Drone]]:
    drone_kwargs.setdefault("video", False)
    async with (
        FakeDrone("127.0.0.1", scenario=Scenario(start_airborne=True)) as fake,
        Drone(
            "127.0.0.1",
            at_port=fake.at_port,
            navdata_port=fake.navdata_port,
            video_port=fake.video_port,
            **drone_kwargs,
        ) as drone,
    ):
        await asyncio.sleep(0.3)
        assert drone.flying
        yield fake, drone


def _forged(drone: Drone, *, ahead: int = 1, state: DroneState | None = None) -> bytes:
    """The newest genuine packet, renumbered and with `state` (default: emergency, landed)."""
    latest = drone.navdata_latest
    assert latest is not None
    nav = latest.navdata
    if state is None:
        state = (nav.state | DroneState.EMERGENCY) & ~DroneState.FLYING
    forged = Navdata(state, nav.sequence + ahead, 0, (LANDED_DEMO,))
    return build_navdata(forged)


def _from_the_drones_port(fake: FakeDrone, datagram: bytes) -> None:
    # What a forger with the drone's address and port (or a corrupted packet that still
    # passes the checksum) would deliver.
    transport, addr = fake._navdata_transport, fake.navdata_subscriber
    assert transport is not None and addr is not None
    transport.sendto(datagram, addr)


async def _from_another_port(fake: FakeDrone, datagram: bytes) -> None:
    loop = asyncio.get_running_loop()
    sender, _ = await loop.create_datagram_endpoint(
        asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0)
    )
    try:
        assert fake.navdata_subscriber is not None
        sender.sendto(datagram, fake.navdata_subscriber)
    finally:
        sender.close()


async def _states_seen(drone: Drone, duration_s: float) -> list[DroneState]:
    seen: list[DroneState] = []
    stream = drone.navdata()
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(duration_s):
            async for sample in stream:
                seen.append(sample.state)
    await stream.aclose()
    return seen


async def test_navdata_from_the_drones_address_but_another_port_is_dropped() -> None:
    async with _flying() as (fake, drone):
        watch = asyncio.create_task(_states_seen(drone, 0.5))
        await asyncio.sleep(0.05)
        for ahead in (1, 2, 3):  # three agreeing packets: still not the drone's port
            await _from_another_port(fake, _forged(drone, ahead=ahead))
        states = await watch
        assert drone.stats.navdata_dropped_foreign == 3
        assert states and not any(s & DroneState.EMERGENCY for s in states)
        assert all(s & DroneState.FLYING for s in states)
        assert drone.airborne and drone.stats.takeoff_withdrawn == 0


async def test_a_forged_huge_sequence_number_does_not_make_genuine_packets_old() -> None:
    async with _flying(navdata_timeout_s=0.5) as (fake, drone):
        latest = drone.navdata_latest
        assert latest is not None
        state = latest.navdata.state
        _from_the_drones_port(fake, _forged(drone, ahead=10_000_000, state=state))
        received = drone.stats.navdata_received
        states = await _states_seen(drone, 1.0)  # the stream would raise LinkLostError
        stats = drone.stats
        assert stats.navdata_dropped_jump == 1
        assert stats.navdata_received >= received + 10 and len(states) >= 10
        assert stats.navdata_link_lost == 0 and stats.navdata_reboots == 0


async def test_one_surprising_packet_is_held_and_dropped_two_are_believed() -> None:
    async with _flying() as (fake, drone):
        watch = asyncio.create_task(_states_seen(drone, 0.4))
        await asyncio.sleep(0.05)
        _from_the_drones_port(fake, _forged(drone))  # one packet: emergency, landed
        states = await watch
        assert drone.stats.navdata_dropped_unconfirmed == 1
        assert not any(s & DroneState.EMERGENCY for s in states)
        assert drone.airborne
        # A real emergency (the firmware's own cut-out) is on every packet: believed one
        # packet later.
        fake.commands.emergency = True
        states = await _states_seen(drone, 1.0)
        assert any(s & DroneState.EMERGENCY for s in states)


async def test_a_forged_emergency_does_not_abort_a_landing() -> None:
    """The landing goes on through forged packets; a controller wrapper ends it at 2 s."""

    def touchdown_after_2_s(pilot: Any, now_s: float, config: Any) -> Any:
        command, pilot = pilot_mod.tick(pilot, now_s, config)
        if pilot.done:  # the real pilot aborted: let the runner report why
            return command, pilot
        if now_s - pilot.controller.start_s >= 2.0:
            c = dataclasses.replace(pilot.controller, phase=Phase.TOUCHDOWN)
            return LAND_COMMAND, dataclasses.replace(pilot, controller=c)
        return command, pilot

    async with _flying() as (fake, drone):

        async def forge() -> None:
            await asyncio.sleep(1.0)
            for ahead in (1, 2, 3):
                await _from_another_port(fake, _forged(drone, ahead=ahead))
            _from_the_drones_port(fake, _forged(drone))
            _from_the_drones_port(fake, _forged(drone, ahead=10_000_000))

        task = asyncio.create_task(forge())
        result = await run_landing(drone, takeoff=False, controller=touchdown_after_2_s)
        await task
    assert result.landed, result.reason
    assert not result.airborne
