"""The `GloveDevice` interface every backend implements, with its messages in SI units.

The simulated glove (MuJoCo), the emulator (firmware core behind a pseudo-terminal) and the
real glove (Teensy over USB serial) all speak this interface, so the grasp runner, the policy
and the app never know which one they drive.

Abilities only some devices have are small Protocols of their own, checked with `isinstance`
where they are used: `Resettable` (armed for a task), `ReportsLinkLoss` (a link that can
drop), `ReportsGraspOutcome` (a device that can judge its own grasp: the simulation) and
`SnapshotsScene` (a device that can show its object: the simulation).
`tests/test_device_contract.py` runs one suite over every device and checks what each claims.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Literal, NamedTuple, Protocol, TypedDict, runtime_checkable

from glove.params import DIGITS

# Actuator order everywhere (observation vectors, commands, wire protocol, database columns):
# the five linear digit actuators, then the thumb CMC rotary actuator.
ACTUATORS: tuple[str, ...] = (*DIGITS, "thumb_cmc")
N_ACTUATORS = len(ACTUATORS)
LINEAR = tuple(range(len(DIGITS)))
ROTARY = len(DIGITS)
FINGERTIP_SENSORS: tuple[str, ...] = ("thumb", "index")

DeviceKind = Literal["sim", "emulator", "hardware"]


class Mode(IntEnum):
    """Per-actuator control mode (the firmware runs the matching loop)."""

    OFF = 0        # motor driver disabled
    FORCE = 1      # PID current loop to a force (N) or torque (N·m) setpoint
    POSITION = 2   # PID position loop to a stroke (m) or angle (rad) setpoint
    RELEASE = 3    # open at the constant safe release speed, then OFF


class Fault(IntFlag):
    """Fault flags reported with every observation (bit values are part of the wire protocol)."""

    NONE = 0
    HEARTBEAT_TIMEOUT = 1 << 0   # no valid command for 300 ms: firmware released
    OVER_FORCE = 1 << 1          # a force above the limit was measured or requested
    OVER_POSITION = 1 << 2       # an actuator left its position range
    STALL = 1 << 3               # motor driven but not moving
    SENSOR_RANGE = 1 << 4        # a sensor reading outside its physical range
    NOT_ARMED = 1 << 5           # after power-up or reconnect: no motion until armed
    LINK_LOST = 1 << 6           # host side: serial link closed or silent
    RESET = 1 << 7               # the firmware restarted since the last hello
    BAD_COMMAND = 1 << 8         # host side: a command was refused (NaN, out of range)


STOP_FAULTS = (Fault.HEARTBEAT_TIMEOUT | Fault.OVER_FORCE | Fault.OVER_POSITION | Fault.STALL
               | Fault.SENSOR_RANGE | Fault.LINK_LOST | Fault.RESET)
"""Faults after which a host must not go on commanding motion: the grasp runner safe-stops
on them, and the grasp environment ends its episode on them (as failures)."""


@dataclass(frozen=True)
class ActuatorSetpoint:
    """Mode and setpoint of one actuator. Units: FORCE in N (linear) or N·m (thumb CMC);
    POSITION in m of stroke (linear) or rad (thumb CMC); ignored for OFF and RELEASE."""

    mode: Mode
    value: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.mode, Mode):
            raise ValueError(f"mode must be a Mode, got {self.mode!r}")
        if not math.isfinite(self.value):
            raise ValueError(f"setpoint value must be finite, got {self.value!r}")


@dataclass(frozen=True)
class Command:
    """One control period's command: a setpoint per actuator, in ACTUATORS order."""

    setpoints: tuple[ActuatorSetpoint, ...]

    def __post_init__(self) -> None:
        if len(self.setpoints) != N_ACTUATORS:
            raise ValueError(f"setpoints must have {N_ACTUATORS} entries ({', '.join(ACTUATORS)}),"
                             f" got {len(self.setpoints)}")

    @staticmethod
    def all(mode: Mode, value: float = 0.0) -> Command:
        return Command(tuple(ActuatorSetpoint(mode, value) for _ in ACTUATORS))

    @staticmethod
    def release() -> Command:
        return Command.all(Mode.RELEASE)


