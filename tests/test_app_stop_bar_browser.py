"""The Stop bar in real Chromium: always in reach, from any browser, within one control period.

A therapist stops a simulation preview with the side panel scrolled to its bottom, with the
panel minimized, and by the Esc key; a second, watching browser stops a grasp on the
emulated glove; and Stop works over the open "Start the glove?" confirmation. Each time the
Stop button must be the element under the pointer at its centre (nothing covers it), the
release must be commanded within one control period of the press reaching the app (at most
one more command after it), and the
stop is logged with the browser's address. Screenshots land in test-artifacts/.
"""

from __future__ import annotations

import time
import urllib.error
import urllib.request

import pytest

from app import requests as rq
from app.config import AppConfig
from app.wiring import build_app
from tests.browser_util import (
    OPERATORS,
    assert_page_plain,
    choose,
    field,
    open_app,
    wait_until,
    with_operators,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

STOP = "Stop (Esc key)"


def _stop_button(page):
    return page.get_by_role("button", name=STOP)


def _press_stop(page) -> float:
    """Press Stop with the pointer at its centre (where `_assert_stop_in_reach` found it on
    top): a real press, without Playwright's waits for a still page, which on a software-
    rendered 3D scene under load take seconds. Returns when the press began (monotonic)."""
    box = _stop_button(page).bounding_box()
    assert box is not None
    began = time.monotonic()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    return began


def _assert_stop_in_reach(page) -> None:
    """The Stop button is inside the window and is what a click at its centre hits."""
    button = _stop_button(page)
    box = button.bounding_box()
    size = page.viewport_size
    assert box is not None and size is not None
    assert box["x"] >= 0 and box["y"] >= 0
    assert box["x"] + box["width"] <= size["width"]
    assert box["y"] + box["height"] <= size["height"]
    assert box["width"] >= 150 and box["height"] >= 60        # large, not a small icon
    hit = page.evaluate(
        "([x, y]) => { const e = document.elementFromPoint(x, y);"
        " return e && e.closest('#exoglove-stop-button') !== null; }",
        [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2])
    assert hit, "something covers the Stop button"
    assert button.is_enabled()


def _start_preview(page, app) -> int:
    """Start a preview from the Grasp tab and wait until it moves; the runner's periods."""
    page.get_by_role("tab", name="Grasp").click()
    page.get_by_role("button", name="Preview in simulation").click()
    wait_until(lambda: app.state.trial.phase == "running", what="preview running")
    runner = app.sim_runner
    start = runner.counters.periods
    wait_until(lambda: runner.counters.periods >= start + 3, timeout_s=30,
               what="the preview under way")
    return runner.counters.periods


def _assert_stopped_within_a_period(app, runner, pressed_after: float, how: str,
                                    began: float | None = None) -> None:
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=20, what="the grasp ended")
    result = runner.last_result
    reached = app.stop_clicked_at
    arrived = reached is not None and reached > pressed_after
    took = f", {reached - began:.2f} s after the press began" if (
        arrived and began is not None and reached is not None) else ""
    assert result is not None and result.status == "stopped", (
        f"{result}; the press reached the app: {arrived}{took}")
    assert reached is not None and reached > pressed_after
    # Within one control period: the runner sent at most one more command after the press
    # reached it (counted in periods, not timed: the box's load must not decide a test).
    assert runner.last_stop_command_at is not None and runner.last_stop_command_at >= reached
    assert runner.stop_requested_period is not None and runner.last_stop_period is not None
    assert 0 <= runner.last_stop_period - runner.stop_requested_period <= 1
    assert app.wait_idle()
    words = {"button": "Stop button", "key": "Esc key"}[how]
    details = [e.detail for e in app.store.events(session_id=app.state.session_id)
               if e.kind == "operator_action"]
    assert f"stop: {words} pressed in the browser at 127.0.0.1" in details, details


@pytest.fixture()
def sim_app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8330, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           trial_duration_s=20.0, export_dir=str(tmp_path / "exports"))
                                 )).start()
    yield a
    a.stop()


