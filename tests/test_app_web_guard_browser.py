"""The web door: only the app's own origin (and those named with --allow-origin) may open
its websocket, only its own Host names are served, and every refusal is stored."""

from __future__ import annotations

import asyncio
import http.server
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import pytest
import viser
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from app.config import AppConfig
from app.web_guard import GuardPolicy
from app.wiring import build_app
from tests.browser_util import in_own_thread, open_app, wait_until, with_operators
from tests.conftest import CHROMIUM, CHROMIUM_ARGS

pytestmark = pytest.mark.browser
SUBPROTOCOL = f"viser-v{viser.__version__}"
PROXY = "https://glove.clinic.example"

EVIL_HTML = """<!doctype html><title>evil</title><script>
window.result = "pending"; window.messages = 0;
const ws = new WebSocket("ws://127.0.0.1:APP_PORT/", ["SUBPROTOCOL"]);
ws.binaryType = "arraybuffer";
ws.onopen = () => { window.result = "open"; };
ws.onmessage = () => { window.messages += 1; };
ws.onerror = () => { if (window.result === "pending") window.result = "error"; };
ws.onclose = (e) => { if (window.result === "pending") window.result = "closed " + e.code; };
</script>"""


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8240, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           allowed_origins=(PROXY,)))).start()
    yield a
    a.stop()


@pytest.fixture()
def evil_site(tmp_path, app) -> Iterator[str]:
    """Another origin on this machine: http://127.0.0.1:<other port>/evil.html."""
    root = Path(tmp_path / "evil")
    root.mkdir()
    (root / "evil.html").write_text(EVIL_HTML.replace("APP_PORT", str(app.port))
                                    .replace("SUBPROTOCOL", SUBPROTOCOL), encoding="utf-8")
    handler = partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/evil.html"
    server.shutdown()
    server.server_close()


def _try_websocket(port: int, uri_host: str, origin: str | None) -> str:
    """'open <bytes of the first message>' or 'refused <HTTP status>'."""
    async def attempt() -> str:
        headers = {} if origin is None else {"Origin": origin}
        try:
            async with connect(f"ws://{uri_host}/", host="127.0.0.1", port=port,
                               subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                               additional_headers=headers, open_timeout=20) as ws:
                first = await asyncio.wait_for(ws.recv(), 20)
                return f"open {len(first)}"
        except InvalidStatus as exc:
            return f"refused {exc.response.status_code}"
    return in_own_thread(lambda: asyncio.run(attempt()), timeout_s=60)


def _get(port: int, host: str) -> int:
    req = urllib.request.Request(f"http://127.0.0.1:{port}/", headers={"Host": host})
    try:
        with urllib.request.urlopen(req, timeout=20) as resp:
            return int(resp.status)
    except urllib.error.HTTPError as exc:
        return exc.code


def _stored(app, kind: str) -> list[str]:
    assert app.wait_idle()
    return [e.detail for e in app.store.security_events(kind)]


def test_page_of_another_origin_cannot_open_the_websocket(app, evil_site, chromium):
    page = chromium.new_page()
    page.goto(evil_site)
    page.wait_for_function("window.result !== 'pending'", timeout=30_000)
    assert page.evaluate("window.result") != "open"
    assert page.evaluate("window.messages") == 0
    page.close()
    origin = evil_site.removesuffix("/evil.html")
    wait_until(lambda: any(origin in d for d in _stored(app, "origin_refused")),
               what="the refusal in the security log")
    assert app.views == {}                  # the app never saw a browser


def test_dns_rebinding_page_is_refused_in_chromium(app, chromium):
    """A second Chromium resolving a foreign name to 127.0.0.1, as a rebinding DNS server
    makes it: the page carries Host rebind.example:PORT and gets 403, nothing of the app."""
    browser = chromium.browser_type.launch(executable_path=CHROMIUM, args=[
        *CHROMIUM_ARGS, "--host-resolver-rules=MAP rebind.example 127.0.0.1"])
    try:
        page = browser.new_page()
        response = page.goto(f"http://rebind.example:{app.port}/")
        assert response is not None and response.status == 403
        assert "viser" not in page.content().lower()
    finally:
        browser.close()
    hosts = _stored(app, "host_refused")
    assert hosts and all("rebind.example" in d for d in hosts)
    assert app.views == {}


def test_the_apps_own_page_works(app, chromium):
    page = open_app(chromium, app.port)
    page.get_by_role("tab", name="Patient").wait_for(timeout=60_000)
    assert len(app.views) == 1
    assert [e.kind for e in app.store.security_events()] == ["signed_in"]   # nothing refused
    page.close()


def test_foreign_host_and_origin_are_refused_from_any_client(app):
    port = app.port
    own = f"127.0.0.1:{port}"
    assert _try_websocket(port, own, f"http://{own}").startswith("open")
    assert _try_websocket(port, f"localhost:{port}", f"http://localhost:{port}") \
        .startswith("open")
    # Cross-site websocket: a foreign Origin, or none at all.
    assert _try_websocket(port, own, "http://evil.example") == "refused 403"
    assert _try_websocket(port, own, f"http://127.0.0.1:{port + 1}") == "refused 403"
    assert _try_websocket(port, own, "null") == "refused 403"
    assert _try_websocket(port, own, None) == "refused 403"
    # DNS rebinding: a foreign name (resolving to 127.0.0.1) in Host, Origin to match.
    rebind = f"rebind.example:{port}"
    assert _try_websocket(port, rebind, f"http://{rebind}") == "refused 403"
    assert _get(port, rebind) == 403
    assert _get(port, own) == 200
    # The reverse proxy named with --allow-origin passes.
    assert _try_websocket(port, "glove.clinic.example", PROXY).startswith("open")
    assert len(_stored(app, "origin_refused")) == 4
    hosts = _stored(app, "host_refused")
    assert len(hosts) == 2 and all("rebind.example" in d for d in hosts)
    assert all(e.source.startswith("127.0.0.1:") for e in app.store.security_events()
               if e.kind.endswith("_refused"))


def test_policy_names_only_the_apps_own_hosts():
    p = GuardPolicy("127.0.0.1")
    own = {"Host": ["127.0.0.1:8080"], "Origin": ["http://127.0.0.1:8080"]}
    assert p.check(own, True, "127.0.0.1", 8080) is None
    assert p.check(own, True, "127.0.0.1", 8081) is not None     # another port's origin
    assert p.check({"Host": ["127.0.0.1:8080"]}, False, "127.0.0.1", 8080) is None
    assert p.check({"Host": ["127.0.0.1:8080", "x:1"]}, False, "127.0.0.1", 8080)
    assert p.check({}, False, "127.0.0.1", 8080) is not None
    wide = GuardPolicy("0.0.0.0")     # on every address: the one the request reached
    reached = {"Host": ["192.168.1.5:8080"], "Origin": ["http://192.168.1.5:8080"]}
    assert wide.check(reached, True, "192.168.1.5", 8080) is None
    assert wide.check(reached, True, "10.0.0.2", 8080) is not None
    with pytest.raises(ValueError, match="allow-origin"):
        GuardPolicy("127.0.0.1", ("https://glove.example/path",))
    with pytest.raises(ValueError, match="allow-origin"):
        GuardPolicy("127.0.0.1", ("ftp://glove.example",))
