"""The glove in the browser: a slider moved in real Chromium poses the glove on the server."""

from __future__ import annotations

import asyncio
import logging
import math

import pytest
from viser._messages import ShareUrlDisconnect, ShareUrlRequest

from app.config import AppConfig
from app.wiring import build_app
from tests.browser_util import open_app, wait_until, with_operators

pytestmark = pytest.mark.browser


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8180, db_path=str(tmp_path / "s.db"),
                                           policy_path="scripted"))).start()
    yield a
    a.stop()


def test_server_binds_loopback_and_hides_share(app, caplog):
    """A client's ShareUrlRequest is refused: viser hands it to `server.request_share_url`,
    looked up at each call (viser/_viser.py, `register_handler(ShareUrlRequest, ...)`), and
    app/server.py replaces that method with a refusal. Unrefused, viser would claim a tunnel
    to share.viser.studio at once (`_share_tunnel` set before it even tries to connect), so
    this fails whether or not the relay can be reached."""
    server = app.server
    assert server.get_host() == "127.0.0.1"
    ws = server._websock_server
    with caplog.at_level(logging.WARNING, logger="app.server"):
        for message in (ShareUrlRequest(), ShareUrlDisconnect()):   # as a client sends them
            asyncio.run_coroutine_threadsafe(ws._handle_incoming_message(0, message),
                                             server._event_loop).result(timeout=5.0)
        wait_until(lambda: sum("share link requested and refused" in r.getMessage()
                               for r in caplog.records) == 2, what="both share messages refused")
    assert server._share_tunnel is None


def test_slider_moves_glove_pose_on_server(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port)
    page.get_by_role("tab", name="Model").click()
    slider = page.get_by_role("slider").nth(1)       # the index stroke slider
    slider.focus()
    for _ in range(60):                              # 60 steps of 0.05 mm = 3 mm
        page.keyboard.press("ArrowRight")
    wait_until(lambda: getattr(app, "last_model_pose", None) is not None
               and app.last_model_pose.joints_rad["index"][0] > 0.0,
               what="index pose on server")
    mcp, pip, dip = app.last_model_pose.joints_rad["index"]
    assert 0 < mcp < pip and dip > 0                 # coupled flexion reached the server
    page.get_by_text(f"{math.degrees(mcp):.1f}").first.wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "glove_slider.png"))
