"""Where calibration readings come from (paper Sec. 3.1-3.2, Figs. 5-7).

A `CalibrationRig` is the bench around the glove: the load cell under a fingertip (and its
angle), the weights placed on an FSR. On the emulator (`EmulatorRig`) the firmware's emulated
load cell answers CAL_REQUEST LOAD_CELL_SAMPLE and SIM_SET mounts the load cell and places
weights, all from the plant's hidden truth with its noise. On hardware (`HardwareRig`) the
technician mounts and places by hand; load-cell readings are streamed by a callable the bench
supplies, or typed in by the technician at each prompt (`manual_load_cell`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from glove import protocol as p
from glove.device import (
    ACTUATORS,
    FINGERTIP_SENSORS,
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    Mode,
    Observation,
)
from glove.limits import default_limits

# The emulated rig's thumb CMC lever r of Eq. 19 (firmware/emulator/plant.hpp kCmcLeverM: the
# rotary maximum, 0.35 N·m, gives the 4.07 N of Sec. 3.2 at the fingertip; the emulator
# reports it with --reveal-truth). A technician measures it by hand.
EMULATOR_CMC_LEVER_M = default_limits().rotary_torque_max_nm / 4.07


class CalibrationDevice(Protocol):
    """What a procedure needs of the glove (`SerialDevice` provides it)."""

    @property
    def telemetry(self) -> Any: ...

    def step(self, command: Command) -> Observation: ...

    def stop(self) -> Observation: ...

    def calibration_data(self, kind: int, target: int, arg: float = 0.0
                         ) -> tuple[float, ...]: ...

    def upload_table(self, target: int, x: tuple[float, ...], y: tuple[float, ...]) -> None: ...

    def sim_set(self, kind: int, target: int, value: float) -> None: ...


@dataclass(frozen=True)
class LoadCellSample:
    """One pair: actuator position (m, rad), filtered current (A), load-cell force (N)."""

    position: float
    current_a: float
    load_cell_n: float


@dataclass(frozen=True)
class FsrSample:
    raw: int
    conductance_us: float


def actuator_index(name: str) -> int:
    if name not in ACTUATORS:
        raise ValueError(f"actuator must be one of {', '.join(ACTUATORS)}, got {name!r}")
    return ACTUATORS.index(name)


def fsr_index(name: str) -> int:
    if name not in FINGERTIP_SENSORS:
        raise ValueError(f"FSR sensor must be one of {', '.join(FINGERTIP_SENSORS)}, "
                         f"got {name!r}")
    return FINGERTIP_SENSORS.index(name)


def one_axis(axis: int, mode: Mode, value: float = 0.0) -> Command:
    """A command that drives one actuator and leaves the others OFF."""
    sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
    sp[axis] = ActuatorSetpoint(mode, value)
    return Command(tuple(sp))


def read_table(device: CalibrationDevice, target: int
               ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The firmware's calibration table `target` (CAL_TABLE numbering) as (x, y)."""
    v = device.calibration_data(p.CalKind.TABLE_READ, target)
    n = len(v) // 2
    return tuple(v[:n]), tuple(v[n:])


def interp_table(x: tuple[float, ...], y: tuple[float, ...], v: float) -> float:
    """The firmware's piecewise-linear table, linear beyond the ends (control.cpp)."""
    i = 1
    while i < len(x) - 1 and v > x[i]:
        i += 1
    t = (v - x[i - 1]) / (x[i] - x[i - 1])
    return y[i - 1] + t * (y[i] - y[i - 1])


def fsr_target(sensor: int) -> int:
    """FSR `sensor` (0 thumb, 1 index) as the wire numbers it in every message (6-7)."""
    return p.SPEC.cal_target_fsr_first + sensor


def read_fsr(device: CalibrationDevice, sensor: int) -> FsrSample:
    raw, g_us, _ = device.calibration_data(p.CalKind.FSR_SAMPLE, fsr_target(sensor))
    return FsrSample(int(round(raw)), float(g_us))


class CalibrationRig(Protocol):
    """The bench: load cell and weights."""

    @property
    def name(self) -> str: ...

    @property
    def manual_load_cell(self) -> bool:
        """True: the technician reads the load cell and types each value in."""
        ...

    @property
    def simulated(self) -> bool:
        """True: the rig mounts the load cell and places weights itself (emulator)."""
        ...

    @property
    def suggested_lever_mm(self) -> float | None: ...

    def mount_load_cell(self, actuator: int, angle_rad: float) -> None: ...

    def read_load_cell(self, actuator: int) -> LoadCellSample: ...

    def place_weight(self, sensor: int, mass_g: float) -> None: ...

    def remove_weight(self, sensor: int) -> None: ...


@dataclass
class EmulatorRig:
    """The emulator's simulated bench (SIM_SET and the emulated load cell)."""

    device: CalibrationDevice
    name: str = "emulator"
    manual_load_cell: bool = False
    simulated: bool = True
    suggested_lever_mm: float | None = EMULATOR_CMC_LEVER_M * 1e3

    def mount_load_cell(self, actuator: int, angle_rad: float) -> None:
        if not math.isfinite(angle_rad):
            raise ValueError(f"angle_rad must be finite, got {angle_rad}")
        self.device.sim_set(p.SimKind.LOAD_CELL_ANGLE_RAD, actuator, angle_rad)

    def read_load_cell(self, actuator: int) -> LoadCellSample:
        pos, current_a, force_n = self.device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE,
                                                               actuator)
        return LoadCellSample(float(pos), float(current_a), float(force_n))

    def place_weight(self, sensor: int, mass_g: float) -> None:
        self.device.sim_set(p.SimKind.FSR_WEIGHT_G, fsr_target(sensor), mass_g)

    def remove_weight(self, sensor: int) -> None:
        self.device.sim_set(p.SimKind.FSR_WEIGHT_G, fsr_target(sensor), 0.0)


@dataclass
class HardwareRig:
    """A real bench. load_cell: a callable returning the load cell's force in N now (a load
    cell amplifier on the host); None: the technician types each reading in."""

    device: CalibrationDevice
    load_cell: Callable[[], float] | None = None
    name: str = "hardware"
    simulated: bool = False
    suggested_lever_mm: float | None = None

    @property
    def manual_load_cell(self) -> bool:
        return self.load_cell is None

    def mount_load_cell(self, actuator: int, angle_rad: float) -> None:
        del actuator, angle_rad  # the technician mounted it

    def sample_with(self, actuator: int, load_cell_n: float) -> LoadCellSample:
        """Pair a load-cell force with the actuator's latest position and current."""
        t = self.device.telemetry
        if t is None:
            raise ValueError("no telemetry from the glove yet")
        return LoadCellSample(float(t.position[actuator]), float(t.current_a[actuator]),
                              float(load_cell_n))

    def read_load_cell(self, actuator: int) -> LoadCellSample:
        if self.load_cell is None:
            raise ValueError("this rig has no streamed load cell: the technician enters "
                             "each reading")
        return self.sample_with(actuator, float(self.load_cell()))

    def place_weight(self, sensor: int, mass_g: float) -> None:
        del sensor, mass_g  # the technician places it

    def remove_weight(self, sensor: int) -> None:
        del sensor
