"""A session's events and alarms in the Review tab, in real Chromium: a preview stopped with
the Stop bar, then the emulated glove connected, a grasp on it stopped with the Stop bar and
its cable pulled (an alarm the therapist acknowledges in the browser, filed with the glove's
session, not the preview's); the Review tab lists them in plain words with who acknowledged
the alarm and when, and the stored technical lines one click away. Screenshots in
test-artifacts/."""

from __future__ import annotations

import pytest

from app import requests as rq
from app.config import AppConfig
from app.event_words import event_words
from app.handlers.review import STATION_EVENTS_LABEL
from app.wiring import build_app
from app.words import local_time_words
from glove.serial_device import UNPLUGGED_WORDS
from sessions.review import session_events, station_events
from tests.browser_util import (
    OPERATORS,
    assert_page_plain,
    choose,
    open_app,
    wait_until,
    with_operators,
)
from tests.drill_util import store_nominal_calibration

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path, firmware_built):
    a = with_operators(build_app(AppConfig(port=8390, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           operator="dr-events", export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def test_the_review_tab_lists_a_sessions_events_and_alarms(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port, width=1200, height=1000)
    wait_until(lambda: len(app.views) == 1, what="the browser's view")
    app.submit(rq.CreatePatient(next(iter(app.views)), code="P-0901", hand_side="left"))
    page.get_by_text("Patient: P-0901").first.wait_for(timeout=15_000)

    # A preview, stopped with the Stop bar as soon as it runs.
    page.get_by_role("tab", name="Grasp").click()
    page.get_by_role("button", name="Preview in simulation").click()
    wait_until(lambda: app.state.trial.phase == "running", timeout_s=30, what="preview runs")
    page.get_by_role("button", name="Stop (Esc key)").click()
    wait_until(lambda: app.state.result is not None and app.state.trial.phase == "idle",
               timeout_s=60, what="the stopped preview's result")
    preview_session = app.state.session_id
    assert preview_session is not None

    # The emulated glove connected and a grasp on it stopped with the Stop bar; then its
    # cable pulled: an alarm of the glove's session (not the preview's), acknowledged here.
    store_nominal_calibration(app.store)
    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    page.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected and app.state.calibration.valid,
               timeout_s=60, what=f"glove connected and calibrated ({app.state.message})")
    app.submit(rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                             confirmed=True))
    wait_until(lambda: app.state.trial.phase == "running" and app.state.trial.source == "glove",
               timeout_s=30, what=f"the glove grasp runs ({app.state.message})")
    page.get_by_role("button", name="Stop (Esc key)").click()
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=60, what="the glove stopped")
    session_id = app.state.session_id
    assert session_id is not None and session_id != preview_session
    assert app.hub.emulator is not None
    app.hub.emulator.unplug()
    # The alarm says what to check, in plain words; the port's own error is kept for the log.
    page.get_by_text(f"The glove link was lost: {UNPLUGGED_WORDS}.").first.wait_for(
        timeout=30_000)
    page.screenshot(path=str(artifacts_dir / "events_0_alarm.png"))
    assert_page_plain(page)
    page.get_by_role("button", name="Acknowledge alarm").click(timeout=30_000)
    wait_until(lambda: not app.state.alarms, timeout_s=15, what="the alarm acknowledged")
    assert app.wait_idle()
    assert "link_lost" not in [i.event.kind for i in session_events(app.store, preview_session)]

    items = session_events(app.store, session_id)
    kinds = [i.event.kind for i in items]
    assert "link_lost" in kinds and "operator_action" in kinds, kinds
    lost = next(i for i in items if i.event.kind == "link_lost")
    assert lost.event.acknowledged and lost.event.acknowledged_by == OPERATORS["engineer"][0]
    assert lost.event.detail.endswith(")]") and "read failed (" in lost.event.detail
    lost_words = event_words(lost)
    assert lost_words.sentence.startswith(f"The glove link was lost: {UNPLUGGED_WORDS}.")

    page.get_by_role("tab", name="Review").click()
    view = next(iter(app.views.values()))
    label = next(k for k, v in view._session_ids.items() if v == session_id)
    choose(page, "Session", label)            # the glove's session, newer than the preview's
    page.get_by_role("button", name="Show its events and alarms").click()
    # The tab already lists this session's events as they were when the preview ended (Stop
    # alone): wait for the list the button asked for, which has the pulled cable too.
    page.get_by_text("Events and alarms: session").first.wait_for(timeout=15_000)
    table = page.get_by_role("table").filter(has_text="what happened") \
        .filter(has_text="Connection lost")
    table.wait_for(timeout=15_000)
    text = table.inner_text()
    assert "Stop was pressed" in text
    assert "Connection lost" in text and lost_words.sentence in text
    assert lost_words.acknowledged in text and f"acknowledged by {OPERATORS['engineer'][0]}" in text
    assert table.get_by_role("row").count() == len(items) + 1
    # The stored lines are one click away, not on the page until asked for.
    detail = page.get_by_text("Technical detail of these events")
    technical = page.get_by_text(f"#{lost.event.id} link_lost")
    assert not technical.first.is_visible()
    table.scroll_into_view_if_needed()
    page.screenshot(path=str(artifacts_dir / "events_1_plain.png"))
    assert_page_plain(page)
    detail.click()
    technical.first.wait_for(timeout=15_000)
    page.screenshot(path=str(artifacts_dir / "events_2_technical.png"))

    # The glove was connected while the preview's session was open: that is no preview
    # event, it is the station's own, listed with its day under its own entry.
    station = [i for i in station_events(app.store) if "glove connected" in i.event.detail]
    assert len(station) == 1, [i.event.detail for i in station_events(app.store)]
    choose(page, "Session", STATION_EVENTS_LABEL)
    page.get_by_text(f"Events and alarms: {STATION_EVENTS_LABEL}").first.wait_for(
        timeout=15_000)
    rows = page.get_by_role("table").filter(has_text="what happened")
    day = local_time_words(station[0].event.created_at, with_time=False)
    assert day in rows.inner_text() and event_words(station[0]).heading in rows.inner_text()
    rows.scroll_into_view_if_needed()
    page.screenshot(path=str(artifacts_dir / "events_3_station.png"))
    assert_page_plain(page)
    page.close()
