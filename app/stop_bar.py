"""The Stop bar: one large Stop button fixed on every page, and the Esc key, from any browser.

Why not a viser button: viser's controls live in its side panel, which scrolls, collapses
and is dimmed by a confirmation modal; viser has no fixed-overlay widget. So the app's page
is viser's own index page with a small overlay added (STOP_BAR_HTML: a `position: fixed`
button above viser's panel and modals, and a key listener that sees Esc before any control
can swallow it). Pressing it asks the app, over plain HTTP, for `GET /stop`:

- The web guard has already checked Host and Origin (app/web_guard.py) before this door
  sees the request; the door then requires the `X-ExoGlove-Stop` header, which a page of
  another origin cannot send without a CORS preflight (an OPTIONS request, which the server
  never answers), and, where the browser names it, `Sec-Fetch-Site: same-origin`.
- It does nothing but stop: `on_stop` sets the runners' stop events at once (the same
  thread-safe `Runners.stop_now` as before, no device access) and queues the request that
  logs it as an operator stop with the browser's address.
- Stop is never refused for want of control or of the access code: a stop is always safe,
  and whoever is beside the patient must be able to press it.

The page answers in the bar itself ("Stopped. The glove is opening." or that Stop did not
reach the station), so the therapist sees that the press arrived.
"""

from __future__ import annotations

import gzip
import http
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import viser
from websockets.datastructures import Headers
from websockets.http11 import Response

from app.sign_in import MASK_SECRET_HTML

log = logging.getLogger(__name__)

STOP_PATH = "/stop"
STOP_HEADER = "X-ExoGlove-Stop"
STOP_KEY = "Escape"          # KeyboardEvent.key of the shortcut
STOP_KEY_WORDS = "Esc"       # as printed on the key
HOW_VALUES = ("button", "key")   # what the browser says was pressed
STATUS_SHOWN_S = 8.0         # how long the bar shows its answer to a press
INDEX_PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"

# The overlay. z-index: above viser's panel and Mantine's modals (z-index 200) and
# notifications; bottom left: viser shows its notifications top left and its panel right.
STOP_BAR_HTML = """
<style>
#exoglove-stop-bar { position: fixed; left: 16px; bottom: 16px; z-index: 2147483000;
  display: flex; flex-direction: column; align-items: flex-start; gap: 6px;
  font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; }
#exoglove-stop-button { display: flex; flex-direction: column; align-items: center;
  justify-content: center; min-width: 200px; min-height: 84px; padding: 8px 28px;
  background: #c81e1e; color: #fff; border: 3px solid #fff; border-radius: 16px;
  box-shadow: 0 3px 12px rgba(0, 0, 0, 0.45); cursor: pointer; user-select: none;
  touch-action: manipulation; pointer-events: auto; }
#exoglove-stop-button:hover { background: #b01515; }
#exoglove-stop-button:active { background: #8e0f0f; }
#exoglove-stop-button:focus-visible { outline: 4px solid #ffd43b; outline-offset: 2px; }
#exoglove-stop-button .word { font-size: 34px; font-weight: 800; letter-spacing: 0.08em;
  line-height: 1.1; }
#exoglove-stop-button .key { font-size: 14px; font-weight: 600; opacity: 0.95; }
#exoglove-stop-button kbd { font: inherit; border: 1px solid #fff; border-radius: 4px;
  padding: 0 5px; }
#exoglove-stop-status { display: none; max-width: 320px; padding: 6px 10px;
  border-radius: 8px; background: rgba(255, 255, 255, 0.96); color: #1a1a1a;
  font-size: 15px; box-shadow: 0 1px 6px rgba(0, 0, 0, 0.3); pointer-events: auto; }
#exoglove-stop-status.failed { background: #fff3bf; color: #5c0000; font-weight: 600; }
</style>
<script>
(function () {
  "use strict";
  var hideTimer = null;
  function say(text, failed) {
    // The answer to this press only: it goes after a few seconds, so it never stands
    // beside a grasp started later. A failure stays until the next press.
    var box = document.getElementById("exoglove-stop-status");
    if (!box) { return; }
    box.textContent = text;
    box.className = failed ? "failed" : "";
    box.style.display = "block";
    if (hideTimer !== null) { clearTimeout(hideTimer); hideTimer = null; }
    if (!failed) {
      hideTimer = setTimeout(function () { box.style.display = "none"; }, __SHOW_MS__);
    }
  }
  function stop(how) {
    say("Stopping...", false);
    fetch("__STOP_URL__?how=" + how, { method: "GET", cache: "no-store",
                                       headers: { "__STOP_HEADER__": how } })
      .then(function (r) {
        return r.text().then(function (t) {
          if (r.ok) { say(t, false); }
          else { say("Stop was refused by the glove station (" + r.status + "): " + t, true); }
        });
      })
      .catch(function () {
        say("Stop did not reach the glove station. Check the connection; if the glove "
            + "is moving, switch it off.", true);
      });
  }
  window.addEventListener("keydown", function (e) {
    if (e.key === "__STOP_KEY__" && !e.repeat) { stop("key"); }
  }, true);
  function mount() {
    if (document.getElementById("exoglove-stop-bar")) { return; }
    var bar = document.createElement("div");
    bar.id = "exoglove-stop-bar";
    bar.innerHTML = '<button id="exoglove-stop-button" type="button" '
      + 'aria-label="Stop (__STOP_KEY_WORDS__ key)" title="Stops any grasp at once and '
      + 'opens the glove (__STOP_KEY_WORDS__ key)"><span class="word">STOP</span>'
      + '<span class="key">or press <kbd>__STOP_KEY_WORDS__</kbd></span></button>'
      + '<div id="exoglove-stop-status" role="status" aria-live="assertive"></div>';
    document.body.appendChild(bar);
    var b = document.getElementById("exoglove-stop-button");
    // Stop on the press itself (pointerdown), not on the release; the click that follows
    // that press is the same press. A click with no press before it is the keyboard's
    // (Enter or Space on the focused button).
    var pressed = false;
    b.addEventListener("pointerdown", function () { pressed = true; stop("button"); });
    b.addEventListener("click", function () {
      if (pressed) { pressed = false; } else { stop("button"); }
    });
  }
  if (document.body) { mount(); } else { document.addEventListener("DOMContentLoaded", mount); }
})();
</script>
"""
for _name, _value in (("__STOP_URL__", STOP_PATH.lstrip("/")), ("__STOP_HEADER__", STOP_HEADER),
                      ("__STOP_KEY_WORDS__", STOP_KEY_WORDS), ("__STOP_KEY__", STOP_KEY),
                      ("__SHOW_MS__", str(int(STATUS_SHOWN_S * 1000)))):
    STOP_BAR_HTML = STOP_BAR_HTML.replace(_name, _value)


