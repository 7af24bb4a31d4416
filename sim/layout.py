"""Sim-only geometry of the patient's hand that the glove parameter file does not hold.

Link lengths (Table 1), MCP mounts and abduction ranges, and the thumb's metacarpal length
(Table 2, l_C2C3) come from `GloveParams`; the numbers here are the soft tissue around them
and the thumb's CMC axis, chosen for a typical adult hand (design choices, not paper values).
Hand frame: x toward the fingertips, y toward the thumb, z dorsal (as in the parameter file).
"""

from __future__ import annotations

# Phalanx radii (m): half the finger thickness of a typical adult (index ~18 mm thick).
FINGER_RADIUS_M: dict[str, float] = {
    "thumb": 0.0095, "index": 0.0088, "middle": 0.0088, "ring": 0.0082, "little": 0.0075}

# Palm: a box from the wrist crease to just past the MCP heads (m), in the hand frame.
PALM_X_M = (-0.085, 0.004)
PALM_Y_M = (-0.042, 0.030)
PALM_Z_M = (-0.016, 0.014)
PALM_MASS_KG = 0.40          # patient's hand without fingers (about 0.6 % of body mass)

# Thumb CMC (the active thenar joint, paper C1). The thumb is given in its opposed pose
# (metacarpal pointing palmar from the wrist, its pad facing the fingertips),
# reached where the CMC has turned the
# abducted metacarpal onto the opposed one: the metacarpal points toward the index
# fingertip of a half-closed hand and its pad faces the index pad (flexion toward +x, +z). At 0 rad the thumb lies abducted beside the palm, out of the object's way.
# Directions are in the hand frame; the CMC axis is the one that turns the abducted
# thumb (beside the index, 60 deg out of line and a little dorsal) into the opposed one.
THUMB_OPPOSED_META_DIR = (0.30, 0.05, -0.95)
THUMB_OPPOSED_FLEX_DIR = (0.95, 0.0, 0.30)
THUMB_ABDUCTED_META_DIR = (0.35, 0.75, -0.55)

# Densities (kg/m^3): soft tissue and bone of a finger.
FINGER_DENSITY = 1100.0

# Glove visuals (m): lead-screw housing on the dorsum behind each MCP, link plates.
HOUSING_HALF_M = (0.022, 0.006, 0.005)
LINK_PLATE_HALF_T_M = 0.0015

# Precision grasps: the object sits where thumb and index tips, each near this fraction of
# its stroke, are the object's width apart (sim.scene.PinchGeometry).
PINCH_STROKE_FRACTION = 0.6
# Paper bowl: rim wall height (nominal bowl) and how far its top edge rises above the
# pinch point (m).
BOWL_WALL_HEIGHT_M = 0.040
BOWL_RIM_ABOVE_PINCH_M = 0.008
# Paper bowl: it lies on the index's side of the pinch (the index inside its rim, the thumb
# outside, as a bowl is picked up by its edge), its body reaching out from the pinch halfway
# between straight beyond the fingertips and straight out of the palm: this angle (rad) from
# the fingertip direction toward the palm's normal, in the hand's flexion plane. The spot a
# therapist aims for, from the hand's geometry alone. NOTE: sim versions 4-5 turned it by an
# angle chosen from the scripted grasp's results (1.1 rad about the pinch, 0.16 rad less).
BOWL_BODY_ANGLE_RAD = 0.7853981633974483
# Power grasps: x of the object's centre in front of the palm (m).
POWER_GRASP_X_M = 0.010
# Power grasps: gap between the palm and the object at the start (m): just touching.
POWER_GRASP_GAP_M = 0.0005
# The thumb preshape stops this far (m) short of the object.
THUMB_PRESHAPE_CLEARANCE_M = 0.004
