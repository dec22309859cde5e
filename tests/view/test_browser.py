"""The view in a real headless Chromium, during `autoland fly --sim --view` and in
`autoland view` of the recorded flight."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from view_helpers import AutolandProcess, fly_with_view, read_records, save_screenshot

pytestmark = pytest.mark.slow

PHASES = {"APPROACH", "SEARCH", "CENTER", "ALIGN", "DESCEND", "TOUCHDOWN"}


def _sample(page: Any) -> dict[str, Any]:
    """What the numbers panel shows, read in one go."""
    sample: dict[str, Any] = page.evaluate(
        """() => ({
            t_s: document.getElementById('num-t').dataset.tS,
            x: document.getElementById('num-x').textContent,
            y: document.getElementById('num-y').textContent,
            h: document.getElementById('num-h').textContent,
            dist: document.getElementById('num-dist').textContent,
            phase: document.getElementById('phase').textContent,
        })"""
    )
    return sample


def _ticks_by_time(records: list[dict[str, Any]]) -> dict[float, dict[str, Any]]:
    return {round(float(r["t_s"]), 6): r for r in records if r["kind"] == "tick"}


def _phase_at(records: list[dict[str, Any]], t_s: float) -> str:
    phase = "preflight"
    for r in records:
        if r["kind"] == "phase" and r["t_s"] <= t_s + 1e-9:
            phase = r["phase"]
    return phase


@pytest.fixture(scope="module")
def live_flight(browser: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One read-only `fly --sim --view` watched by the browser from start to end."""
    tmp = tmp_path_factory.mktemp("live")
    proc, url, record = fly_with_view(tmp)
    page = browser.new_page(viewport={"width": 1000, "height": 900})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    out: dict[str, Any] = {"record": record, "url": url, "errors": errors, "samples": []}
    try:
        page.goto(url)
        page.wait_for_selector('#video[data-marker-drawn="1"]', timeout=60_000)
        page.wait_for_function(
            "phases => phases.includes(document.getElementById('phase').textContent)",
            arg=sorted(PHASES),
        )
        out["buttons"] = page.locator("#land-now, #emergency, #controls button").count()
        out["command_status"] = page.evaluate(
            """async () => {
                const tries = [
                  {}, {'X-Autoland-Token': 'guess'}, {'X-Autoland-Token': ''},
                ];
                const codes = [];
                for (const h of tries) {
                  const r = await fetch('/api/command', {method: 'POST',
                    headers: {'Content-Type': 'application/json', ...h},
                    body: JSON.stringify({action: 'land'})});
                  codes.push(r.status);
                }
                return codes;
            }"""
        )
        screenshot_taken = False
        deadline = time.monotonic() + 60.0
        while proc.proc.poll() is None and time.monotonic() < deadline:
            sample = _sample(page)
            if sample["t_s"]:
                out["samples"].append(sample)
            drawn = page.get_attribute("#video", "data-marker-drawn") == "1"
            if not screenshot_taken and drawn and sample["phase"] == "DESCEND":
                out["screenshot"] = save_screenshot(page, tmp, "view-live-landing.png")
                out["marker_in_screenshot"] = True
                screenshot_taken = True
            time.sleep(0.25)
        out["stats"] = page.evaluate(
            "({frames: __view.frames, markerFrames: __view.markerFrames, "
            "delays: __view.delays_s.slice(), plotInk: (() => { const c = "
            "document.getElementById('plot'); const d = c.getContext('2d').getImageData(0, 0, "
            "c.width, c.height).data; let n = 0; for (let i = 3; i < d.length; i += 4) "
            "n += d[i] > 0; return n; })()})"
        )
        out["final_text"] = page.inner_text("#outcome")
    finally:
        out["code"] = proc.wait(timeout_s=60.0)
        page.close()
    out["stdout"] = proc.stdout
    out["records"] = read_records(record)
    return out


def test_live_page_shows_the_marker_outline_phase_and_plots(live_flight: dict[str, Any]) -> None:
    assert not live_flight["errors"], live_flight["errors"]
    stats = live_flight["stats"]
    assert stats["frames"] >= 30, stats["frames"]
    assert stats["markerFrames"] >= 10
    assert stats["plotInk"] > 2000, "the x/y/height plot drew nothing"
    phases = {s["phase"] for s in live_flight["samples"]}
    assert phases & {"CENTER", "ALIGN", "DESCEND"}, phases
    assert live_flight.get("marker_in_screenshot"), "no DESCEND frame with the marker drawn"
    shot = live_flight["screenshot"]
    assert shot.stat().st_size > 20_000
    assert "flight over: landed" in live_flight["final_text"]


def test_live_numbers_match_the_flights_own_records(live_flight: dict[str, Any]) -> None:
    ticks = _ticks_by_time(live_flight["records"])
    tick_times = sorted(ticks)
    period = 1.0 / 30.0
    samples = [s for s in live_flight["samples"] if s["x"] != "–"]
    assert len(samples) >= 10, samples
    for s in samples:
        t = round(float(s["t_s"]), 6)
        nearest = min(tick_times, key=lambda k: abs(k - t))
        assert abs(nearest - t) <= period, (t, nearest)  # within a tick (exact in practice)
        x, y, z = ticks[nearest]["estimate"]["position_m"]
        assert float(s["x"]) == pytest.approx(x * 100, abs=0.051), s
        assert float(s["y"]) == pytest.approx(y * 100, abs=0.051), s
        assert float(s["h"]) == pytest.approx(z, abs=0.0006), s
        assert float(s["dist"]) == pytest.approx((x * x + y * y) ** 0.5 * 100, abs=0.051)
        assert s["phase"] == _phase_at(live_flight["records"], ticks[nearest]["t_s"])


