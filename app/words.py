"""The therapist's words: objects, digits, where a trial runs and why it stopped, in plain
sentences made from the facts (never from the identifiers the code and the store use).

The technical line stays where an engineer looks for it (the stored trial's stop reason, the
event log); what a clinician reads on the screen comes from here. `RAW_IDENTIFIERS` lists the
names that must never reach the screen; the browser tests check each page against it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import UTC, datetime

import numpy as np

from glove.calibration_hand_fit import HandIdentification
from glove.calibration_results import CalibrationResult, max_error_in_store_units, max_error_unit
from glove.device import ACTUATORS, ROTARY, Fault
from glove.fault_words import FAULT_WORDS, fault_words
from glove.params import GloveParams
from policy.holding_table import GraspNeed, Shortfall
from policy.runner import TrialResult
from policy.safety import VIOLATION_KINDS, Violation, measured_force_margin
from sessions.records import DivergenceTrendPoint, HandRecord, TrialDivergence
from sessions.review import is_void
from sim.model import PatientProfile
from sim.objects import OBJECTS

ACTUATOR_WORDS: dict[str, str] = {
    "thumb": "thumb", "index": "index finger", "middle": "middle finger",
    "ring": "ring finger", "little": "little finger", "thumb_cmc": "thumb's rotation",
}
assert tuple(ACTUATOR_WORDS) == ACTUATORS

SOURCE_WORDS = {"sim": "SIMULATION preview", "glove": "GLOVE"}
DEVICE_KIND_WORDS = {"sim": "simulation preview", "emulator": "emulated glove",
                     "hardware": "glove"}
"""A session's device kind (sessions.schema.DEVICE_KINDS) as the Review tab says it."""
STATUS_WORDS = {"completed": "completed", "stopped": "stopped", "running": "running",
                "safety_stopped": "stopped for safety", "failed": "did not start"}
"""A trial's status (the runner's or the store's) as the result line and review say it."""


RAW_IDENTIFIERS: tuple[str, ...] = (
    *(name for name in OBJECTS if "_" in name),
    *(name for name in ACTUATORS if "_" in name),
    *(kind for kind in VIOLATION_KINDS if "_" in kind),
    *(f.name for f in FAULT_WORDS if f.name is not None),
    "safety_stopped", "current_force", "Errno", "MAPE", "Eq. ", "Traceback",
    "readiness to read", "SerialException",
)
"""What a clinician must never read: the code's and the store's names, and the machine's
own words for an error."""


def _local(iso_utc: str) -> datetime:
    try:
        t = datetime.fromisoformat(iso_utc.replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"iso_utc: expected an ISO 8601 time, got {iso_utc!r}") from None
    return (t if t.tzinfo is not None else t.replace(tzinfo=UTC)).astimezone()


def local_time_words(iso_utc: str, *, with_time: bool = True) -> str:
    """A stored UTC time (ISO 8601, as sessions.db.utc_now writes it) in the station's local
    time, as a clinic reads it: "17 Dec 2026, 09:15" ("17 Dec 2026" without the time)."""
    local = _local(iso_utc)
    day = f"{local.day} {local:%b %Y}"
    return f"{day}, {local:%H:%M}" if with_time else day


def local_clock_words(iso_utc: str) -> str:
    """A stored UTC time as the station's local clock time, to the second: "09:15:04"."""
    return f"{_local(iso_utc):%H:%M:%S}"


def object_words(name: str) -> str:
    """An object as a therapist says it ("glue jar"); an unknown name is shown as it is."""
    spec = OBJECTS.get(name)
    return spec.label.lower() if spec is not None else name.replace("_", " ")


def actuator_words(index: int) -> str:
    """A digit as a therapist says it ("index finger")."""
    return ACTUATOR_WORDS[ACTUATORS[index]]


def actuator_label(name: str) -> str:
    """A digit's name on a plot legend ("Index", "Thumb rotation")."""
    words = ACTUATOR_WORDS[name]
    return "Thumb rotation" if name == "thumb_cmc" else words.split()[0].capitalize()


