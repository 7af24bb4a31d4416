"""The glove in the browser: a slider moved in real Chromium poses the glove on the server."""

from __future__ import annotations

import math

import pytest

from app.app import AppConfig, ExoGloveApp
from tests.browser_util import open_app, wait_until

pytestmark = pytest.mark.browser


@pytest.fixture()
def app(tmp_path):
    a = ExoGloveApp(AppConfig(port=8180, db_path=str(tmp_path / "s.db"),
                              policy_path="scripted")).start()
    yield a
    a.stop()


def test_server_binds_loopback_and_hides_share(app):
    assert app.server.get_host() == "127.0.0.1"
    assert app.server.request_share_url() is None   # refused even if a client asks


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
