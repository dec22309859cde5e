"""Latest-value broadcast and the async streams read from it.

Telemetry and video are "newest wins": a consumer that is slow gets the most recent value,
never a backlog, and a channel never buffers without bound. One `Latest` per channel holds
the newest value and a version number; each `LatestStream` remembers the last version it
returned, so any number of consumers can read the same channel independently.

End of data is typed (anyio's ``abc/_streams.py`` pattern):

* the channel closed normally: ``__anext__`` raises ``StopAsyncIteration`` (``async for``
  ends), ``receive()`` raises `StreamClosedError`;
* the channel failed: both raise the channel's error (e.g. `LinkLostError`);
* the consumer closed its own stream: both raise `StreamClosedError`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from types import TracebackType
from typing import Generic, TypeVar

import structlog

from ardrone_autoland.errors import StreamClosedError

log = structlog.get_logger(__name__)

T = TypeVar("T")

__all__ = ["Latest", "LatestStream", "cancel_and_wait"]


class Latest(Generic[T]):
    """The newest value of a channel, with wake-ups for whoever waits for a newer one."""

    __slots__ = ("_closed", "_error", "_value", "_version", "_waiters")

    def __init__(self) -> None:
        self._value: T | None = None
        self._version = 0
        self._closed = False
        self._error: BaseException | None = None
        self._waiters: set[asyncio.Future[None]] = set()

    @property
    def version(self) -> int:
        """How many values were published so far (0 = none yet)."""
        return self._version

    @property
    def value(self) -> T | None:
        """The newest value, or None before the first."""
        return self._value

    @property
    def closed(self) -> bool:
        return self._closed

    def publish(self, value: T) -> None:
        if self._closed:
            return
        self._value = value
        self._version += 1
        self._wake()

    def close(self, error: BaseException | None = None) -> None:
        """End the channel; waiting and later readers see `error` or a clean end."""
        if self._closed:
            return
        self._closed = True
        self._error = error
        self._wake()

    def _wake(self) -> None:
        waiters, self._waiters = self._waiters, set()
        for fut in waiters:
            if not fut.done():
                fut.set_result(None)

    def _check_open(self) -> None:
        if self._closed:
            if self._error is not None:
                raise self._error
            raise StopAsyncIteration

    def _waiter(self) -> asyncio.Future[None]:
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.add(fut)
        return fut

    async def wait_newer(self, version: int, timeout_s: float | None = None) -> tuple[int, T]:
        """Wait until a value newer than `version` exists; return (version, value).

        Raises TimeoutError after `timeout_s`, StopAsyncIteration at a clean end, or the
        channel's error.
        """
        return await _wait(self, lambda: version, lambda: False, timeout_s, None)

    def stream(self) -> LatestStream[T]:
        return LatestStream(self)


class LatestStream(Generic[T]):
    """One consumer's view of a `Latest`: each read returns a value newer than the last.

    A new stream starts at the current version, so its first read waits for a fresh value
    rather than returning one that may be long stale.
    """

    def __init__(self, source: Latest[T]) -> None:
        self._source = source
        self._seen = source.version
        self._closed = False
        self._wake: asyncio.Future[None] | None = None

    def __aiter__(self) -> LatestStream[T]:
        return self

    async def __anext__(self) -> T:
        return await self._next(None)

    async def receive(self, timeout_s: float | None = None) -> T:
        """Like ``__anext__`` but a clean end raises `StreamClosedError`; TimeoutError on
        `timeout_s`."""
        try:
            return await self._next(timeout_s)
        except StopAsyncIteration:
            raise StreamClosedError("channel closed") from None

    async def _next(self, timeout_s: float | None) -> T:
        version, value = await _wait(
            self._source, lambda: self._seen, lambda: self._closed, timeout_s, self._set_wake
        )
        self._seen = version
        return value

    def _set_wake(self, fut: asyncio.Future[None] | None) -> None:
        self._wake = fut

    async def aclose(self) -> None:
        if self._closed:
            return
        self._closed = True
        # Wake a reader blocked in another task; it sees `_closed` and raises.
        if self._wake is not None and not self._wake.done():
            self._wake.set_result(None)

    @property
    def closed(self) -> bool:
        return self._closed

    async def __aenter__(self) -> LatestStream[T]:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()


async def _wait(
    source: Latest[T],
    seen: Callable[[], int],
    consumer_closed: Callable[[], bool],
    timeout_s: float | None,
    on_wait: Callable[[asyncio.Future[None] | None], None] | None,
) -> tuple[int, T]:
    loop = asyncio.get_running_loop()
    deadline = None if timeout_s is None else loop.time() + timeout_s
    while True:
        if consumer_closed():
            raise StreamClosedError("stream was closed by its consumer")
        if source._version > seen():
            assert source._value is not None
            return source._version, source._value
        source._check_open()
        remaining = None if deadline is None else deadline - loop.time()
        if remaining is not None and remaining <= 0:
            raise TimeoutError
        fut = source._waiter()
        if on_wait is not None:
            on_wait(fut)
        try:
            async with asyncio.timeout(remaining):
                await fut
        finally:
            source._waiters.discard(fut)
            if on_wait is not None:
                on_wait(None)


async def cancel_and_wait(task: asyncio.Task[object] | None) -> None:
    """Cancel a channel task and wait for it to finish, without swallowing our own
    cancellation: `asyncio.wait` never raises the task's outcome, only our CancelledError.
    """
    if task is None or task.done():
        if task is not None and not task.cancelled() and task.exception() is not None:
            log.error("channel_task_failed", task=task.get_name(), error=repr(task.exception()))
        return
    # Cancel until it is done: a task may catch one CancelledError (3.11's wait_for can
    # swallow it), and close() must never hang on it.
    while not task.done():
        task.cancel()
        await asyncio.wait([task], timeout=0.5)
    if not task.cancelled() and task.exception() is not None:
        # Closing must go on whatever a task died of; say so rather than raise here.
        log.error("channel_task_failed", task=task.get_name(), error=repr(task.exception()))
