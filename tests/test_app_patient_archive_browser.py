"""Changing and archiving a patient in real Chromium: the change form opens filled with the
patient's own values, a change is saved with who made it; an archived patient leaves the
list (shown again on request), says so on the Patient view, runs no grasp, and comes back
when restored. Screenshots in test-artifacts/."""

from __future__ import annotations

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
    type_into,
    wait_until,
    with_operators,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8375, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           operator="dr-archive", export_dir=str(tmp_path / "exports")))).start()
    a.store.create_patient("P-0602", "left")
    a.store.create_patient("P-0601", "right", notes="C6 injury, right hand",
                           force_limits={"index": 6.0})
    yield a
    a.stop()


def _options(page) -> list[str]:
    page.get_by_role("combobox", name="Patient").click()
    names = [o.inner_text() for o in page.get_by_role("option").all()]
    page.keyboard.press("Escape")
    return names


def test_change_archive_and_restore_a_patient(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port, width=1100, height=1100)
    wait_until(lambda: len(app.views) == 1, what="the browser's view")
    choose(page, "Patient", "P-0601")
    page.get_by_role("button", name="Use this patient").click()
    page.get_by_text("Patient: P-0601").first.wait_for(timeout=15_000)

    # The change form holds this patient's values, not the new-patient defaults.
    page.get_by_text("Change this patient").click()
    wait_until(lambda: field(page, "Notes on this patient").input_value()
               == "C6 injury, right hand", what="the form filled with the patient's notes")
    type_into(page, "Notes on this patient", "C6 injury; tolerates 6 N at the index")
    page.get_by_role("button", name="Save changes").click()
    page.get_by_text("Changes to P-0601 saved.").first.wait_for(timeout=10_000)
    stored = app.store.get_patient("P-0601")
    assert stored.notes == "C6 injury; tolerates 6 N at the index"
    assert stored.force_limit("index") == 6.0
    assert {c.changed_by for c in app.store.patient_changes("P-0601")} == {OPERATORS["engineer"][0]}
    page.screenshot(path=str(artifacts_dir / "patient_1_changed.png"), full_page=True)
    assert_page_plain(page)

    # Archived: said on the view, the button offers the way back, no grasp runs.
    page.get_by_role("button", name="Archive this patient").click()
    page.get_by_text("P-0601 archived: every record is kept").first.wait_for(timeout=10_000)
    assert app.store.get_patient("P-0601").archived
    page.get_by_role("button", name="Restore this patient").wait_for(timeout=10_000)
    page.get_by_text("restore the patient (Change this patient) to run a grasp").first \
        .wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "patient_2_archived.png"), full_page=True)
    assert_page_plain(page)
    page.get_by_role("tab", name="Grasp").click()
    page.get_by_role("button", name="Preview in simulation").click()
    page.get_by_text("P-0601 is archived: restore the patient").first.wait_for(timeout=10_000)
    assert app.state.trial.phase == "idle" and not app.sim_runner.busy

    # Another patient chosen: the archived one leaves the list, and shows on request.
    page.get_by_role("tab", name="Patient").click()
    choose(page, "Patient", "P-0602")
    page.get_by_role("button", name="Use this patient").click()
    page.get_by_text("Patient: P-0602").first.wait_for(timeout=15_000)
    wait_until(lambda: _options(page) == ["P-0602"], what="the archived patient gone")
    page.get_by_text("Show archived patients").click()
    wait_until(lambda: _options(page) == ["P-0601", "P-0602"], what="archived ones shown")

    # Restored: back in every list, grasps run again.
    choose(page, "Patient", "P-0601")
    page.get_by_role("button", name="Use this patient").click()
    page.get_by_text("Patient: P-0601").first.wait_for(timeout=15_000)
    page.get_by_role("button", name="Restore this patient").click()
    page.get_by_text("P-0601 restored.").first.wait_for(timeout=10_000)
    assert not app.store.get_patient("P-0601").archived
    page.get_by_role("button", name="Archive this patient").wait_for(timeout=10_000)
    app.submit(rq.Preview(client_id=next(iter(app.views)), grasp="cylinder",
                          object_name="glue_jar"))
    wait_until(lambda: app.state.trial.source == "sim", timeout_s=15, what="the preview runs")
    page.close()
