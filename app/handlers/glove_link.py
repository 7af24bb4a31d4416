"""Glove tab, the link: connect and disconnect the physical glove (emulator or serial port)
and watch the link on every `Tick`.

On connect the store's active calibrations are sent to the firmware and the glove's runner
is made; nothing moves until a grasp is started. A lost link stops the glove's runner and
raises an alarm (the firmware's watchdog opens the glove on its own).
"""

from __future__ import annotations

from dataclasses import replace

from app import requests as rq
from app import stored_calibrations
from app.core import AppCore
from app.handlers.calibration import CalibrationControl
from app.messages import Tick
from app.runners import Runners
from app.state import CalibrationStatus, GloveStatus
from glove.device import DeviceError, Fault, ReportsLinkLoss, SnapshotsScene
from glove.protocol import SPEC
from glove.serial_device import SerialDevice
from sessions.errors import SessionStoreError


class GloveLink:
    def __init__(self, core: AppCore, runners: Runners,
                 calibration: CalibrationControl) -> None:
        self._core = core
        self._runners = runners
        self._calibration = calibration

    def on_connect(self, req: rq.ConnectGlove) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        if core.cfg.demo:
            core.set(message="This is the demo: it runs on the simulation only, and no glove "
                             "can be connected. Serve without --demo to use the glove.")
            return
        if core.state.grasping:
            core.set(message="Wait for the grasp (or the exercise protocol) to end.")
            return
        self.disconnect()
        try:
            device, status = core.hub.connect_glove(req.port)
        except (OSError, RuntimeError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            core.set(glove=GloveStatus(detail=str(exc)),
                     message=f"Could not connect to the glove on {req.port}: {why}.")
            return
        core.store.register_glove(status.identity, status.firmware)
        applied: list[str] = []
        calibration = stored_calibrations.status(core.store, status.identity)
        not_sent: Exception | None = None
        try:
            if not isinstance(device, SerialDevice):
                raise RuntimeError(f"{type(device).__name__} takes no calibration tables")
            applied = stored_calibrations.apply(core.store, device, status.identity)
        except (SessionStoreError, RuntimeError, ValueError) as exc:
            not_sent = exc
            # The record has tables the glove did not get: no grasp on it until they are.
            calibration = replace(calibration, valid=False, missing=(
                "the stored calibration sent to the glove (disconnect and connect again)",))
        self._runners.glove = self._runners.make(device, "glove")
        core.set(glove=status, message=f"Glove connected on {status.port}. It will not move "
                                       "until you start a grasp."
                                       + (f" Calibration sent: {len(applied)} table(s)."
                                          if applied else ""),
                 calibration=calibration)
        if not_sent is not None:   # filed once the state names this glove
            core.raise_alarm(f"The stored calibration could not be sent to the glove: "
                             f"{not_sent}", about="glove")
        core.log_event("operator_action", f"glove connected on {status.port}", about="glove")
        if isinstance(device, SerialDevice) and device.observation().faults & Fault.RESET:
            core.log_event("fault", f"glove {status.identity} reports RESET: its firmware "
                                    "restarted since it was last connected (it comes back "
                                    "disarmed; stored calibrations were sent again)",
                           about="glove")
            core.set(message=core.state.message + " Its firmware restarted since it was "
                                                  "last connected.")

    def on_disconnect(self, req: rq.DisconnectGlove) -> None:
        if not self._core.needs_control(req):
            return
        self.disconnect()
        self._core.set(glove=GloveStatus(), calibration=CalibrationStatus())

    def disconnect(self) -> None:
        """End any calibration, stop and close the glove's runner, close the link."""
        self._calibration.close()
        self._runners.close_glove()
        self._core.hub.disconnect_glove()

    def _follow_glove(self, dev: object, lost: bool) -> None:
        """Between trials the 3D view keeps showing the glove it last ran on as the glove
        is: opening after a grasp or a Stop, and (emulator) the object where physics puts
        it. During a trial the runner's samples draw it."""
        core = self._core
        if (lost or core.animator.source != "glove" or core.state.trial.phase != "idle"
                or not isinstance(dev, SerialDevice)):
            return
        try:
            obs = dev.observation()
            scene = dev.scene_snapshot() if isinstance(dev, SnapshotsScene) else None
        except DeviceError:
            return  # nothing heard yet: the view keeps what it shows
        core.animator.push_pose(obs, scene)

    def on_tick(self, msg: Tick) -> None:
        """Watch the glove link: a lost link raises an alarm the operator must acknowledge."""
        del msg
        core = self._core
        dev = core.hub.glove
        loss = dev.link_loss if isinstance(dev, ReportsLinkLoss) else None
        self._follow_glove(dev, lost=loss is not None)
        if loss is not None and core.state.glove.connected:
            g = core.state.glove
            core.set(glove=GloveStatus(g.kind, g.port, False, g.identity, g.firmware,
                                       f"link lost: {loss.words}"))
            if self._runners.glove is not None:
                self._runners.glove.request_stop()
            core.raise_alarm(f"The glove link was lost: {loss.words}. The glove's own "
                             f"watchdog opens it within {SPEC.heartbeat_timeout_s:g} s. Check "
                             "the cable, then reconnect.", kind="link_lost",
                             detail=loss.detail, about="glove")
