"""The nine grasp objects of paper Table 3: real-world sizes, the paper's masses, randomization.

Masses and grasp types are Table 3's. The paper gives no dimensions; each entry says where
its size comes from. Shapes are MuJoCo primitives (solid, uniform density): MuJoCo derives
the inertia from the geom's size and mass, so a randomized size and mass stay consistent.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from glove.grasps import GRASP_TYPES

Shape = Literal["cylinder", "sphere", "box"]


@dataclass(frozen=True)
class ObjectSpec:
    """One object. size_m: cylinder (radius, half-height); sphere (radius,); box half-extents
    (x, y, z) in the object frame, z up. friction: sliding coefficient of its surface."""

    name: str
    label: str
    grasp: str
    shape: Shape
    size_m: tuple[float, ...]
    mass_kg: float
    friction: float
    source: str

    def scaled(self, size_scale: float, mass_scale: float) -> ObjectSpec:
        """A copy with every dimension times size_scale and the mass times mass_scale."""
        return replace(self, size_m=tuple(s * size_scale for s in self.size_m),
                       mass_kg=self.mass_kg * mass_scale)

    @property
    def half_height_m(self) -> float:
        """Half its extent along world z as it stands on the support."""
        if self.shape == "sphere":
            return self.size_m[0]
        return self.size_m[1] if self.shape == "cylinder" else self.size_m[2]

    def inertia_diag(self) -> np.ndarray:
        """Principal moments (kg m^2) of the solid primitive, as MuJoCo computes them."""
        m = self.mass_kg
        if self.shape == "sphere":
            return np.full(3, 0.4 * m * self.size_m[0] ** 2)
        if self.shape == "cylinder":
            r, h = self.size_m[0], 2 * self.size_m[1]
            ixx = m * (3 * r**2 + h**2) / 12
            return np.array([ixx, ixx, 0.5 * m * r**2])
        x, y, z = (2 * s for s in self.size_m)
        return m / 12 * np.array([y**2 + z**2, x**2 + z**2, x**2 + y**2])


# Sizes in m. Frictions: dry skin/glove pad against the material (order of the values in
# Derler & Gerhardt 2012, "Tribology of skin", Tribol. Lett. 45: 0.4-1.0 for most materials).
OBJECTS: dict[str, ObjectSpec] = {o.name: o for o in (
    ObjectSpec("glue_jar", "Glue jar", "cylinder", "cylinder", (0.030, 0.045), 0.200, 0.8,
               "jar of wood glue / craft paste, 60 mm diameter x 90 mm (typical 250 ml jar)"),
    ObjectSpec("water_bottle", "Water bottle", "cylinder", "cylinder", (0.0325, 0.1025), 0.600,
               0.7, "standard 500 ml PET water bottle, 65 mm x 205 mm (filled, with cap)"),
    ObjectSpec("orange", "Orange", "sphere", "sphere", (0.0425,), 0.385, 0.9,
               "large navel orange, 85 mm diameter (385 g at about 1.2 g/cm3 incl. peel)"),
    ObjectSpec("tennis_ball", "Tennis ball", "sphere", "sphere", (0.0335,), 0.069, 1.0,
               "ITF Rules of Tennis, Appendix I: diameter 6.54-6.86 cm (67 mm used)"),
    ObjectSpec("pen", "Pen", "tripod", "cylinder", (0.0055, 0.070), 0.013, 0.7,
               "gel/ballpoint pen with grip, 11 mm diameter x 140 mm"),
    ObjectSpec("flat_box", "Flat box", "lateral", "box", (0.010, 0.045, 0.060), 0.102, 0.6,
               "flat card box (e.g. a deck-of-cards gift box), 20 x 90 x 120 mm, standing on "
               "its long edge and pinched across its 20 mm side"),
    ObjectSpec("paper_bowl", "Paper bowl", "lateral", "cylinder", (0.060, 0.010), 0.008, 0.6,
               "small disposable paper bowl, 120 mm rim diameter; modelled as a solid 20 mm "
               "disc of its mass (its rim is pinched)"),
    ObjectSpec("small_box", "Small box", "tip", "box", (0.008, 0.018, 0.026), 0.011, 0.6,
               "matchbox, 16 x 36 x 52 mm (about 11 g full), standing on its end and "
               "pinched across its 16 mm side"),
    ObjectSpec("heavy_box", "Heavy box", "tip", "box", (0.022, 0.035, 0.020), 0.211, 0.8,
               "box of 5000 staples, 44 x 70 x 40 mm (about 210 g)"),
)}
OBJECT_NAMES: tuple[str, ...] = tuple(OBJECTS)
assert all(o.grasp in GRASP_TYPES for o in OBJECTS.values())


def object_spec(name: str) -> ObjectSpec:
    if name not in OBJECTS:
        raise ValueError(f"unknown object {name!r}; expected one of {', '.join(OBJECT_NAMES)}")
    return OBJECTS[name]


def grasps_for(name: str) -> tuple[str, ...]:
    """Grasp types allowed for an object (Table 3 gives one each)."""
    return (object_spec(name).grasp,)


def check_grasp(name: str, grasp: str) -> None:
    """Raise ValueError naming the allowed grasp when `grasp` does not fit object `name`."""
    allowed = grasps_for(name)
    if grasp not in GRASP_TYPES:
        raise ValueError(f"unknown grasp type {grasp!r}; expected one of {', '.join(GRASP_TYPES)}")
    if grasp not in allowed:
        raise ValueError(f"grasp type {grasp!r} is not allowed for object {name!r} "
                         f"(Table 3: {', '.join(allowed)})")

