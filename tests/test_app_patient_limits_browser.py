"""Patient limits in real Chromium: a limit typed out of range is refused with its field
named, never silently changed (the browser's number box used to clamp -3 to 0 and 20 to 13),
and the new-patient defaults fill the form. Screenshots in test-artifacts/."""

from __future__ import annotations

import pytest

from app.config import AppConfig
from app.patient_limits import new_patient_limits
from app.wiring import build_app
from glove.device import ACTUATORS
from sessions.errors import SessionStoreError
from tests.browser_util import field, open_app, settle, type_into, wait_until, with_operators

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8360, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def test_limits_are_refused_by_name_and_never_changed(app, chromium, artifacts_dir, params):
    page = open_app(chromium, app.port, width=1100, height=1000)
    page.get_by_text("New patient").click()
    defaults = new_patient_limits(params)
    assert float(field(page, "Index limit (N)").input_value()) == defaults[1]
    assert float(field(page, "Thumb base (CMC) limit (N·m)").input_value()) == defaults[5]
    field(page, "Patient code").fill("P-0401")
    settle(page)

    # Above the maximum: refused where typed and on Create, the typed value left as typed.
    type_into(page, "Index limit (N)", "20")
    page.get_by_text("Index limit (N): 20 is above the glove's maximum of 13 N").first \
        .wait_for(timeout=10_000)
    assert field(page, "Index limit (N)").input_value() == "20"
    page.get_by_role("button", name="Create patient").click()
    page.get_by_text("Patient not created: Index limit (N): 20 is above").wait_for(
        timeout=10_000)
    # Below zero, on another field: both named.
    type_into(page, "Ring limit (N)", "-3")
    page.get_by_text("Ring limit (N): -3 is not above 0").first.wait_for(timeout=10_000)
    assert field(page, "Ring limit (N)").input_value() == "-3"
    page.get_by_role("button", name="Create patient").click()
    page.get_by_text("Ring limit (N): -3 is not above 0; type a limit above 0 and at most "
                     "13 N.").last.wait_for(timeout=10_000)
    assert app.wait_idle()
    with pytest.raises(SessionStoreError):
        app.store.get_patient("P-0401")
    page.screenshot(path=str(artifacts_dir / "patient_limits_refused.png"), full_page=True)

    # Corrected: taken as typed, the others at their defaults.
    type_into(page, "Index limit (N)", "9")
    type_into(page, "Ring limit (N)", "4")
    wait_until(lambda: page.get_by_text("Not taken:").count() == 0, what="the hints gone")
    page.get_by_role("button", name="Create patient").click()
    page.get_by_text("Patient: P-0401").first.wait_for(timeout=15_000)
    stored = app.store.get_patient("P-0401")
    want = dict(zip(ACTUATORS, defaults, strict=True)) | {"index": 9.0, "ring": 4.0}
    assert {a: stored.force_limit(a) for a in ACTUATORS} == pytest.approx(want)
    page.get_by_text(f"index 9 N, middle {defaults[2]:g} N, ring 4 N").first.wait_for(
        timeout=10_000)
    # The form is empty again for the next patient, its limits back at the defaults.
    wait_until(lambda: field(page, "Patient code").input_value() == "",
               what="the New patient form emptied")
    assert float(field(page, "Index limit (N)").input_value()) == pytest.approx(defaults[1])
    assert float(field(page, "Ring limit (N)").input_value()) == pytest.approx(defaults[3])
    # The runner enforces the stored limits at once.
    assert app.sim_runner.limits.force_max == pytest.approx(tuple(want.values()))
    page.screenshot(path=str(artifacts_dir / "patient_limits_created.png"), full_page=True)
    page.close()
