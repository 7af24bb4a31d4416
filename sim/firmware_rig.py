"""`FirmwareRig`: the firmware's control core and the glove's actuator model, in the loop with a
MuJoCo scene (ctypes over `firmware/rig/rig.h`, the shared library `firmware.build` makes).

The C++ sources are the ones the Teensy compiles (PID current and position loops at 100 Hz,
the 2 Hz Butterworth current filter, calibration tables, safety supervisor) and the one motor +
lead-screw + current-sensing model (`firmware/emulator/plant.hpp`); the MuJoCo hand and object
are the load on each nut. Nothing of either is written again in Python.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from firmware.build import rig_library_path
from glove.device import N_ACTUATORS
from glove.protocol import AckStatus

N_FSR = 2
ABI = 3

_Axes = ctypes.c_double * N_ACTUATORS


class _State(ctypes.Structure):
    _fields_ = [
        ("time_us", ctypes.c_uint64),
        ("position", _Axes), ("speed", _Axes), ("current_a", _Axes), ("force", _Axes),
        ("duty", _Axes), ("motor_force", _Axes), ("winding_a", _Axes),
        ("fsr_n", ctypes.c_double * N_FSR),
        ("mode", ctypes.c_uint8 * N_ACTUATORS),
        ("faults", ctypes.c_uint32),
        ("armed", ctypes.c_uint8),
        ("control_ticks", ctypes.c_uint32),
        ("overruns", ctypes.c_uint32),
        ("plant_faults", ctypes.c_uint32),
        ("bench", ctypes.c_uint8),
        ("frozen", ctypes.c_uint8),
    ]


@dataclass(frozen=True)
class RigState:
    """What the firmware measures (its TELEMETRY numbers) and, for tests and diagnostics, what
    the actuator model knows that the firmware does not (`motor_force`, `winding_a`)."""

    time_us: int
    position: np.ndarray      # m, rad: the encoder
    speed: np.ndarray         # m/s, rad/s
    current_a: np.ndarray     # filtered current sense
    force: np.ndarray         # N, N*m: estimated from the filtered current (Eq. 18 table)
    duty: np.ndarray
    motor_force: np.ndarray   # truth: what the drive puts on the nut (a locked screw's share too)
    winding_a: np.ndarray     # truth: winding current
    fsr_n: np.ndarray         # the firmware's FSR estimate (thumb, index)
    mode: np.ndarray
    faults: int
    armed: bool
    control_ticks: int
    overruns: int
    plant_faults: int
    bench: bool = False
    """On the calibration bench (the actuator model's spring finger and load cell), not on
    the MuJoCo hand."""
    frozen: bool = False
    """The physics went non-finite: the world stands still until the next placement."""


@dataclass(frozen=True)
class RigEvent:
    """One firmware event (armed, watchdog, released, stall, sensor_range, ...), as the
    emulator prints them."""

    name: str
    axis: int
    t_us: int
    detail_us: int


@lru_cache(maxsize=1)
def _lib() -> ctypes.CDLL:
    lib = ctypes.CDLL(str(rig_library_path()))
    p, i32p, u8p, f32p = (ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32),
                          ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_float))
    dp = ctypes.POINTER(ctypes.c_double)
    sig = {
        "exo_rig_abi": ([], ctypes.c_int),
        "exo_rig_new": ([ctypes.c_uint32], p),
        "exo_rig_free": ([p], None),
        "exo_rig_bind": ([p, p, p, i32p, i32p, i32p], ctypes.c_int),
        "exo_rig_axis_constants": ([p, dp, dp], None),
        "exo_rig_boot": ([p, ctypes.c_uint32], None),
        "exo_rig_open": ([p], ctypes.c_int),
        "exo_rig_command": ([p, u8p, f32p], ctypes.c_int),
        "exo_rig_stop": ([p], ctypes.c_int),
        "exo_rig_step": ([p, ctypes.c_int], ctypes.c_int),
        "exo_rig_state": ([p, ctypes.POINTER(_State)], None),
        "exo_rig_rx": ([p, ctypes.c_char_p, ctypes.c_size_t], None),
        "exo_rig_tx": ([p, ctypes.c_char_p, ctypes.c_size_t], ctypes.c_size_t),
        "exo_rig_poison": ([p], None),
        "exo_rig_set_identity": ([p, ctypes.c_char_p, ctypes.c_uint32], None),
        "exo_rig_place": ([p, ctypes.c_uint32], None),
        "exo_rig_set_self_locking": ([p, ctypes.c_int], None),
        "exo_rig_sim_set": ([p, ctypes.c_uint8, ctypes.c_uint8, ctypes.c_float], ctypes.c_int),
        "exo_rig_next_event": ([p, ctypes.c_char_p, ctypes.c_size_t, i32p,
                                ctypes.POINTER(ctypes.c_uint64),
                                ctypes.POINTER(ctypes.c_uint64)], ctypes.c_int),
    }
    for name, (args, res) in sig.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    if lib.exo_rig_abi() != ABI:
        raise RuntimeError(f"{rig_library_path()} has ABI {lib.exo_rig_abi()}, expected {ABI}: "
                           "rebuild it (python -m firmware.build exo_rig)")
    return lib


class FirmwareRig:
    """One glove unit (its actuator constants drawn from `seed`, hidden as on the emulator)
    bound to a MuJoCo model and data.

    joints: the six actuated joints in ACTUATORS order; fsr_sensors: the two fingertip touch
    sensors. The model and data must outlive the rig (or its next `bind`)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, joints: list[str],
                 fsr_sensors: list[str], seed: int = 1) -> None:
        if not 0 <= seed < 2**32:
            raise ValueError(f"seed must be in 0..{2**32 - 1}, got {seed}")
        self._lib = _lib()
        self._h = self._lib.exo_rig_new(seed)
        self.bind(model, data, joints, fsr_sensors)
        self._state = _State()
        self._modes = (ctypes.c_uint8 * N_ACTUATORS)()
        self._setpoints = (ctypes.c_float * N_ACTUATORS)()
        self._tx = ctypes.create_string_buffer(1 << 16)
        self._event_name = ctypes.create_string_buffer(64)

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData, joints: list[str],
             fsr_sensors: list[str]) -> None:
        """Drive this model and data (again, or another scene's: the firmware keeps running;
        `place` next)."""
        if len(joints) != N_ACTUATORS or len(fsr_sensors) != N_FSR:
            raise ValueError(f"joints must name {N_ACTUATORS} joints and fsr_sensors "
                             f"{N_FSR} sensors, got {len(joints)} and {len(fsr_sensors)}")
        q = (ctypes.c_int32 * N_ACTUATORS)(*[model.jnt_qposadr[model.joint(j).id] for j in joints])
        v = (ctypes.c_int32 * N_ACTUATORS)(*[model.jnt_dofadr[model.joint(j).id] for j in joints])
        s = (ctypes.c_int32 * N_FSR)(*[model.sensor_adr[model.sensor(n).id] for n in fsr_sensors])
        rc = self._lib.exo_rig_bind(self._h, model._address, data._address, q, v, s)
        if rc != 0:
            raise RuntimeError(f"exo_rig_bind failed ({rc})")
        self._model, self._data = model, data  # keep them alive: the rig holds their address

    def close(self) -> None:
        if self._h:
            self._lib.exo_rig_free(self._h)
            self._h = None

    def __del__(self) -> None:
        self.close()

    def axis_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """Reflected inertia (kg, kg·m²) and back-EMF damping (N/(m/s), N·m/(rad/s)) per axis:
        the model's own numbers, for the MuJoCo joints it drives."""
        inertia, emf = _Axes(), _Axes()
        self._lib.exo_rig_axis_constants(self._h, inertia, emf)
        return np.array(inertia), np.array(emf)

    def boot(self, noise_seed: int) -> None:
        """Power-up after the MuJoCo data was reset: a new firmware core, the actuators at
        rest, sensor noise drawn from noise_seed."""
        self._lib.exo_rig_boot(self._h, noise_seed % 2**32)

    def set_identity(self, device_id: str, boot_id: int = 0) -> None:
        """What the next `boot` reports in HELLO_REPLY: device id (ASCII, at most 16 bytes) and
        boot id (0: count boots 1, 2, ...)."""
        raw = device_id.encode("ascii")
        if not 0 < len(raw) <= 16:
            raise ValueError(f"device_id must be 1-16 ASCII characters, got {device_id!r}")
        if not 0 <= boot_id < 2**32:
            raise ValueError(f"boot_id must be in 0..{2**32 - 1}, got {boot_id}")
        self._lib.exo_rig_set_identity(self._h, raw, boot_id)

    def place(self, noise_seed: int) -> None:
        """A new task, no power-up: after the MuJoCo data was reset and the object placed, the
        model restarts at rest on the hand (off the bench; a blown-up world thawed) and the
        firmware goes on (its session, arming and clock)."""
        self._lib.exo_rig_place(self._h, noise_seed % 2**32)

    def set_self_locking(self, on: bool) -> None:
        """The drive's model: self-locking (as the real gear and lead screw: the load never
        drives the motor) or, the default, a motor its load may drive back while powered."""
        self._lib.exo_rig_set_self_locking(self._h, int(on))

    def sim_set(self, kind: int, target: int, value: float) -> bool:
        """A SimKind setting as the firmware's HAL takes SIM_SET, out of band; False when
        refused (kind, target or value out of range, or not one this rig models)."""
        if not (0 <= kind < 256 and 0 <= target < 256):
            return False
        return self._lib.exo_rig_sim_set(self._h, kind, target, float(value)) == 0

    def events(self) -> list[RigEvent]:
        """The firmware events since the last call, oldest first."""
        out = []
        axis, t, detail = ctypes.c_int32(), ctypes.c_uint64(), ctypes.c_uint64()
        buf = self._event_name
        while self._lib.exo_rig_next_event(self._h, buf, len(buf), ctypes.byref(axis),
                                           ctypes.byref(t), ctypes.byref(detail)):
            out.append(RigEvent(buf.value.decode("ascii", "replace"), int(axis.value),
                                int(t.value), int(detail.value)))
        return out

    def open(self) -> AckStatus:
        """HELLO and ARM, as a host sends them; the ARM's answer."""
        return AckStatus(self._lib.exo_rig_open(self._h))

    def command(self, modes: np.ndarray | list[int], setpoints: np.ndarray | list[float]
                ) -> AckStatus | None:
        """One COMMAND frame; the firmware's ACK status (CLAMPED, NOT_ARMED, ...) or None
        when it accepted the command as sent."""
        for i in range(N_ACTUATORS):
            self._modes[i] = int(modes[i])
            self._setpoints[i] = float(setpoints[i])
        rc = self._lib.exo_rig_command(self._h, self._modes, self._setpoints)
        return None if rc < 0 else AckStatus(rc)

    def stop(self) -> AckStatus:
        return AckStatus(self._lib.exo_rig_stop(self._h))

    def step(self, n: int) -> bool:
        """n physics steps with the firmware polling after each; False when the physics went
        non-finite (the world then stands still and the firmware faults and releases)."""
        rc = self._lib.exo_rig_step(self._h, int(n))
        if rc < 0:
            raise RuntimeError("the rig was stepped before boot()")
        return rc == 0

    def state(self) -> RigState:
        s = self._state
        self._lib.exo_rig_state(self._h, ctypes.byref(s))
        return RigState(
            time_us=int(s.time_us), position=np.array(s.position), speed=np.array(s.speed),
            current_a=np.array(s.current_a), force=np.array(s.force), duty=np.array(s.duty),
            motor_force=np.array(s.motor_force), winding_a=np.array(s.winding_a),
            fsr_n=np.array(s.fsr_n), mode=np.array(s.mode), faults=int(s.faults),
            armed=bool(s.armed), control_ticks=int(s.control_ticks),
            overruns=int(s.overruns), plant_faults=int(s.plant_faults), bench=bool(s.bench),
            frozen=bool(s.frozen))

    # --- link mode: the bytes of a serial link --------------------------------------------

    def rx(self, data: bytes) -> None:
        self._lib.exo_rig_rx(self._h, data, len(data))

    def tx(self) -> bytes:
        n = self._lib.exo_rig_tx(self._h, self._tx, len(self._tx))
        return self._tx.raw[:n]

    def poison(self) -> None:
        """Test hook: the physics blows up at the next step (NaN in a nut's speed)."""
        self._lib.exo_rig_poison(self._h)
