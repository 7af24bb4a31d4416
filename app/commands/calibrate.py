"""`exoglove calibrate`: run one guided calibration (paper Sec. 3.1-3.2) from the command line,
store it as a new version in the session database and send it to the glove.

  exoglove calibrate --glove emulator --procedure current-force --digit index
  exoglove calibrate --glove /dev/ttyACM0 --procedure fsr --digit thumb --operator "A. Tech"
  exoglove calibrate --glove emulator --procedure hand --hand truth.toml --json

`--procedure hand` identifies the patient's hand instead (issue 19): with the relaxed hand in
the glove it sweeps every digit slowly and fits each joint group's passive stiffness and the
joint damping with 95 % intervals (glove.calibration_hand). On the emulator, --hand FILE.toml
is the simulated hand's hidden truth (PatientProfile fields; default: the simulation's
default hand), and the object is taken out of the hand first. It prints the estimate and
sends nothing to the glove. With --patient CODE it sweeps within that patient's force limits
and stores the result in --db as the patient's next hand version (sessions/store_hands.py):
identified, it becomes the hand the patient's previews use; failed or cancelled, it is kept
with why and the hand in use stays.

  exoglove calibrate --glove emulator --procedure hand --hand truth.toml --patient P-0042

On the emulator the simulated bench mounts the load cell and places the weights, and every
prompt takes its suggested value. On a real glove each prompt waits for the technician
(Enter confirms, a number answers, "cancel" stops and opens the glove).
"""

from __future__ import annotations

import argparse
import getpass
import json
import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from glove.calibration_hand import (
    HAND_PROCEDURE,
    NOMINAL_TABLE_SCALE_SD,
    CallbackHandRig,
    HandProcedure,
)
from glove.calibration_hand_fit import HandIdentification
from glove.calibration_procedure import (
    PROCEDURE_TARGETS,
    PROCEDURES,
    CalibrationProcedure,
    InputKind,
    Phase,
    ProcedureState,
)
from glove.calibration_rig import EmulatorRig, HardwareRig
from glove.calibration_steps import SteppedProcedure, unattended_answer
from glove.device import ACTUATORS, DeviceInfo
from glove.params import GloveParams
from glove.serial_device import SerialConfig, SerialDevice
from sessions.store import DEFAULT_DB_PATH, SessionStore

DEFAULT_TARGET = {"current-force": "middle", "fsr": "index", "current-torque": "thumb_cmc"}


@dataclass(frozen=True)
class CalibrateConfig:
    glove: str                 # "emulator" or a serial port
    procedure: str
    digit: str | None
    db: str
    operator: str
    json: bool = False
    seed: int = 1
    auto: bool | None = None   # None: auto on the emulator, interactive on hardware
    apply: bool = True
    hand: Path | None = None   # procedure "hand" on the emulator: the true hand's file
    patient: str | None = None  # procedure "hand": store the result for this patient
    finger_rest_deg: tuple[float, float] = (0.0, 0.0)  # procedure "hand": MCP; PIP and DIP


