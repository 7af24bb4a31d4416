"""Named operators in real Chromium (issue 21): everyone signs in, wrong passwords are told
and logged without the password, a therapist cannot calibrate the glove (the controls are
not shown; a hand-made request is refused and logged), everything a browser does is named
after who signed in there, signing out (or staying idle) takes the app away, and --demo
needs no sign-in. Screenshots in test-artifacts/."""

from __future__ import annotations

import logging

import pytest

from app import requests as rq
from app.calibration_session import PROCEDURE_LABELS
from app.config import AppConfig
from app.state import DEMO_CALIBRATION_WORDS, NO_GLOVE_CALIBRATION_WORDS
from app.wiring import build_app
from glove.calibration_hand import HAND_PROCEDURE
from tests.browser_util import (
    OPERATORS,
    dismiss_webgl_toast,
    field,
    open_app,
    sign_in,
    wait_until,
    with_operators,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]
THERAPIST, ENGINEER = OPERATORS["therapist"][0], OPERATORS["engineer"][0]


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(
                       port=8470, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                       export_dir=str(tmp_path / "exports"), trial_duration_s=1.0))).start()
    yield a
    a.stop()


def _view_of(app, name: str):
    wait_until(lambda: any(v.operator is not None and v.operator.name == name
                           for v in app.views.values()), what=f"{name} signed in")
    return next((cid, v) for cid, v in app.views.items()
                if v.operator is not None and v.operator.name == name)


def _refused(app, page, n: int) -> None:
    """Wait until the app has refused the n-th sign-in and the browser shows it, its password
    box emptied by the app. The words alone stay from the first refusal: typing the next
    attempt before the app had handled this one sent a stale name (seen under load)."""
    wait_until(lambda: len(app.store.security_events("sign_in_failed")) == n,
               timeout_s=30.0, what=f"sign-in refusal {n}")
    page.get_by_text("do not match an account").wait_for(timeout=20_000)
    wait_until(lambda: field(page, "Password").input_value() == "", timeout_s=20.0,
               what="the password box emptied")


def test_sign_in_roles_and_attribution(app, chromium, artifacts_dir, caplog):
    caplog.set_level(logging.DEBUG)
    page = open_app(chromium, app.port, sign_in_as=None)
    assert page.get_by_role("tab", name="Patient").count() == 0
    assert page.get_by_role("button", name="Stop (Esc key)").count() == 1
    # The password box masks what is typed.
    sign_in(page, THERAPIST, "not my password")
    _refused(app, page, 1)
    assert page.locator("input[type=password]").count() == 1
    page.screenshot(path=str(artifacts_dir / "operators_1_sign_in_refused.png"))
    sign_in(page, "someone's password typed as a name", "x")
    _refused(app, page, 2)
    sign_in(page, *OPERATORS["therapist"])
    page.get_by_role("tab", name="Patient").wait_for(timeout=60_000)
    dismiss_webgl_toast(page)
    page.get_by_text(f"Signed in: {THERAPIST} (therapist)").wait_for(timeout=10_000)
    assert app.wait_idle()
    failed = [e.detail for e in app.store.security_events("sign_in_failed")]
    assert len(failed) == 2 and f"as {THERAPIST!r}" in failed[0] \
        and "no account" in failed[1] and "typed as a name" not in " ".join(failed)
    stored = " ".join(e.detail for e in app.store.security_events())
    assert "not my password" not in stored and "not my password" not in caplog.text
    assert OPERATORS["therapist"][1] not in caplog.text
    assert len(app.store.security_events("signed_in")) == 1

    # A therapist is not shown the glove's calibrations, and a hand-made request is refused.
    tid, tview = _view_of(app, THERAPIST)
    assert list(tview.cal_proc_dd.options) == [
        label for label, proc in PROCEDURE_LABELS.items() if proc == HAND_PROCEDURE]
    page.get_by_role("tab", name="Glove").click()
    page.get_by_text("is for engineers").wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "operators_2_therapist_glove_tab.png"))
    app.submit(rq.CalibrationAction(tid, action="start", procedure="current-force",
                                    target="index"))
    assert app.wait_idle()
    refused = app.store.security_events("role_refused")
    assert len(refused) == 1 and THERAPIST in refused[0].detail
    assert not app.calibration.running

    # What the therapist does is named after them: the patient, the session, the trial, its
    # events.
    app.submit(rq.CreatePatient(tid, code="P-0501", hand_side="right"))
    app.submit(rq.Preview(tid, grasp="cylinder", object_name="glue_jar"))
    assert app.wait_idle()
    wait_until(lambda: app.state.trial.phase == "idle" and app.state.result is not None,
               timeout_s=60, what="the preview's end")
    assert app.wait_idle()
    session = app.store.get_session(app.state.session_id)
    with app.store.reading() as db:
        trial_ops = [r["operator"] for r in db.query(
            "SELECT operator FROM trials WHERE session_id = ?", (session.id,))]
    assert session.operator == THERAPIST and trial_ops == [THERAPIST], session

    # An engineer signs in at another browser and takes control: named after them.
    page2 = open_app(chromium, app.port, sign_in_as="engineer")
    eid, eview = _view_of(app, ENGINEER)
    assert len(eview.cal_proc_dd.options) == len(PROCEDURE_LABELS)
    page2.get_by_role("button", name="Take control").click()
    wait_until(lambda: app.state.controller == eid, what="the engineer in control")
    assert app.wait_idle()
    events = app.store.events(session_id=session.id)
    took = [e for e in events if "took control" in e.detail]
    assert [e.operator for e in took] == [ENGINEER]
    assert all(e.operator == THERAPIST for e in events if e not in took), events

    # Signing out takes the app away; the Stop bar stays.
    page.get_by_role("button", name="Sign out").click()
    page.get_by_text("You signed out.").wait_for(timeout=20_000)
    assert page.get_by_role("tab", name="Patient").count() == 0
    assert page.get_by_role("button", name="Stop (Esc key)").count() == 1
    assert not tview.unlocked and tview.operator is None
    page.screenshot(path=str(artifacts_dir / "operators_3_signed_out.png"))
    assert app.wait_idle()
    out = app.store.security_events("signed_out")
    assert len(out) == 1 and THERAPIST in out[0].detail


