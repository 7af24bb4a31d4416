"""Hand-stiffness identification, the guided procedure: slow position sweeps of every digit
with the patient's relaxed hand in the glove (no object), then the fit of
`glove.calibration_hand_fit` (issue 19).

    proc = HandProcedure(device, rig)            # or with a HandPlan and the patient's limits
    while not proc.state.finished:
        proc.advance(value_for(proc.state))      # the rest angles (deg), confirm the set-up,
                                                 # then None per sweep
    ident = proc.result()                        # HandIdentification (also failed/cancelled)

It first asks how the relaxed hand's fingers rest (the MCP, then the PIP and DIP, in degrees:
a goniometer, before the glove goes on), which the fit takes the springs about
(`fit_hand`'s finger_rest_rad).

The sweeps, all digits at once (each its own actuator; the thumb CMC stays off):

1. probe: each digit closes slowly until the force it measures, leaned forward over the
   filter's lag, reaches the force cap (by default a quarter below POSITION's current limit,
   `actuators.position_force_share` of 13 N: 2.9 N; or the patient's limit, whichever is
   lower), or its stroke reaches the plan's share of the range; it holds there.
   That is its reach: a stiff hand reaches a millimetre or two, a flaccid one most of the
   stroke.
2. per ramp duration in the plan: close from just off the end stop to the reach, hold,
   open, hold: every digit takes that time over its own reach, or ramps at the plan's
   slowest speed where its reach is too short for it, so two durations give two speeds per
   digit. The digits ramp together: each closing lasts as long as the longest ramp (on the
   emulator's stiff hand, the thumb's 3 s), and a short digit's nut, which lags its command,
   goes on closing after its own ramp has ended.

Safety, every telemetry period: a fault that ends a grasp (`FAULTS_THAT_END`: over-force,
stall, sensor range, the watchdog, a lost link, a firmware restart, the glove disarmed) ends
the sweep; so does a measured force above the abort level (a hard stop or a spastic catch
the probe did not meet), a digit
that stops following its position command (a jam or a hard stop), and one left short of its
command after a ramp and its hold (a jam: POSITION's current limit keeps a seized nut's
closing drive below the supervisor's stall duty, so the glove does not fault on it). Each ends safely: the
glove releases at the safe speed, the procedure is FAILED, and `result()` holds a
HandIdentification whose `reason` and `faults` say why. `cancel()` from any thread stops at
once (within one telemetry period) the same way, status "cancelled".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any, Protocol

from glove.calibration_hand_fit import (
    REFERENCE_STIFFNESS,
    REST_MAX_RAD,
    HandIdentification,
    HandSweepRecord,
    SweepSegment,
    check_finger_rest,
    fit_hand,
)
from glove.calibration_steps import (
    BENCH_TASK_OBJECT,
    CONFIRM,
    FAULTS_THAT_END,
    NONE,
    ExpectedInput,
    InputKind,
    Phase,
    ProcedureState,
    StepCancelled,
    StepFailed,
    SteppedProcedure,
)
from glove.device import (
    ACTUATORS,
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    DeviceError,
    Fault,
    GraspTask,
    Mode,
    Observation,
    Resettable,
)
from glove.fault_words import disarmed_words
from glove.limits import DeviceLimits, limits_of
from glove.params import DIGITS, GloveParams, default_params

HAND_PROCEDURE = "hand"
PATIENT_ABORT_FACTOR = 1.25
"""A measured force above this times the patient's lowest force limit among the swept digits
ends the sweep, where that is below the plan's abort level (the grasp runner's
measured-force margin, `SafetyLimits`)."""
STORE_KIND_HAND = "hand_stiffness"
NOMINAL_TABLE_SCALE_SD = 0.05
"""How far (1 sd) a glove's force estimate may be off in scale on the boot-time current-force
table: the spread of the motor gain between glove units (the emulated glove's, 5 %,
firmware/emulator/plant.hpp). The hand identification's intervals include it."""