def register(subparsers: argparse._SubParsersAction) -> None:
    ps = subparsers.add_parser(
        "calibrate", help="run a guided calibration, store it and apply it to the glove",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ps.add_argument("--glove", required=True, metavar="emulator|PORT",
                    help="'emulator' (launches one) or the glove's serial port")
    ps.add_argument("--procedure", required=True, choices=(*PROCEDURES, HAND_PROCEDURE))
    ps.add_argument("--digit", default=None,
                    help="current-force: thumb/index/middle/ring/little (default middle, as in"
                         " the paper); fsr: thumb/index (default index)")
    ps.add_argument("--db", default=str(DEFAULT_DB_PATH),
                    help=f"session database (default: {DEFAULT_DB_PATH}, or $EXOGLOVE_DB)")
    ps.add_argument("--operator", default=None, help="who calibrates (default: login name)")
    ps.add_argument("--seed", type=int, default=1, help="emulator plant seed (hidden truth)")
    mode = ps.add_mutually_exclusive_group()
    mode.add_argument("--auto", dest="auto", action="store_true", default=None,
                      help="answer every prompt with its suggested value")
    mode.add_argument("--interactive", dest="auto", action="store_false",
                      help="ask at every prompt, even on the emulator")
    ps.add_argument("--no-apply", dest="apply", action="store_false",
                    help="store the calibration but do not send it to the glove")
    ps.add_argument("--hand", default=None, metavar="FILE.toml",
                    help="procedure hand on the emulator: the simulated patient's hand, the "
                         "hidden truth (PatientProfile fields; default: the default hand)")
    ps.add_argument("--patient", default=None, metavar="CODE",
                    help="procedure hand: sweep within this patient's force limits and store "
                         "the result as the patient's hand in --db")
    ps.add_argument("--finger-rest-deg", default="0,0", metavar="MCP,IP",
                    help="procedure hand: where the relaxed hand's fingers rest, the MCP and "
                         "the PIP and DIP in degrees of flexion (a goniometer), which the "
                         "fit takes the springs' stiffness about: the answer to the "
                         "procedure's two rest steps with --auto, their suggestion when "
                         "asked (default 0,0: straight). NOTE: a hand resting flexed pulls the glove closed "
                         "early in each sweep, where the glove's force reading is least "
                         "true; on the emulator such sweeps misfit, and the result says so")
    ps.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ps.set_defaults(func=_main)


def parse_rest_deg(text: str) -> tuple[float, float]:
    """"20,10" -> (20.0, 10.0); ValueError naming --finger-rest-deg otherwise."""
    parts = text.split(",")
    try:
        mcp, ip = (float(v) for v in parts)
    except ValueError:
        raise ValueError(f"--finger-rest-deg must be two angles in degrees, MCP,IP (e.g. "
                         f"20,10), got {text!r}") from None
    for name, v in (("MCP", mcp), ("IP", ip)):
        if not (math.isfinite(v) and 0 <= v <= 90):
            raise ValueError(f"--finger-rest-deg: the {name} rest must be in [0, 90] "
                             f"degrees, got {v:g}")
    return mcp, ip


def _main(args: argparse.Namespace) -> int:
    cfg = CalibrateConfig(glove=args.glove, procedure=args.procedure, digit=args.digit,
                          db=args.db, operator=args.operator or _login(), json=args.json,
                          seed=args.seed, auto=args.auto, apply=args.apply,
                          hand=Path(args.hand) if args.hand else None,
                          patient=args.patient,
                          finger_rest_deg=parse_rest_deg(args.finger_rest_deg))
    if cfg.procedure == HAND_PROCEDURE:
        return run_hand_identification(cfg)
    return run_calibrate(cfg)


def _login() -> str:
    try:
        return getpass.getuser()
    except (OSError, KeyError):
        return "technician"


def resolve_target(procedure: str, digit: str | None) -> str:
    target = digit or DEFAULT_TARGET[procedure]
    allowed = PROCEDURE_TARGETS[procedure]
    if target not in allowed:
        raise ValueError(f"--digit for {procedure} must be one of {', '.join(allowed)}, "
                         f"got {target!r}")
    return target


def build_procedure(procedure: str, target: str, device: Any, rig: Any,
                    params: GloveParams | None = None) -> CalibrationProcedure:
    return CalibrationProcedure.create(procedure, target, device, rig, params=params)


def _ask(state: ProcedureState) -> float | bool | None | str:
    e = state.expects
    while True:
        if e.kind is InputKind.CONFIRM:
            text = input("  Enter to confirm, or 'cancel': ").strip()
            return "cancel" if text == "cancel" else True
        hint = f" [{e.suggested:g}]" if e.suggested is not None else ""
        text = input(f"  {e.unit}{hint}: ").strip()
        if text == "cancel":
            return text
        if not text and e.suggested is not None:
            return e.suggested
        try:
            return float(text)
        except ValueError:
            print(f"  a number in {e.unit}, please (or 'cancel')")


def _auto(state: ProcedureState) -> float | bool | None | str:
    try:
        return unattended_answer(state.expects)
    except ValueError:
        raise ValueError(f"step {state.title!r} has no suggested value: run it with "
                         "--interactive") from None


def drive(proc: SteppedProcedure, answer: Callable[[ProcedureState], Any],
          say: Callable[[str], None]) -> ProcedureState:
    """Run the step machine to its end, answering prompts with `answer`."""
    shown = -1
    try:
        while not proc.state.finished:
            s = proc.state
            if s.step_index != shown:
                say(f"[{s.step_index}/{s.n_steps}] {s.title}: {s.instruction}")
                shown = s.step_index
            value = None if s.expects.kind is InputKind.NONE else answer(s)
            if value == "cancel":
                proc.cancel()
                break
            try:
                proc.advance(value)
            except ValueError as exc:  # a refused answer: ask again
                say(f"  {exc}")
    except KeyboardInterrupt:
        proc.cancel()
        raise
    return proc.state


def run_calibrate(cfg: CalibrateConfig) -> int:
    if cfg.hand is not None or cfg.patient is not None or any(cfg.finger_rest_deg):
        raise ValueError("--hand, --patient and --finger-rest-deg are for --procedure hand")
    target = resolve_target(cfg.procedure, cfg.digit)
    emu = None
    kind: Literal["emulator", "hardware"]
    if cfg.glove == "emulator":
        from firmware.emulator_process import EmulatorConfig, EmulatorProcess

        emu = EmulatorProcess(EmulatorConfig(seed=cfg.seed))
        port, kind = emu.start(), "emulator"
    else:
        port, kind = cfg.glove, "hardware"
    say: Callable[[str], None] = (lambda m: print(m, file=sys.stderr)) if cfg.json else print
    try:
        with SerialDevice(SerialConfig(port, kind=kind)) as device:
            rig = EmulatorRig(device) if emu is not None else HardwareRig(device)
            proc = build_procedure(cfg.procedure, target, device, rig)
            auto = (emu is not None) if cfg.auto is None else cfg.auto
            state = drive(proc, _auto if auto else _ask, say)
            if state.phase is not Phase.DONE:
                print(f"exoglove calibrate: {state.phase.value}: {state.message or state.instruction}",
                      file=sys.stderr)
                return 1
            info = device.info
            with SessionStore(cfg.db) as store:
                record = proc.save(store, info.identity, cfg.operator, info.firmware_version)
            if cfg.apply:
                proc.apply(device)
            _report(proc, record, info.identity, cfg)
    finally:
        if emu is not None:
            emu.stop()
    return 0


def _report(proc: CalibrationProcedure, record: Any, identity: str, cfg: CalibrateConfig) -> None:
    res = proc.result()
    q = res.quality
    out = {"procedure": res.procedure, "target": res.target, "glove": identity,
           "calibration_id": record.id, "version": record.version, "kind": record.kind,
           "applied": cfg.apply, "mape_pct": q.mape_pct, "max_error": q.max_error,
           "max_error_units": q.units, "noise_floor_pct": res.noise_floor_pct,
           "n_fit": q.n_fit, "n_validate": q.n_validate, "outliers": list(q.outliers),
           "model": res.model, "table_target": res.table_target,
           "table_x": list(res.table_x), "table_y": list(res.table_y),
           "plot": asdict(res.plot)}
    if cfg.json:
        print(json.dumps(out, allow_nan=False))
        return
    print(res.summary())
    print(f"stored as {record.kind} version {record.version} for glove {identity} "
          f"(id {record.id})" + ("; sent to the glove" if cfg.apply else ""))


def run_hand_identification(cfg: CalibrateConfig) -> int:
    """`--procedure hand`: identify the patient's hand; print the estimate and intervals.

    On the emulator the physics emulator runs with the --hand file as its hidden hand, and
    the object is taken out of the simulated hand before the sweeps (the rig's set-up); the
    glove's force estimate rests on its current-force table as the firmware has it (the
    emulator boots with the nominal one), which the result names."""
    if cfg.digit is not None:
        raise ValueError("--digit is not for --procedure hand (every digit is swept)")
    patient_limits = None
    if cfg.patient is not None:   # refused here, before any sweep, if there is no such patient
        with SessionStore(cfg.db) as store:
            p = store.get_patient(cfg.patient)
        patient_limits = tuple(p.force_limit(a) for a in ACTUATORS)
    emu = None
    kind: Literal["emulator", "hardware"]
    if cfg.glove == "emulator":
        from firmware.emulator_process import EmulatorConfig, EmulatorProcess
        from sim.hand_profile import load_hand_profile

        if cfg.hand is not None:
            load_hand_profile(cfg.hand)   # refused here, naming the field
        emu = EmulatorProcess(EmulatorConfig(seed=cfg.seed, object="glue_jar", hand=cfg.hand))
        port, kind = emu.start(), "emulator"
    else:
        if cfg.hand is not None:
            raise ValueError("--hand is the emulator's hidden hand: a real glove holds the "
                             "patient's own")
        port, kind = cfg.glove, "hardware"
    say: Callable[[str], None] = (lambda m: print(m, file=sys.stderr)) if cfg.json else print
    try:
        with SerialDevice(SerialConfig(port, kind=kind)) as device:
            rig = CallbackHandRig(emu.clear if emu is not None else None)
            table = ("the emulator's boot-time (nominal) current-force table" if emu
                     is not None else "the glove's active current-force table")
            proc = HandProcedure(device, rig, force_table=table,
                                 force_scale_rel_sd=NOMINAL_TABLE_SCALE_SD,
                                 patient_force_max=patient_limits,
                                 finger_rest_rad=(math.radians(cfg.finger_rest_deg[0]),
                                                  math.radians(cfg.finger_rest_deg[1])))
            auto = (emu is not None) if cfg.auto is None else cfg.auto
            state = drive(proc, _auto if auto else _ask, say)
            ident = proc.result() if state.phase in (Phase.DONE, Phase.FAILED,
                                                     Phase.CANCELLED) else None
            stored = None
            if ident is not None and cfg.patient is not None:
                stored = _store_hand(cfg, ident, device.info)
                say(f"stored as hand version {stored['version']} of {cfg.patient} "
                    f"(id {stored['hand_id']})" + (": previews now use it"
                                                   if stored["active"] else ""))
            out = None if ident is None else _hand_json(ident, device.info.identity, stored)
            if state.phase is not Phase.DONE:
                print(f"exoglove calibrate: {state.phase.value}: {state.message or state.instruction}",
                      file=sys.stderr)
                if cfg.json and out is not None:
                    print(json.dumps(out, allow_nan=False))
                return 1
            assert ident is not None
            if cfg.json:
                print(json.dumps(out, allow_nan=False))
            else:
                from glove.calibration_hand import reach_summary

                print(ident.summary())
                print(reach_summary(ident))
    finally:
        if emu is not None:
            emu.stop()
    return 0


def _store_hand(cfg: CalibrateConfig, ident: HandIdentification, info: DeviceInfo
                ) -> dict[str, Any]:
    """Store the result as the patient's next hand version, on the glove it was measured
    with; what the JSON reports of the stored record."""
    assert cfg.patient is not None
    with SessionStore(cfg.db) as store:
        store.register_glove(info.identity, info.firmware_version)
        rec = store.add_hand_identification(cfg.patient, info.identity, ident,
                                            operator=cfg.operator)
    return {"patient": rec.patient_code, "hand_id": rec.id, "version": rec.version,
            "active": rec.active, "created_at": rec.created_at}


def _hand_json(ident: HandIdentification, identity: str,
               stored: dict[str, Any] | None = None) -> dict[str, Any]:
    """The identification as printed: the estimate with its intervals first, then the whole
    stored form (HandIdentification.to_dict), and the stored record's version if stored."""
    return {"procedure": HAND_PROCEDURE, "glove": identity, "status": ident.status,
            "reason": ident.reason, "model": ident.model,
            "estimates": {k: asdict(e) for k, e in ident.hand.items()},
            "stored": stored, "identification": ident.to_dict()}