def source_words(source: str | None, glove_kind: str) -> str:
    """Which glove a trial runs on, as the therapist must read it: the simulation preview,
    the emulated glove (firmware with a simulated hand and object) or the real glove."""
    if source == "sim":
        return SOURCE_WORDS["sim"]
    if source != "glove":
        return ""
    if glove_kind == "emulator":
        return "EMULATED glove: simulated hand and object"
    return "REAL glove"


def device_kind_words(kind: str) -> str:
    return DEVICE_KIND_WORDS.get(kind, kind.replace("_", " "))


def status_words(status: str) -> str:
    return STATUS_WORDS.get(status, status.replace("_", " "))


def trial_status_words(status: str, stop_reason: str) -> str:
    """A stored trial's status; "void" where the simulation blew up, which judges nothing."""
    if is_void(stop_reason):
        return "void: the simulation became unstable"
    return status_words(status)


def _amount(v: Violation) -> str:
    """`value` against `limit` in the digit's own units, rounded for reading."""
    assert v.actuator is not None and v.value is not None and v.limit is not None
    rotary = v.actuator == ROTARY
    if v.quantity == "force":
        unit = "N·m" if rotary else "N"
        return f"{v.value:.2f} {unit} against its limit of {v.limit:.2f} {unit}"
    if rotary:
        return f"{math.degrees(v.value):.0f}° against its limit of {math.degrees(v.limit):.0f}°"
    return f"{v.value * 1000:.1f} mm against its limit of {v.limit * 1000:.1f} mm"


def stop_words(v: Violation) -> str:
    """Why the glove stopped, in one sentence a clinician can act on."""
    digit = actuator_words(v.actuator) if v.actuator is not None else None
    measured = (v.value is not None and v.limit is not None and digit is not None
                and v.quantity != "")
    amount = f" ({_amount(v)})" if measured else ""
    who = f"The {digit}" if digit is not None else "A digit"
    if v.kind == "over_force":
        return f"{who} pressed too hard{amount}, so the glove stopped and opened."
    if v.kind == "over_position":
        return f"{who} moved outside its safe range{amount}, so the glove stopped and opened."
    if v.kind == "bad_command":
        if measured:
            asked = "force" if v.quantity == "force" else "position"
            return (f"The grasp controller asked the {digit} for a {asked} beyond what is "
                    f"allowed ({_amount(v)}); the glove refused it, stopped and opened.")
        if digit is not None:
            return (f"The grasp controller gave an invalid command for the {digit}; the glove "
                    "refused it, stopped and opened.")
        return "The grasp controller failed; the glove stopped and opened."
    if v.kind == "device_fault":
        if v.faults & Fault.STALL and digit is not None:   # a release that could not open it
            others = v.faults & ~int(Fault.STALL)
            also = f" The glove also reported: {fault_words(others)}." if others else ""
            still = ("the thumb may still be turned in towards the palm" if v.actuator == ROTARY
                     else f"the {digit} may still be partly closed")
            return (f"The {digit} could not open: {FAULT_WORDS[Fault.STALL]}. The glove "
                    f"stopped pushing it open.{also} Check the patient's hand: {still}.")
        return f"The glove stopped: {fault_words(v.faults)}."
    if v.kind == "plant_fault":
        # A simulation preview, or the emulated glove's simulated hand: never the glove's.
        return ("The simulation's physics became unstable, so the grasp stopped: it tells "
                "nothing about this grasp, the patient's hand or the glove. Run it again.")
    if v.kind == "software":
        return ("The grasp stopped on an error in the station's software; the glove was told "
                "to stop and open. Tell the engineer: the event log has the detail.")
    return ("The glove stopped answering as expected; its own watchdog opens it. Check the "
            "cable and the glove's power.")


