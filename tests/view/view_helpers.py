"""Helpers for the view's tests: `autoland fly --sim --view` and `autoland view` in a
subprocess, screenshots kept as artifacts."""

from __future__ import annotations

import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
# Screenshots the browser tests take; the folder is in .gitignore.
ARTIFACTS = ROOT / "artifacts" / "view"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
_URL = re.compile(r"^view: (http://\S+)$")


class AutolandProcess:
    """`python -m ardrone_autoland ARGS` with its stderr read in a thread."""

    def __init__(self, *args: str, cwd: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ardrone_autoland", *args],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.stderr_lines: list[str] = []
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._stdout: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._out_reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._out_reader.start()
        self.stdout = ""

    def _read_stdout(self) -> None:
        assert self.proc.stdout is not None
        self._stdout.extend(self.proc.stdout)

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr_lines.append(line.rstrip("\n"))
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)

    def wait_for_url(self, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if line is None:
                break
            match = _URL.match(line)
            if match:
                return match.group(1)
        self.kill()
        raise AssertionError("no view URL printed:\n" + "\n".join(self.stderr_lines[-30:]))

    def wait(self, timeout_s: float = 120.0) -> int:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self._reader.join(timeout=5.0)
        self._out_reader.join(timeout=5.0)
        self.stdout = "".join(self._stdout)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()  # our own child, by its handle
            self.proc.wait(timeout=10.0)

    def log_events(self) -> list[dict[str, Any]]:
        events = []
        for line in self.stderr_lines:
            if line.startswith("{"):
                try:
                    events.append(json.loads(line))
                except json.JSONDecodeError:
                    continue
        return events


def fly_with_view(tmp: Path, *extra: str) -> tuple[AutolandProcess, str, Path]:
    record = tmp / "flight"
    proc = AutolandProcess(
        "fly",
        "--sim",
        "--view",
        "--view-port",
        "0",
        "--record",
        str(record),
        "--log-json",
        *extra,
        cwd=tmp,
    )
    return proc, proc.wait_for_url(), record


def read_records(record: Path) -> list[dict[str, Any]]:
    with (record / "flight.jsonl").open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def save_screenshot(page: Any, tmp: Path, name: str) -> Path:
    """A PNG of the page, under the test's tmp dir and artifacts/view/."""
    path = tmp / name
    page.screenshot(path=str(path), full_page=True)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / name).write_bytes(path.read_bytes())
    return path