@dataclass(frozen=True)
class Observation:
    """What the device measured, in SI units. Vectors follow ACTUATORS order.

    position: m of stroke for the linear actuators, rad for the thumb CMC.
    force: N for linear, N·m for the thumb CMC (from current through the calibration).
    speed: m/s for linear, rad/s for the thumb CMC.
    fingertip_force_n: FSR forces of the thumb and index fingertips.
    """

    time_s: float
    position: tuple[float, ...]
    force: tuple[float, ...]
    speed: tuple[float, ...]
    fingertip_force_n: tuple[float, float]
    faults: Fault = Fault.NONE
    commanded: Command | None = None

    def __post_init__(self) -> None:
        for name in ("position", "force", "speed"):
            v = getattr(self, name)
            if len(v) != N_ACTUATORS:
                raise ValueError(f"observation {name} must have {N_ACTUATORS} entries, got {len(v)}")
            if not all(math.isfinite(x) for x in v):
                raise ValueError(f"observation {name} has a non-finite value: {v}")
        if len(self.fingertip_force_n) != 2 or not all(
                math.isfinite(x) for x in self.fingertip_force_n):
            raise ValueError(f"fingertip_force_n must be 2 finite values, got "
                             f"{self.fingertip_force_n}")


@dataclass(frozen=True)
class GraspTask:
    """What to grasp: a grasp type, an object name and (simulation only) a seed. options:
    what a device may take for this task besides; the simulation takes the hand to simulate
    (`sim.hand_profile.hand_options`: a patient's identified hand), a glove nothing."""

    grasp: str
    object_name: str
    seed: int | None = None
    options: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class DeviceInfo:
    kind: DeviceKind
    identity: str           # glove serial number or "sim"
    firmware_version: str   # "n/a" for the simulation
    port: str | None = None


class DeviceError(RuntimeError):
    """The device cannot do what was asked: not connected, link lost, refused."""


class LinkLostError(DeviceError):
    """The serial link closed or went silent."""


@dataclass(frozen=True)
class LinkLoss:
    """Why a link dropped: `words` for the operator (what they can check), `detail` for the
    log (the port's own error, which names no cause a clinician can act on)."""

    words: str
    detail: str


class DeviceRefusedError(DeviceError):
    """The device answered a request with a refusal (`status`: the protocol's AckStatus
    name, e.g. BAD_VALUE)."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.status = status


class PlantFaultError(DeviceError):
    """The simulated plant behind a device failed (its physics blew up): what it reports
    from then on is no glove's or hand's state, and the episode is void."""


@runtime_checkable
class GloveDevice(Protocol):
    """A glove the runner can drive: simulated, emulated or real."""

    @property
    def info(self) -> DeviceInfo: ...

    @property
    def control_period_s(self) -> float:
        """The period at which `step` returns observations (0.1 s: the paper's 10 Hz)."""
        ...

    def reset(self, task: GraspTask) -> Observation:
        """Prepare for a grasp (sim: new episode; hardware: arm, fingers open, no motion)."""
        ...

    def step(self, command: Command) -> Observation:
        """Apply a command and return the observation one control period later."""
        ...

    def stop(self) -> Observation:
        """Safe stop: release every actuator at the constant safe speed."""
        ...

    def close(self) -> None: ...


# --- optional abilities ---------------------------------------------------------------------

class GraspOutcome(NamedTuple):
    """How a grasp ended by the device's own success rule (simulation: `sim.outcome`)."""

    success: bool
    max_slip_m: float   # the largest slip (Eq. 21) seen during the grasp


class SceneSnapshot(TypedDict):
    """What the 3D view shows of a simulated grasp, in the hand frame."""

    object_pos_m: tuple[float, float, float]
    object_wxyz: tuple[float, float, float, float]
    hand_lift_m: float


@runtime_checkable
class Resettable(Protocol):
    """Can be armed for a task: fingers open, nothing moving (what a procedure arms with)."""

    def reset(self, task: GraspTask) -> Observation: ...


@runtime_checkable
class ReportsLinkLoss(Protocol):
    """A device behind a link that can drop (serial): the app polls it to raise an alarm."""

    @property
    def link_loss(self) -> LinkLoss | None:
        """Why the link was lost; None while it is up."""
        ...


@runtime_checkable
class ObservesLatest(Protocol):
    """A device whose actuators move on their own between commands (a glove behind a link:
    its firmware releases in real time): the latest observation, without commanding."""

    def observation(self) -> Observation: ...


@runtime_checkable
class ReportsGraspOutcome(Protocol):
    """A device that can judge the grasp it just ran (the simulation knows the object)."""

    def grasp_outcome(self) -> GraspOutcome | None:
        """The outcome since the last reset; None before any step."""
        ...


@runtime_checkable
class SnapshotsScene(Protocol):
    """A device that can show where its object is (the simulation)."""

    def scene_snapshot(self) -> SceneSnapshot: ...
