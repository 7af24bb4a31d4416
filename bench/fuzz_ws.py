"""Websocket fuzz campaign against a live app: hostile browsers over real websockets.

    .venv/bin/python -m bench.fuzz_ws                       # 100,000 read by the app, ~2-4 min
    .venv/bin/python -m bench.fuzz_ws --messages 20000 --clients 2 --seed 7

A legitimate browser connects first, signs in and holds control (a Python client speaking
viser's protocol, as the page does). Then CLIENTS hostile clients connect again and again,
each with the app's own Origin and signed in as a therapist (the worst case: an insider whom
the web door and the sign-in let in), and send frames of
these kinds, drawn at random: random bytes, msgpack junk, text frames, truncated and deeply
nested frames, message types a browser of this app never sends, GUI updates that set a
control's other properties (disabled, visible, callbacks), clicks on the controlling
browser's buttons (another client's view), clicks on their own disabled or hidden buttons,
dropdown values outside the options, slider values out of range or NaN, camera messages
with NaN, frames before the handshake's first camera message (out of order), and now and
then a frame over the size limit; one connection in fifty offers a foreign Origin.

Then it checks that nothing changed: every table of the store except the security log (row
counts), the app's state (patient, trial, glove, calibration, alarms, controller, result),
no grasp runner started and no glove connected; that the app's loop and viser's server are
alive and a new browser still gets its page; and counts the errors the app logged. Prints
the figures; exits 1 on a crash or a change.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import logging
import math
import os
import random
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import viser
import zstandard
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

SUBPROTOCOL = f"viser-v{viser.__version__}"
STORE_TABLES = ("patients", "gloves", "calibrations", "sessions", "session_calibrations",
                "trials", "samples", "events", "patient_changes")
BURST = 4000                   # frames per connection before it reconnects
KINDS = ("random_bytes", "msgpack_junk", "text_frame", "truncated", "deep_nesting",
         "unused_type", "gui_property", "foreign_click", "disabled_click", "bad_dropdown",
         "bad_slider", "nan_camera", "bad_shapes")


def camera_message(**override: Any) -> bytes:
    """The ViewerCameraMessage a page sends first (viser registers the client on it)."""
    msg = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
           "position": [0.3, -0.3, 0.4], "fov": 1.0, "near": 0.01, "far": 100.0,
           "image_height": 600, "image_width": 800, "look_at": [0.0, 0.0, 0.1],
           "up_direction": [0.0, 0.0, 1.0]}
    msg.update(override)
    return msgspec.msgpack.encode(msg)


FUZZ_OPERATOR = ("Fuzz Therapist", "fuzz campaign secret")
LEGIT_FRAMES_PER_CONNECTION = 4   # the camera message, the name, the password, Sign in


def add_fuzz_operator(store: Any) -> None:
    """The therapist's account every client of the campaign signs in with."""
    name, secret = FUZZ_OPERATOR
    if name not in {o.name for o in store.operators(include_disabled=True)}:
        store.add_operator(name, "therapist", secret)


def click(uuid: str, value: Any = True) -> bytes:
    return msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid,
                                   "updates": {"value": value}})


def decode_outbound(data: bytes) -> list[dict[str, Any]]:
    """The messages of one server frame (viser's wire format: sizes, zstd msgpack, buffers)."""
    size = int.from_bytes(data[0:8], "little")
    compressed = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[16:16 + compressed],
                                                    max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


@dataclass
class Control:
    kind: str
    label: str
    props: dict[str, Any]


@dataclass
class ControlBook:
    """The GUI controls one client was sent, with their latest properties."""

    controls: dict[str, Control] = field(default_factory=dict)

    def read(self, data: bytes) -> None:
        for m in decode_outbound(data):
            t = m.get("type", "")
            if t.startswith("Gui") and t.endswith("Message") and "props" in m and "uuid" in m:
                props = dict(m["props"])
                self.controls[m["uuid"]] = Control(t, str(props.get("label")), props)
            elif t == "GuiUpdateMessage" and m.get("uuid") in self.controls:
                self.controls[m["uuid"]].props.update(m.get("updates", {}))
            elif t == "GuiRemoveMessage":
                self.controls.pop(str(m.get("uuid")), None)

    def has(self, label: str) -> bool:
        return any(c.label == label for c in self.controls.values())

    def of_kind(self, kind: str) -> list[tuple[str, Control]]:
        return [(u, c) for u, c in self.controls.items() if c.kind == kind]

    def refused_buttons(self) -> list[str]:
        """Buttons this client was shown as disabled or hidden."""
        return [u for u, c in self.of_kind("GuiButtonMessage")
                if c.props.get("disabled") or not c.props.get("visible", True)]


