"""Pushes the glove pose to every browser's scene at 30 Hz during a grasp.

Samples arrive at the control rate (10 Hz); the animator interpolates between the last two,
so the scene moves smoothly one control period behind the measurements.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.words import source_words
from glove.device import N_ACTUATORS, Observation
from glove.hand_pose import glove_pose
from glove.limits import limits_of
from glove.params import DIGITS, GloveParams
from policy.runner import RunnerSample

SCENE_RATE_HZ = 30.0

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ObjectDisplay:
    shape: str
    size_m: tuple[float, ...]
    position_m: tuple[float, float, float]


@dataclass
class _Frame:
    t_wall: float
    position: np.ndarray          # (6,) m / rad
    fingertip_n: tuple[float, float]
    hand_lift_m: float
    object_pos_m: tuple[float, float, float] | None
    object_wxyz: tuple[float, float, float, float] | None


class Animator:
    def __init__(self, params: GloveParams, views: Callable[[], list]) -> None:
        self.params = params
        self._views = views
        self._lock = threading.Lock()
        self._prev: _Frame | None = None
        self._last: _Frame | None = None
        self._period = limits_of(params).control_period_s   # until two frames measure it
        self._object: ObjectDisplay | None = None
        self._source = ""
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self.frames_sent = 0
        self._thread = threading.Thread(target=self._run, name="scene-animator", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(timeout=2.0)

    def refresh(self) -> None:
        self._dirty.set()

    def set_source(self, source: str, glove_kind: str = "none") -> None:
        """A trial starts on `source`: every scene shows it live (a replay or the Model
        tab's pose gives way, so no browser watches a recording while the glove moves)."""
        self._source = source
        for v in self._views():
            if v.scene is not None:
                v.scene.set_source("Showing: " + source_words(source, glove_kind))
                v.scene.release()

    @property
    def has_frame(self) -> bool:
        """Whether any pose was pushed (a scene given back before any has nothing to show)."""
        with self._lock:
            return self._last is not None

    def set_object(self, obj: ObjectDisplay | None) -> None:
        with self._lock:
            self._object = obj
        for v in self._views():
            if v.scene is not None:
                if obj is None:
                    v.scene.show_object(None)
                else:
                    v.scene.show_object(obj.shape, obj.size_m, obj.position_m)

    @property
    def source(self) -> str:
        """Which glove the view shows ("sim" or "glove"; "" before any trial)."""
        return self._source

    def push(self, sample: RunnerSample) -> None:
        self.push_pose(sample.observation, sample.scene)

    def push_pose(self, observation: Observation, scene: object | None) -> None:
        """Draw the glove as observed (and the object where the scene snapshot says)."""
        snap = scene if isinstance(scene, dict) else {}
        frame = _Frame(time.monotonic(), np.asarray(observation.position, float),
                       observation.fingertip_force_n,
                       float(snap.get("hand_lift_m", 0.0)), snap.get("object_pos_m"),
                       snap.get("object_wxyz"))
        with self._lock:
            self._prev, self._last = self._last, frame
            if self._prev is not None:
                self._period = float(np.clip(frame.t_wall - self._prev.t_wall, 0.02, 0.5))
        self._dirty.set()

    def _interpolated(self) -> _Frame | None:
        with self._lock:
            prev, last, period = self._prev, self._last, self._period
        if last is None:
            return None
        if prev is None:
            return last
        a = float(np.clip((time.monotonic() - last.t_wall) / period, 0.0, 1.0))
        pos = prev.position + a * (last.position - prev.position)
        lift = prev.hand_lift_m + a * (last.hand_lift_m - prev.hand_lift_m)
        obj = last.object_pos_m
        if prev.object_pos_m is not None and last.object_pos_m is not None:
            p0, p1 = prev.object_pos_m, last.object_pos_m
            obj = (float(p0[0] + a * (p1[0] - p0[0])), float(p0[1] + a * (p1[1] - p0[1])),
                   float(p0[2] + a * (p1[2] - p0[2])))
        return _Frame(time.monotonic(), pos, last.fingertip_n, lift, obj, last.object_wxyz)

    def _moving(self) -> bool:
        """Whether a sample came within the last second: the interpolation may still be under
        way. An idle scene is not redrawn (each redraw costs every browser a frame)."""
        with self._lock:
            last = self._last
        return last is not None and time.monotonic() - last.t_wall < 1.0

    def _run(self) -> None:
        dt = 1.0 / SCENE_RATE_HZ
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += dt
            frame = self._interpolated()
            if frame is not None and (self._moving() or self._dirty.is_set()):
                self._dirty.clear()
                try:
                    self._draw(frame)
                except RuntimeError:
                    # viser's message buffer can race with its own event loop ("deque
                    # mutated during iteration", seen once in a full test run); one lost
                    # frame, where an uncaught one ended this thread and froze every scene.
                    log.exception("scene frame not sent")
            time.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > dt:
                next_t = time.monotonic()

    def _draw(self, f: _Frame) -> None:
        strokes = {d: float(f.position[i]) * 1e3 for i, d in enumerate(DIGITS)}
        pose = glove_pose(self.params, strokes, float(f.position[N_ACTUATORS - 1]))
        full = self.params.sensors.fsr_force_max_n
        for v in self._views():
            if v.scene is None:
                continue
            v.scene.show(pose, f.hand_lift_m)
            v.scene.show_contact(f.fingertip_n, full)
            if f.object_pos_m is not None and self._object is not None:
                v.scene.show_object(self._object.shape, self._object.size_m, f.object_pos_m,
                                    f.object_wxyz or (1.0, 0.0, 0.0, 0.0))
        self.frames_sent += 1
