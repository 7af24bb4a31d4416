"""The physics emulator: the glove's firmware behind a pseudo-terminal with the simulated hand and
a Table 3 object as its plant, at real time (`python -m sim.emulator --object NAME`).

The firmware core and the actuator model are `sim.firmware_rig`'s (the sources the Teensy
compiles, the one motor + lead-screw + current-sense model); the load on the nuts is the
MuJoCo hand and object of a `GraspScene`. Bytes from the pty go to the firmware as they
arrive and its bytes go back after every control tick (link mode: nothing is commanded in
process). Physics follows the wall clock in chunks of one firmware control tick (10 ms, ten
1 ms steps), never ahead of it; at each 0.1 s control boundary the scene starts its lift
(as `GraspScene.step` does) and the grasp is judged (`Judge`: `sim.outcome`'s success rule
and the environment's reward).

On stdout, one JSON line per event, as `exo_emulator` prints them: first
`{"event": "ready", "port", "link", "device_id", "pid", "t_us"}`; the firmware's own events
(armed, watchdog, released, stall, ...); at every control boundary (10 Hz) a `scene` line
(object pose and hand lift as `SimDevice.scene_snapshot` gives them, the plant, the outcome
so far); `outcome` when a judged grasp ends; `timing` (control ticks, overruns: ticks served
a full tick or more late) every few seconds and at exit; `plant_fault` once when the physics
blows up (NaN): the world then stands still, every current sense reads full scale, so the
firmware faults (SENSOR_RANGE) and releases, and the emulator goes on serving the link.
Every `t_us` is the firmware's clock: simulated time, which follows the wall clock.

With --control-stdin, lines on stdin (a bench fixture's wiring, out of band):
  task GRASP OBJECT SEED   place that task's object, drawn from SEED as `SimDevice.reset` does
                           (the firmware keeps running); answers `placed`
  clear                    the relaxed hand alone: the object is taken out of the hand (set
                           down on the floor out of reach) for hand identification; answers
                           `placed` with object null (the next `task` puts one back)
  sim KIND TARGET VALUE    a SimKind setting (JAM, SENSOR_PIN, DIGIT_FREE, the bench's
                           LOAD_CELL_ANGLE_RAD and FSR_WEIGHT_G, UNPLUG_S); answers `injected`
  nan                      test hook: the physics blows up at the next step; answers `poisoned`
  timing                   a `timing` line now
and the emulator exits when stdin closes. SIGUSR1 unplugs the link, SIGUSR2 plugs a new one
in; SIGINT/SIGTERM exit.

With --hand FILE.toml the simulated hand is that patient (`sim.hand_profile`: the joint
stiffness and damping of `PatientProfile`); it is the plant's hidden truth, as the glove
unit's constants are: nothing of it goes over the link.

The calibration bench: a SIM_SET LOAD_CELL_ANGLE_RAD or FSR_WEIGHT_G (over the link or here)
puts the glove on the bench (the actuator model's spring-damper finger, load cell and FSR
weights, as the spring emulator has them); the next `task` puts it back on the hand.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import math
import os
import select
import signal
import sys
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import mujoco
import numpy as np

from glove.device import ROTARY, Mode
from glove.grasps import GRASP_TYPES, grasp_type
from glove.params import GloveParams, default_params
from glove.protocol import SimKind
from sim.device import episode_draw, scene_snapshot_of
from sim.env import GraspEnvCfg, scene_reward_terms
from sim.hand_profile import load_hand_profile
from sim.model import DRIVE_MODELS, PatientProfile, SimCfg
from sim.objects import OBJECT_NAMES, check_grasp, object_spec
from sim.outcome import OutcomeTracker
from sim.scene import GraspScene

DEVICE_ID = "EXOGLOVE-EMU-001"
TIMING_EVERY_S = 5.0
CATCH_UP_MAX_S = 0.25
"""Further behind the wall clock than this (the process was stopped, the machine starved),
physics gives the lost time up rather than run it in a burst; counted as `skipped_s`."""
_UNPLUG_S = SimKind["UNPLUG_S"]
OBJECT_PARKED_AT_M = (0.45, 0.45)
"""Where `clear` sets the object down (world x, y on the 1.2 m floor): 0.45 m from the
hand, out of reach of every digit."""


@dataclass(frozen=True)
class EmulatorCfg:
    object_name: str = "glue_jar"
    grasp: str | None = None        # None: the object's Table 3 grasp
    seed: int = 1                   # the glove unit: the actuator model's hidden constants
    link: Path | None = None        # symlink kept pointing at the current pseudo-terminal
    device_id: str = DEVICE_ID
    control_stdin: bool = False
    hand: PatientProfile = PatientProfile()
    """The patient's hand (hidden truth): joint stiffness and damping of the simulated hand."""
    drive: str = SimCfg().drive
    """The glove's drive (`SimCfg.drive`): back-drivable, or self-locking as the real gear."""

    def __post_init__(self) -> None:
        check_grasp(object_spec(self.object_name).name, self.grasp_name)
        self.hand.validate()
        SimCfg(drive=self.drive).validate()
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be in 0..{2**32 - 1}, got {self.seed}")
        if not 0 < len(self.device_id.encode("ascii", "replace")) <= 16:
            raise ValueError(f"device_id must be 1-16 ASCII characters, got {self.device_id!r}")

    @property
    def grasp_name(self) -> str:
        return self.grasp or object_spec(self.object_name).grasp


