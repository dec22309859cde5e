"""The one place that reads the wall clock. Everything else takes time as an argument."""

import time


def monotonic_s() -> float:
    """Seconds on a monotonic clock (for the asyncio adapters and the mission runner)."""
    return time.monotonic()