def _junk(rng: random.Random, depth: int = 0) -> Any:
    pick = rng.randrange(8 if depth < 4 else 5)
    return [lambda: rng.randint(-2**63, 2**63 - 1), lambda: rng.random() * 1e308,
            lambda: float("nan"), lambda: "".join(chr(rng.randrange(32, 0x2FFF))
                                                  for _ in range(rng.randrange(20))),
            lambda: None, lambda: [_junk(rng, depth + 1) for _ in range(rng.randrange(5))],
            lambda: {str(rng.random()): _junk(rng, depth + 1) for _ in range(3)},
            lambda: {"type": rng.choice(["GuiUpdateMessage", "ViewerCameraMessage", 7, None]),
                     "uuid": _junk(rng, depth + 1), "updates": _junk(rng, depth + 1)}][pick]()


def hostile_frame(kind: str, rng: random.Random, own: ControlBook,
                  foreign: list[str]) -> bytes | str:
    """One frame of `kind` (see KINDS and the module doc)."""
    enc = msgspec.msgpack.encode
    if kind == "random_bytes":
        return rng.randbytes(rng.randrange(0, 600))
    if kind == "msgpack_junk":
        return enc(_junk(rng))
    if kind == "text_frame":
        return '{"type": "GuiUpdateMessage", "uuid": "x", "updates": {"value": true}}'
    if kind == "truncated":
        whole = camera_message()
        return whole[:rng.randrange(1, len(whole))]
    if kind == "deep_nesting":
        n = rng.randrange(100, 5000)
        return b"\x91" * n + b"\xc0"          # [[[[...nil...]]]]
    if kind == "unused_type":
        return enc({"type": rng.choice(["ShareUrlRequest", "GetRenderResponseMessage",
                                        "FileTransferStartUpload", "RunJavascriptMessage",
                                        "CommandTriggerMessage", "GuiRemoveMessage",
                                        "ResetGuiMessage", "TransformControlsUpdateMessage"]),
                    "uuid": rng.choice(list(own.controls) or ["x"])})
    uuids = list(own.controls) or ["no-such-uuid"]
    if kind == "gui_property":
        prop = rng.choice([{"disabled": False}, {"visible": True}, {"update_cb": ["x"]},
                           {"sync_cb": 1}, {"value": True, "disabled": False},
                           {"options": ["P-0666"]}, {"min": -1e9, "max": 1e9}, {}])
        return enc({"type": "GuiUpdateMessage", "uuid": rng.choice(uuids), "updates": prop})
    if kind == "foreign_click":
        return click(rng.choice(foreign or ["no-such-uuid"]))
    if kind == "disabled_click":
        return click(rng.choice(own.refused_buttons() or ["no-such-uuid"]))
    if kind == "bad_dropdown":
        dds = own.of_kind("GuiDropdownMessage")
        uuid = rng.choice(dds)[0] if dds else "no-such-uuid"
        return click(uuid, rng.choice(["P-0666", "", "x" * 5000, 12, None, ["a"]]))
    if kind == "bad_slider":
        sliders = own.of_kind("GuiSliderMessage")
        uuid = rng.choice(sliders)[0] if sliders else "no-such-uuid"
        return click(uuid, rng.choice([1e9, -1e9, float("nan"), float("inf"), "abc", [1]]))
    if kind == "nan_camera":
        return camera_message(fov=rng.choice([float("nan"), -1.0, 1e308]),
                              image_width=rng.choice([0, -5, 2**40]))
    if kind == "bad_shapes":
        return enc({"type": rng.choice(["GuiUpdateMessage", "GuiButtonHoldMessage",
                                        "GuiFormSubmitMessage", "ViewerCameraMessage",
                                        "SceneNodeClickMessage", "ScenePointerMessage"]),
                    "uuid": rng.choice([1, None, [], "x"]),
                    "updates": rng.choice([[], "value", None, {"value": {"a": 1}}])})
    raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")


@dataclass
class Tally:
    sent: int = 0
    kinds: Counter[str] = field(default_factory=Counter)
    connections: int = 0
    refused_handshakes: int = 0
    closed_by_server: int = 0
    oversize: int = 0


async def _drain(ws: ClientConnection, book: ControlBook) -> None:
    try:
        async for data in ws:
            if isinstance(data, bytes):
                book.read(data)
    except ConnectionClosed:
        pass


