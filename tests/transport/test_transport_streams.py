"""Latest-value streams: newest wins, several consumers, typed ends."""

from __future__ import annotations

import asyncio

import pytest

from ardrone_autoland.errors import LinkLostError, StreamClosedError
from ardrone_autoland.transport.streams import Latest


async def test_new_stream_waits_for_a_fresh_value() -> None:
    latest: Latest[int] = Latest()
    latest.publish(1)
    stream = latest.stream()
    with pytest.raises(TimeoutError):
        await stream.receive(timeout_s=0.02)
    latest.publish(2)
    assert await stream.receive(timeout_s=1.0) == 2


async def test_slow_consumer_gets_newest_not_backlog_and_consumers_are_independent() -> None:
    latest: Latest[int] = Latest()
    fast, slow = latest.stream(), latest.stream()
    for i in range(10):
        latest.publish(i)
        assert await fast.receive(timeout_s=1.0) == i
    assert await slow.receive(timeout_s=1.0) == 9  # one read, the newest
    latest.publish(10)
    assert await slow.receive(timeout_s=1.0) == 10
    assert await fast.receive(timeout_s=1.0) == 10


async def test_waiting_readers_all_wake_on_publish() -> None:
    latest: Latest[str] = Latest()
    streams = [latest.stream() for _ in range(3)]
    tasks = [asyncio.create_task(s.receive(timeout_s=1.0)) for s in streams]
    await asyncio.sleep(0.01)
    latest.publish("x")
    assert await asyncio.gather(*tasks) == ["x", "x", "x"]


async def test_clean_end_stops_iteration_and_receive_raises_closed() -> None:
    latest: Latest[int] = Latest()
    stream = latest.stream()

    async def consume() -> list[int]:
        return [v async for v in stream]

    task = asyncio.create_task(consume())
    await asyncio.sleep(0.01)
    latest.publish(1)
    await asyncio.sleep(0.01)
    latest.close()
    assert await asyncio.wait_for(task, 1.0) == [1]
    with pytest.raises(StreamClosedError):
        await latest.stream().receive()


async def test_channel_error_reaches_readers() -> None:
    latest: Latest[int] = Latest()
    stream = latest.stream()
    task = asyncio.create_task(stream.__anext__())
    await asyncio.sleep(0.01)
    latest.close(LinkLostError("gone"))
    with pytest.raises(LinkLostError):
        await task


async def test_aclose_wakes_a_blocked_reader_with_stream_closed() -> None:
    latest: Latest[int] = Latest()
    stream = latest.stream()
    task = asyncio.create_task(stream.receive())
    await asyncio.sleep(0.01)
    await stream.aclose()
    with pytest.raises(StreamClosedError):
        await asyncio.wait_for(task, 1.0)
    with pytest.raises(StreamClosedError):
        await stream.__anext__()
    # Other consumers of the same channel are not affected.
    other = latest.stream()
    latest.publish(5)
    assert await other.receive(timeout_s=1.0) == 5


async def test_stream_as_context_manager_closes() -> None:
    latest: Latest[int] = Latest()
    async with latest.stream() as stream:
        latest.publish(1)
        assert await stream.receive(timeout_s=1.0) == 1
    assert stream.closed


async def test_cancel_and_wait_finishes_a_task_that_swallows_one_cancel() -> None:
    import asyncio

    from ardrone_autoland.transport.streams import cancel_and_wait

    swallowed = 0

    async def stubborn() -> None:
        nonlocal swallowed
        while True:
            try:
                await asyncio.sleep(10)
            except asyncio.CancelledError:
                if swallowed:
                    raise
                swallowed += 1  # what 3.11's wait_for does when a cancel races completion

    task = asyncio.create_task(stubborn())
    await asyncio.sleep(0)
    async with asyncio.timeout(5):
        await cancel_and_wait(task)
    assert task.cancelled()
    assert swallowed == 1
