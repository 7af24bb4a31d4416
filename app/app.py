"""The ExoGlove browser app: wires the server, the scene and the panels to a request loop.

UI callbacks run on viser's thread pool and only enqueue requests; the loop thread here
drains the queue and is the only code that changes app state or the scene.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass

from app.glove_scene import GloveScene
from app.pose_panel import PosePanel, PoseRequest
from app.server import LOOPBACK_HOSTS, start_server
from glove.hand_pose import GlovePose, glove_pose
from glove.params import GloveParams, default_params, load_params

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AppConfig:
    host: str = "127.0.0.1"
    port: int = 8080
    params_path: str | None = None

    def validate(self) -> None:
        if not 1 <= self.port <= 65535:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if not self.host:
            raise ValueError("host must not be empty")


class ExoGloveApp:
    def __init__(self, cfg: AppConfig) -> None:
        cfg.validate()
        self.cfg = cfg
        self.params: GloveParams = load_params(cfg.params_path) if cfg.params_path \
            else default_params()
        if cfg.host not in LOOPBACK_HOSTS:
            log.warning("listening on %s: reachable from other machines", cfg.host)
        self._requests: queue.Queue[object] = queue.Queue()
        self._stop = threading.Event()
        self.server = start_server(cfg.host, cfg.port)
        self.scene = GloveScene(self.server, self.params)
        self.pose_panel = PosePanel(self.server.gui, self.params, self.submit)
        self._pose_lock = threading.Lock()
        self._pose: GlovePose = glove_pose(self.params, {})
        self.scene.show(self._pose)
        self._thread = threading.Thread(target=self._loop, name="exoglove-app", daemon=True)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def pose(self) -> GlovePose:
        """The glove pose last shown (for tests and the review replay)."""
        with self._pose_lock:
            return self._pose

    def submit(self, request: object) -> None:
        self._requests.put(request)

    def start(self) -> ExoGloveApp:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._requests.put(None)
        self._thread.join(timeout=2.0)
        self.server.stop()

    def _loop(self) -> None:
        while not self._stop.is_set():
            req = self._requests.get()
            if req is None:
                continue
            try:
                self._handle(req)
            except Exception:  # one bad request must not kill the loop
                log.exception("request %r failed", req)

    def _handle(self, req: object) -> None:
        if isinstance(req, PoseRequest):
            pose = glove_pose(self.params, req.strokes_mm, req.cmc_rad)
            self.scene.show(pose)
            self.pose_panel.show(pose)
            with self._pose_lock:
                self._pose = pose
        else:
            raise TypeError(f"unknown request {req!r}")


def run_app(cfg: AppConfig) -> None:
    app = ExoGloveApp(cfg).start()
    print(f"ExoGlove running at http://{cfg.host}:{app.port}  (Ctrl+C to stop)", flush=True)
    try:
        threading.Event().wait()
    finally:
        app.stop()
