"""Shared test fixtures: where the real captures live."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

ROOT = Path(__file__).resolve().parents[1]
# The team's shared fixtures sit beside the checkout (../shared/fixtures), in CI too.
SHARED_FIXTURES = ROOT.parent / "shared" / "fixtures"


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    if not SHARED_FIXTURES.is_dir():
        pytest.fail(f"real fixtures not found at {SHARED_FIXTURES}")
    return SHARED_FIXTURES


@pytest.fixture(autouse=True)
def _structlog_defaults() -> Iterator[None]:
    # CLI commands run in-process (CliRunner) configure structlog globally, e.g. filtering
    # below INFO; put the defaults back so no test sees another test's logging set-up.
    yield
    structlog.reset_defaults()


@pytest.fixture(autouse=True)
def _signal_dispositions() -> Iterator[None]:
    # `autoland fly` run in-process ignores SIGINT and SIGTERM once its outcome is decided
    # (a late signal must not change the exit status). Child processes inherit ignored
    # signals, so a later test's `autoland sim` or client could no longer be stopped.
    saved = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)