def test_stop_in_reach_scrolled_collapsed_and_by_the_esc_key(sim_app, chromium,
                                                              artifacts_dir):
    app = sim_app
    # A short window, so that the side panel must scroll.
    page = open_app(chromium, app.port, width=1100, height=560)
    wait_until(lambda: len(app.views) == 1, what="the browser's view")
    cid = next(iter(app.views))
    app.submit(rq.CreatePatient(cid, code="P-0101", hand_side="right"))
    page.get_by_text("Patient: P-0101").first.wait_for(timeout=15_000)
    _assert_stop_in_reach(page)
    runner = app.sim_runner
    assert runner is not None

    # 1. The panel scrolled to its bottom: the top bar is out of sight, Stop is not.
    _start_preview(page, app)
    panel = page.locator(".mantine-ScrollArea-viewport").first
    panel.hover()
    for _ in range(12):
        page.mouse.wheel(0, 400)
    wait_until(lambda: panel.evaluate("e => e.scrollTop + e.clientHeight >= "
                                      "e.scrollHeight - 2 && e.scrollTop > 0"),
               what="the panel scrolled to its bottom")
    assert not page.get_by_text("Now:").first.is_visible() or \
        page.get_by_text("Now:").first.bounding_box()["y"] < 0
    _assert_stop_in_reach(page)
    page.screenshot(path=str(artifacts_dir / "stop_1_panel_scrolled.png"))
    assert_page_plain(page)
    pressed = app.runners.stop_clicked_at or 0.0
    _press_stop(page)
    _assert_stopped_within_a_period(app, runner, pressed, "button")
    page.get_by_text("Stopped: the simulation preview ends").wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "stop_1_panel_scrolled_stopped.png"))
    assert_page_plain(page)
    panel.evaluate("e => { e.scrollTop = 0; }")

    # 2. The panel minimized: none of its controls is on the page, Stop is.
    _start_preview(page, app)
    page.get_by_role("button", name="Minimize panel").click()
    page.get_by_role("tab", name="Grasp").wait_for(state="hidden", timeout=10_000)
    _assert_stop_in_reach(page)
    page.screenshot(path=str(artifacts_dir / "stop_2_panel_minimized.png"))
    assert_page_plain(page)
    pressed = app.stop_clicked_at or 0.0
    _press_stop(page)
    _assert_stopped_within_a_period(app, runner, pressed, "button")
    page.screenshot(path=str(artifacts_dir / "stop_2_panel_minimized_stopped.png"))
    assert_page_plain(page)
    page.get_by_role("button", name="Expand").click()      # the panel back
    page.get_by_role("tab", name="Grasp").wait_for(timeout=10_000)

    # 3. The Esc key, with the typing focus in a text field of the panel.
    _start_preview(page, app)
    page.get_by_role("tab", name="Patient").click()
    page.get_by_text("New patient").click()
    field(page, "Patient code").click()
    pressed = app.stop_clicked_at or 0.0
    page.keyboard.press("Escape")
    _assert_stopped_within_a_period(app, runner, pressed, "key")
    page.get_by_text("Stopped: the simulation preview ends").wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "stop_3_esc_key.png"))
    assert_page_plain(page)

    # Nothing moving: Stop says so and is still ready.
    _press_stop(page)
    page.get_by_text("Nothing was moving").wait_for(timeout=10_000)


def test_stop_door_takes_only_the_apps_own_page(sim_app):
    """`GET /stop` stops only when sent by the app's page: a request without its header (a
    link, an <img> on another site) or marked cross-site is refused and stops nothing."""
    url = f"http://127.0.0.1:{sim_app.port}/stop?how=button"
    for headers in ({}, {"X-ExoGlove-Stop": "button", "Sec-Fetch-Site": "cross-site"},
                    {"X-ExoGlove-Stop": "anything"}):
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=10)
        assert refused.value.code == 403
    assert sim_app.stop_clicked_at is None and sim_app.core.door.stops == 0
    ok = urllib.request.urlopen(urllib.request.Request(
        url, headers={"X-ExoGlove-Stop": "button"}), timeout=10)
    assert ok.status == 200 and b"Nothing was moving" in ok.read()
    assert sim_app.stop_clicked_at is not None and sim_app.core.door.stops == 1


