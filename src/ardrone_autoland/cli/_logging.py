"""structlog set-up for the CLI: pretty on a terminal, JSON lines otherwise.

On a terminal `fly` keeps one live status line at the bottom (`STATUS_LINE`). A log line
written while it is shown would land in the middle of it, so the CLI's logger clears the
status line, writes the log line, and draws the status line again below it.
"""

from __future__ import annotations

import logging
import sys
import threading
from typing import Any, TextIO

import structlog


class StatusLine:
    """The one line rewritten in place at the bottom of a terminal (``\\r``, no newline)."""

    def __init__(self) -> None:
        self.text = ""
        self.width = 0
        # Log lines may come from worker threads (vision runs off the event loop).
        self.lock = threading.RLock()

    def draw(self, text: str, file: TextIO | None = None) -> None:
        out = file if file is not None else sys.stderr
        with self.lock:
            self.text = text
            self.width = max(self.width, len(text))
            out.write("\r" + text.ljust(self.width))
            out.flush()

    def clear(self, file: TextIO | None = None) -> None:
        """Erase the line and forget it (the cursor stays at the start of the line)."""
        out = file if file is not None else sys.stderr
        with self.lock:
            if self.width:
                out.write("\r" + " " * self.width + "\r")
                out.flush()
            self.text = ""
            self.width = 0

    def write_above(self, line: str, file: TextIO) -> None:
        """Write a full line above the status line: erase it, write, draw it again."""
        with self.lock:
            shown = self.text if file is sys.stderr else ""
            if shown:
                file.write("\r" + " " * self.width + "\r")
            file.write(line + "\n")
            if shown:
                file.write(shown.ljust(self.width))
            file.flush()


STATUS_LINE = StatusLine()


class _LineLogger:
    """structlog's PrintLogger, but each line goes above the status line."""

    def __init__(self, file: TextIO) -> None:
        self._file = file

    def msg(self, message: str) -> None:
        STATUS_LINE.write_above(message, self._file)

    log = debug = info = warn = warning = error = err = critical = exception = fatal = msg
    failure = msg


def _logger_factory(file: TextIO) -> Any:
    def factory(*_args: Any) -> _LineLogger:
        return _LineLogger(file)

    return factory


def configure_logging(*, json_lines: bool | None = None, level: int = logging.INFO) -> None:
    """Configure structlog once for a CLI process.

    ``json_lines=None`` picks JSON when stderr is not a terminal.
    """
    if json_lines is None:
        json_lines = not sys.stderr.isatty()
    renderer: structlog.typing.Processor = (
        structlog.processors.JSONRenderer() if json_lines else structlog.dev.ConsoleRenderer()
    )
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=_logger_factory(sys.stderr),
        # Not cached: commands also run in-process (click's CliRunner, library users), and
        # a cached logger would ignore any later configuration such as capture_logs().
        cache_logger_on_first_use=False,
    )
