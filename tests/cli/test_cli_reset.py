"""`autoland reset`, and `fly` naming it when the drone is found in emergency (issue 15)."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario


class ThreadedFake:
    """A FakeDrone on its own event loop in a thread, so a CLI can run asyncio.run beside it."""

    def __init__(self, scenario: Scenario) -> None:
        self.fake = FakeDrone("127.0.0.1", scenario=scenario)
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)

    def __enter__(self) -> ThreadedFake:
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self.fake.__aenter__(), self.loop).result(10.0)
        return self

    def __exit__(self, *exc: object) -> None:
        asyncio.run_coroutine_threadsafe(self.fake.__aexit__(None, None, None), self.loop).result(
            10.0
        )
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5.0)
        self.loop.close()

    def call(self, fn: Callable[[], None]) -> None:
        """Run `fn` on the fake's loop and wait for it."""

        async def run() -> None:
            fn()

        asyncio.run_coroutine_threadsafe(run(), self.loop).result(5.0)

    def ports(self) -> list[str]:
        return [
            "--host",
            "127.0.0.1",
            "--at-port",
            str(self.fake.at_port),
            "--navdata-port",
            str(self.fake.navdata_port),
        ]


@pytest.fixture
def in_emergency() -> Iterator[ThreadedFake]:
    with ThreadedFake(Scenario()) as rig:

        def latch() -> None:
            rig.fake.commands.emergency = True  # a crash left it latched, on the ground

        rig.call(latch)
        time.sleep(0.2)  # the motors stop; navdata shows it
        yield rig


def test_reset_clears_the_emergency_of_a_drone_on_the_ground(in_emergency: ThreadedFake) -> None:
    assert in_emergency.fake.truth.emergency
    result = CliRunner().invoke(main, ["reset", *in_emergency.ports()])
    assert result.exit_code == 0, result.output
    assert "emergency cleared" in result.output
    assert not in_emergency.fake.truth.emergency
    assert not in_emergency.fake.truth.flying
    again = CliRunner().invoke(main, ["reset", *in_emergency.ports()])
    assert again.exit_code == 0 and "not in emergency" in again.output


def test_fly_refuses_a_drone_in_emergency_and_names_the_reset_command(
    in_emergency: ThreadedFake,
) -> None:
    args = ["fly", *in_emergency.ports(), "--video-port", str(in_emergency.fake.video_port)]
    result = CliRunner().invoke(main, [*args, "--marker-id", "0", "--no-record"])
    assert result.exit_code == 1, result.output
    assert "refused: the drone is in emergency" in result.output
    expected = " ".join(["autoland reset", *in_emergency.ports()])
    assert expected in result.output
    assert in_emergency.fake.truth.emergency  # fly itself never clears an emergency it found
    assert not in_emergency.fake.truth.flying


def test_reset_without_a_drone_says_it_cannot_reach_it() -> None:
    result = CliRunner().invoke(
        main, ["reset", "--host", "127.0.0.1", "--navdata-port", "9", "--timeout-s", "0.5"]
    )
    assert result.exit_code == 3, result.output
    assert "cannot reach the drone at 127.0.0.1" in result.output
