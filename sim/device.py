"""`SimDevice`: the MuJoCo glove behind the `GloveDevice` interface, in SI units.

reset(task) starts a grasp of a Table 3 object (randomized from task.seed), step(command)
applies one command for one 0.1 s control period, stop() releases every actuator at the
constant safe release speed (paper Sec. 5.3). The sim-only 25 N lift starts by itself when
thumb and index touch the object, as in the environment.
"""

from __future__ import annotations

import numpy as np

from glove.device import (
    N_ACTUATORS,
    Command,
    DeviceError,
    DeviceInfo,
    Fault,
    GraspTask,
    Mode,
    Observation,
)
from glove.grasps import grasp_type
from glove.params import GloveParams, default_params
from sim.model import PatientProfile, SimCfg
from sim.objects import check_grasp, object_spec
from sim.scene import GraspScene

RANDOMIZE_FRACTION = 0.15


class SimDevice:
    """A simulated glove; one scene per object, built on first use."""

    def __init__(self, params: GloveParams | None = None, cfg: SimCfg | None = None,
                 patient: PatientProfile | None = None,
                 randomize_fraction: float = RANDOMIZE_FRACTION) -> None:
        self.params = params or default_params()
        self.cfg = cfg or SimCfg()
        self.patient = patient or PatientProfile()
        self.randomize_fraction = randomize_fraction
        self._scenes: dict[str, GraspScene] = {}
        self.scene: GraspScene | None = None
        self.task: GraspTask | None = None
        self._closed = False
        self._last: Command | None = None

    @property
    def info(self) -> DeviceInfo:
        return DeviceInfo(kind="sim", identity="sim", firmware_version="n/a")

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.params.sensors.telemetry_hz

    def reset(self, task: GraspTask) -> Observation:
        self._check_open()
        spec = object_spec(task.object_name)
        check_grasp(spec.name, task.grasp)
        if spec.name not in self._scenes:
            self._scenes[spec.name] = GraspScene(self.params, spec, self.patient, self.cfg)
        self.scene = self._scenes[spec.name]
        rng = np.random.default_rng(task.seed)
        f = self.randomize_fraction
        s, k = rng.uniform(1 - f, 1 + f, size=2)
        self.scene.reset(grasp_type(task.grasp), float(s), float(k))
        # Nothing moves until the first command: every actuator holds with zero force.
        self.scene.command([Mode.OFF] * N_ACTUATORS, np.zeros(N_ACTUATORS))
        self.task = task
        self._last = None
        return self._observe()

    def step(self, command: Command) -> Observation:
        sc = self._active()
        modes = [sp.mode for sp in command.setpoints]
        values = np.array([sp.value for sp in command.setpoints])
        sc.command(modes, values)
        self._last = command
        sc.step()
        return self._observe()

    def stop(self) -> Observation:
        return self.step(Command.release())

    def close(self) -> None:
        self._closed = True
        self._scenes.clear()
        self.scene = None

    # --- helpers ------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError("the simulated glove is closed")

    def _active(self) -> GraspScene:
        self._check_open()
        if self.scene is None:
            raise DeviceError("call reset(task) before step()")
        return self.scene

    def _observe(self) -> Observation:
        sc = self._active()
        fsr = np.clip(sc.fingertip_forces(), 0.0, None)
        return Observation(
            time_s=float(sc.data.time), position=tuple(map(float, sc.positions())),
            force=tuple(map(float, sc.forces())), speed=tuple(map(float, sc.speeds())),
            fingertip_force_n=(float(fsr[0]), float(fsr[1])), faults=Fault.NONE,
            commanded=self._last)
