"""Issue 15: a second flight on the same drone.

The touchdown cuts the motors with the emergency toggle, so every landing leaves the
drone in emergency; run_landing clears it after its own cut (and only then), and a
second client connects to a drone that the first one left in its multiconfig session.
"""

from __future__ import annotations

import asyncio
import dataclasses
from typing import Any

import pytest

from ardrone_autoland.control import Phase
from ardrone_autoland.control import pilot as pilot_mod
from ardrone_autoland.control.types import EMERGENCY_COMMAND
from ardrone_autoland.drone import Drone
from ardrone_autoland.mission import run_landing
from ardrone_autoland.protocol.navdata import CtrlState, DroneState
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario


def _client(fake: FakeDrone, **kwargs: Any) -> Drone:
    kwargs.setdefault("video", False)
    return Drone(
        "127.0.0.1",
        at_port=fake.at_port,
        navdata_port=fake.navdata_port,
        video_port=fake.video_port,
        **kwargs,
    )


def touchdown_cut_after(seconds: float) -> Any:
    """The pilot, but TOUCHDOWN with the motor cut `seconds` after it started (the
    real pilot's touchdown command, only sooner)."""

    def controller(pilot: Any, now_s: float, config: Any) -> Any:
        command, pilot = pilot_mod.tick(pilot, now_s, config)
        if not pilot.done and now_s - pilot.controller.start_s >= seconds:
            c = dataclasses.replace(pilot.controller, phase=Phase.TOUCHDOWN)
            return EMERGENCY_COMMAND, dataclasses.replace(pilot, controller=c)
        return command, pilot

    return controller


def _in_emergency(drone: Drone) -> bool:
    latest = drone.navdata_latest
    return latest is not None and bool(latest.state & DroneState.EMERGENCY)


async def test_second_client_connects_to_a_drone_left_in_another_session() -> None:
    async with FakeDrone("127.0.0.1") as fake:
        async with _client(fake) as first:
            await first.use_camera("bottom")
        assert fake.config["custom:session_id"] == first.session_id
        # A new client has its own random session: before the fix its first CONFIG
        # (navdata_demo, with no CONFIG_IDS) was ignored and the connection failed.
        async with _client(fake, config_timeout_s=1.0) as second:
            await second.use_camera("front")
            assert second.session_id != first.session_id
            assert fake.config["custom:session_id"] == second.session_id
            assert fake.config["video:video_channel"] == "0"
        assert fake.commands.stats.ignored_config == 0


@pytest.mark.slow
async def test_after_its_own_touchdown_cut_the_landing_clears_the_emergency() -> None:
    """Two landings in a row on one fake drone, and a third client after them."""
    async with FakeDrone("127.0.0.1", scenario=Scenario()) as fake:
        # With video: the preflight takes off only once the bottom camera's frames flow.
        async with _client(fake, video=True) as drone:
            # Option off: the touchdown leaves the drone in emergency, as before.
            result = await run_landing(
                drone, controller=touchdown_cut_after(0.5), clear_touchdown_emergency=False
            )
            assert result.landed, result.reason
            await asyncio.sleep(0.3)
            assert fake.truth.emergency and _in_emergency(drone)
            refused = await run_landing(drone)
            assert refused.reason.startswith("refused: the drone is in emergency")
            # Cleared by hand while landed, then a landing with the default clears itself.
            assert await drone.clear_emergency()
            assert not fake.truth.emergency
            result = await run_landing(drone, controller=touchdown_cut_after(0.5))
            assert result.landed, result.reason
            assert not fake.truth.emergency and not _in_emergency(drone)
            assert fake.truth.ctrl_state is CtrlState.LANDED
            await asyncio.sleep(0.5)
            assert not fake.truth.flying  # leaving emergency did not start a take-off
        async with _client(fake) as third:  # and the next `autoland fly` connects
            assert third.navdata_latest is not None
            assert not third.navdata_latest.state & DroneState.EMERGENCY


async def test_an_emergency_the_landing_did_not_cause_stays_latched() -> None:
    async with (
        FakeDrone("127.0.0.1", scenario=Scenario(start_airborne=True)) as fake,
        _client(fake, video=True) as drone,
    ):

        async def cut_out() -> None:
            await asyncio.sleep(1.0)
            fake.commands.emergency = True  # the drone's own cut-out (a crash)

        task = asyncio.create_task(cut_out())
        result = await run_landing(drone, takeoff=False)
        await task
        assert not result.landed and "emergency" in result.reason
        await asyncio.sleep(1.0)
        assert fake.truth.emergency and _in_emergency(drone)
        assert not fake.truth.flying


@pytest.mark.slow
async def test_two_real_landings_in_a_row_on_one_fake_drone() -> None:
    async with FakeDrone("127.0.0.1", scenario=Scenario()) as fake:
        for flight in (1, 2):
            async with _client(fake, video=True) as drone:
                result = await run_landing(drone)
                assert result.landed, (flight, result.reason)
                assert not fake.truth.emergency, flight
                assert not _in_emergency(drone), flight
