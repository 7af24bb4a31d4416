"""The two grasp runners (simulation preview, physical glove) and the stop that reaches both.

Each runner owns its device in its own thread and posts what it emits to the app's queue as
a `RunnerMessage`. Stop bypasses the queue: `stop_now` sets the runners' stop events from any
thread (the Stop button's own callback calls it), so a busy loop cannot delay it.
"""

from __future__ import annotations

import logging
import time

from app.core import AppCore
from app.messages import RunnerMessage
from app.state import Source
from glove.device import ACTUATORS, GloveDevice
from policy.runner import GraspRunner, RunnerCfg
from policy.safety import SafetyLimits
from sessions.errors import SessionStoreError

log = logging.getLogger(__name__)


class Runners:
    def __init__(self, core: AppCore) -> None:
        self._core = core
        self.sim: GraspRunner | None = None      # made by `start` (its thread starts with it)
        self.glove: GraspRunner | None = None    # made when a glove connects
        self.stop_clicked_at: float | None = None   # monotonic time of the last Stop

    def start(self) -> None:
        self.sim = self.make(self._core.hub.sim_device(), "sim")

    def make(self, device: GloveDevice, source: Source) -> GraspRunner:
        """A runner on `device` with the current patient's limits, posting to the queue."""
        core = self._core
        runner = GraspRunner(device, core.hub.controller, self.limits(),
                             RunnerCfg(period_s=device.control_period_s,
                                       realtime=core.cfg.realtime))
        runner.add_listener(lambda item: core.submit(RunnerMessage(source, item)))
        return runner

    def limits(self) -> SafetyLimits:
        """The device's limits lowered by the current patient's force limits and range of
        motion. A patient whose record cannot be read gets limits of 0 (nothing moves), not
        the device's."""
        core = self._core
        if not core.state.patient:
            return SafetyLimits.for_device(core.params)
        try:
            p = core.store.get_patient(core.state.patient)
        except SessionStoreError:
            log.exception("the limits of %s cannot be read: nothing may move",
                          core.state.patient)
            return SafetyLimits.for_device(core.params, (0.0,) * len(ACTUATORS))
        return SafetyLimits.for_device(core.params, tuple(p.force_limit(a) for a in ACTUATORS),
                                       p.range_limits_frac)

    def limits_changed(self) -> None:
        """Give both runners the current patient's limits (the patient or limits changed)."""
        limits = self.limits()
        for runner in (self.sim, self.glove):
            if runner is not None:
                runner.limits = limits

    def stopped_since(self, t: float) -> bool:
        """A Stop came at or after monotonic time `t` (a request made then is cancelled)."""
        return self.stop_clicked_at is not None and self.stop_clicked_at >= t

    def stop_now(self) -> None:
        """Stop from any thread: reaches both runners at once, bypassing the queue."""
        self.stop_clicked_at = time.monotonic()
        for runner in (self.sim, self.glove):
            if runner is not None:
                runner.request_stop()

    def close_glove(self) -> None:
        """Stop the glove's runner, wait for it to open the glove, and end its thread."""
        runner, self.glove = self.glove, None
        if runner is not None:
            runner.request_stop()
            runner.wait_idle(5.0)
            runner.close()

    def close(self) -> None:
        runner, self.sim = self.sim, None
        for r in (runner, self.glove):
            if r is not None:
                r.request_stop()
                r.wait_idle(5.0)
                r.close()
        self.glove = None
