"""Issue 10, item 1: a drone that reboots in flight is recognised and never told to take off.

The fake drone is closed while the client flies it and a new one, a fresh boot, starts on
the same ports: navdata counting from 1 again, in bootstrap, on the ground. Before the
fix the client dropped its packets as "old", kept sending REF with the take-off bit, and
the rebooted fake took off about 0.1 s after it started.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any

import pytest

from ardrone_autoland.drone import Drone
from ardrone_autoland.errors import DroneRebootedError, LinkLostError
from ardrone_autoland.groundstation.types import FlightPhase, MissionUpdate
from ardrone_autoland.mission import run_landing
from ardrone_autoland.protocol.navdata import CtrlState, DroneState
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario

_AIRBORNE = {
    CtrlState.TRANS_TAKEOFF,
    CtrlState.FLYING,
    CtrlState.HOVERING,
    CtrlState.TRANS_GOTOFIX,
    CtrlState.TRANS_LANDING,
}


class Reboots:
    """One fake drone that can be 'rebooted': closed, then a fresh one on the same ports."""

    def __init__(self, scenario: Scenario) -> None:
        self.fake = FakeDrone("127.0.0.1", scenario=scenario)
        self.states_after_boot: set[CtrlState] = set()
        self._watch: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Reboots:
        await self.fake.__aenter__()
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._watch is not None:
            self._watch.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watch
        await self.fake.__aexit__(None, None, None)

    def client(self, **kwargs: Any) -> Drone:
        kwargs.setdefault("video", False)
        return Drone(
            "127.0.0.1",
            at_port=self.fake.at_port,
            navdata_port=self.fake.navdata_port,
            video_port=self.fake.video_port,
            **kwargs,
        )

    async def reboot(self, down_s: float) -> FakeDrone:
        old = self.fake
        ports = {
            "at_port": old.at_port,
            "navdata_port": old.navdata_port,
            "video_port": old.video_port,
            "control_port": old.control_port,
        }
        await old.__aexit__(None, None, None)
        await asyncio.sleep(down_s)
        self.fake = FakeDrone("127.0.0.1", scenario=Scenario(), **ports)
        await self.fake.__aenter__()
        self._watch = asyncio.create_task(self._watch_states(self.fake))
        return self.fake

    async def _watch_states(self, fake: FakeDrone) -> None:
        while True:
            self.states_after_boot.add(fake.truth.ctrl_state)
            await asyncio.sleep(0.005)


async def _read_until_error(drone: Drone, timeout_s: float) -> BaseException | None:
    stream = drone.navdata()
    try:
        async with asyncio.timeout(timeout_s):
            async for _ in stream:
                pass
    except TimeoutError:
        return None
    except LinkLostError as exc:
        return exc
    finally:
        await stream.aclose()
    return None


@contextlib.asynccontextmanager
async def _flying(
    scenario: Scenario | None = None, **client: Any
) -> AsyncIterator[tuple[Reboots, Drone]]:
    rig_ = Reboots(scenario or Scenario(start_airborne=True))
    async with rig_ as rig, rig.client(**client) as drone:
        await asyncio.sleep(0.3)
        assert drone.airborne and rig.fake.truth.flying
        yield rig, drone


async def test_a_drone_rebooted_in_flight_is_detected_and_never_takes_off() -> None:
    async with _flying() as (rig, drone):
        reader = asyncio.create_task(_read_until_error(drone, 3.0))
        fresh = await rig.reboot(down_s=0.2)
        error = await reader
        assert isinstance(error, DroneRebootedError), error
        assert "rebooted" in str(error)
        assert drone.rebooted is not None and drone.stats.navdata_reboots == 1
        await asyncio.sleep(0.5)  # keep flying the client: the keepalive goes on
        assert not (rig.states_after_boot & _AIRBORNE), rig.states_after_boot
        assert not fresh.truth.flying
        # The client no longer asks for take-off, and refuses to be asked.
        assert not drone.airborne
        with pytest.raises(DroneRebootedError):
            drone.takeoff()
        assert drone.stats.takeoff_withdrawn == 1
    assert not (rig.states_after_boot & _AIRBORNE)


async def test_a_reboot_after_the_link_timeout_is_still_told_apart_by_bootstrap_navdata() -> None:
    # Down longer than the 1 s navdata timeout: the link-lost path withdraws the take-off
    # bit first, and the reboot is recognised by bootstrap navdata after demo navdata.
    async with _flying() as (rig, drone):
        reader = asyncio.create_task(_read_until_error(drone, 3.0))
        await rig.reboot(down_s=1.3)
        first = await reader
        assert isinstance(first, LinkLostError)
        second = await _read_until_error(drone, 2.0)
        assert isinstance(second, DroneRebootedError), second
        await asyncio.sleep(0.3)
    assert not (rig.states_after_boot & _AIRBORNE), rig.states_after_boot


async def test_the_mission_aborts_on_a_reboot_and_the_rebooted_drone_stays_down() -> None:
    # With video: a drone taken over flies its landing only once the frames flow.
    async with _flying(video=True) as (rig, drone):
        landing = asyncio.Event()

        def on_update(update: MissionUpdate) -> None:
            if update.phase not in (FlightPhase.PREFLIGHT, FlightPhase.TAKEOFF):
                landing.set()

        async def reboot_during_the_landing() -> None:
            # Once the pilot flies (not after a fixed time): at load 8 the fake's first
            # video frames take over a second, and a fake closed while its video worker
            # still builds them is down for longer than the 1 s navdata timeout, which
            # is the link-lost path of the test above, not this one.
            async with asyncio.timeout(60.0):
                await landing.wait()
            await rig.reboot(down_s=0.2)

        task = asyncio.create_task(reboot_during_the_landing())
        with pytest.raises(DroneRebootedError):
            await run_landing(drone, takeoff=False, on_update=on_update)
        await task
        await asyncio.sleep(0.5)
    assert rig.states_after_boot and not (rig.states_after_boot & _AIRBORNE)


async def test_a_drone_cut_out_withdraws_the_takeoff_bit_so_a_reset_cannot_lift_it() -> None:
    # The drone cuts its own motors (the firmware's emergency latch: a blocked propeller).
    # The client did not ask to land, so it keeps REF's take-off bit only until navdata
    # shows the drone down; clearing the emergency afterwards must not start a take-off.
    async with _flying() as (rig, drone):
        rig.fake.commands.emergency = True
        async with asyncio.timeout(3.0):
            while drone.airborne:
                await asyncio.sleep(0.01)
        latest = drone.navdata_latest
        assert latest is not None and latest.state & DroneState.EMERGENCY
        assert drone.stats.takeoff_withdrawn == 1
        assert await drone.clear_emergency(timeout_s=3.0)
        await asyncio.sleep(0.5)
        assert rig.fake.truth.ctrl_state is CtrlState.LANDED and not rig.fake.truth.emergency


async def test_reboot_detection_never_fires_under_reordering_duplication_and_loss() -> None:
    # Late, duplicated and lost datagrams look "old" one at a time; newer ones arrive in
    # between, so they never make a restart run.
    scenario = Scenario(
        start_airborne=True, navdata_loss=0.2, navdata_duplication=0.3, navdata_reorder=0.3
    )
    async with _flying(scenario) as (rig, drone):
        await drone.configure("general:navdata_demo", "FALSE")  # 200 Hz: many packets
        await asyncio.sleep(1.5)
        stats = drone.stats
        assert stats.navdata_dropped_old > 20
        assert stats.navdata_reboots == 0 and stats.navdata_sequence_restarts == 0
        assert stats.takeoff_withdrawn == 0 and drone.airborne and rig.fake.truth.flying
