"""Helpers for driving a viser page in Chromium."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

# The accounts `with_operators` adds to a test app's database (app/sign_in.py).
OPERATORS: dict[str, tuple[str, str]] = {"engineer": ("Test Engineer", "engineer secret 1"),
                                         "therapist": ("Test Therapist", "therapist secret 1")}


def in_own_thread(fn: Callable[[], T], timeout_s: float = 300.0) -> T:
    """Run fn on a thread of its own: asyncio.run needs a thread without a running event loop,
    and the browser tests' Playwright (sync API) keeps one on the main thread of a test
    worker that ran one before. Its error is raised here; one that has not finished within
    timeout_s fails the test."""
    out: list[T] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            out.append(fn())
        except BaseException as exc:  # noqa: BLE001 - raised again on the caller's thread
            errors.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if errors:
        raise errors[0]
    assert out, f"did not finish within {timeout_s} s"
    return out[0]


def with_operators(app):
    """`app` (an ExoGloveApp) with an engineer's and a therapist's account in its store."""
    known = {o.name for o in app.store.operators(include_disabled=True)}
    for role, (name, secret) in OPERATORS.items():
        if name not in known:
            app.store.add_operator(name, role, secret)
    return app


def open_app(browser, port: int, width: int = 1200, height: int = 820,
             sign_in_as: str | None = "engineer"):
    """Open the app and sign in as one of OPERATORS (None: stay at the prompt). Headless
    WebGL renders in software, so a busy 2-core machine can take seconds per frame:
    generous timeouts, and a viewport no larger than needed."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(90_000)
    page.goto(f"http://127.0.0.1:{port}/", wait_until="domcontentloaded")
    if sign_in_as is None:
        page.get_by_role("button", name="Sign in").wait_for(timeout=90_000)
        return page
    sign_in(page, *OPERATORS[sign_in_as])
    page.wait_for_selector("text=Patient", timeout=90_000)
    dismiss_webgl_toast(page)
    return page


def sign_in(page, name: str, secret: str) -> None:
    """Answer the sign-in prompt."""
    button = page.get_by_role("button", name="Sign in")
    button.wait_for(timeout=90_000)
    field(page, "Name").fill(name)
    settle(page)
    field(page, "Password").fill(secret)
    field(page, "Password").press("Tab")
    settle(page)
    button.click()


def dismiss_webgl_toast(page) -> None:
    """Headless WebGL is software-rendered and viser shows a dismissable toast saying so."""
    toasts = page.locator(".mantine-Notification-root").filter(has_text="WebGL")
    for button in toasts.locator("button").all():
        try:
            button.click(timeout=1000)
        except Exception:  # noqa: BLE001 - a toast may vanish on its own
            pass


VISER_SEND_INTERVAL_MS = 50
"""viser's client sends every GUI change and button click through one throttled sender: at
most one message per 50 ms, and of those that come in between only the latest is sent
(viser/client/src/ControlPanel/Generated.tsx, useThrottledMessageSender(50)). A name and a
password filled within 50 ms reach the server as the password alone."""


def settle(page) -> None:
    """Wait, on the page's own timers, until the change just made has been sent: a timer set
    now fires after the sender's pending one, so the next change is never merged into it."""
    page.evaluate(f"() => new Promise(r => setTimeout(r, {VISER_SEND_INTERVAL_MS + 20}))")


def wait_until(predicate: Callable[[], bool], timeout_s: float = 10.0,
               what: str | Callable[[], str] = "condition") -> None:
    """Poll `predicate` until true; `what` names the wait (a callable: read at the timeout,
    so the message shows the state that never came right)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    words = what() if callable(what) else what
    raise AssertionError(f"timed out after {timeout_s} s waiting for {words}")


def field(page, label: str):
    """The input (or textarea) next to a viser widget label."""
    return page.locator(
        f"xpath=//*[normalize-space(text())='{label}']/ancestor::div"
        f"[.//input[not(@type='hidden')] or .//textarea][1]"
        f"//*[self::textarea or self::input[not(@type='hidden')]]").first


def type_into(page, label: str, text: str) -> None:
    """Type into a viser text or number box and leave it (Tab), which sends the value."""
    box = field(page, label)
    box.fill(text)
    box.press("Tab")
    settle(page)


def choose(page, label: str, option: str) -> None:
    """Pick an option of a viser dropdown."""
    page.get_by_role("combobox", name=label).click()
    page.get_by_role("option", name=option, exact=True).click()
    settle(page)


def assert_plain_words(text: str) -> None:
    """What a therapist reads names no code identifier (app.words.RAW_IDENTIFIERS)."""
    from app.words import RAW_IDENTIFIERS

    raw = [r for r in RAW_IDENTIFIERS if r in text]
    assert not raw, f"a therapist would read {raw} in: {text!r}"


def assert_page_plain(page) -> None:
    """The page's visible text (hidden panels excluded) is plain words."""
    assert_plain_words(page.inner_text("body"))