def test_an_unused_browser_is_signed_out(tmp_path, chromium):
    a = with_operators(build_app(AppConfig(
                       port=8475, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                       idle_sign_out_s=3.0))).start()
    try:
        # Signed in, it is left alone; under load the page may not have drawn its tabs
        # within the 3 s, so the test waits on the app's record of the sign-in, not on them.
        page = open_app(chromium, a.port, sign_in_as=None)
        sign_in(page, *OPERATORS["therapist"])
        wait_until(lambda: bool(a.store.security_events("signed_in")), timeout_s=60,
                   what="the sign-in")
        page.get_by_text("Signed out after 3 s without use.").wait_for(timeout=30_000)
        assert page.get_by_role("tab", name="Patient").count() == 0
        assert a.wait_idle()
        (cid, view), = a.views.items()
        assert a.state.controller is None and not view.unlocked    # it had control
        out = a.store.security_events("signed_out")
        assert len(out) == 1 and f"browser {cid}: {THERAPIST}" in out[0].detail \
            and "3 s without use" in out[0].detail
        # It may sign in again.
        sign_in(page, *OPERATORS["therapist"])
        page.get_by_role("tab", name="Patient").wait_for(timeout=60_000)
    finally:
        a.stop()


def test_the_demo_needs_no_sign_in_and_has_no_glove(tmp_path, chromium, artifacts_dir):
    a = build_app(AppConfig(port=8478, db_path=str(tmp_path / "demo.db"),
                            policy_path="scripted", demo=True)).start()
    try:
        page = chromium.new_page(viewport={"width": 1200, "height": 820})
        page.goto(f"http://127.0.0.1:{a.port}/", wait_until="domcontentloaded")
        page.get_by_role("tab", name="Patient").wait_for(timeout=90_000)
        dismiss_webgl_toast(page)
        page.get_by_text("Demo: simulation only").wait_for(timeout=10_000)
        assert page.get_by_role("button", name="Sign out").count() == 0
        page.get_by_role("tab", name="Glove").click()
        page.get_by_text("no glove can be connected").wait_for(timeout=10_000)
        page.get_by_text(DEMO_CALIBRATION_WORDS).wait_for(timeout=10_000)
        assert page.get_by_text(NO_GLOVE_CALIBRATION_WORDS).count() == 0
        # Nothing in the tab offers what the demo cannot do.
        for label in ("Connect glove", "Start calibration"):
            assert page.get_by_role("button", name=label, exact=True).is_disabled(), label
        page.screenshot(path=str(artifacts_dir / "operators_4_demo.png"))
        wait_until(lambda: len(a.views) == 1, what="the view")
        cid = next(iter(a.views))
        a.submit(rq.ConnectGlove(cid, port="emulator"))
        assert a.wait_idle()
        assert "demo" in a.state.message and not a.state.glove.connected
    finally:
        a.stop()


def test_a_browser_nobody_signed_in_at_can_still_stop(tmp_path, chromium):
    """Stop is for whoever stands beside the patient: a page still at the sign-in prompt
    stops a grasp that a signed-in therapist started."""
    a = with_operators(build_app(AppConfig(
        port=8480, db_path=str(tmp_path / "s.db"), policy_path="scripted",
        trial_duration_s=20.0))).start()
    try:
        open_app(chromium, a.port, sign_in_as="therapist")
        tid, _ = _view_of(a, THERAPIST)
        prompt = open_app(chromium, a.port, sign_in_as=None)
        a.submit(rq.CreatePatient(tid, code="P-0502", hand_side="right"))
        a.submit(rq.Preview(tid, grasp="cylinder", object_name="glue_jar"))
        wait_until(lambda: a.state.trial.phase == "running", timeout_s=60,
                   what="the preview running")
        stop = prompt.get_by_role("button", name="Stop (Esc key)")
        box = stop.bounding_box()
        assert box is not None
        prompt.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        wait_until(lambda: a.state.trial.phase == "idle" and a.state.result is not None,
                   timeout_s=30, what="the preview's end")
        assert a.state.result.status == "stopped", a.state.result
        assert prompt.get_by_role("tab", name="Patient").count() == 0   # still signed out
    finally:
        a.stop()