class Judge:
    """One placed task's grasp, judged at each control boundary as the environment judges an
    episode: `OutcomeTracker` (success, largest slip) and the return (Eq. 20).

    The grasp runs from the first boundary at which the firmware is armed on the hand with no
    actuator releasing (the host armed and the fingers are open: its first command follows)
    to the first one at which it is not (the host's stop, a fault's release, the watchdog):
    the release is not part of the grasp, as on `SimDevice`."""

    def __init__(self, env_cfg: GraspEnvCfg, control_period_s: float) -> None:
        self.env_cfg = env_cfg
        self.period_s = control_period_s
        self.tracker = OutcomeTracker(env_cfg, control_period_s)
        self.reset()

    def reset(self) -> None:
        self.state = "waiting"          # waiting -> judging -> ended
        self.tracker.reset()
        self.episode_return = 0.0
        self._prev_force = np.zeros(ROTARY)

    def boundary(self, scene: GraspScene) -> bool:
        """Account one control boundary; True when the grasp ended at it."""
        st = scene.firmware_state()
        live = st.armed and not st.bench and not st.frozen and not bool(
            np.any(st.mode == Mode.RELEASE))
        if self.state == "waiting":
            if live:
                self.state = "judging"
                self._prev_force = st.force[:ROTARY].copy()
            return False
        if self.state == "ended":
            return False
        if not live:
            self.state = "ended"
            if not scene.plant_ok:
                # The physics blew up (the rig froze the world): the grasp is void, and it
                # scores as the environment's does (`scene_reward_terms`).
                self.tracker.update(scene)
                self.episode_return += float(sum(scene_reward_terms(
                    self.env_cfg, scene, self._prev_force, np.zeros(ROTARY),
                    self.period_s).values()))
            return True
        f_now = st.force[:ROTARY]
        df = (f_now - self._prev_force) / self.period_s
        self._prev_force = f_now.copy()
        terms = scene_reward_terms(self.env_cfg, scene, f_now, df, self.period_s)
        self.episode_return += float(sum(terms.values()))
        self.tracker.update(scene)
        return False

    def outcome(self) -> dict[str, Any]:
        t = self.tracker
        return {"state": self.state, "success": t.succeeded, "max_slip_m": t.max_slip_m,
                "steps": t.steps, "held_steps": t.held_steps, "return": self.episode_return,
                "plant_fault": t.void}


