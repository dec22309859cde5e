"""Sliding windows of time-stamped samples, shared by the in-flight fits."""

from __future__ import annotations

from typing import TypeVar

_T = TypeVar("_T", bound=tuple[float, ...])


def recent(items: tuple[_T, ...], now_s: float, span_s: float) -> tuple[_T, ...]:
    """The samples (oldest first, time in their first field) no older than ``span_s``."""
    start = 0
    while start < len(items) and items[start][0] < now_s - span_s:
        start += 1
    return items[start:]
