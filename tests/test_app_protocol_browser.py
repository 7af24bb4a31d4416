"""An exercise protocol in real Chromium, on the emulated glove: the therapist sets three
repetitions with a hold and a rest, confirms, watches the progress, and presses Stop in the
second repetition. The protocol ends there: the first repetition is stored completed, the
second stopped, no third starts, and every browser says so in plain words. Screenshots land
in test-artifacts/."""

from __future__ import annotations

import time

import pytest

from app import requests as rq
from app.config import AppConfig
from app.wiring import build_app
from tests.browser_util import (
    OPERATORS,
    assert_page_plain,
    choose,
    open_app,
    type_into,
    wait_until,
    with_operators,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

HOLD_S, REST_S = 8.0, 3.0


@pytest.fixture()
def glove_app(calibrated_db, tmp_path, firmware_built):
    a = with_operators(build_app(AppConfig(port=8215, db_path=str(calibrated_db), policy_path="scripted",
                                           export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def _press_stop(page) -> None:
    """The Stop bar, pressed with the pointer at its centre (see the Stop-bar tests)."""
    box = page.get_by_role("button", name="Stop (Esc key)").bounding_box()
    assert box is not None
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def test_a_three_repetition_protocol_stopped_in_the_second(glove_app, chromium, artifacts_dir):
    app = glove_app
    page = open_app(chromium, app.port, width=1100, height=1000)
    wait_until(lambda: len(app.views) == 1, what="the view")
    app.submit(rq.CreatePatient(next(iter(app.views)), code="P-0301", hand_side="right"))
    page.get_by_text("Patient: P-0301").first.wait_for(timeout=15_000)
    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    page.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected and app.state.calibration.valid,
               timeout_s=60, what=f"glove connected and calibrated ({app.state.message})")

    page.get_by_role("tab", name="Grasp").click()
    page.get_by_text("Exercise protocol (on the glove)").click()
    type_into(page, "Repetitions", "3")
    type_into(page, "Hold (s)", str(HOLD_S))
    type_into(page, "Rest (s)", str(REST_S))
    page.get_by_role("button", name="Run protocol on glove").click()
    page.get_by_role("button", name="Yes, start the protocol").click()
    page.get_by_text("repetition 1 of 3: the glove holds the grasp").wait_for(timeout=20_000)

    page.get_by_text("1 of 3 repetitions done.").wait_for(timeout=(HOLD_S + 20) * 1000)
    # Counted at rest (still resting once read), where the runner is idle: the second
    # repetition's periods are those beyond it, however late a busy browser shows it.
    runner = app.glove_runner
    assert runner is not None
    start = runner.counters.periods
    assert app.state.protocol.phase == "resting", app.state.protocol
    page.screenshot(path=str(artifacts_dir / "protocol_1_resting.png"))
    assert_page_plain(page)

    page.get_by_text("repetition 2 of 3: the glove holds the grasp").wait_for(
        timeout=(REST_S + 15) * 1000)
    wait_until(lambda: runner.counters.periods >= start + 10, timeout_s=20,
               what="the second repetition closing")
    _press_stop(page)
    wait_until(lambda: runner.stop_requested_period is not None
               and runner.stop_requested_period > start, what="the Stop reaching the runner")
    into, steps = runner.stop_requested_period - start, round(HOLD_S / runner.cfg.period_s)
    assert into < steps, f"the Stop reached the runner {into} periods into a repetition " \
        f"of {steps}: after it ended, not in it"
    wait_until(lambda: app.state.protocol.phase == "ended", timeout_s=15,
               what=lambda: f"the protocol ending ({app.state.protocol})")
    page.get_by_text("1 of 3 repetitions done. Ended in repetition 2").wait_for(timeout=15_000)
    time.sleep(REST_S + 1.0)             # the rest would have ended: no third repetition
    assert app.wait_idle()
    page.screenshot(path=str(artifacts_dir / "protocol_2_stopped_in_second.png"))
    assert_page_plain(page)

    p = app.state.protocol
    assert p.phase == "ended" and p.done == 1, p
    assert p.run_id is not None
    app.core.recorder.flush()   # the end goes through the recorder
    run = app.store.protocol_run(p.run_id)
    assert run.status == "stopped" and run.started_by == OPERATORS["engineer"][0]
    assert [(r.repetition, r.status) for r in run.repetitions] == [(1, "completed"),
                                                                   (2, "stopped")]
    assert app.state.trial.phase == "idle"