def peak_force_words(peak_force_n: float, over_limit: float, params: GloveParams) -> str:
    """A trial's peak finger force for the result line, and how far a finger's reading went
    over its own limit (`over_limit`: `TrialResult.peak_over_limit`).

    A grasp held at a limit reads above it: the firmware lets a digit's current run up to
    `actuators.force_current_margin` over what the limit takes, and its filtered force
    reading overshoots as a grasp settles, up to `policy.safety.measured_force_margin` in
    all, past which the runner stops the glove. A reading within that is said with what it
    means; one past it is flagged."""
    words = f"peak force {peak_force_n:.2f} N"
    if not over_limit > 1.0:
        return words
    if not math.isfinite(over_limit):
        return f"{words} (**a finger pushed where its limit is 0 N**)"
    over = f"a finger read {_percent(over_limit - 1.0)} over its limit"
    margin = measured_force_margin(params)
    if over_limit > margin:
        return f"{words} (**{over}**)"
    cap = _percent(params.actuators.force_current_margin)
    return (f"{words} ({over}: the glove holds a finger's force within {cap} of its limit, "
            f"and the reading runs up to {_percent(margin - 1.0)} over as a grasp settles)")


def _percent(fraction: float) -> str:
    """A small excess with its tenth (0.5%, never a bare 0%), a large one whole (32%)."""
    pct = 100.0 * fraction
    if pct < 0.05:
        return "under 0.1%"
    return f"{pct:.1f}%" if pct < 9.95 else f"{pct:.0f}%"


def result_stop_words(result: TrialResult) -> str:
    """Why a trial ended early, for the result line; "" for a trial that ran its course."""
    if result.status == "stopped":
        return "Stopped by the operator."
    if result.status == "safety_stopped":
        return stop_words(result.stop) if result.stop is not None else (
            "The glove stopped for safety.")
    if result.status == "failed":
        return "The grasp could not start: the glove did not get ready."
    return ""


def beyond_limits_words(shortfalls: list[Shortfall]) -> str:
    """What a grasp needs that the patient's limits do not allow, said before it runs; ""
    when it is within them. Names the digit limited furthest below the need."""
    if not shortfalls:
        return ""
    # Furthest below first; on a tie (a patient limited to one fraction everywhere) a finger's
    # newtons read more plainly than the thumb rotation's newton-metres.
    s = max(shortfalls, key=lambda x: (round(x.need / max(x.limit, 1e-9), 6),
                                       ACTUATORS.index(x.actuator) != ROTARY))
    rotary = ACTUATORS.index(s.actuator) == ROTARY
    unit, digits = ("N·m", 2) if rotary else ("N", 1)
    return (f"Beyond this patient's limits: the {object_words(s.object_name)} needs about "
            f"{s.need:.{digits}f} {unit} from the {ACTUATOR_WORDS[s.actuator]} to stay held "
            f"(measured in simulation), and this patient's limit there is "
            f"{s.limit:.{digits}f} {unit}. It may slip; raise the limit only if the "
            "patient tolerates it.")


def _joints_words(hand: PatientProfile) -> str:
    v = stiffness_value_words
    return (f"MCP {v(hand.mcp_stiffness_nm_per_rad)}, PIP {v(hand.pip_stiffness_nm_per_rad)}, "
            f"DIP {v(hand.dip_stiffness_nm_per_rad)} N·m/rad")


def beyond_glove_words(need: GraspNeed, identified: bool) -> str:
    """That the glove's full force did not hold the object in simulation on a hand as stiff
    as the patient's, said before the grasp runs; "" when it did. `identified`: the
    patient's hand is an identified one (else the default hand stands in for it)."""
    if not need.beyond_glove:
        return ""
    n = need.object_need
    whose = (f"this patient's ({_joints_words(need.patient_hand)})" if identified else
             f"the default hand ({_joints_words(need.patient_hand)}), which stands in while "
             "no hand is identified for this patient")
    table = f"MCP {stiffness_value_words(need.hand.mcp_stiffness_nm_per_rad)} N·m/rad"
    where = (f"on the stiffest hand measured, of {table}, less stiff than {whose}"
             if need.stiffer_than_table else
             f"on a measured hand of {table}, at least as stiff in every finger joint as "
             f"{whose}")
    held = "none" if n.held_at_max == 0 else f"only {n.held_at_max}"
    why = ("the finger joints' stiffness takes much of the glove's force"
           if need.held_on_supple_hand else
           "this object does not hold well in this grasp on any hand measured")
    return (f"Beyond the glove for this hand: in simulation, {where}, even the glove's full "
            f"force held the {object_words(n.object_name)} in {held} of {n.episodes} grasps; "
            f"{why}. Expect the grasp not to hold it.")