@dataclass(frozen=True)
class HandPlan:
    """How the digits are swept. Fractions are of each digit's stroke range and of the
    linear actuators' force limit (13 N)."""

    digits: tuple[str, ...] = DIGITS
    position_headroom: float = 0.25
    """The probe's force cap sits this share below POSITION's current limit (the firmware
    limits POSITION's closing current to `actuators.position_force_share` of the force
    limit, 0.3 x 13 N = 3.9 N): the sweeps are in POSITION, and a digit that needs more
    than the limit to reach its command stops following it. The headroom covers what the
    firmware's filtered force estimate shows above the hand's force at the reach: the lead
    screw's friction is inside both; the faster ramps' damping force and the 2 Hz filter's
    ~13 % step overshoot are not in the probe's; and the limit itself is set open loop,
    from the motor's nominal resistance and back-EMF, which a warm or worn motor misses by
    some %. NOTE: with the cap at 0.4 of the force limit (5.2 N, above the 3.9 N limit) the
    sweeps ended with "stopped following its position command" (why the hand work was
    reverted once, fe8044c). At 0.225 the emulator's sweeps peaked at 2.5-3.3 N measured."""
    force_cap_frac: float | None = None
    """The probe stops a digit at this share of the force limit; None: (1 -
    position_headroom) x position_force_share of the glove's parameters (0.225, 2.9 N). A
    value above that is refused (`cap_frac`)."""
    abort_frac: float = 0.7
    """A measured force above this share (9.1 N) ends the sweep: a hard stop."""
    stroke_frac_max: float = 0.9
    """The probe closes at most this far: clear of the joint-range ends."""
    start_mm: float = 0.1
    """Ramps start and end this far off the open end stop (its contact is not the hand)."""
    probe_speed_mm_s: float = 1.5
    ramp_s: tuple[float, ...] = (6.0, 2.5)
    """Duration of each closing (and opening) ramp over a digit's reach: two speeds."""
    min_speed_mm_s: float = 0.3
    """The slowest ramp. A digit whose reach is too short for the ramp durations at this speed
    ramps faster, its speeds in the ratio of the durations. Above the supervisor's 0.2 mm/s
    stall speed; slow enough that a stiff hand's closings (reaches of 0.3-1 mm, the digits
    ramping together) last well past the firmware filter's memory (about 0.5 s) once each
    nut breaks away, and that their speeds span the rise of the glove's friction (fitted, f
    tanh(v / v_s)). NOTE: at 1 mm/s a stiff hand's middle finger closed its 0.24 mm in 0.24
    s; on a self-locking drive (the real gear's), whose every closing starts from a locked
    screw and a near-0 N reading, the fit found the stiff hand's MCP 21 % low. At 0.3 mm/s,
    fitted from the nut's breakaway (`calibration_hand_fit.BREAKAWAY_MM`), 3 % low on
    either drive (`python -m bench.bench_hand_identification`). Not enough for such a digit
    swept on its own (`digits`): the middle finger alone on that hand and drive closed
    0.03-0.07 mm per ramp and failed with "only 4 closing samples to fit". An older NOTE,
    from before the friction's speed was fitted: at 0.4 mm/s the emulated glove's friction,
    still rising with speed there, read as joint damping ten times the truth on a stiff
    hand."""
    min_closing_s: float = 5.0
    """Each speed closes for at least this long in all: a short reach (a stiff hand) is
    swept back and forth several times."""
    max_cycles: int = 8
    hold_s: float = 1.2
    follow_mm: float = 1.5
    """A digit this far behind its position command for follow_s is stuck: the sweep ends."""
    follow_s: float = 1.0
    settle_mm: float = 0.3
    """After each ramp and its hold a digit must be this close to its command (short of it
    in the ramp's direction): at the reach the hand's force is below POSITION's limit, and
    when opening the relaxed hand helps, so one left short is jammed (or caught). NOTE:
    POSITION's current limit keeps a seized lead screw's drive below the stall duty, so a
    jam no longer faults STALL while closing; the probe, its current rising against the
    seized nut, took it for a stiff digit's reach, and the sweeps ran on (0.75 mm short of
    every closing command, at the 3.9 N limit). On the emulator's flaccid to stiff hands
    every digit ended its holds within 0.06 mm (closing) and 0.10 mm (opening)."""
    lag_s: float = 0.26
    """The probe leans the measured force forward by this much (the firmware's 2 Hz filter's
    group delay) so it stops where the hand's true force reaches the cap."""

    def __post_init__(self) -> None:
        if not self.digits or any(d not in DIGITS for d in self.digits) or len(
                set(self.digits)) != len(self.digits):
            raise ValueError(f"digits must be distinct names from {', '.join(DIGITS)}, got "
                             f"{self.digits}")
        if not (math.isfinite(self.position_headroom) and 0 < self.position_headroom < 1):
            raise ValueError(f"position_headroom must be in (0, 1), got "
                             f"{self.position_headroom}")
        if self.force_cap_frac is not None and not (
                math.isfinite(self.force_cap_frac) and self.force_cap_frac > 0):
            raise ValueError(f"force_cap_frac must be a positive share of the force limit "
                             f"(or None), got {self.force_cap_frac}")
        if not (math.isfinite(self.abort_frac) and 0 < self.abort_frac < 1):
            raise ValueError(f"abort_frac must be in (0, 1), got {self.abort_frac}")
        self.cap_frac(default_params())   # the shipped glove's limits; the procedure re-checks
        if not 0 < self.stroke_frac_max <= 0.95:
            raise ValueError(f"stroke_frac_max must be in (0, 0.95], got "
                             f"{self.stroke_frac_max}")
        if not 1 <= self.max_cycles <= 50:
            raise ValueError(f"max_cycles must be in 1..50, got {self.max_cycles}")
        for name in ("start_mm", "probe_speed_mm_s", "min_speed_mm_s", "min_closing_s",
                     "hold_s", "follow_mm", "follow_s", "settle_mm", "lag_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v}")
        if len(self.ramp_s) < 2 or any(not (math.isfinite(t) and t >= 1.0)
                                       for t in self.ramp_s):
            raise ValueError(f"ramp_s needs at least two durations of 1 s or more (two "
                             f"speeds separate damping from friction), got {self.ramp_s}")


    def cap_frac(self, params: GloveParams) -> float:
        """The probe's force cap as a share of the force limit, on a glove of `params`:
        force_cap_frac, or by default (1 - position_headroom) x POSITION's current share.
        ValueError naming force_cap_frac where it would not sit that far below POSITION's
        limit, or abort_frac where the abort level is not above the cap."""
        share = params.actuators.position_force_share
        most = (1.0 - self.position_headroom) * share
        cap = most if self.force_cap_frac is None else self.force_cap_frac
        fmax = params.actuators.linear_force_max_n
        if cap > most * (1.0 + 1e-9):
            raise ValueError(
                f"force_cap_frac {cap:g} ({cap * fmax:.2f} N) is above (1 - position_headroom "
                f"{self.position_headroom:g}) x actuators.position_force_share {share:g} = "
                f"{most:.4g} ({most * fmax:.2f} N): the sweeps run in POSITION, whose closing "
                f"current the firmware limits to {share:g} of the force limit, so a digit "
                f"would stop following its command before the probe met the cap")
        if not cap < self.abort_frac:
            raise ValueError(f"abort_frac {self.abort_frac:g} must be above the force cap "
                             f"{cap:.4g} (force_cap_frac)")
        return cap


