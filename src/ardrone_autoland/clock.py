"""The one place that reads the wall clock. Everything else takes time as an argument."""

import time


def monotonic_s() -> float:
    """Seconds on a monotonic clock (for the asyncio adapters and the mission runner)."""
    return time.monotonic()


def unix_s() -> float:
    """Wall-clock seconds since 1970: only to compare with another program's clock on the
    same machine (the view's capture-to-display delay against the browser's Date.now())."""
    return time.time()