def may_not_hold_words(need: GraspNeed, identified: bool) -> str:
    """That the glove's full force held the object in some but not all of the simulated
    grasps on a hand as stiff as the patient's (fewer than half is beyond the glove), said
    before the grasp runs; "" otherwise."""
    if not need.may_not_hold:
        return ""
    n = need.object_need
    whose = "this patient's" if identified else "the default hand"
    hand = (f"the stiffest hand measured, less stiff than {whose}" if need.stiffer_than_table
            else f"a measured hand at least as stiff as {whose}")
    return (f"May not hold: in simulation the glove's full force held the "
            f"{object_words(n.object_name)} in {n.held_at_max} of {n.episodes} grasps, on "
            f"{hand} (MCP {stiffness_value_words(need.hand.mcp_stiffness_nm_per_rad)} "
            "N·m/rad).")


def table_rest_words(finger_rest_rad: tuple[float, float]) -> str:
    """What the holding table's words leave out for a hand resting bent: the table measured
    hands resting straight; "" for a hand resting straight."""
    mcp, ip = (round(math.degrees(a)) for a in finger_rest_rad)
    if not (mcp or ip):
        return ""
    return (f" Those grasps were simulated on hands resting straight; this hand rests bent "
            f"(MCP {mcp}°, PIP and DIP {ip}°), which they did not cover.")


def objects_beyond_glove_words(objects: Sequence[str],
                               finger_rest_rad: tuple[float, float] = (0.0, 0.0)) -> str:
    """The Patient view's line on which objects the patient's hand is too stiff for (and
    that the table did not cover a hand resting bent); "" when none is."""
    if not objects:
        return ""
    names = ("every object" if set(objects) == set(OBJECTS) else
             ", ".join(f"the {object_words(o)}" for o in objects))
    return (f"Beyond the glove for this hand: {names}. In simulation, on a measured hand at "
            "least as stiff in every finger joint (or the stiffest measured), even the "
            "glove's full force held each in fewer than half of its grasps."
            + table_rest_words(finger_rest_rad))


def grasp_need_words(need: GraspNeed | None, identified: bool) -> str:
    """What the therapist is told before a grasp about its force: beyond the glove for this
    hand; else that it may not hold on this hand, and beyond the patient's limits; or ""
    (held in every simulated grasp and within the limits, or no table to read)."""
    if need is None:
        return ""
    said = beyond_glove_words(need, identified) or " ".join(
        x for x in (may_not_hold_words(need, identified),
                    beyond_limits_words(list(need.shortfalls))) if x)
    rest = (need.patient_hand.finger_mcp_rest_rad, need.patient_hand.finger_ip_rest_rad)
    return said + table_rest_words(rest) if said else ""


UNIT_WORDS = {"deg": "degrees"}
"""A calibration step's unit as its number field says it (others as they are: mm, N)."""
CALIBRATION_WORDS = {"current-force": "force calibration", "current-torque": "torque calibration",
                     "fsr": "fingertip sensor calibration"}


def calibration_result_words(result: CalibrationResult) -> str:
    """A calibration's review in a technician's plain words (the engineer's line, with the
    statistic's name and the fit model, is `CalibrationResult.summary`, a click away)."""
    q = result.quality
    digit = ACTUATOR_WORDS.get(result.target, f"{result.target} fingertip")
    what = CALIBRATION_WORDS.get(result.procedure, "calibration")
    unit = max_error_unit(result.kind)
    # No-break spaces keep a figure on the line of its unit in the narrow panel.
    scatter = ("" if result.noise_floor_pct is None else
               f" (the readings' own scatter is {result.noise_floor_pct:.2f}\u00a0%)")
    text = (f"{what.capitalize()} of the {digit}: on readings kept back to check it, the fit "
            f"is off by {q.mape_pct:.2f}\u00a0% on average{scatter} and by "
            f"{max_error_in_store_units(result):.3f}\u00a0{unit} "
            f"at worst; {q.n_fit} readings fitted, {q.n_validate} kept back, "
            f"{len(q.outliers)} left out as outliers.")
    if result.extrapolated:
        u = result.unit
        text += (f" It was measured up to {result.measured_max:.2f}\u00a0{u}: the glove reads "
                 f"more, up to {result.table_max:.2f}\u00a0{u}, from the fitted curve, not "
                 f"from a measurement.")
    return text + "".join(f" Look at this: {w}." for w in result.warnings)