@pytest.fixture()
def glove_app(calibrated_db, tmp_path, firmware_built):
    a = with_operators(build_app(AppConfig(port=8331, db_path=str(calibrated_db), glove_trial_duration_s=15.0,
                                           trial_duration_s=20.0, policy_path="scripted",
                                           export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def test_a_watching_browser_stops_the_glove_and_stop_works_over_the_modal(
        glove_app, chromium, artifacts_dir):
    app = glove_app
    holder = open_app(chromium, app.port, width=1000, height=640)
    wait_until(lambda: len(app.views) == 1, what="the holder's view")
    cid = next(iter(app.views))
    app.submit(rq.CreatePatient(cid, code="P-0102", hand_side="right"))
    holder.get_by_text("Patient: P-0102").first.wait_for(timeout=15_000)
    holder.get_by_role("tab", name="Glove").click()
    choose(holder, "Glove port", "emulator")
    holder.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected and app.glove_runner is not None,
               timeout_s=60, what=f"glove connected ({app.state.message})")
    watcher = open_app(chromium, app.port, width=1000, height=640)
    watcher.get_by_text(f"Control: {OPERATORS['engineer'][0]} at another browser").first \
        .wait_for(timeout=30_000)

    # 1. The holder runs the grasp on the glove; the watcher, without control, stops it.
    holder.get_by_role("tab", name="Grasp").click()
    holder.get_by_role("button", name="Run on glove").click()
    holder.get_by_role("button", name="Yes, start the glove").click()
    runner = app.glove_runner
    wait_until(lambda: app.state.trial.phase == "running" and app.state.trial.source == "glove",
               timeout_s=15, what="glove trial running")
    start = runner.counters.periods
    wait_until(lambda: runner.counters.periods >= start + 5, timeout_s=20,
               what="the glove closing")
    closing = app.hub.glove.observation().position[1]
    _assert_stop_in_reach(watcher)
    pressed = app.stop_clicked_at or 0.0
    began = _press_stop(watcher)
    _assert_stopped_within_a_period(app, runner, pressed, "button", began)
    watcher.get_by_text("Stopped: the glove is opening.").wait_for(timeout=10_000)
    watcher.screenshot(path=str(artifacts_dir / "stop_4_watcher_stops_glove.png"))
    assert_page_plain(watcher)
    wait_until(lambda: app.hub.glove.observation().position[1] < closing - 0.0002,
               timeout_s=10, what="the glove opening after Stop")

    # 2. The holder's "Start the glove?" confirmation is open (it dims the panel) while the
    #    watcher takes control and previews: the holder's Stop is on top of it and works.
    holder.get_by_role("button", name="Run on glove").click()
    holder.get_by_role("button", name="Yes, start the glove").wait_for(timeout=10_000)
    watcher.get_by_role("button", name="Take control").click()
    wait_until(lambda: app.state.controller is not None and app.state.controller != cid,
               what="the watcher holding control")
    _start_preview(watcher, app)
    assert holder.get_by_role("button", name="Yes, start the glove").is_visible()
    _assert_stop_in_reach(holder)
    holder.screenshot(path=str(artifacts_dir / "stop_5_over_the_modal.png"))
    assert_page_plain(holder)
    pressed = app.stop_clicked_at or 0.0
    _press_stop(holder)
    _assert_stopped_within_a_period(app, app.sim_runner, pressed, "button")
    holder.get_by_text("Stopped: the simulation preview ends").wait_for(timeout=10_000)
    holder.screenshot(path=str(artifacts_dir / "stop_5_over_the_modal_stopped.png"))
    assert_page_plain(holder)
