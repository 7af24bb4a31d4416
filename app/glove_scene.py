"""The glove in the 3D scene: link meshes posed by the kinematics, fingertip force as colour."""

from __future__ import annotations

import numpy as np
import viser
from scipy.spatial.transform import Rotation

from glove.hand_pose import GlovePose
from glove.meshes import PartMesh, glove_parts
from glove.params import GloveParams

MM = 1e-3
COLORS = {"link": (70, 110, 160), "housing": (45, 50, 60), "base": (60, 70, 85),
          "finger": (232, 190, 160), "pin": (200, 200, 200)}
CONTACT_COLOR = (220, 60, 50)


def _wxyz(rot: np.ndarray) -> tuple[float, float, float, float]:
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
    """Owns the scene nodes of the glove; `show(pose)` moves them (call from one thread)."""

    def __init__(self, server: viser.ViserServer, params: GloveParams, root: str = "/glove"):
        self._server = server
        self._root = root
        self._frames: dict[str, viser.FrameHandle] = {}
        self._tips: dict[str, list[viser.MeshHandle]] = {}
        # Hand frame (x distal, z dorsal) shown with the palm facing down and the wrist at -x.
        server.scene.add_frame(root, show_axes=False, wxyz=(1.0, 0.0, 0.0, 0.0),
                               position=(0.0, 0.0, 0.15))
        for part in glove_parts(params):
            frame = _frame_of(part)
            if frame not in self._frames:
                self._frames[frame] = server.scene.add_frame(f"{root}/{frame}", show_axes=False)
            handle = server.scene.add_mesh_simple(
                f"{root}/{frame}/{part.name}", part.mesh.vertices * MM, part.mesh.faces,
                color=COLORS[part.kind], flat_shading=False)
            if part.name.endswith("distal_finger") and part.digit in ("thumb", "index"):
                self._tips.setdefault(part.digit, []).append(handle)
        self._server.scene.add_grid("/ground", width=0.6, height=0.6, cell_size=0.05)
        server.initial_camera.position = (0.32, -0.30, 0.40)
        server.initial_camera.look_at = (0.02, 0.0, 0.13)
        server.initial_camera.up = (0.0, 0.0, 1.0)

    def show(self, pose: GlovePose) -> None:
        with self._server.atomic():
            for name, tf in pose.links.items():
                frame = self._frames.get(name)
                if frame is not None:
                    frame.wxyz = _wxyz(tf[:3, :3])
                    frame.position = tuple(float(v) for v in tf[:3, 3] * MM)

    def show_contact(self, fingertip_force_n: tuple[float, float], full_scale_n: float) -> None:
        """Colour the thumb and index fingertips from skin colour to red with contact force."""
        for digit, force in zip(("thumb", "index"), fingertip_force_n, strict=True):
            a = float(np.clip(force / full_scale_n, 0.0, 1.0))
            rgb = tuple(int(round((1 - a) * c0 + a * c1))
                        for c0, c1 in zip(COLORS["finger"], CONTACT_COLOR, strict=True))
            for handle in self._tips.get(digit, []):
                handle.color = rgb
