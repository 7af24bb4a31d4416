"""The glove in a browser's 3D scene: link meshes posed by the kinematics, the object, and
fingertip contact force as colour.

Two writers pose it: the animator thread (the live glove or preview) and the app's loop
thread (a stored trial's replay, the Model tab's sliders). While the loop thread holds the
scene (`hold`), the live writer's calls are dropped, so a replay is not overwritten by the
idle glove 30 times a second; `release` gives it back. One lock orders the two.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import AbstractContextManager

import numpy as np
import trimesh
import viser
from scipy.spatial.transform import Rotation

from glove.hand_pose import GlovePose
from glove.meshes import PartMesh, glove_parts
from glove.params import GloveParams

MM = 1e-3
COLORS = {"link": (70, 110, 160), "housing": (45, 50, 60), "base": (60, 70, 85),
          "finger": (232, 190, 160), "pin": (200, 200, 200), "object": (120, 170, 90)}
CONTACT_COLOR = (220, 60, 50)
HAND_HEIGHT_M = 0.15   # where the hand frame sits above the scene's ground grid


def wxyz_of(rot: np.ndarray) -> tuple[float, float, float, float]:
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return (float(w), float(x), float(y), float(z))


def _frame_of(part: PartMesh) -> str:
    """Which posed link frame a part rides on."""
    if part.digit is None:
        return "hand"
    if part.kind == "housing":
        return f"{part.digit}_base"
    return f"{part.digit}_{part.name.split('_')[1]}"


class GloveScene:
    """Owns one scene's glove nodes; `show(pose)` moves them (any thread: see the module)."""

    def __init__(self, scene: viser.SceneApi, params: GloveParams,
                 atomic: Callable[[], AbstractContextManager[None]], root: str = "/glove"):
        self._scene = scene
        self._atomic = atomic
        self._frames: dict[str, viser.FrameHandle] = {}
        self._tips: dict[str, list[viser.MeshHandle]] = {}
        self._object: viser.MeshHandle | None = None
        self._object_key: tuple | None = None
        self._shown: dict[str, np.ndarray] = {}
        self._tip_rgb: dict[str, tuple[int, ...]] = {}
        self._lift = 0.0
        self._lock = threading.RLock()
        self._held = False
        self._live_label = ""
        self._hand = scene.add_frame(root, show_axes=False, position=(0.0, 0.0, HAND_HEIGHT_M))
        for part in glove_parts(params):
            frame = _frame_of(part)
            if frame not in self._frames:
                self._frames[frame] = scene.add_frame(f"{root}/{frame}", show_axes=False)
            handle = scene.add_mesh_simple(
                f"{root}/{frame}/{part.name}", part.mesh.vertices * MM, part.mesh.faces,
                color=COLORS[part.kind], cast_shadow=False, receive_shadow=False)
            if part.name.endswith("distal_finger") and part.digit in ("thumb", "index"):
                self._tips.setdefault(part.digit, []).append(handle)
        scene.add_grid("/ground", width=0.6, height=0.6, cell_size=0.05)
        # Above the hand and left of it as the camera looks, clear of the side panel.
        self._label = scene.add_label("/source", "", position=(-0.10, -0.04, 0.30))

    def set_source(self, text: str) -> None:
        """What the live view shows ("Showing: GLOVE"); under a hold, kept for `release`."""
        with self._lock:
            self._live_label = text
            if not self._held:
                self._label.text = text

    @property
    def held(self) -> bool:
        """True while a replay or the Model tab poses the glove instead of the live view."""
        return self._held

    @property
    def label(self) -> str:
        return self._label.text

    def hold(self, label: str) -> None:
        """Take the scene from the live view (until `release`) and say what it shows."""
        with self._lock:
            self._held = True
            self._label.text = label

    def release(self) -> None:
        """Give the scene back to the live view; its label comes back at once, its pose at
        the live writer's next draw."""
        with self._lock:
            self._held = False
            self._label.text = self._live_label

    def link_transforms(self) -> dict[str, np.ndarray]:
        """The transform (hand frame, mm) last sent for each moving link: what the browser
        draws (tests compare it)."""
        with self._lock:
            return {name: tf.copy() for name, tf in self._shown.items()}

    def show(self, pose: GlovePose, hand_lift_m: float = 0.0, *, live: bool = True) -> bool:
        """Move the links; only transforms that changed are sent (the bases never move).
        A live pose under a hold is dropped (False)."""
        with self._lock:
            if live and self._held:
                return False
            self._show(pose, hand_lift_m)
            return True

    def _show(self, pose: GlovePose, hand_lift_m: float) -> None:
        with self._atomic():
            if abs(hand_lift_m - self._lift) > 1e-5:
                self._lift = hand_lift_m
                self._hand.position = (0.0, 0.0, HAND_HEIGHT_M + hand_lift_m)
            for name, tf in pose.links.items():
                frame = self._frames.get(name)
                if frame is None:
                    continue
                last = self._shown.get(name)
                if last is not None and np.allclose(last, tf, atol=1e-6):
                    continue
                self._shown[name] = tf
                frame.wxyz = wxyz_of(tf[:3, :3])
                x, y, z = (float(v) for v in tf[:3, 3] * MM)
                frame.position = (x, y, z)

    def show_contact(self, fingertip_force_n: tuple[float, float], full_scale_n: float,
                     *, live: bool = True) -> None:
        """Colour the thumb and index fingertips from skin colour to red with contact force."""
        with self._lock:
            if not (live and self._held):
                self._show_contact(fingertip_force_n, full_scale_n)

    def _show_contact(self, fingertip_force_n: tuple[float, float], full_scale_n: float
                      ) -> None:
        for digit, force in zip(("thumb", "index"), fingertip_force_n, strict=True):
            a = float(np.clip(force / full_scale_n, 0.0, 1.0))
            r, g, b = (int(round((1 - a) * c0 + a * c1))
                       for c0, c1 in zip(COLORS["finger"], CONTACT_COLOR, strict=True))
            rgb = (r, g, b)
            if self._tip_rgb.get(digit) == rgb:
                continue
            self._tip_rgb[digit] = rgb
            for handle in self._tips.get(digit, []):
                handle.color = rgb

    def show_object(self, shape: str | None, size_m: tuple[float, ...] = (),
                    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
                    *, live: bool = True) -> None:
        """Place the grasped object (hand frame, metres); shape None hides it."""
        with self._lock:
            if not (live and self._held):
                self._show_object(shape, size_m, position_m, wxyz)

    def _show_object(self, shape: str | None, size_m: tuple[float, ...],
                     position_m: tuple[float, float, float],
                     wxyz: tuple[float, float, float, float]) -> None:
        key = (shape, tuple(round(s, 5) for s in size_m))
        if key != self._object_key:
            if self._object is not None:
                self._object.remove()
                self._object = None
            self._object_key = key
            if shape is not None:
                mesh = object_mesh(shape, size_m)
                self._object = self._scene.add_mesh_simple(
                    "/glove/object", mesh.vertices, mesh.faces, color=COLORS["object"],
                    opacity=0.85, cast_shadow=False, receive_shadow=False)
        if self._object is not None:
            self._object.position = position_m
            self._object.wxyz = wxyz


def object_mesh(shape: str, size_m: tuple[float, ...]) -> trimesh.Trimesh:
    """A display mesh for a catalogue object: sphere (r), cylinder (r, half-height), box."""
    if shape == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=size_m[0])
    if shape == "cylinder":
        return trimesh.creation.cylinder(radius=size_m[0], height=2 * size_m[1], sections=32)
    if shape == "box":
        return trimesh.creation.box(extents=tuple(2 * s for s in size_m[:3]))
    raise ValueError(f"unknown object shape {shape!r}")
