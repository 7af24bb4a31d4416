"""The five grasp types: abduction pose and control mask per actuator (paper Sec. 3.2.1, 5)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from glove.device import ACTUATORS, Mode

GRASP_TYPES: tuple[str, ...] = ("cylinder", "sphere", "tripod", "lateral", "tip")


@dataclass(frozen=True)
class GraspType:
    """How the glove shapes one grasp.

    control: per actuator (ACTUATORS order), FORCE if the policy's force output drives it,
    POSITION if it closes to a fixed fraction of its stroke and holds (paper: in a tip grasp
    middle, ring and little hold a position). hold_fraction: that fraction (0 open, 1 closed).
    abduction_rad: passive abduction pose per digit (thumb, index, middle, ring, little).
    """

    name: str
    label: str
    control: tuple[Mode, ...]
    hold_fraction: tuple[float, ...]
    abduction_rad: tuple[float, ...]

    @property
    def force_mask(self) -> tuple[bool, ...]:
        return tuple(m == Mode.FORCE for m in self.control)


F, P = Mode.FORCE, Mode.POSITION


def _deg(*a: float) -> tuple[float, ...]:
    return tuple(math.radians(x) for x in a)


GRASPS: dict[str, GraspType] = {
    "cylinder": GraspType("cylinder", "Cylinder (whole hand around a jar or bottle)",
                          (F, F, F, F, F, F), (0, 0, 0, 0, 0, 0), _deg(0, 2, 0, -2, -5)),
    "sphere": GraspType("sphere", "Sphere (fingers spread around a ball)",
                        (F, F, F, F, F, F), (0, 0, 0, 0, 0, 0), _deg(0, 8, 0, -8, -12)),
    # Tripod: ring and little rest lightly flexed (0.2), clear of the pen's shaft. NOTE: curled
    # to 0.8 they pressed on the pen below the pinch and tipped it (sim version 3: 14 of 20
    # scripted grasps held; at 0.2: 18 of 20).
    "tripod": GraspType("tripod", "Tripod (thumb, index and middle around a pen)",
                        (F, F, F, P, P, F), (0, 0, 0, 0.2, 0.2, 0), _deg(0, 0, -3, -5, -8)),
    "lateral": GraspType("lateral", "Lateral (thumb against the side of the index)",
                         (F, F, P, P, P, F), (0, 0, 0.8, 0.8, 0.8, 0), _deg(0, 0, 0, -3, -5)),
    "tip": GraspType("tip", "Tip (thumb tip to index tip)",
                     (F, F, P, P, P, F), (0, 0, 0.8, 0.8, 0.8, 0), _deg(0, 0, 0, -3, -5)),
}
assert all(len(g.control) == len(ACTUATORS) for g in GRASPS.values())


def grasp_type(name: str) -> GraspType:
    if name not in GRASPS:
        raise ValueError(f"unknown grasp type {name!r}; expected one of {', '.join(GRASP_TYPES)}")
    return GRASPS[name]