class Pty:
    """A pseudo-terminal in raw mode; the slave stays open here so the master never sees a
    hang-up while no host has it open (as exo_emulator does)."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.tx_dropped = 0

    def write(self, data: bytes) -> None:
        """Write what the pty takes now; the rest is dropped (nobody reads: a full buffer)."""
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, OSError):
            n = 0
        if n < len(data):
            self.tx_dropped += 1

    def close(self) -> None:
        for fd in (self.slave, self.master):
            try:
                os.close(fd)
            except OSError:
                pass


def _um(x: Any) -> Any:
    """Metres to the micrometre (the scene lines' precision)."""
    if isinstance(x, (tuple, list)):
        return [round(float(v), 6) for v in x]
    return round(float(x), 6)


def _update_link(link: Path | None, target: str) -> None:
    if link is None:
        return
    tmp = Path(f"{link}.tmp")
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(target)
    tmp.replace(link)


def _die_with_parent() -> None:
    """SIGTERM when the launching process dies (Linux), as exo_emulator asks for."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class PhysicsEmulator:
    """The emulator's state and its real-time loop (`run`)."""

    def __init__(self, cfg: EmulatorCfg, params: GloveParams | None = None,
                 out: TextIO = sys.stdout) -> None:
        self.cfg = cfg
        self.params = params or default_params()
        self.out = out
        self.sim_cfg = SimCfg(glove_seed=cfg.seed, drive=cfg.drive)
        self.env_cfg = GraspEnvCfg(sim=self.sim_cfg)
        self._scenes: dict[str, GraspScene] = {}
        self.scene = self._scene_for(cfg.object_name)
        rig = self.scene.rig
        assert rig is not None
        self.rig = rig
        self.judge = Judge(self.env_cfg, self.scene.control_period_s)
        self.placement = 0
        self.task: dict[str, Any] = {}
        self._fault_reported = False
        self._place(cfg.grasp_name, cfg.object_name, None)
        boot_id = (time.monotonic_ns() ^ (os.getpid() << 16)) & 0xFFFFFFFF or 1
        rig.set_identity(cfg.device_id, boot_id)
        rig.boot(0)
        self.tick_s = 1.0 / self.params.sensors.current_loop_hz
        self.steps_per_tick = int(round(self.tick_s / self.scene.model.opt.timestep))
        self.ticks = 0
        self.overruns = 0
        self.max_lag_s = 0.0
        self.skipped_s = 0.0
        self.pty: Pty | None = None
        self._stop = False
        self._unplug = False
        self._plug = False
        self._replug_at: float | None = None
        self._stdin_open = cfg.control_stdin
        self._line = b""

    # --- events ---------------------------------------------------------------------------

    def emit(self, event: str, **fields: Any) -> None:
        self.out.write(json.dumps({"event": event, **fields}) + "\n")
        self.out.flush()

    def _t_us(self) -> int:
        return self.scene.firmware_state().time_us

    # --- tasks ----------------------------------------------------------------------------

    def _scene_for(self, name: str) -> GraspScene:
        if name not in self._scenes:
            shared = next(iter(self._scenes.values())).rig if self._scenes else None
            self._scenes[name] = GraspScene(self.params, object_spec(name),
                                            patient=self.cfg.hand, cfg=self.sim_cfg, rig=shared)
        return self._scenes[name]

    def _place(self, grasp: str, name: str, seed: int | None) -> None:
        """Reset the world with this task's object, drawn from `seed` as SimDevice.reset
        draws it (None: the nominal object); the firmware keeps running."""
        spec = object_spec(name)
        check_grasp(spec.name, grasp)
        scene = self._scene_for(spec.name)
        s, k, noise = episode_draw(seed) if seed is not None else (1.0, 1.0, 0)
        scene.reset(grasp_type(grasp), s, k, noise_seed=noise, keep_firmware=True)
        self.scene = scene
        self.judge.reset()
        self.placement += 1
        self._fault_reported = False
        self.task = {"grasp": grasp, "object": spec.name, "seed": seed, "size_scale": s,
                     "mass_scale": k}

    def _clear(self) -> None:
        """The relaxed hand alone: the current object's world is reset (the firmware keeps
        running) and the object is set down on the floor out of the hand's reach, so the
        only load on the nuts is the hand itself."""
        sc = self.scene
        self._place(self.task["grasp"], sc.spec.name, None)
        m, d = sc.model, sc.data
        q = m.jnt_qposadr[m.joint("object_free").id]
        v = m.jnt_dofadr[m.joint("object_free").id]
        half_h = sc.spec.half_height_m
        d.qpos[q:q + 3] = OBJECT_PARKED_AT_M[0], OBJECT_PARKED_AT_M[1], half_h + 0.002
        d.qpos[q + 3:q + 7] = 1.0, 0.0, 0.0, 0.0
        d.qvel[v:v + 6] = 0.0
        mujoco.mj_forward(m, d)
        self.task = {"grasp": self.task["grasp"], "object": None, "seed": None,
                     "size_scale": 1.0, "mass_scale": 1.0}

    def _scene_line(self) -> None:
        sc = self.scene
        st = sc.firmware_state()
        plant = "fault" if st.frozen else "bench" if st.bench else "hand"
        snap = scene_snapshot_of(sc)
        self.emit("scene", placement=self.placement, t_us=st.time_us, plant=plant,
                  object_pos_m=_um(snap["object_pos_m"]),
                  object_wxyz=[round(q, 7) for q in snap["object_wxyz"]],
                  hand_lift_m=_um(snap["hand_lift_m"]), lifted=sc.lifted,
                  raised_m=_um(sc.object_raise_m()), outcome=self.judge.outcome())

    def _on_boundary(self) -> None:
        if self.judge.boundary(self.scene):
            self.emit("outcome", placement=self.placement, t_us=self._t_us(), **self.task,
                      raised_m=_um(self.scene.object_raise_m()), lifted=self.scene.lifted,
                      **self.judge.outcome())
        self._scene_line()

    # --- stdin control --------------------------------------------------------------------

    def _read_stdin(self) -> None:
        try:
            data = os.read(0, 4096)
        except BlockingIOError:
            return
        if not data:
            self._stdin_open = False
            self._stop = True   # the controlling process went away
            return
        self._line += data
        while b"\n" in self._line:
            line, self._line = self._line.split(b"\n", 1)
            self._control(line.decode("utf-8", "replace").strip())
        self._line = self._line[-256:]

    def _control(self, line: str) -> None:
        words = line.split()
        if not words:
            return
        if words[0] == "task" and len(words) == 4:
            self._control_task(words[1], words[2], words[3])
        elif words[0] == "sim" and len(words) == 4:
            self._control_sim(words[1:])
        elif words == ["clear"]:
            self._clear()
            self.emit("placed", ok=True, placement=self.placement, t_us=self._t_us(),
                      **self.task)
        elif words == ["nan"]:
            self.rig.poison()
            self.emit("poisoned", placement=self.placement, t_us=self._t_us())
        elif words == ["timing"]:
            self._timing()
        else:
            self.emit("refused", line=line[:200],
                      error="expected 'task GRASP OBJECT SEED', 'clear', 'sim KIND TARGET "
                            "VALUE', 'nan' or 'timing'")

    def _control_task(self, grasp: str, name: str, seed_text: str) -> None:
        try:
            seed = int(seed_text)
            if not 0 <= seed < 2**63:
                raise ValueError(f"seed must be a non-negative integer, got {seed_text}")
            self._place(grasp, name, seed)
        except ValueError as exc:
            self.emit("placed", ok=False, error=str(exc), t_us=self._t_us())
            return
        self.emit("placed", ok=True, placement=self.placement, t_us=self._t_us(), **self.task)

    def _control_sim(self, args: list[str]) -> None:
        kind = target = -1
        value = math.nan
        try:
            kind, target, value = int(args[0]), int(args[1]), float(args[2])
        except ValueError:
            pass
        if kind == _UNPLUG_S and math.isfinite(value) and 0 < value <= 60:
            ok = True
            self._unplug = True
            self._replug_at = time.monotonic() + value
        else:
            ok = math.isfinite(value) and self.rig.sim_set(kind, target, value)
        self.emit("injected", kind=kind, target=target, value=value if math.isfinite(value)
                  else None, ok=ok, t_us=self._t_us())

    # --- the link -------------------------------------------------------------------------

    def _plug_in(self) -> None:
        self.pty = Pty()
        _update_link(self.cfg.link, self.pty.path)
        self.emit("ready", port=self.pty.path, link=str(self.cfg.link or ""),
                  device_id=self.cfg.device_id, pid=os.getpid(), t_us=self._t_us())

    def _pull_out(self) -> None:
        if self.pty is not None:
            self.pty.close()
            self.pty = None
            self.emit("unplugged", axis=-1, t_us=self._t_us(), detail_us=0)

    def _link_signals(self) -> None:
        if self._unplug:
            self._unplug = False
            self._pull_out()
        replug_due = self._replug_at is not None and time.monotonic() >= self._replug_at
        if (self._plug or replug_due) and self.pty is None:
            self._plug = False
            self._replug_at = None
            self._plug_in()

    def _read_link(self) -> None:
        assert self.pty is not None
        try:
            data = os.read(self.pty.master, 4096)
        except (BlockingIOError, OSError):
            return
        if data:
            self.rig.rx(data)

    def _flush(self) -> None:
        data = self.rig.tx()
        if data and self.pty is not None:
            self.pty.write(data)
        for ev in self.rig.events():
            self.emit(ev.name, axis=ev.axis, t_us=ev.t_us, detail_us=ev.detail_us,
                      prev_poll_us=ev.t_us)
        if not self.scene.plant_ok and not self._fault_reported:
            self._fault_reported = True
            self.emit("plant_fault", placement=self.placement, t_us=self._t_us(),
                      detail="the physics went non-finite: the world stands still and every "
                             "current sense reads full scale, so the firmware releases")

    # --- the loop -------------------------------------------------------------------------

    def _timing(self) -> None:
        st = self.rig.state()
        self.emit("timing", control_ticks=self.ticks, overruns=self.overruns,
                  max_lag_ms=round(self.max_lag_s * 1e3, 3), skipped_s=round(self.skipped_s, 3),
                  firmware_ticks=st.control_ticks, firmware_overruns=st.overruns,
                  tx_dropped=self.pty.tx_dropped if self.pty else 0, t_us=st.time_us)

    def _wait(self, timeout_s: float) -> None:
        """Serve the link and stdin until the next tick is due."""
        fds = ([self.pty.master] if self.pty is not None else []) + (
            [0] if self._stdin_open else [])
        try:
            ready, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
        except InterruptedError:
            return
        if self.pty is not None and self.pty.master in ready:
            self._read_link()
        if 0 in ready:
            self._read_stdin()

    def run(self) -> int:
        """Serve until SIGINT/SIGTERM (or stdin's end with --control-stdin)."""
        signal.signal(signal.SIGINT, self._on_stop)
        signal.signal(signal.SIGTERM, self._on_stop)
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "_unplug", True))
        signal.signal(signal.SIGUSR2, lambda *_: setattr(self, "_plug", True))
        if self._stdin_open:
            os.set_blocking(0, False)
        self._plug_in()
        gc.collect()
        gc.freeze()   # start-up's objects out of the collector's reach: shorter pauses
        t0 = time.monotonic()
        next_timing = t0 + TIMING_EVERY_S
        try:
            while not self._stop:
                due = t0 + (self.ticks + 1) * self.tick_s
                self._wait(due - time.monotonic())
                self._link_signals()
                now = time.monotonic()
                if now < due:
                    continue
                lag = now - due
                self.max_lag_s = max(self.max_lag_s, lag)
                if lag >= self.tick_s:
                    self.overruns += 1
                if lag > CATCH_UP_MAX_S:
                    t0 += lag
                    self.skipped_s += lag
                self.scene.advance(self.steps_per_tick, self._on_boundary)
                self.ticks += 1
                self._flush()
                if now >= next_timing:
                    next_timing = now + TIMING_EVERY_S
                    self._timing()
        finally:
            self._timing()
            if self.pty is not None:
                self.pty.close()
            if self.cfg.link is not None:
                self.cfg.link.unlink(missing_ok=True)
        return 0

    def _on_stop(self, *_: object) -> None:
        self._stop = True


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim.emulator", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--object", choices=OBJECT_NAMES, default="glue_jar",
                   help="the Table 3 object in the hand (default glue_jar)")
    p.add_argument("--grasp", choices=GRASP_TYPES, default=None,
                   help="grasp type (default: the object's Table 3 grasp)")
    p.add_argument("--seed", type=int, default=SimCfg().glove_seed,
                   help="the glove unit: the actuator model's hidden constants (default: the "
                        "simulation's)")
    p.add_argument("--link", default=None, help="symlink kept pointing at the current pty")
    p.add_argument("--device-id", default=DEVICE_ID)
    p.add_argument("--hand", default=None, metavar="FILE.toml",
                   help="the patient's hand (PatientProfile fields, sim.hand_profile; default: "
                        "the simulation's default hand)")
    p.add_argument("--drive", choices=DRIVE_MODELS, default=SimCfg().drive,
                   help=f"the glove's drive (default {SimCfg().drive}; self-locking: a load "
                        "never drives the motor, as the real gear)")
    p.add_argument("--control-stdin", action="store_true",
                   help="take task/sim/nan lines on stdin; exit when it closes")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        hand = load_hand_profile(args.hand) if args.hand else PatientProfile()
        cfg = EmulatorCfg(object_name=args.object, grasp=args.grasp, seed=args.seed,
                          link=Path(args.link) if args.link else None,
                          device_id=args.device_id, control_stdin=args.control_stdin,
                          hand=hand, drive=args.drive)
    except ValueError as exc:
        parser.error(str(exc))
    if args.control_stdin:
        _die_with_parent()
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    return PhysicsEmulator(cfg).run()


if __name__ == "__main__":
    sys.exit(main())
