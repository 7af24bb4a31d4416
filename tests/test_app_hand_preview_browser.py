"""The patient's identified hand in real Chromium (issue 19): the Patient view shows the hand
the previews use, and a preview says which hand it ran on, while it runs and in its result,
and that so stiff a hand is beyond what the glove can hold the object with.
Screenshots land in test-artifacts/."""

from __future__ import annotations

import pytest

from app.config import AppConfig
from app.wiring import build_app
from sessions import SessionStore
from tests.browser_util import assert_page_plain, choose, open_app, wait_until, with_operators
from tests.drill_util import EMULATOR_ID
from tests.test_app_hand_preview import STIFF, stiff_identification

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path, firmware_built):
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        store.create_patient(STIFF, "right")
        store.register_glove(EMULATOR_ID, "1.0.0")
        store.add_hand_identification(STIFF, EMULATOR_ID, stiff_identification(),
                                      operator="dr-test")
    a = with_operators(build_app(AppConfig(port=8197, db_path=str(db), policy_path="scripted",
                                           trial_duration_s=6.0, export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def test_the_patient_view_and_the_preview_name_the_identified_hand(app, chromium,
                                                                   artifacts_dir):
    page = open_app(chromium, app.port)
    choose(page, "Patient", STIFF)
    page.get_by_role("button", name="Use this patient").first.click()
    page.get_by_text("Hand: stiff, identified").first.wait_for(timeout=15_000)
    page.get_by_text("MCP 0.49 (0.46 to 0.52)").first.wait_for(timeout=5_000)
    page.get_by_text("Beyond the glove for this hand: every object.").first.wait_for(
        timeout=5_000)
    page.screenshot(path=str(artifacts_dir / "hand_1_patient_view.png"))
    assert_page_plain(page)

    page.get_by_role("tab", name="Grasp").click()
    page.get_by_role("button", name="Preview in simulation").first.click()
    wait_until(lambda: app.state.trial.phase == "running", what="preview running")
    hand = f"{STIFF}'s identified hand (stiff: MCP 0.49 N·m/rad,"
    page.get_by_text(f"Preview on {hand}").first.wait_for(timeout=15_000)
    # So stiff a hand is beyond the glove for the jar: the therapist is told before it runs.
    page.get_by_text("Beyond the glove for this hand: in simulation").first.wait_for(timeout=5_000)
    page.screenshot(path=str(artifacts_dir / "hand_2_preview_running.png"))
    wait_until(lambda: app.state.result is not None, timeout_s=60, what="preview result")
    page.get_by_text("SIMULATION preview) — completed").first.wait_for(timeout=15_000)
    result = page.get_by_text("SIMULATION preview) — completed").first.inner_text()
    assert f"Preview on {hand}" in result, result
    page.screenshot(path=str(artifacts_dir / "hand_3_preview_result.png"))
    assert_page_plain(page)
