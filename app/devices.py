"""The devices the app drives: the simulated glove for previews (`SimDevice`, which also
judges each grasp by `sim.outcome`'s rule and gives the 3D view its scene), and the physical
glove (the emulator, as `EmulatorDevice`, or a real Teensy on a serial port), plus the
controller both run.

The emulated glove is the physics emulator (`sim.emulator`): the firmware behind a pty with
the simulated hand as its plant, so a grasp run on it lifts or drops a simulated object and
is judged by physics; each task places its own object (`EmulatorDevice.reset`), and its
calibration procedures put it on the emulated bench."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from app.animator import ObjectDisplay
from app.state import GloveStatus
from glove.device import DeviceInfo, GloveDevice
from glove.limits import limits_of
from glove.params import GloveParams

EMULATOR_FIRST_OBJECT = "glue_jar"
"""The object in the emulated hand until the first task places its own."""

if TYPE_CHECKING:

    from firmware.emulator_process import EmulatorProcess
    from policy.holding_table import GraspNeed, HoldingTable
    from policy.learned import LearnedController
    from sim.model import PatientProfile

log = logging.getLogger(__name__)


@dataclass
class _Glove:
    device: GloveDevice
    status: GloveStatus
    emulator: EmulatorProcess | None = None


class DeviceHub:
    def __init__(self, params: GloveParams, policy_path: str | None = None,
                 emulator_hand: str | None = None) -> None:
        from policy.learned import load_controller

        self.params = params
        self.emulator_hand = emulator_hand   # the emulated glove's hand file (None: default)
        self.controller = scripted_controller(params) if policy_path == "scripted" \
            else load_controller(policy_path, params)
        self._sim: GloveDevice | None = None
        self._glove: _Glove | None = None
        # Boot id per glove identity at its last connection: a new one on reconnect means the
        # firmware restarted in between, which the new link then reports as Fault.RESET.
        self._boot_ids: dict[str, int] = {}
        self._holding: HoldingTable | Literal[False] | None = None   # loaded on first use

    # --- simulation -------------------------------------------------------------------------
    def sim_device(self) -> GloveDevice:
        if self._sim is None:
            from sim.device import SimDevice

            self._sim = SimDevice(self.params)
        return self._sim

    def sim_info(self) -> DeviceInfo:
        return self.sim_device().info

    @staticmethod
    def objects_for(grasp: str) -> tuple[tuple[str, str], ...]:
        """(name, label for the therapist) of each catalogue object for a grasp type."""
        from sim.objects import OBJECTS

        return tuple((name, f"{spec.label} ({spec.mass_kg * 1000:.0f} g)")
                     for name, spec in OBJECTS.items() if spec.grasp == grasp)

    def _table(self) -> HoldingTable | None:
        """The shipped table of minimum holding forces (`policy.holding_table`), loaded on
        first use; None when it cannot be read, which is logged: its warnings are advice,
        never a gate."""
        from policy.holding_table import HoldingTableError, load

        if self._holding is None:
            try:
                self._holding = load()
            except HoldingTableError:
                log.exception("no minimum-holding-force table: no beyond-limits or "
                              "beyond-the-glove warnings")
                self._holding = False
        return self._holding or None

    def grasp_need(self, obj: str, hand: PatientProfile,
                   patient_force_max: tuple[float, ...]) -> GraspNeed | None:
        """What `obj` needs to stay held from a patient with this hand and these limits;
        None without a table."""
        from policy.holding_table import assess

        table = self._table()
        if table is None:
            return None
        return assess(table, obj, hand, patient_force_max,
                      tuple(limits_of(self.params).force_max))

    def objects_beyond_glove(self, hand: PatientProfile) -> tuple[str, ...]:
        """The catalogue's objects the glove's full force does not hold on a hand this stiff
        (`ObjectNeed.beyond_glove`); () without a table."""
        table = self._table()
        if table is None:
            return ()
        return tuple(name for name, need in table.hand_of(hand).needs.items()
                     if need.beyond_glove)

    @staticmethod
    def object_display(name: str) -> ObjectDisplay:
        """Nominal shape and size; the live pose comes with each simulated sample."""
        from sim.objects import object_spec

        spec = object_spec(name)
        return ObjectDisplay(spec.shape, tuple(spec.size_m), (0.0, 0.0, -0.06))

    # --- the physical glove --------------------------------------------------------------------
    def list_ports(self) -> list[str]:
        from glove.serial_config import list_ports

        return [p.device for p in list_ports()]

    def connect_glove(self, port: str) -> tuple[GloveDevice, GloveStatus]:
        """Open a glove ("emulator" starts one). The app polls `link_loss` for the link."""
        from glove.serial_device import SerialConfig, SerialDevice

        emulator = None
        kind: Literal["emulator", "hardware"] = "hardware"
        if port == "emulator":
            from firmware.emulator_process import EmulatorConfig, EmulatorProcess

            hand = None if self.emulator_hand is None else Path(self.emulator_hand)
            emulator = EmulatorProcess(EmulatorConfig(object=EMULATOR_FIRST_OBJECT, hand=hand))
            try:
                port = emulator.start()
            except Exception:
                emulator.stop()
                raise
            kind = "emulator"
        try:
            config = SerialConfig(port, kind=kind, known_boot_ids=dict(self._boot_ids))
            if emulator is not None:
                from firmware.emulator_device import EmulatorDevice

                # It places each task's object and judges the grasp by physics.
                device: SerialDevice = EmulatorDevice(config, plant=emulator)
            else:
                device = SerialDevice(config)
        except Exception:
            if emulator is not None:
                emulator.stop()
            raise
        info = device.info
        if device.boot_id is not None:
            self._boot_ids[info.identity] = device.boot_id
        status = GloveStatus(kind, port, True, info.identity, info.firmware_version,
                             "connected")
        self._glove = _Glove(device, status, emulator)
        return device, status

    def glove_info(self) -> DeviceInfo:
        if self._glove is None:
            raise RuntimeError("no glove connected")
        return self._glove.device.info

    @property
    def glove(self) -> GloveDevice | None:
        return self._glove.device if self._glove else None

    @property
    def emulator(self) -> EmulatorProcess | None:
        return self._glove.emulator if self._glove else None

    def disconnect_glove(self) -> None:
        g, self._glove = self._glove, None
        if g is None:
            return
        try:
            g.device.close()
        finally:
            if g.emulator is not None:
                g.emulator.stop()

    def close(self) -> None:
        self.disconnect_glove()
        if self._sim is not None:
            self._sim.close()


def scripted_controller(params: GloveParams) -> LearnedController:
    """The scripted baseline as the runner's controller (bench-testing the app): it is told
    the patient's limits before each trial and clamps to them, as in `exoglove evaluate`."""
    from policy.evaluate import VectorPolicy
    from policy.learned import LearnedController
    from policy.scripted import ScriptedController

    policy = VectorPolicy(ScriptedController(params=params), "scripted", "baseline")
    return LearnedController(policy, params)  # type: ignore[arg-type]