class HandRig(Protocol):
    """What is around the glove for this procedure: someone (or, on the emulator, the bench
    wiring) who makes sure the hand is relaxed in the glove and holds nothing."""

    @property
    def simulated(self) -> bool: ...

    def relaxed_hand(self) -> None:
        """Empty the hand (emulator: the object out of the simulated hand)."""
        ...


@dataclass
class CallbackHandRig:
    """A HandRig whose set-up is a callable (the emulator's `clear`); None: the therapist
    confirms the set-up."""

    clear: Callable[[], Any] | None = None

    @property
    def simulated(self) -> bool:
        return self.clear is not None

    def relaxed_hand(self) -> None:
        if self.clear is not None:
            self.clear()


class HandDevice(Protocol):
    """What the procedure needs of the glove (`SerialDevice` provides it)."""

    def step(self, command: Command) -> Observation: ...

    def stop(self) -> Observation: ...


@dataclass
class _Recorder:
    digits: tuple[str, ...]
    t: list[float] = field(default_factory=list)
    x: dict[str, list[float]] = field(default_factory=dict)
    v: dict[str, list[float]] = field(default_factory=dict)
    f: dict[str, list[float]] = field(default_factory=dict)
    cmd: dict[str, list[float]] = field(default_factory=dict)
    segments: list[SweepSegment] = field(default_factory=list)
    reach_m: dict[str, float] = field(default_factory=dict)
    limited_by: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for store in (self.x, self.v, self.f, self.cmd):
            for d in self.digits:
                store[d] = []

    def add(self, obs: Observation, targets: dict[str, float]) -> None:
        self.t.append(obs.time_s)
        for d in self.digits:
            i = DIGITS.index(d)
            self.x[d].append(obs.position[i])
            self.v[d].append(obs.speed[i])
            self.f[d].append(obs.force[i])
            self.cmd[d].append(targets[d])

    def record(self) -> HandSweepRecord:
        tup = lambda s: {d: tuple(s[d]) for d in self.digits}  # noqa: E731
        return HandSweepRecord(self.digits, tuple(self.t), tup(self.x), tup(self.v),
                               tup(self.f), tup(self.cmd), tuple(self.segments),
                               dict(self.reach_m), dict(self.limited_by))


