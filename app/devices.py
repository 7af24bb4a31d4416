"""The devices the app drives: the simulated glove for previews, and the physical glove
(the emulator or a real Teensy on a serial port), plus the controller both run."""

from __future__ import annotations

import logging
from dataclasses import dataclass

from app.animator import ObjectDisplay
from app.state import GloveStatus
from glove.device import DeviceInfo, GloveDevice
from glove.params import GloveParams

log = logging.getLogger(__name__)


@dataclass
class _Glove:
    device: GloveDevice
    status: GloveStatus
    emulator: object | None = None


class DeviceHub:
    def __init__(self, params: GloveParams, policy_path: str | None = None) -> None:
        from policy.learned import load_controller

        self.params = params
        self.controller = scripted_controller(params) if policy_path == "scripted" \
            else load_controller(policy_path, params)
        self._sim: GloveDevice | None = None
        self._glove: _Glove | None = None
        # Boot id per glove identity at its last connection: a new one on reconnect means the
        # firmware restarted in between, which the new link then reports as Fault.RESET.
        self._boot_ids: dict[str, int] = {}

    # --- simulation -------------------------------------------------------------------------
    def sim_device(self) -> GloveDevice:
        if self._sim is None:
            self._sim = PreviewDevice(self.params)
        return self._sim

    def sim_info(self) -> DeviceInfo:
        return self.sim_device().info

    @staticmethod
    def objects_for(grasp: str) -> tuple[tuple[str, str], ...]:
        """(name, label for the therapist) of each catalogue object for a grasp type."""
        from sim.objects import OBJECTS

        return tuple((name, f"{spec.label} ({spec.mass_kg * 1000:.0f} g)")
                     for name, spec in OBJECTS.items() if spec.grasp == grasp)

    @staticmethod
    def object_display(name: str) -> ObjectDisplay:
        """Nominal shape and size; the live pose comes with each simulated sample."""
        from sim.objects import object_spec

        spec = object_spec(name)
        return ObjectDisplay(spec.shape, tuple(spec.size_m), (0.0, 0.0, -0.06))

    # --- the physical glove --------------------------------------------------------------------
    def list_ports(self) -> list[str]:
        from glove.serial_device import list_ports

        return [p.device for p in list_ports()]

    def connect_glove(self, port: str) -> tuple[GloveDevice, GloveStatus]:
        """Open a glove ("emulator" starts one). The app polls `lost_reason` for the link."""
        from glove.serial_device import SerialConfig, SerialDevice

        emulator = None
        kind = "hardware"
        if port == "emulator":
            from firmware.emulator_process import EmulatorProcess

            emulator = EmulatorProcess()
            port = emulator.start()
            kind = "emulator"
        try:
            device = SerialDevice(SerialConfig(port, kind=kind,
                                               known_boot_ids=dict(self._boot_ids)))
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
    def emulator(self):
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


class PreviewDevice:
    """The simulated glove for previews: `SimDevice` plus what the app shows of a grasp.

    `grasp_outcome` applies the environment's strict success rule (`GraspEnvCfg`): lifted,
    raised at least 2 cm with slip under 1 cm for the last second of the grasp.
    `scene_snapshot` gives the object pose and hand lift in the hand frame for the 3D view.
    """

    def __init__(self, params: GloveParams) -> None:
        from sim.device import SimDevice
        from sim.env import GraspEnvCfg

        self._dev = SimDevice(params)
        self._cfg = GraspEnvCfg()
        self._hold = 0
        self._slip = 0.0

    info = property(lambda self: self._dev.info)
    control_period_s = property(lambda self: self._dev.control_period_s)

    def reset(self, task):
        self._hold, self._slip = 0, 0.0
        return self._dev.reset(task)

    def step(self, command):
        obs = self._dev.step(command)
        sc = self._dev.scene
        slip = sc.vertical_slip_m()
        self._slip = max(self._slip, slip)
        held = sc.lifted and sc.object_raise_m() >= self._cfg.success_raise_m \
            and slip < self._cfg.success_slip_m
        self._hold = self._hold + 1 if held else 0
        return obs

    def stop(self):
        return self._dev.stop()

    def close(self) -> None:
        self._dev.close()

    def grasp_outcome(self) -> tuple[bool, float] | None:
        hold_steps = int(round(self._cfg.success_hold_s / self._dev.control_period_s))
        return self._hold >= hold_steps, self._slip

    def scene_snapshot(self) -> dict:
        import numpy as np
        from scipy.spatial.transform import Rotation

        from sim.model import HAND_ROT

        sc = self._dev.scene
        d = sc.data
        rel = HAND_ROT.T @ (d.xpos[sc._obj_body] - d.xpos[sc._hand_body])
        rot = HAND_ROT.T @ d.xmat[sc._obj_body].reshape(3, 3)
        x, y, z, w = Rotation.from_matrix(rot).as_quat()
        return {"object_pos_m": tuple(float(v) for v in rel),
                "object_wxyz": (float(w), float(x), float(y), float(z)),
                "hand_lift_m": float(np.asarray(sc.hand_raise_m()))}


class ScriptedPolicy:
    """The scripted baseline in the learned policy's shape (bench-testing the app)."""

    name = "scripted"
    version = "baseline"

    def __init__(self) -> None:
        from policy.scripted import ScriptedController

        self._c = ScriptedController()

    def reset(self) -> None:
        self._c.reset()

    def __call__(self, obs):
        return self._c(obs)


def scripted_controller(params: GloveParams):
    from policy.learned import LearnedController

    return LearnedController(ScriptedPolicy(), params)  # type: ignore[arg-type]
