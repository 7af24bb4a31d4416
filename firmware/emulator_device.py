"""`EmulatorDevice`: `SerialDevice` on the emulator's pseudo-terminal, plus the emulator's
plant set-up for each task.

The glove itself has nothing to set for a task, so `SerialDevice.reset` only arms. The
emulator's plant has an object at `--object-at` in every digit's way; for a task only the
digits the grasp closes in FORCE should meet it, those it holds in POSITION close freely, as
a patient's fingers do that curl out of the way. `place_object` is that set-up (SIM_SET
DIGIT_FREE per axis, over the link), and `EmulatorDevice.reset` does it before arming.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

from glove import protocol as p
from glove.device import GraspTask, Mode, Observation
from glove.grasps import grasp_type
from glove.serial_device import SerialConfig, SerialDevice

# A protocol enum member, by name: the enums are built from protocol.json at import.
_DIGIT_FREE = p.SimKind["DIGIT_FREE"]


class PlantSettings(Protocol):
    """Where emulator plant settings go: SIM_SET over the link (`SerialDevice.sim_set`)."""

    def sim_set(self, kind: int, target: int, value: float) -> None: ...


def digit_free(task: GraspTask) -> tuple[bool, ...]:
    """Per actuator: no object in its way (the grasp holds it in POSITION)."""
    return tuple(mode == Mode.POSITION for mode in grasp_type(task.grasp).control)


def place_object(plant: PlantSettings, task: GraspTask) -> None:
    """Set the emulator's plant for a task: the object meets only the FORCE digits."""
    for axis, free in enumerate(digit_free(task)):
        plant.sim_set(_DIGIT_FREE, axis, 1.0 if free else 0.0)


class EmulatorDevice(SerialDevice):
    """A `SerialDevice` whose other end is the emulator: reset(task) places the task's
    object in the plant, then arms. Its kind is always "emulator"."""

    def __init__(self, config: SerialConfig | str) -> None:
        cfg = SerialConfig(config) if isinstance(config, str) else config
        super().__init__(replace(cfg, kind="emulator"))

    def reset(self, task: GraspTask) -> Observation:
        place_object(self, task)
        return super().reset(task)
