"""Hostile websocket input, over real websockets to a live app: forged clicks (another
browser's control, a disabled or hidden one, a value no option offers, a property a page
never sets) are ignored and logged; malformed frames are dropped; a short fuzz campaign
crashes nothing and changes nothing."""

from __future__ import annotations

import asyncio
import time
from types import SimpleNamespace

import msgspec
import pytest
import viser

from app.config import AppConfig
from app.panels.base import PanelBase
from app.wiring import build_app
from bench.fuzz_ws import (
    LEGIT_FRAMES_PER_CONNECTION,
    ControlBook,
    add_fuzz_operator,
    camera_message,
    click,
    legit_browser,
    run,
)
from tests.browser_util import in_own_thread, with_operators


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8250, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           realtime=False))).start()
    a.store.create_patient("P-0001", "right")
    add_fuzz_operator(a.store)
    yield a
    a.stop()


def uuid_of(book: ControlBook, label: str) -> str:
    found = [u for u, c in book.controls.items() if c.label == label]
    assert len(found) == 1, (label, found)
    return found[0]


def forged(app) -> list[str]:
    assert app.wait_idle()
    return [e.detail for e in app.store.security_events("forged_message")]


async def until(predicate, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.05)


def patient_dropdown(book: ControlBook) -> list[str]:
    return [u for u, c in book.of_kind("GuiDropdownMessage")
            if "P-0001" in c.props.get("options", ())]


async def settle(app) -> None:
    """Let viser's pool hand the last callbacks to the app's queue, then drain it."""
    await asyncio.sleep(0.5)
    assert await asyncio.to_thread(app.wait_idle)


def test_forged_clicks_are_ignored_and_logged(app):
    async def scenario() -> None:
        a, book_a, reader_a = await legit_browser(app.port)   # first: it has control
        b, book_b, reader_b = await legit_browser(app.port)
        try:
            await settle(app)
            controller = app.state.controller
            assert controller is not None and len(app.views) == 2
            # A clicks B's "Take control" (B's view, never shown to A): viser finds no such
            # control for A, so nothing happens.
            await a.send(click(uuid_of(book_b, "Take control")))
            # A clicks its own disabled Preview (no patient chosen) and hidden alarm button.
            await a.send(click(uuid_of(book_a, "Preview in simulation")))
            await a.send(click(uuid_of(book_a, "Acknowledge alarm")))
            # A first tries to enable Preview, then clicks it: the property update is
            # dropped at the door, the click refused.
            await a.send(msgspec.msgpack.encode({
                "type": "GuiUpdateMessage", "uuid": uuid_of(book_a, "Preview in simulation"),
                "updates": {"disabled": False}}))
            await a.send(click(uuid_of(book_a, "Preview in simulation")))
            # A picks a patient no option offers and presses Use.
            await until(lambda: len(patient_dropdown(book_a)) == 1, "the patient list")
            await a.send(click(patient_dropdown(book_a)[0], "P-0666"))
            await a.send(click(uuid_of(book_a, "Use this patient")))
            await until(lambda: len(forged(app)) >= 5, "five forged inputs logged")
            await settle(app)
            assert app.state.controller == controller          # B did not take control
            assert app.state.patient is None and app.state.trial.phase == "idle"
            assert not app.sim_runner.busy
            view_a = app.views[controller]
            assert view_a.preview_btn.disabled                  # still, on the server
            details = forged(app)
            assert any("'Preview in simulation': input on a disabled control" in d
                       for d in details), details
            assert any("'Acknowledge alarm': input on a hidden control" in d for d in details)
            assert any("'P-0666' is none of the options" in d for d in details)
            assert any("a GUI update of ['disabled'], not of a value" in d for d in details)
        finally:
            for ws, reader in ((a, reader_a), (b, reader_b)):
                await ws.close()
                reader.cancel()
    in_own_thread(lambda: asyncio.run(scenario()))


def test_malformed_frames_are_dropped_and_the_app_goes_on(app):
    async def scenario() -> None:
        a, book, reader = await legit_browser(app.port)
        try:
            frames: list[bytes | str] = [b"", b"\xc1", b"\x91" * 5000 + b"\xc0", "text",
                                         msgspec.msgpack.encode([1, 2]),
                                         msgspec.msgpack.encode({"type": "ShareUrlRequest"}),
                                         camera_message()[:20],
                                         msgspec.msgpack.encode({
                                             "type": "GuiUpdateMessage", "uuid": [],
                                             "updates": {"value": True}})]
            for f in frames:
                await a.send(f)
            await until(lambda: app.core.guard.dropped_frames >= len(frames), "the drops")
            await settle(app)
            assert app.core.guard.dropped_frames == len(frames)
            assert len(forged(app)) == len(frames)
            await until(lambda: len(patient_dropdown(book)) == 1, "the patient list")
            await a.send(click(patient_dropdown(book)[0], "P-0001"))
            await a.send(click(uuid_of(book, "Use this patient")))   # real clicks work
            await until(lambda: app.state.patient == "P-0001", "the patient chosen")
        finally:
            await a.close()
            reader.cancel()
    in_own_thread(lambda: asyncio.run(scenario()))


def test_short_fuzz_campaign_crashes_nothing_and_changes_nothing(app):
    result = in_own_thread(lambda: run(app, messages=3000, clients=2, seed=3))
    assert result.crashes == 0
    assert result.changed == {}
    # The campaign runs until the app has read 3000 frames; each connection's camera message
    # and sign-in are among them but are not hostile frames, so `sent` falls short by those.
    assert result.screened_frames >= 3000
    assert result.tally.sent >= 3000 - LEGIT_FRAMES_PER_CONNECTION * result.tally.connections
    assert result.dropped_frames > 1000 and result.forged_logged > 0
    assert result.errors == []          # mistyped values are counted, not printed
    assert result.viser_refused > 0



class _Panel(PanelBase):
    """A panel with one dropdown it hides, on a real viser server's GUI."""

    def __init__(self, server: viser.ViserServer, sent: list) -> None:
        self.client = SimpleNamespace(client_id=7)  # type: ignore[assignment]
        self._submit = sent.append
        self.hidden_dd = server.gui.add_dropdown("Hidden", options=("a", "b"), visible=False)


def test_a_hidden_dropdown_does_not_refuse_another_controls_click():
    """A panel hides a dropdown it does not need now; a real click elsewhere still runs,
    and input on the hidden dropdown itself is still refused."""
    server = viser.ViserServer(host="127.0.0.1", port=8395, verbose=False)
    try:
        sent: list = []
        panel = _Panel(server, sent)
        ran: list[str] = []
        panel._checked(server.gui.add_button("Go"), lambda _e: ran.append("go"))(None)
        assert ran == ["go"] and sent == []
        panel._checked(panel.hidden_dd, lambda _e: ran.append("hidden"))(None)
        assert ran == ["go"] and len(sent) == 1 and "hidden control" in sent[0].what
    finally:
        server.stop()
