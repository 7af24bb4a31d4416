"""Access: loopback by default; elsewhere an access code, without which a browser sees only
the prompt and can change nothing; the code is never logged."""

from __future__ import annotations

import logging
from dataclasses import replace

import pytest

from app import requests as rq
from app.access import (
    BACKOFF_BASE_S,
    BACKOFF_MAX_S,
    FREE_FAILURES,
    GLOBAL_FAILURES_PER_MINUTE,
    AccessConfigError,
    AccessGate,
    backoff_s,
)
from app.app import ExoGloveApp
from app.config import AppConfig
from app.wiring import build_app, build_parts
from tests.browser_util import (
    OPERATORS,
    dismiss_webgl_toast,
    field,
    settle,
    sign_in,
    wait_until,
    with_operators,
)

pytestmark = pytest.mark.browser
CODE = "tulip-harbor-42"


def test_non_loopback_host_needs_a_code(tmp_path):
    with pytest.raises(AccessConfigError, match="access code"):
        AccessGate.for_host("0.0.0.0", None)
    with pytest.raises(AccessConfigError, match="at least 8"):
        AccessGate.for_host("0.0.0.0", "short")
    assert not AccessGate.for_host("127.0.0.1", None).required
    assert AccessGate.for_host("127.0.0.1", CODE).required   # behind a proxy: still asked


class Clock:
    """A clock the test moves by hand, so no test waits out a back-off."""

    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s


def test_gate_limits_attempts_per_address_with_growing_backoff():
    clock = Clock()
    gate = AccessGate(CODE, clock=clock)
    tries = [gate.check("10.0.0.7", f"wrong-code-{i}") for i in range(FREE_FAILURES)]
    assert not any(t.ok for t in tries)
    # The wrong code that starts the wait says so (the prompt tells when the next is read).
    assert [t.next_wait_s for t in tries] == [0.0] * (FREE_FAILURES - 1) + [BACKOFF_BASE_S]
    locked = gate.check("10.0.0.7", CODE)          # right, but this address must wait
    assert not locked.ok and locked.wait_s == BACKOFF_BASE_S
    assert gate.check("10.0.0.8", CODE).ok         # another address is not blocked
    clock.now_s += BACKOFF_BASE_S
    assert not gate.check("10.0.0.7", "wrong-again").ok    # sixth failure: the wait doubles
    assert gate.check("10.0.0.7", CODE).wait_s == 2 * BACKOFF_BASE_S
    clock.now_s += 2 * BACKOFF_BASE_S
    assert gate.check("10.0.0.7", CODE).ok         # after the wait the right code works
    assert gate.check("10.0.0.7", "wrong").failures == 1    # ... and forgot the failures
    assert [backoff_s(n) for n in range(FREE_FAILURES, FREE_FAILURES + 3)] == \
        [BACKOFF_BASE_S, 2 * BACKOFF_BASE_S, 4 * BACKOFF_BASE_S]
    assert backoff_s(100) == BACKOFF_MAX_S


def test_gate_limits_attempts_globally():
    clock = Clock()
    gate = AccessGate(CODE, clock=clock)
    for i in range(GLOBAL_FAILURES_PER_MINUTE):   # many addresses, one wrong code each
        assert not gate.check(f"10.1.0.{i}", "wrong-code").ok
    verdict = gate.check("10.2.0.1", CODE)        # a fresh address must wait too
    assert verdict.locked_out and verdict.wait_s == 60.0
    clock.now_s += 60.0
    assert gate.check("10.2.0.1", CODE).ok


@pytest.fixture()
def gated_app(tmp_path):
    # 127.0.0.2 is loopback on this machine but not the default host, so the gate applies.
    a = with_operators(build_app(AppConfig(host="127.0.0.2", port=8230, db_path=str(tmp_path / "s.db"),
                                           access_code=CODE, policy_path="scripted"))).start()
    yield a
    a.stop()


def test_locked_browser_sees_only_the_prompt(gated_app, chromium, artifacts_dir, caplog):
    caplog.set_level(logging.DEBUG)
    page = chromium.new_page(viewport={"width": 1200, "height": 800})
    page.goto(f"http://127.0.0.2:{gated_app.port}/")
    page.get_by_text("needs its access code").wait_for(timeout=30_000)
    dismiss_webgl_toast(page)
    # The Stop bar is on every page, the prompt's too: anyone beside the patient may stop.
    assert page.get_by_role("button", name="Stop (Esc key)").count() == 1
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
    settle(page)
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("not right").wait_for(timeout=10_000)
    # Right code: the app appears.
    field(page, "Access code").fill(CODE)
    settle(page)
    sign_in(page, *OPERATORS["therapist"])
    page.get_by_role("tab", name="Patient").wait_for(timeout=60_000)
    assert view.unlocked
    assert CODE not in caplog.text and "not-the-code" not in caplog.text


def test_reconnecting_gives_no_fresh_tries(tmp_path, chromium, caplog, artifacts_dir):
    """Each try on a new page (a new websocket, a new viser client): after FREE_FAILURES
    wrong codes from this address even the right code is refused, every failure is stored
    in the security log, and the code is in no log or row."""
    caplog.set_level(logging.DEBUG)
    clock = Clock()
    parts = build_parts(AppConfig(host="127.0.0.2", port=8232, db_path=str(tmp_path / "s.db"),
                                  access_code=CODE, policy_path="scripted"))
    app = with_operators(ExoGloveApp(replace(parts, gate=AccessGate(CODE, clock=clock)))).start()
    try:
        def try_code(code: str, answer: str, shot: str | None = None) -> None:
            page = chromium.new_page(viewport={"width": 900, "height": 700})
            page.goto(f"http://127.0.0.2:{app.port}/")
            page.get_by_text("needs its access code").wait_for(timeout=60_000)
            field(page, "Access code").fill(code)
            settle(page)
            sign_in(page, *OPERATORS["therapist"])
            page.get_by_text(answer).wait_for(timeout=30_000)
            if shot is not None:
                page.screenshot(path=str(artifacts_dir / shot))
            page.close()

        for i in range(FREE_FAILURES - 1):
            try_code(f"wrong-code-{i}", "not right")
        # The wrong code that starts the wait says when the next try is read.
        try_code(f"wrong-code-{FREE_FAILURES - 1}", "the next try is read in 30 s",
                 shot="access_wait_starts.png")
        try_code(CODE, "Too many wrong codes")
        assert app.wait_idle()
        assert not any(v.unlocked for v in app.views.values())
        failed = app.store.security_events("code_failed")
        assert [e.detail.endswith(f"({i + 1} from this address)")
                for i, e in enumerate(failed)] == [True] * FREE_FAILURES
        sources = {e.source for e in failed}          # the peer's address, not the browser
        assert len(sources) == 1 and next(iter(sources)).startswith("127."), sources
        assert len(app.store.security_events("code_locked_out")) == 1
        clock.now_s += BACKOFF_BASE_S                       # the wait is over
        try_code(CODE, "Now:")
        stored = " ".join(e.detail for e in app.store.security_events())
    finally:
        app.stop()
    assert CODE not in stored and "wrong-code" not in stored
    assert CODE not in caplog.text and "wrong-code-0" not in caplog.text