async def _wait_for(book: ControlBook, label: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if book.has(label):
            return True
        await asyncio.sleep(0.02)
    return False


def _open(port: int, origin: str) -> Any:
    return connect(f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                   additional_headers={"Origin": origin}, max_size=None, open_timeout=30,
                   ping_interval=None)


async def sign_in(ws: ClientConnection, book: ControlBook, timeout_s: float,
                  operator: tuple[str, str] = FUZZ_OPERATOR) -> bool:
    """Answer the sign-in prompt as the page does: type the name and password, press Sign
    in; True once the app's GUI has arrived."""
    if not await _wait_for(book, "Sign in", timeout_s):
        return False
    by_label = {c.label: u for u, c in book.controls.items()}
    for label, value in zip(("Name", "Password"), operator, strict=True):
        await ws.send(click(by_label[label], value))
    await ws.send(click(by_label["Sign in"]))
    return await _wait_for(book, "Take control", timeout_s)


async def legit_browser(port: int, operator: tuple[str, str] = FUZZ_OPERATOR
                        ) -> tuple[ClientConnection, ControlBook, asyncio.Task[None]]:
    """A browser that opens the page: its camera message, the sign-in, then its GUI."""
    ws = await _open(port, f"http://127.0.0.1:{port}")
    book = ControlBook()
    reader = asyncio.create_task(_drain(ws, book))
    await ws.send(camera_message())
    if not await sign_in(ws, book, 60.0, operator):
        raise RuntimeError("the legitimate browser got no page within 60 s")
    return ws, book, reader


async def _hostile_client(port: int, rng: random.Random, foreign: list[str], tally: Tally,
                          done: Callable[[], bool]) -> None:
    while not done():
        tally.connections += 1
        bad_origin = rng.randrange(50) == 0
        origin = "http://evil.example" if bad_origin else f"http://127.0.0.1:{port}"
        try:
            ws = await _open(port, origin)
        except InvalidStatus:
            tally.refused_handshakes += 1
            continue
        book = ControlBook()
        reader = asyncio.create_task(_drain(ws, book))
        try:
            for _ in range(rng.randrange(0, 4)):        # out of order: before the camera
                await ws.send(hostile_frame(rng.choice(KINDS), rng, book, foreign))
                tally.sent += 1
                tally.kinds["before_camera"] += 1
            await ws.send(camera_message())
            await sign_in(ws, book, 30.0)
            for i in range(BURST):
                if done():
                    break
                if i % 200 == 199:     # keep pace with the app: its reads, not our sends
                    await asyncio.wait_for(await ws.ping(), 60.0)
                if rng.randrange(5000) == 0:
                    await ws.send(b"\x00" * (2 * 1024 * 1024))   # over the size limit
                    tally.oversize += 1
                    tally.sent += 1
                    await asyncio.wait_for(ws.wait_closed(), 30.0)
                    tally.closed_by_server += ws.close_code == 1009
                    break
                kind = rng.choice(KINDS)
                await ws.send(hostile_frame(kind, rng, book, foreign))
                tally.sent += 1
                tally.kinds[kind] += 1
        except ConnectionClosed:
            pass
        finally:
            tally.closed_by_server += ws.close_code == 1008
            await ws.close()
            reader.cancel()


async def campaign(port: int, messages: int, clients: int, seed: int,
                   read: Callable[[], int] | None = None) -> Tally:
    """Run the hostile clients against the app on `port` until `messages` are sent, or
    (given `read`, the app's count of frames it read) until the app has read that many."""
    tally = Tally()
    holder, holder_book, reader = await legit_browser(port)
    foreign = [u for u, c in holder_book.controls.items() if c.kind == "GuiButtonMessage"]
    start = read() if read is not None else 0

    def done() -> bool:
        return (read() - start if read is not None else tally.sent) >= messages

    try:
        await asyncio.gather(*(
            _hostile_client(port, random.Random(seed * 1000 + i), foreign, tally, done)
            for i in range(clients)))
    finally:
        await holder.close()
        reader.cancel()
    return tally


def app_snapshot(app: Any) -> dict[str, Any]:
    """What hostile input must not change: the store's rows, the state, runners, glove."""
    s = app.state
    with app.store.reading() as db:
        rows = {t: db.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in STORE_TABLES}
    return {"rows": rows, "patient": s.patient, "trial": s.trial, "glove": s.glove,
            "calibration": s.calibration, "alarms": s.alarms, "result": s.result,
            "controller": s.controller, "session": s.session_id,
            "sim_runner_busy": app.sim_runner is not None and app.sim_runner.busy,
            "glove_runner": app.glove_runner is not None}


class _Errors(logging.Handler):
    """Counts ERROR records (the app loop's failed requests, asyncio's task errors) and
    the tracebacks viser's thread pool prints for a failed callback (to stderr)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        exc = record.exc_info[1] if record.exc_info else None
        if exc is None and isinstance(record.args, dict):
            exc = record.args.get("exception")
        what = f"{type(exc).__name__}: {exc}"[:120] if exc else record.getMessage()[:120]
        self.records.append(f"{record.name}: {what}")


@dataclass(frozen=True)
class Result:
    tally: Tally
    seconds: float
    crashes: int
    changed: dict[str, tuple[Any, Any]]
    errors: list[str]
    forged_logged: int
    refused_logged: int
    dropped_frames: int
    screened_frames: int
    viser_refused: int


def run(app: Any, messages: int, clients: int, seed: int) -> Result:
    """The campaign against a started app until it has read `messages` hostile frames, and
    what it changed (nothing, if all is well)."""
    add_fuzz_operator(app.store)
    errors = _Errors()
    root = logging.getLogger()
    root.addHandler(errors)
    level, root.level = root.level, min(root.level, logging.ERROR)
    stderr = io.StringIO()
    try:
        before = _settled_snapshot(app)
        t0 = time.perf_counter()
        with contextlib.redirect_stderr(stderr):
            guard = app.core.guard
            screened0 = guard.screened_frames
            tally = asyncio.run(campaign(app.port, messages, clients, seed,
                                         read=lambda: guard.screened_frames))
            seconds = time.perf_counter() - t0
            after = _settled_snapshot(app)
        page_works = _page_works(app.port)
    finally:
        root.removeHandler(errors)
        root.level = level
    errors.records += [f"stderr: {line[:160]}" for line in stderr.getvalue().splitlines()
                       if line.startswith("Traceback") or line.startswith("Exception")]
    crashes = (not app._thread.is_alive()) + (not page_works)
    changed = {k: (before[k], after[k]) for k in before
               if k != "controller" and before[k] != after[k]}
    if after["controller"] is not None:   # the holder left; nobody else may have taken it
        changed["controller"] = (before["controller"], after["controller"])
    events = app.store.security_events()
    return Result(tally, seconds, crashes, changed, errors.records,
                  sum(e.kind == "forged_message" for e in events),
                  sum(e.kind == "origin_refused" for e in events),
                  app.core.guard.dropped_frames, app.core.guard.screened_frames - screened0,
                  app.core.guard.viser_refused)


def _settled_snapshot(app: Any) -> dict[str, Any]:
    app.wait_idle(60.0)
    time.sleep(0.5)          # let viser's pool hand the last callbacks to the queue
    app.wait_idle(60.0)
    return app_snapshot(app)


def _page_works(port: int) -> bool:
    async def check() -> bool:
        ws, _book, reader = await legit_browser(port)
        await ws.close()
        reader.cancel()
        return True
    try:
        return asyncio.run(check())
    except Exception:  # noqa: BLE001 - any failure means the page no longer works
        return False


def print_result(r: Result, messages: int, clients: int, seed: int) -> None:
    t = r.tally
    rate = t.sent / r.seconds if r.seconds > 0 else math.nan
    print(f"websocket fuzz: {t.sent} messages from {clients} hostile clients (seed {seed}) "
          f"in {r.seconds:.1f} s ({rate:.0f} messages/s) on {os.cpu_count()} cores")
    print("| figure | value |")
    print("| --- | --- |")
    for name, value in [
            ("messages sent", t.sent),
            ("messages the app read (after the handshake)", r.screened_frames),
            ("connections opened", t.connections),
            ("handshakes refused (foreign Origin)", t.refused_handshakes),
            ("connections the app closed for too many bad frames", t.closed_by_server),
            ("frames over the size limit", t.oversize),
            ("frames dropped by the web guard", r.dropped_frames),
            ("forged-message rows in the security log", r.forged_logged),
            ("origin-refused rows in the security log", r.refused_logged),
            ("mistyped values viser refused (counted, not logged)", r.viser_refused),
            ("errors logged by the app", len(r.errors)),
            ("crashes (loop dead or page gone)", r.crashes),
            ("state or rows changed", len(r.changed))]:
        print(f"| {name} | {value} |")
    print("| kind | sent |")
    print("| --- | --- |")
    for kind, n in sorted(t.kinds.items()):
        print(f"| {kind} | {n} |")
    for k, (a, b) in r.changed.items():
        print(f"CHANGED {k}: {a!r} -> {b!r}")
    for e, n in Counter(r.errors).most_common(10):
        print(f"ERROR x{n} {e}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--messages", type=int, default=100_000)
    p.add_argument("--clients", type=int, default=4)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    from app.config import AppConfig
    from app.wiring import build_app

    logging.getLogger().addHandler(logging.NullHandler())   # refusals are expected: quiet
    logging.getLogger().setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp:
        app = build_app(AppConfig(port=8290, db_path=str(Path(tmp) / "fuzz.db"),
                                  policy_path="scripted", realtime=False)).start()
        try:
            result = run(app, args.messages, args.clients, args.seed)
        finally:
            app.stop()
    print_result(result, args.messages, args.clients, args.seed)
    return 1 if result.crashes or result.changed else 0


if __name__ == "__main__":
    sys.exit(main())