Prompt = tuple[Phase, str, str, ExpectedInput]


class HandProcedure(SteppedProcedure):
    """The hand-stiffness identification as a step machine (`SteppedProcedure`, as the
    calibrations: state, advance, cancel, result; `state.n_fit` counts the telemetry samples
    recorded so far). Thread-safe: one thread advances, any thread may read `state` or call
    `cancel()`."""

    _device: HandDevice

    def __init__(self, device: HandDevice, rig: HandRig, plan: HandPlan | None = None, *,
                 params: GloveParams | None = None,
                 patient_force_max: tuple[float, ...] | None = None,
                 force_table: str = "", force_scale_rel_sd: float = 0.0,
                 reference: tuple[float, float, float] = REFERENCE_STIFFNESS,
                 finger_rest_rad: tuple[float, float] = (0.0, 0.0)) -> None:
        """patient_force_max: the patient's force limits (ACTUATORS order, N / N·m, as
        `SafetyLimits.for_device` takes them): the cap is the lowest of the swept digits' if
        that is below the plan's. force_table: which current-force table the glove's
        estimate rests on (stored); force_scale_rel_sd: how far (relative, 1 sd) that table
        may be off in scale, which widens the intervals (`fit_hand`). finger_rest_rad: where
        the relaxed hand's fingers rest, MCP and PIP/DIP (rad, the therapist's goniometer),
        which the springs are fitted about (`fit_hand`): the rest steps suggest it."""
        self._device = device
        self._rig = rig
        self.plan = plan or HandPlan()
        self._params = params or default_params()
        self._limits: DeviceLimits = limits_of(self._params)
        fmax = self._limits.linear_force_max_n
        self.cap_n = self.plan.cap_frac(self._params) * fmax
        self.abort_n = self.plan.abort_frac * fmax
        if patient_force_max is not None:
            if len(patient_force_max) != N_ACTUATORS:
                raise ValueError(f"patient_force_max must have {N_ACTUATORS} entries "
                                 f"({', '.join(ACTUATORS)}), got {len(patient_force_max)}")
            for d in self.plan.digits:
                lim = patient_force_max[DIGITS.index(d)]
                if not (math.isfinite(lim) and 0 < lim <= fmax):
                    raise ValueError(f"the patient's force limit for {d} must be in (0, "
                                     f"{fmax:g}] N to sweep it, got {lim}")
            lowest = min(patient_force_max[DIGITS.index(d)] for d in self.plan.digits)
            self.cap_n = min(self.cap_n, lowest)
            # Whatever the cap, no force past the runner's margin over the patient's limit
            # (before, only a limit below the cap lowered it: 4 N aborted at 9.1 N, not 5).
            self.abort_n = min(self.abort_n, PATIENT_ABORT_FACTOR * lowest)
        self._force_table = force_table
        if not (math.isfinite(force_scale_rel_sd) and 0 <= force_scale_rel_sd < 1):
            raise ValueError(f"force_scale_rel_sd must be in [0, 1), got {force_scale_rel_sd}")
        self._force_scale_rel_sd = force_scale_rel_sd
        self._reference = reference
        self._finger_rest_rad = check_finger_rest(finger_rest_rad)
        super().__init__()
        self._rec = _Recorder(self.plan.digits)
        self._result: HandIdentification | None = None
        self._targets = {d: 0.0 for d in self.plan.digits}
        self._n_steps = 5 + len(self.plan.ramp_s)
        self._state = ProcedureState(HAND_PROCEDURE, "hand", 0, self._n_steps, Phase.SETUP,
                                     "", "", NONE, 0, 0)
        self._body = self._steps()
        self._run(lambda: next(self._body))

    # --- the step machine -----------------------------------------------------------------

    @property
    def record(self) -> HandSweepRecord:
        """What was measured so far."""
        return self._rec.record()

    def _end_cancelled(self) -> None:
        self._end(Phase.CANCELLED, "cancelled", "Cancelled by the operator.")

    def result(self) -> HandIdentification:
        """The identification (REVIEW, DONE), or why there is none (FAILED, CANCELLED)."""
        if self._result is None:
            raise ValueError(f"no result yet: the procedure is {self._state.phase.value}")
        return self._result

    def _run(self, step: Callable[[], Prompt]) -> None:
        try:
            phase, title, text, expects = step()
        except StopIteration:
            self._set(Phase.DONE, "Hand identification accepted",
                      "Accepted: store it on the patient's record.", NONE)
            return
        except StepCancelled:
            self._end(Phase.CANCELLED, "cancelled", "Cancelled by the operator.")
            return
        except (StepFailed, DeviceError, ValueError) as exc:
            faults = exc.faults if isinstance(exc, StepFailed) else Fault.NONE
            self._end(Phase.FAILED, "failed", str(exc), faults)
            return
        self._set(phase, title, text, expects)

    def _end(self, phase: Phase, status: str, reason: str, faults: Fault = Fault.NONE) -> None:
        self._safe_stop()
        self._result = HandIdentification(status=status, reason=reason, faults=int(faults),
                                          force_table=self._force_table,
                                          reference_stiffness=self._reference,
                                          finger_rest_rad=self._finger_rest_rad)
        text = ("Cancelled. The glove opened; nothing was identified." if status ==
                "cancelled" else f"{reason} The glove opened; nothing was identified.")
        self._set(phase, "Cancelled" if status == "cancelled" else "Identification failed",
                  text, NONE, message=reason, faults=faults)

    def _set(self, phase: Phase, title: str, text: str, expects: ExpectedInput,
             message: str = "", faults: Fault = Fault.NONE) -> None:
        n = len(self._rec.t)
        self._state = ProcedureState(HAND_PROCEDURE, "hand",
                                     min(self._state.step_index + 1, self._n_steps),
                                     self._n_steps, phase, title, text, expects, n, 0,
                                     message, faults)


    # --- the steps ------------------------------------------------------------------------

    def _steps(self) -> Generator[Prompt, Any, None]:
        plan = self.plan
        names = ", ".join(plan.digits)
        mcp_deg = yield (
            Phase.SETUP, "How the fingers rest: knuckles",
            "Before the glove goes on, with the patient's hand relaxed and supported: how far "
            "are the fingers' knuckles (MCP joints) bent at rest? Measure the index and "
            "middle fingers with a goniometer, in degrees (0: straight). The fit takes the "
            "hand's springs about where it rests; a hand that rests bent, fitted as if it "
            "rested straight, reads far too supple.", self._rest_input(0))
        ip_deg = yield (
            Phase.SETUP, "How the fingers rest: middle and end joints",
            "And the fingers' middle and end joints (PIP and DIP): how far are they bent at "
            "rest, in degrees (0: straight)? The thumb is taken as resting straight.",
            self._rest_input(1))
        self._finger_rest_rad = check_finger_rest((math.radians(mcp_deg),
                                                   math.radians(ip_deg)))
        yield (Phase.SETUP, "Relaxed hand in the glove",
               f"Put the patient's hand in the glove, relaxed, holding nothing, the wrist "
               f"supported. The glove will close {names} slowly, each until it meets "
               f"{self.cap_n:.1f} N or {plan.stroke_frac_max:.0%} of its range, and open "
               f"them again, {len(plan.ramp_s)} times. Ask the patient not to help or "
               f"resist. Stop opens the glove at once. Confirm when ready.", CONFIRM)
        self._rig.relaxed_hand()
        if not isinstance(self._device, Resettable):
            raise StepFailed("this device cannot be armed for a hand identification")
        self._device.reset(GraspTask("cylinder", BENCH_TASK_OBJECT))
        yield (Phase.MEASURING, "Finding each digit's reach",
               f"Closing every digit at {plan.probe_speed_mm_s:g} mm/s until it meets "
               f"{self.cap_n:.1f} N or the end of its sweep range.", NONE)
        self._probe()
        for k, dur in enumerate(plan.ramp_s):
            yield (Phase.MEASURING, f"Sweep {k + 1} of {len(plan.ramp_s)}",
                   f"Closing and opening every digit over {dur:g} s each way.", NONE)
            self._cycle(dur, plan.ramp_s[0])
        self._release()
        ident = fit_hand(self._params, self._rec.record(), self._force_table,
                         self._reference, self._force_scale_rel_sd, self._finger_rest_rad)
        self._result = ident
        yield (Phase.REVIEW, "Check the identification",
               ident.summary() + ". Confirm to accept it, or cancel to discard it.", CONFIRM)

    def _rest_input(self, k: int) -> ExpectedInput:
        """A rest angle's answer: degrees, 0 to 90, suggesting the one the procedure was
        given (`finger_rest_rad`)."""
        return ExpectedInput(InputKind.NUMBER, "deg", 0.0, math.degrees(REST_MAX_RAD),
                             round(math.degrees(self._finger_rest_rad[k]), 6))

    def _command(self) -> Command:
        sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
        for d, x in self._targets.items():
            sp[DIGITS.index(d)] = ActuatorSetpoint(Mode.POSITION, x)
        return Command(tuple(sp))

    def _tick(self) -> Observation:
        """One telemetry period: check cancel, command, record, check safety."""
        if self._cancel.is_set():
            raise StepCancelled()
        obs = self._device.step(self._command())
        self._rec.add(obs, self._targets)
        faults = Fault(obs.faults) & FAULTS_THAT_END
        if faults:
            hint = (": a digit driven hard that does not move (an object or a hard stop in "
                    "its way, or a jam)" if faults & Fault.STALL else "")
            raise StepFailed(f"the glove stopped {self._state.title!r}: "
                             f"{disarmed_words(faults)}{hint}.",
                             faults)
        for d in self.plan.digits:
            f = obs.force[DIGITS.index(d)]
            if f > self.abort_n:
                raise StepFailed(f"{d} measured {f:.1f} N, above the {self.abort_n:.1f} N abort "
                                 "level: a hard stop or a joint catching")
        return obs

    def _follow_check(self, behind_since: dict[str, float | None], obs: Observation) -> None:
        for d in self.plan.digits:
            lag = self._targets[d] - obs.position[DIGITS.index(d)]
            if abs(lag) * 1e3 <= self.plan.follow_mm:
                behind_since[d] = None
            elif behind_since[d] is None:
                behind_since[d] = obs.time_s
            elif obs.time_s - (behind_since[d] or 0.0) >= self.plan.follow_s:
                raise StepFailed(f"{d} stopped following its position command "
                                 f"({lag * 1e3:+.1f} mm for {self.plan.follow_s:g} s): a jam "
                                 "or a hard stop")

    def _probe(self) -> None:
        plan, lim = self.plan, self._limits
        stroke_max = {d: plan.stroke_frac_max * lim.stroke_max_m[DIGITS.index(d)]
                      for d in plan.digits}
        rate = plan.probe_speed_mm_s * 1e-3 * lim.control_period_s
        active = set(plan.digits)
        hist: dict[str, list[tuple[float, float]]] = {d: [] for d in plan.digits}
        behind: dict[str, float | None] = {d: None for d in plan.digits}
        start = len(self._rec.t)
        held_from: dict[str, int] = {}
        while active:
            for d in active:
                self._targets[d] = min(self._targets[d] + rate, stroke_max[d])
            obs = self._tick()
            self._follow_check(behind, obs)
            for d in list(active):
                i = DIGITS.index(d)
                f = obs.force[i]
                hist[d] = [*hist[d][-2:], (obs.time_s, f)]
                rate_n_s = 0.0
                if len(hist[d]) == 3 and hist[d][-1][0] > hist[d][0][0]:
                    rate_n_s = (hist[d][-1][1] - hist[d][0][1]) / (hist[d][-1][0]
                                                                   - hist[d][0][0])
                ahead = f + max(0.0, rate_n_s) * plan.lag_s
                if ahead >= self.cap_n or self._targets[d] >= stroke_max[d]:
                    self._targets[d] = obs.position[i]
                    self._rec.reach_m[d] = obs.position[i]
                    self._rec.limited_by[d] = ("force cap" if ahead >= self.cap_n
                                               else "stroke range")
                    active.discard(d)
                    # Its closing ramp ends here; it holds while the others go on.
                    stop = len(self._rec.t)
                    self._rec.segments.append(SweepSegment(d, "close",
                                                           plan.probe_speed_mm_s, start, stop))
                    held_from[d] = stop
        stop = len(self._rec.t)
        for d in plan.digits:
            if stop > held_from[d]:
                self._rec.segments.append(SweepSegment(d, "hold", 0.0, held_from[d], stop))
        self._hold()
        self._move_to({d: plan.start_mm * 1e-3 for d in plan.digits}, plan.probe_speed_mm_s,
                      "open")
        self._hold()
        self._check_settled(-1.0)

    def _check_settled(self, direction: float) -> None:
        """After a ramp (direction +1 closing, -1 opening) and its hold: every digit within
        `settle_mm` of its command."""
        for d in self.plan.digits:
            short_mm = direction * (self._rec.cmd[d][-1] - self._rec.x[d][-1]) * 1e3
            if short_mm > self.plan.settle_mm:
                how = "close to its reach" if direction > 0 else "open"
                raise StepFailed(f"{d} did not {how}: {short_mm:.2f} mm short of its command "
                                 f"after {self.plan.hold_s:g} s: a jam, or something in its "
                                 "way")

    def _hold(self) -> None:
        start = len(self._rec.t)
        n = max(1, int(round(self.plan.hold_s / self._limits.control_period_s)))
        for _ in range(n):
            self._tick()
        for d in self.plan.digits:
            self._rec.segments.append(SweepSegment(d, "hold", 0.0, start, len(self._rec.t)))

    def _move_to(self, goal_m: dict[str, float], speed_mm_s: float | dict[str, float],
                 kind: str) -> None:
        """Ramp every digit's command to its goal at its speed, recording one segment."""
        dt = self._limits.control_period_s
        speeds = speed_mm_s if isinstance(speed_mm_s, dict) else {
            d: speed_mm_s for d in self.plan.digits}
        start = len(self._rec.t)
        behind: dict[str, float | None] = {d: None for d in self.plan.digits}
        while any(self._targets[d] != goal_m[d] for d in self.plan.digits):
            for d in self.plan.digits:
                step = speeds[d] * 1e-3 * dt
                x, g = self._targets[d], goal_m[d]
                self._targets[d] = min(g, x + step) if g > x else max(g, x - step)
            obs = self._tick()
            self._follow_check(behind, obs)
        for d in self.plan.digits:
            self._rec.segments.append(SweepSegment(d, kind, speeds[d], start,
                                                   len(self._rec.t)))

    def _cycle(self, duration_s: float, slowest_s: float) -> None:
        lo = self.plan.start_mm * 1e-3
        reach = {d: max(lo + 1e-4, self._rec.reach_m[d]) for d in self.plan.digits}
        v_min = self.plan.min_speed_mm_s * slowest_s / duration_s
        speeds = {d: max(v_min, (reach[d] - lo) * 1e3 / duration_s) for d in self.plan.digits}
        ramp_s = min((reach[d] - lo) * 1e3 / speeds[d] for d in self.plan.digits)
        cycles = min(self.plan.max_cycles, max(1, math.ceil(self.plan.min_closing_s / ramp_s)))
        for _ in range(cycles):
            self._move_to(reach, speeds, "close")
            self._hold()
            self._check_settled(1.0)
            self._move_to({d: lo for d in self.plan.digits}, speeds, "open")
            self._hold()
            self._check_settled(-1.0)

    def _release(self) -> None:
        self._device.stop()


def reach_summary(ident: HandIdentification) -> str:
    """One line per digit: reach, what limited it, and the fit's scatter."""
    return "\n".join(f"  {g.digit}: reach {g.reach_mm:.2f} mm ({g.reach_limited_by}), "
                     f"k_mcp {g.stiffness['mcp'].value:.4g} [{g.stiffness['mcp'].lo:.4g}, "
                     f"{g.stiffness['mcp'].hi:.4g}], rms {g.rms_residual_n:.3f} N, noise "
                     f"{g.noise_rms_n:.3f} N" for g in ident.digits)


__all__ = ["HAND_PROCEDURE", "STORE_KIND_HAND", "CallbackHandRig", "HandPlan",
           "HandProcedure", "HandRig", "reach_summary"]
