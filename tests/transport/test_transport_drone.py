"""The async Drone client and its UDP channels against a small in-test peer on loopback.

The peer speaks the protocol with the codecs in reverse (`at.decode` on what it receives,
`build_navdata` for what it sends) and emulates only what each test needs: the navdata
start request, bootstrap, the config ACK bit. It is deliberately not the simulator's
FakeDrone, so the client is checked against an independent, minimal reading of the spec.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import pytest
import structlog.testing

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.drone import Drone
from ardrone_autoland.errors import CommandRefusedError, ConfigHandshakeError, LinkLostError
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.navdata import CtrlState, Demo, DroneState, Navdata, build_navdata
from ardrone_autoland.transport.navdata import NAVDATA_START, NavdataChannel, sequence_is_newer


@dataclass
class Received:
    t_s: float
    seq: int
    command: at.AtCommand


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, tuple[str, int]], None]) -> None:
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data, addr)


@dataclass
class FakePeer:
    """Minimal drone: AT sink, navdata source, config ACK emulation."""

    stream_period_s: float = 0.02
    auto_stream: bool = True  # start streaming navdata on the first start request
    ignore_starts: int = 0  # ignore this many start requests (lost datagrams)
    ack_config: bool = True
    state: DroneState = DroneState.NAVDATA_BOOTSTRAP
    sequence: int = 0
    at_datagrams: list[tuple[float, bytes]] = field(default_factory=list)
    commands: list[Received] = field(default_factory=list)
    start_times: list[float] = field(default_factory=list)
    client_addr: tuple[str, int] | None = None
    paused: bool = False
    demo: Demo = field(default_factory=lambda: Demo(altitude_m=1.0))
    toggle_emergency: bool = False  # each rising edge of REF bit 8 toggles emergency
    emergency_bit: bool = False  # the last REF's bit 8
    at_port: int = 0
    navdata_port: int = 0

    async def __aenter__(self) -> FakePeer:
        loop = asyncio.get_running_loop()
        self._at_t, _ = await loop.create_datagram_endpoint(
            lambda: _Udp(self._on_at), local_addr=("127.0.0.1", 0)
        )
        self._nav_t, _ = await loop.create_datagram_endpoint(
            lambda: _Udp(self._on_nav), local_addr=("127.0.0.1", 0)
        )
        self.at_port = self._at_t.get_extra_info("sockname")[1]
        self.navdata_port = self._nav_t.get_extra_info("sockname")[1]
        self._task: asyncio.Task[None] | None = None
        self._client_seen = asyncio.Event()
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._at_t.close()
        self._nav_t.close()

    def drone(self, **kwargs: object) -> Drone:
        kwargs.setdefault("video", False)
        kwargs.setdefault("connect_timeout_s", 2.0)
        return Drone(
            "127.0.0.1",
            at_port=self.at_port,
            navdata_port=self.navdata_port,
            video_port=1,
            **kwargs,  # type: ignore[arg-type]
        )

    # -- AT side -------------------------------------------------------------------------

    def _on_at(self, data: bytes, addr: tuple[str, int]) -> None:
        now_s = monotonic_s()
        self.at_datagrams.append((now_s, data))
        for seq, command in at.decode(data):
            self.commands.append(Received(now_s, seq, command))
            if isinstance(command, at.Config) and self.ack_config:
                self.state |= DroneState.COMMAND_ACK
                if command.key == "general:navdata_demo":
                    self.state &= ~DroneState.NAVDATA_BOOTSTRAP
                    if command.value == "TRUE":
                        self.state |= DroneState.NAVDATA_DEMO
            elif isinstance(command, at.Ctrl) and command.mode == at.CTRL_MODE_ACK:
                self.state &= ~DroneState.COMMAND_ACK
            elif isinstance(command, at.Comwdg):
                self.state &= ~DroneState.COM_WATCHDOG
            elif isinstance(command, at.Ref) and self.toggle_emergency:
                if command.emergency and not self.emergency_bit:
                    self.state ^= DroneState.EMERGENCY
                self.emergency_bit = command.emergency

    def of_type(self, cls: type) -> list[Received]:
        return [r for r in self.commands if isinstance(r.command, cls)]

    # -- navdata side --------------------------------------------------------------------

    def _on_nav(self, data: bytes, addr: tuple[str, int]) -> None:
        if data != NAVDATA_START:
            return
        self.start_times.append(monotonic_s())
        if len(self.start_times) <= self.ignore_starts:
            return
        self.client_addr = addr
        self._client_seen.set()
        if self.auto_stream and self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._stream())

    def packet(self, sequence: int | None = None, state: DroneState | None = None) -> bytes:
        if sequence is None:
            self.sequence += 1
            sequence = self.sequence
        state = self.state if state is None else state
        if state & DroneState.NAVDATA_BOOTSTRAP:
            nav = Navdata(state=state, sequence=sequence)
        else:
            nav = Navdata(state=state, sequence=sequence, options=(self.demo,))
        return build_navdata(nav)

    def send(self, data: bytes) -> None:
        assert self.client_addr is not None
        self._nav_t.sendto(data, self.client_addr)

    async def _stream(self) -> None:
        while True:
            if not self.paused:
                self.send(self.packet())
            await asyncio.sleep(self.stream_period_s)

    async def wait_client(self) -> None:
        await asyncio.wait_for(self._client_seen.wait(), 2.0)


async def wait_until(predicate: Callable[[], bool], timeout_s: float = 2.0) -> None:
    deadline = monotonic_s() + timeout_s
    while not predicate():
        if monotonic_s() > deadline:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.005)


def ardrone_tasks() -> list[asyncio.Task[object]]:
    return [t for t in asyncio.all_tasks() if t.get_name().startswith("ardrone-") and not t.done()]


# -- connection, bootstrap, start handshake -----------------------------------------------


async def test_connect_leaves_bootstrap_with_acknowledged_navdata_demo() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        assert drone.navdata_latest is not None
        assert not peer.state & DroneState.NAVDATA_BOOTSTRAP
        configs = peer.of_type(at.Config)
        # The session comes first (a drone left in another client's session ignores any
        # CONFIG without matching CONFIG_IDS), then navdata_demo, each after CONFIG_IDS.
        keys = [c.command.key for c in configs if isinstance(c.command, at.Config)]
        assert keys.index("custom:session_id") < keys.index("general:navdata_demo")
        demo = next(c for c in configs if c.command == at.Config("general:navdata_demo", "TRUE"))
        ids = at.ConfigIds(drone.session_id, drone.profile_id, drone.application_id)
        assert any(r.command == ids and r.seq == demo.seq - 1 for r in peer.commands)
        # The ACK was cleared with CTRL 5,0 after the CONFIG.
        ctrl = [r for r in peer.of_type(at.Ctrl) if r.command == at.Ctrl(5, 0)]
        assert ctrl and ctrl[-1].seq > demo.seq
        assert not peer.state & DroneState.COMMAND_ACK
        # Once out of bootstrap the peer sends demo packets and the client sees them.
        sample = await drone.navdata().receive(timeout_s=1.0)
        assert sample.demo is not None and sample.demo.altitude_m == pytest.approx(1.0)


async def test_connecting_to_a_flying_drone_keeps_it_flying() -> None:
    # Taking over a drone already in the air: no REF may tell it to land before we know.
    async with FakePeer(state=DroneState.NAVDATA_BOOTSTRAP | DroneState.FLYING) as peer:
        async with peer.drone() as drone:
            await asyncio.sleep(0.1)
            refs = [r.command for r in peer.of_type(at.Ref)]
            assert refs and all(r == at.TAKEOFF for r in refs), refs[:5]
            assert drone.airborne
        assert peer.of_type(at.Ref)[-1].command == at.LAND  # and land on leaving


async def test_navdata_start_request_is_resent_until_packets_arrive() -> None:
    async with FakePeer(ignore_starts=2) as peer, peer.drone(navdata_resend_s=0.05) as drone:
        assert drone.navdata_latest is not None
        assert len(peer.start_times) >= 3
        gaps = [b - a for a, b in itertools.pairwise(peer.start_times)]
        assert all(g > 0.03 for g in gaps[:2]), gaps  # paced, not a burst
        n = len(peer.start_times)
        await asyncio.sleep(0.3)
        # Packets flow now, so the client stops asking.
        assert len(peer.start_times) == n


async def test_connect_without_navdata_raises_link_lost_and_leaves_nothing_running() -> None:
    async with FakePeer(ignore_starts=10**6) as peer:
        drone = peer.drone(connect_timeout_s=0.3, navdata_resend_s=0.05)
        t0 = monotonic_s()
        with pytest.raises(LinkLostError):
            async with drone:
                pytest.fail("entered without navdata")
        assert 0.25 < monotonic_s() - t0 < 2.0
        assert ardrone_tasks() == []


# -- AT channel ---------------------------------------------------------------------------


async def test_keepalive_keeps_at_datagrams_flowing_with_one_sequence_counter() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        drone.move(roll=0.25)
        start = len(peer.at_datagrams)
        await asyncio.sleep(0.6)
        times = [t for t, _ in peer.at_datagrams[start:]]
        gaps = [b - a for a, b in itertools.pairwise(times)]
        # 30 ms period: ~20 datagrams in 0.6 s. Bounds are loose for a loaded 2-core box,
        # but without a keepalive there would be none at all in this window.
        assert len(times) >= 9, len(times)
        assert max(gaps) < 0.25, max(gaps)
        assert sorted(gaps)[len(gaps) // 2] < 0.06
        # The keepalive repeats the current PCMD.
        last = [r.command for r in peer.commands[-4:] if isinstance(r.command, at.Pcmd)]
        assert last and last[-1].roll == pytest.approx(0.25)
    seqs = [r.seq for r in peer.commands]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # one counter, no reuse
    assert seqs[0] == 1


async def test_comwdg_sent_after_watchdog_bit() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        assert peer.of_type(at.Comwdg) == []
        peer.state |= DroneState.COM_WATCHDOG
        await wait_until(lambda: bool(peer.of_type(at.Comwdg)), 1.0)
        assert drone.stats.comwdg_sent >= 1
        # The peer clears the bit on COMWDG; the client stops sending it.
        await asyncio.sleep(0.1)
        n = len(peer.of_type(at.Comwdg))
        await asyncio.sleep(0.2)
        assert len(peer.of_type(at.Comwdg)) == n


async def test_move_clamps_rejects_nan_and_falls_back_to_hover() -> None:
    async with FakePeer() as peer, peer.drone(pcmd_hold_s=0.2) as drone:
        drone.move(roll=2.0, pitch=-3.0, gaz=0.5, yaw=-0.1)
        await asyncio.sleep(0.05)
        pcmd = peer.of_type(at.Pcmd)[-1].command
        assert isinstance(pcmd, at.Pcmd) and pcmd.progressive
        assert (pcmd.roll, pcmd.pitch, pcmd.gaz) == (1.0, -1.0, 0.5)
        assert pcmd.yaw == pytest.approx(-0.1)
        with pytest.raises(ValueError, match="NaN"):
            drone.move(yaw=math.nan)
        # Not renewed within pcmd_hold_s: the keepalive sends hover (progressive flag 0).
        await asyncio.sleep(0.4)
        assert peer.of_type(at.Pcmd)[-1].command == at.HOVER
        drone.move(pitch=-0.2)
        drone.hover()
        await asyncio.sleep(0.05)
        assert peer.of_type(at.Pcmd)[-1].command == at.HOVER


async def test_takeoff_land_and_one_shot_commands_on_the_wire() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        drone.takeoff()
        await asyncio.sleep(0.1)
        assert peer.of_type(at.Ref)[-1].command == at.TAKEOFF
        assert drone.airborne
        drone.land()
        await asyncio.sleep(0.1)
        assert peer.of_type(at.Ref)[-1].command == at.LAND
        drone.flat_trim()
        with pytest.raises(CommandRefusedError):
            drone.calibrate_magnetometer()  # on the ground the firmware would ignore it
        peer.state |= DroneState.FLYING
        await wait_until(lambda: drone.flying)
        drone.calibrate_magnetometer()
        await asyncio.sleep(0.05)
        assert len(peer.of_type(at.Ftrim)) == 1
        assert [r.command for r in peer.of_type(at.Calib)] == [at.Calib(0)]


async def test_emergency_bit_held_until_state_changes() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        drone.emergency(hold_s=2.0)
        await asyncio.sleep(0.15)
        assert peer.of_type(at.Ref)[-1].command == at.EMERGENCY
        peer.state |= DroneState.EMERGENCY
        await asyncio.sleep(0.15)
        assert peer.of_type(at.Ref)[-1].command == at.LAND  # bit released after the toggle


async def test_emergency_toggle_also_leaves_emergency_and_hold_expires() -> None:
    peer_state = DroneState.EMERGENCY
    async with FakePeer() as peer, peer.drone() as drone:
        peer.state |= peer_state
        await wait_until(
            lambda: bool(drone.navdata_latest and drone.navdata_latest.state & peer_state)
        )
        # In emergency: the same bit toggles back to normal, held until the bit clears.
        drone.emergency(hold_s=2.0)
        await asyncio.sleep(0.15)
        assert peer.of_type(at.Ref)[-1].command == at.EMERGENCY
        peer.state &= ~peer_state
        await asyncio.sleep(0.15)
        assert peer.of_type(at.Ref)[-1].command == at.LAND
        # A drone that never reacts: the bit is released after hold_s, not held forever
        # (holding it would toggle the state again as soon as the drone took it).
        drone.emergency(hold_s=0.2)
        await asyncio.sleep(0.1)
        assert peer.of_type(at.Ref)[-1].command == at.EMERGENCY
        await asyncio.sleep(0.25)
        assert peer.of_type(at.Ref)[-1].command == at.LAND


async def test_flat_trim_refused_while_airborne() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        drone.takeoff()
        with pytest.raises(CommandRefusedError):
            drone.flat_trim()
        drone.land()
        peer.state |= DroneState.FLYING  # still flying by navdata after land() was sent
        await wait_until(lambda: drone.flying)
        with pytest.raises(CommandRefusedError):
            drone.flat_trim()
        peer.state &= ~DroneState.FLYING
        await wait_until(lambda: not drone.flying)
        drone.flat_trim()
        await asyncio.sleep(0.05)
        assert len(peer.of_type(at.Ftrim)) == 1


async def test_no_comwdg_in_bootstrap_mode() -> None:
    # navdata_demo=None: the client leaves the drone in bootstrap (header-only navdata).
    async with FakePeer() as peer, peer.drone(navdata_demo=None) as drone:
        peer.state |= DroneState.COM_WATCHDOG
        await asyncio.sleep(0.3)
        assert drone.navdata_latest is not None
        assert drone.navdata_latest.state & DroneState.NAVDATA_BOOTSTRAP
        assert peer.of_type(at.Comwdg) == []


# -- configuration handshake --------------------------------------------------------------


async def test_session_config_sets_up_multiconfig_then_config_ids_before_each_config() -> None:
    async with FakePeer() as peer, peer.drone(session_id="0a1b2c3d") as drone:
        await drone.use_camera("bottom")
        await drone.use_camera("front")
        await drone.configure("general:navdata_demo", "TRUE")
    ids = at.ConfigIds("0a1b2c3d", drone.profile_id, drone.application_id)
    cmds = [r.command for r in peer.commands if isinstance(r.command, at.Config | at.ConfigIds)]
    # Each CONFIG (resends included), from the very first one, follows CONFIG_IDS.
    assert cmds[0] == ids
    rest = cmds
    for i, c in enumerate(rest):
        if isinstance(c, at.Config):
            assert rest[i - 1] == ids, (i, rest)
    keys = [c.key for c in rest if isinstance(c, at.Config)]
    first = {k: keys.index(k) for k in keys}
    assert (
        first["custom:session_id"]
        < first["custom:profile_id"]
        < first["custom:application_id"]
        < first["video:video_channel"]
    )
    assert keys.count("custom:session_id") == 1 or all(  # set up once (resends aside)
        c.value == "0a1b2c3d" for c in rest if isinstance(c, at.Config) and "session" in c.key
    )
    channels = [c.value for c in rest if isinstance(c, at.Config) and c.key.startswith("video:")]
    assert channels[0] == "1" and channels[-1] == "0"  # 2.0: 1 = bottom, 0 = front


async def test_config_handshake_waits_for_ack_and_clears_it() -> None:
    async with FakePeer() as peer, peer.drone(navdata_demo=None) as drone:
        peer.ack_config = False

        async def ack_late() -> None:
            await asyncio.sleep(0.3)
            peer.ack_config = True  # the resent CONFIG is acknowledged

        task = asyncio.create_task(ack_late())
        t0 = monotonic_s()
        await drone.configure("general:navdata_demo", "FALSE")
        await task
        assert monotonic_s() - t0 >= 0.28
        configs = peer.of_type(at.Config)
        assert len(configs) >= 2  # resent while waiting
        acks = [r for r in peer.of_type(at.Ctrl) if r.command == at.Ctrl(5, 0)]
        assert acks and acks[-1].seq > configs[-1].seq
        assert not peer.state & DroneState.COMMAND_ACK


async def test_config_handshake_times_out_without_ack() -> None:
    async with (
        FakePeer(ack_config=False) as peer,
        peer.drone(navdata_demo=None, config_timeout_s=0.3) as drone,
    ):
        t0 = monotonic_s()
        # The first configure of a connection sets up the session first: that step names itself.
        with pytest.raises(ConfigHandshakeError, match="custom:session_id"):
            await drone.configure("general:navdata_demo", "TRUE")
        assert 0.25 < monotonic_s() - t0 < 1.5


async def test_stale_ack_is_cleared_before_a_new_config() -> None:
    async with FakePeer() as peer, peer.drone(navdata_demo=None) as drone:
        peer.state |= DroneState.COMMAND_ACK  # left over from someone else's command
        await asyncio.sleep(0.05)
        await drone.configure("general:navdata_demo", "TRUE")
        seqs = [(r.seq, type(r.command).__name__) for r in peer.commands]
        kinds = [k for _, k in seqs if k in ("Config", "Ctrl")]
        assert kinds[0] == "Ctrl"  # CTRL 5,0 went out before the CONFIG
        assert "Config" in kinds


# -- navdata filtering ---------------------------------------------------------------------


async def test_old_and_duplicate_sequences_dropped_and_counted() -> None:
    async with FakePeer(auto_stream=False) as peer:
        drone = peer.drone(navdata_demo=None, navdata_resend_s=5.0)

        async def first_packet() -> None:
            await peer.wait_client()
            peer.send(peer.packet(sequence=10, state=DroneState(0)))

        task = asyncio.create_task(first_packet())
        async with drone:
            await task

            def handled() -> int:
                s = drone.stats
                return s.navdata_received + s.navdata_dropped

            for seq in (11, 11, 9, 12, 12, 5):
                n = handled()
                peer.send(peer.packet(sequence=seq, state=DroneState(0)))
                await wait_until(lambda n=n: handled() == n + 1)  # type: ignore[misc]
            stats = drone.stats
            assert stats.navdata_received == 3  # 10, 11, 12
            assert stats.navdata_dropped_old == 4  # 11 again, 9, 12 again, 5
            latest = drone.navdata_latest
            assert latest is not None and latest.navdata.sequence == 12


async def test_sequence_filter_wraps_and_accepts_watchdog_reset() -> None:
    async with FakePeer(auto_stream=False) as peer:
        drone = peer.drone(navdata_demo=None, navdata_resend_s=5.0)

        async def first_packet() -> None:
            await peer.wait_client()
            peer.send(peer.packet(sequence=2**32 - 2, state=DroneState(0)))

        task = asyncio.create_task(first_packet())
        async with drone:
            await task
            for seq, state in (
                (2**32 - 1, DroneState(0)),
                (0, DroneState(0)),  # wrapped: newer
                (1, DroneState(0)),
                (2**31 + 5, DroneState(0)),  # half the circle away: treated as old
                (1, DroneState.COM_WATCHDOG),  # drone reset its counter: accepted
            ):
                n = drone.stats.navdata_received + drone.stats.navdata_dropped
                peer.send(peer.packet(sequence=seq, state=state))
                await wait_until(
                    lambda n=n: drone.stats.navdata_received + drone.stats.navdata_dropped > n  # type: ignore[misc]
                )
            assert drone.stats.navdata_received == 5
            assert drone.stats.navdata_dropped_old == 1
            latest = drone.navdata_latest
            assert latest is not None and latest.navdata.sequence == 1


def test_sequence_is_newer_rules() -> None:
    assert sequence_is_newer(2, 1)
    assert not sequence_is_newer(1, 1)
    assert not sequence_is_newer(1, 2)
    assert sequence_is_newer(0, 2**32 - 1)
    assert not sequence_is_newer(2**32 - 1, 0)


async def test_foreign_host_and_invalid_packets_ignored() -> None:
    loop = asyncio.get_running_loop()
    async with FakePeer(auto_stream=False) as peer:
        drone = peer.drone(navdata_demo=None, navdata_resend_s=5.0)

        async def first_packet() -> None:
            await peer.wait_client()
            peer.send(peer.packet(sequence=100, state=DroneState(0)))

        task = asyncio.create_task(first_packet())
        async with drone:
            await task
            # 127.0.0.2 is loopback on Linux but not the drone's address.
            foreign, _ = await loop.create_datagram_endpoint(
                asyncio.DatagramProtocol, local_addr=("127.0.0.2", 0)
            )
            try:
                assert peer.client_addr is not None
                foreign.sendto(
                    peer.packet(sequence=500, state=DroneState.FLYING),
                    ("127.0.0.1", peer.client_addr[1]),
                )
                await wait_until(lambda: drone.stats.navdata_dropped_foreign == 1)
            finally:
                foreign.close()
            good = peer.packet(sequence=101, state=DroneState(0))
            peer.send(b"\x00" * 40)  # bad magic
            peer.send(good[:-8])  # no checksum block
            corrupt = bytearray(good)
            corrupt[17] ^= 0xFF  # checksum mismatch
            peer.send(bytes(corrupt))
            await wait_until(lambda: drone.stats.navdata_dropped_invalid == 3)
            latest = drone.navdata_latest
            assert latest is not None and latest.navdata.sequence == 100
            assert not drone.flying  # the foreign "flying" packet changed nothing
            peer.send(good)  # and the channel keeps going
            await wait_until(lambda: drone.stats.navdata_received == 2)


async def test_link_lost_raised_from_stream_then_recovers() -> None:
    async with (
        FakePeer() as peer,
        peer.drone(navdata_timeout_s=0.3, navdata_resend_s=0.05) as drone,
    ):
        stream = drone.navdata()
        await stream.receive(timeout_s=1.0)
        peer.paused = True
        t0 = monotonic_s()
        starts = len(peer.start_times)
        with pytest.raises(LinkLostError):
            async for _ in stream:
                pass
        assert 0.2 < monotonic_s() - t0 < 1.5
        assert drone.stats.navdata_link_lost >= 1
        # Still lost: the next read waits one more timeout, then fails again.
        t1 = monotonic_s()
        with pytest.raises(LinkLostError):
            await stream.receive(timeout_s=2.0)
        assert 0.2 < monotonic_s() - t1 < 1.5
        # The client asked the drone to restart navdata while it was silent.
        assert len(peer.start_times) > starts
        peer.paused = False
        sample = await stream.receive(timeout_s=1.0)
        assert sample.received_s > t0


async def test_several_consumers_each_get_the_newest_sample() -> None:
    async with FakePeer() as peer, peer.drone() as drone:
        a, b = drone.navdata(), drone.navdata()
        sa = await a.receive(timeout_s=1.0)
        await asyncio.sleep(0.2)  # b is slow: ~10 packets went by
        sb = await b.receive(timeout_s=1.0)
        assert sb.navdata.sequence >= sa.navdata.sequence + 5  # newest, not a backlog
        await a.aclose()
        sb2 = await b.receive(timeout_s=1.0)
        assert sb2.navdata.sequence > sb.navdata.sequence


# -- leaving the block ---------------------------------------------------------------------


def _refs_after(peer: FakePeer, t_s: float) -> list[at.AtCommand]:
    return [r.command for r in peer.commands if isinstance(r.command, at.Ref) and r.t_s >= t_s]


async def test_land_sent_when_leaving_on_exception() -> None:
    async with FakePeer() as peer:
        drone = peer.drone(land_repeats=4)
        with pytest.raises(RuntimeError, match="boom"):
            async with drone:
                drone.takeoff()
                await asyncio.sleep(0.1)
                assert peer.of_type(at.Ref)[-1].command == at.TAKEOFF
                t_exit = monotonic_s()
                raise RuntimeError("boom")
        await asyncio.sleep(0.05)
        refs = _refs_after(peer, t_exit)
        assert refs.count(at.LAND) >= 4
        assert refs[-1] == at.LAND
        assert ardrone_tasks() == []
        n = len(peer.at_datagrams)
        await asyncio.sleep(0.1)
        assert len(peer.at_datagrams) == n  # sockets closed, keepalive gone


async def test_land_sent_when_cancelled() -> None:
    async with FakePeer() as peer:
        entered = asyncio.Event()

        async def mission() -> None:
            async with peer.drone(land_repeats=3) as drone:
                drone.takeoff()
                entered.set()
                await asyncio.sleep(10)

        task = asyncio.create_task(mission())
        await asyncio.wait_for(entered.wait(), 3.0)
        await asyncio.sleep(0.1)
        t_cancel = monotonic_s()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        await asyncio.sleep(0.05)
        refs = _refs_after(peer, t_cancel)
        # A keepalive sent just before the cancel may be read by the peer just after it:
        # judge from the first land on, which must never be followed by a take-off.
        assert at.LAND in refs
        after_land = refs[refs.index(at.LAND) :]
        assert after_land.count(at.LAND) >= 3 and at.TAKEOFF not in after_land
        assert refs[-1] == at.LAND
        assert ardrone_tasks() == []


async def test_land_sent_on_keyboard_interrupt_when_flying_by_navdata() -> None:
    async with FakePeer() as peer:
        with pytest.raises(KeyboardInterrupt):
            async with peer.drone(land_repeats=3) as drone:
                # Flying without our take-off (e.g. a previous session): navdata decides.
                peer.state |= DroneState.FLYING
                await wait_until(lambda: drone.flying)
                t_exit = monotonic_s()
                raise KeyboardInterrupt
        await asyncio.sleep(0.05)
        assert _refs_after(peer, t_exit).count(at.LAND) >= 3
        assert ardrone_tasks() == []


async def test_drone_frames_from_video_port(fixtures_dir: Path) -> None:
    data = (fixtures_dir / "real" / "pave-68.bin").read_bytes()

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            writer.write(data)
            await writer.drain()
            await asyncio.sleep(2.0)
        except (asyncio.CancelledError, ConnectionError):
            pass
        finally:
            writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    video_port = server.sockets[0].getsockname()[1]
    try:
        async with FakePeer() as peer:
            drone = Drone(
                "127.0.0.1",
                at_port=peer.at_port,
                navdata_port=peer.navdata_port,
                video_port=video_port,
                video=False,
            )
            async with drone:
                stream = drone.frames()  # starts the video channel
                frame = await stream.receive(timeout_s=2.0)
                assert frame.image.shape == (360, 640, 3)
                assert frame.frame_number >= 245401  # from the capture
                assert frame.received_s <= monotonic_s()
                assert drone.stats.video_connections == 1
            with pytest.raises(StopAsyncIteration):
                await stream.__anext__()
            assert ardrone_tasks() == []
    finally:
        server.close()
        await server.wait_closed()


# -- leaving emergency ---------------------------------------------------------------------


def _emergency_refs(peer: FakePeer) -> list[Received]:
    return [r for r in peer.of_type(at.Ref) if cast(at.Ref, r.command).emergency]


async def test_clear_emergency_toggles_once_when_landed_and_still() -> None:
    landed = Demo(ctrl_state=CtrlState.DEFAULT, altitude_m=0.0)
    async with FakePeer(demo=landed, toggle_emergency=True) as peer, peer.drone() as drone:
        peer.state |= DroneState.EMERGENCY
        await asyncio.sleep(0.1)
        t0 = monotonic_s()
        assert await drone.clear_emergency(settle_s=0.2, timeout_s=2.0)
        assert monotonic_s() - t0 >= 0.2  # it waited to see the drone still first
        assert not peer.state & DroneState.EMERGENCY
        await asyncio.sleep(0.1)  # a few keepalives after the change
        refs = [cast(at.Ref, r.command) for r in peer.of_type(at.Ref)]
        assert not any(r.takeoff for r in refs)
        first = _emergency_refs(peer)[0]
        # One rising edge: the bit is held, then dropped, never raised again.
        after = [r for r in peer.of_type(at.Ref) if r.seq > first.seq]
        bits = [bool(cast(at.Ref, r.command).emergency) for r in after]
        assert bits.count(True) < len(bits) and True not in bits[bits.index(False) :]
        assert not await drone.clear_emergency()  # not in emergency: nothing to do


@pytest.mark.parametrize(
    ("state", "demo"),
    [
        (DroneState.FLYING, Demo(ctrl_state=CtrlState.HOVERING, altitude_m=1.0)),
        (DroneState(0), Demo(ctrl_state=CtrlState.DEFAULT, altitude_m=0.9)),  # falling
        (DroneState(0), Demo(ctrl_state=CtrlState.DEFAULT, vz_m_s=-0.8)),
    ],
    ids=["flying", "high", "moving"],
)
async def test_clear_emergency_refuses_unless_on_the_ground(state: DroneState, demo: Demo) -> None:
    async with FakePeer(demo=demo, toggle_emergency=True) as peer, peer.drone() as drone:
        peer.state |= DroneState.EMERGENCY | state
        await asyncio.sleep(0.1)
        with pytest.raises(CommandRefusedError, match="not seen on the ground"):
            await drone.clear_emergency(timeout_s=0.4)
        assert _emergency_refs(peer) == []
        assert peer.state & DroneState.EMERGENCY


@pytest.mark.parametrize(("altitude_m", "level"), [(0.18, "info"), (1.2, "warning")])
async def test_a_cut_at_touchdown_height_is_logged_as_expected_a_cut_higher_up_warns(
    altitude_m: float, level: str
) -> None:
    flying = Demo(ctrl_state=CtrlState.FLYING, altitude_m=altitude_m)
    async with (
        FakePeer(state=DroneState.FLYING, demo=flying) as peer,
        peer.drone(navdata_demo=None) as drone,
    ):
        await asyncio.sleep(0.1)
        with structlog.testing.capture_logs() as logs:
            drone.emergency()
        rows = [r for r in logs if r["event"] == "emergency_toggled"]
        assert [r["log_level"] for r in rows] == [level]


def test_navdata_source_port_is_the_request_port_unless_configured() -> None:
    packet = build_navdata(Navdata(state=DroneState(0), sequence=5, options=(Demo(),)))
    default = NavdataChannel("127.0.0.1", 5554)
    default._datagram(packet, "127.0.0.1", 40000)
    default._datagram(packet, "127.0.0.2", 5554)
    assert default.stats.dropped_foreign == 2 and default.stats.received == 0
    default._datagram(packet, "127.0.0.1", 5554)
    assert default.stats.received == 1
    moved = NavdataChannel("127.0.0.1", 5554, source_port=40000)  # a fake answering elsewhere
    moved._datagram(packet, "127.0.0.1", 5554)
    moved._datagram(packet, "127.0.0.1", 40000)
    assert moved.stats.dropped_foreign == 1 and moved.stats.received == 1


def _feed(channel: NavdataChannel, *seqs: int) -> None:
    for seq in seqs:
        packet = build_navdata(Navdata(state=DroneState(0), sequence=seq, options=(Demo(),)))
        channel._datagram(packet, "127.0.0.1", 5554)


def test_a_restarted_counter_needs_a_run_and_a_quiet_link_and_a_jump_is_no_reboot() -> None:
    reboots: list[str] = []
    channel = NavdataChannel("127.0.0.1", 5554)
    channel.add_reboot_listener(reboots.append)
    _feed(channel, *range(5000, 5010))
    _feed(channel, 1, 2, 3, 4)  # behind, but genuine packets just arrived: late ones
    assert channel.stats.dropped_old == 4 and channel.stats.sequence_restarts == 0
    time.sleep(0.25)  # nothing accepted for a while: a restart now counts after 3 packets
    _feed(channel, 1, 2)
    assert channel.stats.sequence_restarts == 0
    _feed(channel, 3)
    assert channel.stats.sequence_restarts == 1 and channel.stats.reboots == 1
    assert reboots and "restarted at 1" in reboots[0]
    assert channel.latest.value is not None and channel.latest.value.navdata.sequence == 3
    _feed(channel, 4)
    assert channel.stats.received == 10 + 2
    # Far ahead: one packet is a forgery (dropped); a confirmed run after a quiet link is a
    # resync, not a reboot.
    _feed(channel, 10_000_000)
    assert channel.stats.dropped_jump == 1
    time.sleep(0.25)
    _feed(channel, 20_000_001, 20_000_002)  # not a continuation of the forged one
    assert channel.stats.sequence_restarts == 1
    _feed(channel, 20_000_003)
    assert channel.stats.sequence_restarts == 2 and channel.stats.reboots == 1