SUPPLE_MCP_NM_PER_RAD = 0.08
STIFF_MCP_NM_PER_RAD = 0.3
"""How a hand's MCP stiffness reads: below SUPPLE "supple", from STIFF on "stiff", between
"somewhat stiff". Healthy and flaccid hands measure about 0.03-0.05 N·m/rad, Modified
Ashworth 2 about 0.52 and 3 about 0.64 (Front. Bioeng. Biotechnol. 2020, doi
10.3389/fbioe.2020.592637); the words only sort, the number is always shown beside them."""


def stiffness_words(mcp_nm_per_rad: float) -> str:
    if mcp_nm_per_rad < SUPPLE_MCP_NM_PER_RAD:
        return "supple"
    return "stiff" if mcp_nm_per_rad >= STIFF_MCP_NM_PER_RAD else "somewhat stiff"


def day_words(iso_utc: str, now: datetime | None = None) -> str:
    """A stored UTC time as the clinic's calendar day: "17 Dec" this year, else with the
    year ("17 Dec 2025")."""
    when = datetime.fromisoformat(iso_utc.replace("Z", "+00:00")).astimezone()
    now = now or datetime.now().astimezone()
    day = f"{when.day} {when.strftime('%b')}"
    return day if when.year == now.year else f"{day} {when.year}"


def stiffness_value_words(value: float) -> str:
    """A stiffness (N·m/rad) in two significant figures, never in exponent form: the
    clinical range spans 0.03 to 0.6, and two fixed decimals printed a supple hand's 95 %
    range as "0.03 to 0.03"."""
    if not math.isfinite(value):
        raise ValueError(f"stiffness: expected a finite number, got {value!r}")
    return str(np.format_float_positional(value, precision=2, unique=False, fractional=False,
                                          trim="-"))


def preview_hand_words(patient_code: str, hand: HandRecord | None) -> str:
    """Which hand a simulation preview runs on, as the status line and the result say it."""
    if hand is None:
        return f"the default hand (no hand identified for {patient_code})"
    mcp = hand.profile["mcp_stiffness_nm_per_rad"]
    return (f"{patient_code}'s identified hand ({stiffness_words(mcp)}: MCP "
            f"{stiffness_value_words(mcp)} N·m/rad, "
            f"{day_words(hand.created_at)})")


_JOINT_WORDS = (("MCP", "mcp_stiffness_nm_per_rad"), ("PIP", "pip_stiffness_nm_per_rad"),
                ("DIP", "dip_stiffness_nm_per_rad"))


def _interval_words(value: float, lo: float, hi: float) -> str:
    v = stiffness_value_words
    return f"{v(value)} ({v(max(lo, 0.0))} to {v(hi)})"


def hand_summary_words(hand: HandRecord | None) -> str:
    """The Patient view's line on the patient's hand: the identified one the previews use,
    with its 95 % intervals, or that previews use the default hand."""
    if hand is None:
        mcp = PatientProfile().mcp_stiffness_nm_per_rad
        return (f"Hand: not identified yet; previews use the default hand (supple: MCP "
                f"{stiffness_value_words(mcp)} N·m/rad).")
    parts = []
    for joint, field in _JOINT_WORDS:
        lo, hi = hand.intervals[field]
        parts.append(f"{joint} {_interval_words(hand.profile[field], lo, hi)}")
    mcp = hand.profile["mcp_stiffness_nm_per_rad"]
    return (f"Hand: {stiffness_words(mcp)}, identified {day_words(hand.created_at)} on glove "
            f"{hand.glove_identity} by {hand.operator} (version {hand.version}). Stiffness in "
            f"N·m/rad (95 % range): {', '.join(parts)}"
            f"{rest_words(hand.identification.finger_rest_rad)}. Previews use this hand.")


