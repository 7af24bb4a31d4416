"""The Viser server with ExoGlove's safe defaults: loopback only, no share link, every
request checked by the web guard (app/web_guard.py) before viser sees it, and a page that
carries the Stop bar (app/stop_bar.py)."""

from __future__ import annotations

import logging

import viser

from app.stop_bar import StopDoor
from app.web_guard import GuardPolicy, WebGuard, guarded_serve

log = logging.getLogger(__name__)

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


def start_server(host: str = "127.0.0.1", port: int = 8080, guard: WebGuard | None = None,
                 door: StopDoor | None = None) -> viser.ViserServer:
    """Start Viser bound to `host` behind `guard` (by default: the app's own origin only),
    its page carrying the Stop bar that `door` answers (app/stop_bar.py); the port may move
    up if taken: read `server.get_port()`."""
    guard = guard or WebGuard(GuardPolicy(host))
    door = door or StopDoor()
    with guarded_serve(guard, door.process_request) as guarded:
        server = viser.ViserServer(host=host, port=port, label="ExoGlove", verbose=False)
    guard.attach(server)
    if not guarded:
        server.stop()
        raise RuntimeError("viser did not start its websockets server through "
                           "websockets.asyncio.server.serve: the web guard is not in front "
                           "of it (check app/web_guard.py against this viser version)")
    server.gui.configure_theme(show_share_button=False, control_width="large",
                               show_logo=False, brand_color=(36, 110, 185))
    _disable_share_links(server)
    return server


def _disable_share_links(server: viser.ViserServer) -> None:
    """Refuse share-tunnel requests even from a client that sends one without the button."""

    def refuse(*_args: object, **_kwargs: object) -> None:
        log.warning("share link requested and refused: ExoGlove never opens external links")
        return None

    # viser dispatches ShareUrlRequest to `self.request_share_url` looked up per call.
    server.request_share_url = refuse  # type: ignore[method-assign]
    server.disconnect_share_url = refuse  # type: ignore[method-assign]
