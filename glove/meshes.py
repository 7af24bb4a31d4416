"""Link meshes (trimesh): a simple, recognizable solid per glove part, sized from the parameters.

Every mesh is in its part's local frame, in millimetres: a phalanx link starts at its proximal
joint and runs along +x, with the glove plate riding on the dorsal side (+z in the hand frame,
which is -y of the flexion plane). The simulation and the app share these meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from glove.params import DIGITS, GloveParams

PLATE_WIDTH_MM = 12.0
PLATE_THICK_MM = 3.0
PLATE_GAP_MM = 9.0          # from the joint axis (finger centre line) to the plate underside
FINGER_RADIUS_MM = 8.0      # patient phalanx radius for the finger capsule
HOUSING_RADIUS_MM = 6.0
HOUSING_LENGTH_MM = 42.0    # lead-screw actuator housing on the back of the hand
PALM_SIZE_MM = (85.0, 80.0, 22.0)


@dataclass(frozen=True)
class PartMesh:
    name: str           # e.g. "index_proximal_link"
    digit: str | None
    kind: str           # "link", "finger", "housing", "pin", "base"
    mesh: trimesh.Trimesh


def _box(length: float, width: float, thick: float, z0: float) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=(length, width, thick))
    m.apply_translation((length / 2.0, 0.0, z0 + thick / 2.0))
    return m


def _cyl_x(length: float, radius: float, x0: float = 0.0, z0: float = 0.0) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=radius, height=length, sections=24)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))
    m.apply_translation((x0 + length / 2.0, 0.0, z0))
    return m


def link_plate(length_mm: float, with_rack: bool) -> trimesh.Trimesh:
    """A dorsal glove link: a plate over the phalanx, a crank pin at the joint, a rack ridge."""
    plate = _box(length_mm, PLATE_WIDTH_MM, PLATE_THICK_MM, PLATE_GAP_MM)
    pin = trimesh.creation.cylinder(radius=2.0, height=PLATE_WIDTH_MM + 2.0, sections=16)
    pin.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    pin.apply_translation((0.0, 0.0, PLATE_GAP_MM + PLATE_THICK_MM / 2.0))
    parts = [plate, pin]
    if with_rack:
        parts.append(_box(0.6 * length_mm, 3.0, 2.0, PLATE_GAP_MM + PLATE_THICK_MM))
        parts[-1].apply_translation((0.2 * length_mm, 0.0, 0.0))
    mesh = trimesh.util.concatenate(parts)
    if not isinstance(mesh, trimesh.Trimesh):  # concatenating meshes gives a mesh
        raise TypeError(f"link plate: expected a Trimesh, got {type(mesh).__name__}")
    return mesh


def phalanx(length_mm: float, radius_mm: float = FINGER_RADIUS_MM) -> trimesh.Trimesh:
    """The patient's phalanx: a capsule from joint to joint along +x."""
    m = trimesh.creation.capsule(height=max(length_mm - 2 * radius_mm * 0.6, 1.0),
                                 radius=radius_mm * 0.6, count=(12, 12))
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))
    m.apply_translation((length_mm / 2.0, 0.0, 0.0))
    return m


def housing() -> trimesh.Trimesh:
    """Motor and lead-screw housing behind the MCP, along -x, on the back of the hand."""
    return _cyl_x(HOUSING_LENGTH_MM, HOUSING_RADIUS_MM, x0=-HOUSING_LENGTH_MM - 6.0,
                  z0=PLATE_GAP_MM + HOUSING_RADIUS_MM)


def hand_base(params: GloveParams) -> trimesh.Trimesh:
    """The dorsal base plate that carries the housings, spanning the MCP mounts."""
    mounts = np.array([params.mounts[d].mcp_mm for d in DIGITS])
    lo, hi = mounts.min(axis=0), mounts.max(axis=0)
    length = (hi[0] - lo[0]) + HOUSING_LENGTH_MM + 20.0
    width = (hi[1] - lo[1]) + 2 * PLATE_WIDTH_MM
    plate = trimesh.creation.box(extents=(length, width, PLATE_THICK_MM))
    plate.apply_translation((hi[0] - 8.0 - length / 2.0, (hi[1] + lo[1]) / 2.0,
                             PLATE_GAP_MM + 2 * HOUSING_RADIUS_MM + PLATE_THICK_MM))
    return plate


def palm(params: GloveParams) -> trimesh.Trimesh:
    """The patient's palm as a rounded box behind the finger MCPs."""
    sx, sy, sz = PALM_SIZE_MM
    m = trimesh.creation.box(extents=(sx, sy, sz))
    m.apply_translation((-sx / 2.0 - 2.0, 0.0, 0.0))
    return m


def digit_parts(params: GloveParams, digit: str) -> list[PartMesh]:
    """Meshes of one digit's links (glove and finger), in each link's local frame."""
    link = params.digit(digit)
    lengths = [("proximal", link.l_p), ("distal", link.l_d)] if link.is_thumb else [
        ("proximal", link.l_p), ("middle", link.l_m or 0.0), ("distal", link.l_d)]
    parts = [PartMesh(f"{digit}_housing", digit, "housing", housing())]
    for i, (name, length) in enumerate(lengths):
        parts.append(PartMesh(f"{digit}_{name}_link", digit, "link",
                              link_plate(length, with_rack=i < len(lengths) - 1)))
        parts.append(PartMesh(f"{digit}_{name}_finger", digit, "finger", phalanx(length)))
    return parts


def glove_parts(params: GloveParams) -> list[PartMesh]:
    parts = [PartMesh("hand_base", None, "base", hand_base(params)),
             PartMesh("palm", None, "finger", palm(params))]
    for digit in DIGITS:
        parts.extend(digit_parts(params, digit))
    return parts