def page_with_stop_bar(index_html: str) -> str:
    """viser's index page with the Stop bar added at the end of its <head>."""
    at = index_html.rfind("</head>")
    if at < 0:
        raise RuntimeError(f"{INDEX_PAGE} has no </head>: the Stop bar cannot be added "
                           "(check app/stop_bar.py against this viser version)")
    return index_html[:at] + STOP_BAR_HTML + MASK_SECRET_HTML + index_html[at:]


# What `on_stop` gets: the browser's address and what was pressed; returns the words the
# bar shows.
StopHandler = Callable[[str, str], str]


@dataclass
class StopDoor:
    """Serves the app's page with the Stop bar and answers `GET /stop` (see module doc).
    `on_stop` is set once the app is built; before that a stop has nothing to stop."""

    on_stop: StopHandler | None = None
    stops: int = 0              # stops taken (all browsers)
    refused: int = 0            # /stop requests refused (missing header, cross-site)
    _page: bytes = field(default=b"", repr=False)
    _page_gz: bytes = field(default=b"", repr=False)

    def __post_init__(self) -> None:
        page = page_with_stop_bar(INDEX_PAGE.read_text(encoding="utf-8")).encode("utf-8")
        self._page, self._page_gz = page, gzip.compress(page)

    def process_request(self, connection: Any, request: Any) -> Response | None:
        """websockets' `process_request` after the guard: the page, a stop, or None (viser
        answers: its other files and the websocket)."""
        if any(u.lower() == "websocket" for u in request.headers.get_all("Upgrade")):
            return None
        path = request.path.partition("?")[0]
        if path in ("/", "/index.html"):
            return self._index(request)
        if path == STOP_PATH:
            return self._stop(connection, request)
        return None

    def _index(self, request: Any) -> Response:
        gz = "gzip" in request.headers.get("Accept-Encoding", "")
        body = self._page_gz if gz else self._page
        return Response(http.HTTPStatus.OK.value, "OK", Headers(**{
            "Content-Type": "text/html; charset=utf-8", "Content-Length": str(len(body)),
            "Content-Encoding": "gzip" if gz else "identity", "Cache-Control": "no-store"}),
            body)

    def _stop(self, connection: Any, request: Any) -> Response:
        how = request.headers.get(STOP_HEADER, "")
        site = request.headers.get("Sec-Fetch-Site", "same-origin")
        peer = str(connection.remote_address[0])
        if how not in HOW_VALUES or site != "same-origin":
            self.refused += 1
            log.warning("refused a stop request from %s (header %r, Sec-Fetch-Site %r): "
                        "not sent by the app's own page", peer, how[:20], site[:20])
            return _text(connection, http.HTTPStatus.FORBIDDEN,
                         "Only the app's own Stop button can send this.")
        handler = self.on_stop
        if handler is None:
            return _text(connection, http.HTTPStatus.SERVICE_UNAVAILABLE,
                         "The glove station is still starting; nothing is moving yet.")
        self.stops += 1
        return _text(connection, http.HTTPStatus.OK, handler(peer, how))


def _text(connection: Any, status: http.HTTPStatus, text: str) -> Response:
    response: Response = connection.respond(status, text)
    response.headers["Cache-Control"] = "no-store"
    return response
