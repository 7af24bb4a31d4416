"""Access: loopback by default; elsewhere an access code, without which a browser sees only
the prompt and can change nothing; the code is never logged."""

from __future__ import annotations

import logging

import pytest

from app import requests as rq
from app.access import AccessConfigError, AccessGate
from app.config import AppConfig
from app.wiring import build_app
from tests.browser_util import dismiss_webgl_toast, field, wait_until

pytestmark = pytest.mark.browser
CODE = "tulip-harbor-42"


def test_non_loopback_host_needs_a_code(tmp_path):
    with pytest.raises(AccessConfigError, match="access code"):
        AccessGate.for_host("0.0.0.0", None)
    with pytest.raises(AccessConfigError, match="at least 8"):
        AccessGate.for_host("0.0.0.0", "short")
    assert not AccessGate.for_host("127.0.0.1", None).required
    assert AccessGate.for_host("127.0.0.1", CODE).required   # behind a proxy: still asked


def test_gate_limits_attempts():
    gate = AccessGate.for_host("10.0.0.1", CODE)
    assert not any(gate.check(7, "wrong-code-1") for _ in range(5))
    assert not gate.check(7, CODE)          # sixth try in a minute: refused even if right
    assert gate.check(8, CODE)              # another browser is not blocked


@pytest.fixture()
def gated_app(tmp_path):
    # 127.0.0.2 is loopback on this machine but not the default host, so the gate applies.
    a = build_app(AppConfig(host="127.0.0.2", port=8230, db_path=str(tmp_path / "s.db"),
                            access_code=CODE, policy_path="scripted")).start()
    yield a
    a.stop()


def test_locked_browser_sees_only_the_prompt(gated_app, chromium, artifacts_dir, caplog):
    caplog.set_level(logging.DEBUG)
    page = chromium.new_page(viewport={"width": 1200, "height": 800})
    page.goto(f"http://127.0.0.2:{gated_app.port}/")
    page.get_by_text("needs its access code").wait_for(timeout=30_000)
    dismiss_webgl_toast(page)
    assert page.get_by_role("button", name="Stop").count() == 0
    assert page.get_by_role("tab", name="Patient").count() == 0
    wait_until(lambda: len(gated_app.views) == 1, what="view")
    cid, view = next(iter(gated_app.views.items()))
    assert view.scene is None and not view.unlocked
    # A locked browser's requests change nothing, even if crafted by hand.
    gated_app.submit(rq.CreatePatient(cid, code="P-0007", hand_side="left"))
    gated_app.submit(rq.TakeControl(cid))
    assert gated_app.wait_idle()
    assert gated_app.store.list_patients() == [] and gated_app.state.controller is None
    page.screenshot(path=str(artifacts_dir / "access_prompt.png"))
    # Wrong code: refused.
    field(page, "Access code").fill("not-the-code")
    page.get_by_role("button", name="Unlock").click()
    page.get_by_text("not right").wait_for(timeout=10_000)
    # Right code: the app appears.
    field(page, "Access code").fill(CODE)
    page.get_by_role("button", name="Unlock").click()
    page.get_by_role("button", name="Stop").wait_for(timeout=60_000)
    assert view.unlocked
    assert CODE not in caplog.text and "not-the-code" not in caplog.text