def test_read_only_view_has_no_buttons_and_the_endpoint_refuses(
    live_flight: dict[str, Any],
) -> None:
    assert live_flight["buttons"] == 0
    assert live_flight["command_status"] == [403, 403, 403]
    events = [r for r in live_flight["records"] if r["kind"] == "event"]
    assert not [e for e in events if e["event"] == "view_command"]
    # The landing went on as without the view: on the marker, exit 0.
    assert live_flight["code"] == 0, live_flight["stdout"]
    assert "landed" in live_flight["stdout"]


def test_land_now_lands_the_drone_through_the_ctrl_c_path(browser: Any, tmp_path: Path) -> None:
    proc, url, record = fly_with_view(tmp_path, "--view-control")
    page = browser.new_page()
    try:
        page.goto(url)
        page.wait_for_selector('#video[data-marker-drawn="1"]', timeout=60_000)
        # Generous timeouts: under load (2 shared cores) the take-off alone can take 30 s.
        page.wait_for_function(
            "() => Number(document.getElementById('num-h').textContent) > 0.7", timeout=90_000
        )
        height_at_press = float(page.inner_text("#num-h"))
        page.click("#land-now")
        page.wait_for_function(
            "() => document.getElementById('outcome').textContent.startsWith('sent: land')",
            timeout=60_000,
        )
    finally:
        code = proc.wait(timeout_s=60.0)
        page.close()
    assert code == 130, proc.stdout  # the Ctrl-C exit: interrupted, landed
    assert "interrupted: landed" in proc.stdout
    summary = json.loads((record / "summary.json").read_text())
    assert summary["outcome"] == "interrupted" and summary["landed"] is True
    records = read_records(record)
    commands = [r for r in records if r.get("event") == "view_command"]
    assert [c["action"] for c in commands] == ["land"]
    # It landed where it was, not by finishing the approach: no TOUCHDOWN phase, and the
    # last ticks before the press were well above the touchdown height.
    assert "TOUCHDOWN" not in [r["phase"] for r in records if r["kind"] == "phase"]
    assert height_at_press > 0.6
    assert any(r.get("event") == "landing_on_error" for r in records)


def test_emergency_needs_confirmation_then_cuts_the_motors(browser: Any, tmp_path: Path) -> None:
    proc, url, record = fly_with_view(tmp_path, "--view-control")
    page = browser.new_page()
    try:
        page.goto(url)
        page.wait_for_selector('#video[data-marker-drawn="1"]', timeout=60_000)
        page.click("#emergency")
        assert page.is_visible("#confirm")
        page.click("#confirm-no")
        assert not page.is_visible("#confirm")
        time.sleep(0.5)
        assert proc.proc.poll() is None, "cancel must not stop the flight"
        page.click("#emergency")
        page.click("#confirm-yes")
    finally:
        code = proc.wait(timeout_s=60.0)
        page.close()
    assert code == 4, proc.stdout  # the second Ctrl-C exit
    assert "emergency: motors cut" in proc.stdout
    records = read_records(record)
    assert [r["action"] for r in records if r.get("event") == "view_command"] == ["emergency"]


def test_recorded_flight_opens_in_autoland_view_and_scrubs(
    browser: Any, live_flight: dict[str, Any], tmp_path: Path
) -> None:
    record = live_flight["record"]
    records = live_flight["records"]
    ticks = [r for r in records if r["kind"] == "tick"]
    viewer = AutolandProcess("view", str(record), "--view-port", "0", cwd=tmp_path)
    page = browser.new_page(viewport={"width": 1000, "height": 900})
    try:
        url = viewer.wait_for_url()
        page.goto(url)
        page.wait_for_selector('body[data-ready="1"]')
        page.wait_for_selector("#video[data-frame-index]")
        assert page.locator("#land-now, #emergency").count() == 0
        n = int(page.get_attribute("#slider", "max") or 0)
        assert n == len(ticks) - 1
        positions = []
        for index in (0, n // 3, (2 * n) // 3, n):
            page.evaluate(
                "i => { const s = document.getElementById('slider'); s.value = i; "
                "s.dispatchEvent(new Event('input')); }",
                index,
            )
            page.wait_for_function(f"document.getElementById('slider').dataset.index === '{index}'")
            sample = _sample(page)
            tick = ticks[index]
            x, _, z = tick["estimate"]["position_m"]
            assert float(sample["t_s"]) == pytest.approx(tick["t_s"], abs=1e-6)
            assert float(sample["x"]) == pytest.approx(x * 100, abs=0.051)
            assert float(sample["h"]) == pytest.approx(z, abs=0.0006)
            page.wait_for_function(
                "() => document.getElementById('video').dataset.frameIndex !== undefined"
            )
            positions.append(page.get_attribute("#video", "data-frame-index"))
        assert len(set(positions)) == 4, positions  # each scrub showed another frame
        # Play moves the slider on; pause stops it.
        page.evaluate(
            "() => { const s = document.getElementById('slider'); s.value = 0; "
            "s.dispatchEvent(new Event('input')); }"
        )
        page.click("#play")
        time.sleep(1.0)
        page.click("#play")
        moved = int(page.get_attribute("#slider", "data-index") or 0)
        time.sleep(0.5)
        assert moved > 10
        assert int(page.get_attribute("#slider", "data-index") or 0) == moved
        save_screenshot(page, tmp_path, "view-replay.png")
    finally:
        page.close()
        viewer.proc.terminate()  # our own child: Ctrl-C-like stop
        viewer.wait(timeout_s=20.0)