def rest_words(finger_rest_rad: tuple[float, float]) -> str:
    """", about the fingers' rest at MCP 20°, PIP and DIP 10°" where the fit took the springs
    about a flexed rest; "" about full extension (0°, the default)."""
    mcp, ip = (round(math.degrees(a)) for a in finger_rest_rad)
    if not (mcp or ip):   # under half a degree: straight, as the goniometer reads it
        return ""
    return f", about the fingers' rest at MCP {mcp}°, PIP and DIP {ip}°"


def hand_result_words(ident: HandIdentification) -> str:
    """A hand identification's result as the Glove tab shows it, before it is saved."""
    if ident.status != "identified":
        return f"Nothing identified: {ident.reason}"
    parts = []
    for joint, key in (("MCP", "mcp"), ("PIP", "pip"), ("DIP", "dip")):
        e = ident.hand[key]
        parts.append(f"{joint} {_interval_words(e.value, e.lo, e.hi)}")
    mcp = ident.hand["mcp"].value
    d = ident.hand["damping"]
    reach = ", ".join(f"{ACTUATOR_WORDS[g.digit]} {g.reach_mm:.1f} mm" for g in ident.digits)
    notes = "".join(f"  \n**Check:** {w}" for w in ident.warnings)
    return (f"**The hand is {stiffness_words(mcp)}.** Stiffness in N·m/rad (95 % range): "
            f"{', '.join(parts)}{rest_words(ident.finger_rest_rad)}; damping {d.value:.4f} N·m·s/rad. How far each closed "
            f"under the probe: {reach}.{notes}")


def divergence_words(d: TrialDivergence, hand_words: str) -> str:
    """A glove trial against its replay in the simulation, per digit, as the Review tab
    shows it: how far the glove's measured stroke and force were from the simulation's."""
    rows = [f"**The glove against its simulation**: the same commands, sent to the "
            f"simulation of {hand_words}, over {d.n_samples} control periods. The typical "
            "difference (root mean square) of what each digit measured:", "",
            "| digit | stroke | force |", "|---|---|---|"]
    for a, p, f in zip(ACTUATORS, d.position_rms, d.force_rms, strict=True):
        if a == "thumb_cmc":
            rows.append(f"| {ACTUATOR_WORDS[a]} | {math.degrees(p):.1f}° | {f:.3f} N·m |")
        else:
            rows.append(f"| {ACTUATOR_WORDS[a]} | {p * 1e3:.2f} mm | {f:.2f} N |")
    k = int(np.argmax(d.position_rms[:ROTARY]))
    rows += ["", f"Largest stroke difference: the {ACTUATOR_WORDS[ACTUATORS[k]]}, "
                 f"{d.position_rms[k] * 1e3:.1f} mm. If it grows from session to session, "
                 "the hand may have changed since it was identified, or the glove may need a "
                 "check."]
    return "\n".join(rows)


def divergence_trend_words(points: list[DivergenceTrendPoint]) -> str:
    """Per session, the glove trials' mean difference from their simulation: the largest
    finger's stroke and force, so a change in the hand or a worn glove shows as a trend."""
    if not points:
        return ""
    rows = ["**Glove against its simulation** (mean per session; the finger that differed "
            "most)", "", "| session | trials compared | stroke | force |", "|---|---|---|---|"]
    for p in points:
        i = int(np.argmax(p.position_rms[:ROTARY]))
        j = int(np.argmax(p.force_rms[:ROTARY]))
        rows.append(f"| {p.session_id} | {p.n_trials} | {p.position_rms[i] * 1e3:.2f} mm "
                    f"({ACTUATOR_WORDS[ACTUATORS[i]]}) | {p.force_rms[j]:.2f} N "
                    f"({ACTUATOR_WORDS[ACTUATORS[j]]}) |")
    return "\n".join(rows)
