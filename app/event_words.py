"""A session's events and alarms in the therapist's words: what happened, in which grasp,
who acknowledged the alarm and when; the stored technical line kept apart, one click away.

The store keeps each event's kind and the technical line the code wrote (`events.detail`);
the sentence a clinician reads is made here from the kind. An alarm's stored line is the
sentence the therapist read on the screen at the time followed by the technical part in
brackets (`AppCore.raise_alarm`); that sentence is reused when it holds no code identifier.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from app.words import (
    RAW_IDENTIFIERS,
    fault_words,
    local_clock_words,
    local_time_words,
    object_words,
)
from sessions.review import VOID_STOP_PREFIX, SessionEvent

SIMULATION_EVENT_PREFIX = "simulation: "
"""How a preview's safety stop's stored line starts (the runner's reason follows)."""
EMULATED_EVENT_PREFIX = "emulated glove: "
"""How the stored line starts of a stop of the emulated glove's own making (a void trial)."""

KIND_WORDS: dict[str, str] = {
    "safety_stop": "Safety stop", "fault": "Glove fault", "link_lost": "Connection lost",
    "samples_dropped": "Recording gap", "interrupted": "Trial cut short",
    "operator_action": "Action", "note": "Note",
}
"""The heading of each event kind (sessions.schema.EVENT_KINDS)."""

DEFAULT_SENTENCES: dict[str, str] = {
    "safety_stop": "The glove stopped for safety and opened.",
    "fault": "The glove reported a fault.",
    "link_lost": "The connection to the glove was lost; its own watchdog opens it.",
    "samples_dropped": "Some of the glove's readings could not be recorded (the recording "
                       "fell behind).",
    "interrupted": "The trial was cut short: the station stopped before the trial ended.",
}

# What an operator action's stored line starts with -> its heading and sentence.
ACTION_WORDS: tuple[tuple[str, str, str], ...] = (
    ("stop:", "Stop", "Stop was pressed: the grasp was stopped and the glove opened."),
    ("alarm acknowledged", "Alarm acknowledged", "The alarm was acknowledged."),
    ("verdict on trial", "Verdict", "Your verdict on the trial was saved."),
    ("calibration saved", "Calibration", "A calibration was saved and applied to the glove."),
    ("calibration started", "Calibration", "A calibration was started."),
    ("calibration cancelled", "Calibration", "A calibration was cancelled."),
    ("glove connected", "Glove connected", "The glove was connected."),
    ("patient", "Export", "The patient's records were sent to a browser."),
    ("browser in control disconnected", "Control",
     "The browser in control of the station was closed."),
    ("browser", "Control", "Control of the station moved to another browser."),
)


@dataclass(frozen=True)
class EventWords:
    """One event as the Review tab lists it: when (local clock time: the session's date is
    its title's), its heading, the sentence,
    the alarm's acknowledgement ("" if none) and the stored technical line; `who`: the
    operator signed in and in control then ("" if none was stored)."""

    when: str
    heading: str
    sentence: str
    acknowledged: str
    technical: str
    who: str = ""


def is_plain(text: str) -> bool:
    return not any(raw in text for raw in RAW_IDENTIFIERS)


def _alarm_sentence(detail: str) -> str | None:
    """The sentence an alarm showed, if the stored line is one (see the module)."""
    # The first " [": the technical part may hold brackets of its own ("[Errno 5] ...").
    said = detail.split(" [", 1)[0] if detail.endswith("]") else detail
    said = said.strip()
    return said if said and is_plain(said) else None


def _action(detail: str) -> tuple[str, str]:
    """An operator action's heading and sentence."""
    for prefix, heading, words in ACTION_WORDS:
        if detail.startswith(prefix):
            return heading, words
    return "Action", "The operator changed a setting."


def _void(detail: str) -> bool:
    """A stop's stored line says the simulated physics blew up (the preview's or the
    emulated glove's)."""
    return any(detail.startswith(where + VOID_STOP_PREFIX)
               for where in (SIMULATION_EVENT_PREFIX, EMULATED_EVENT_PREFIX))


def _sentence(kind: str, detail: str, faults: int | None) -> str:
    if kind == "operator_action":
        return _action(detail)[1]
    if kind == "note":
        return detail if detail and is_plain(detail) else "A note was added."
    if kind == "safety_stop" and detail.startswith(SIMULATION_EVENT_PREFIX + VOID_STOP_PREFIX):
        return ("In a simulation preview, the simulation's physics became unstable and the "
                "preview stopped; it tells nothing about the grasp or the glove.")
    if kind == "safety_stop" and detail.startswith(EMULATED_EVENT_PREFIX + VOID_STOP_PREFIX):
        return ("On the emulated glove, the emulator's simulated physics became unstable and "
                "the trial stopped; it tells nothing about the grasp or the glove.")
    if kind == "safety_stop" and detail.startswith(SIMULATION_EVENT_PREFIX):
        return "In a simulation preview, the simulated glove stopped for safety."
    if kind in ("safety_stop", "fault", "link_lost"):
        said = _alarm_sentence(detail)
        if said is not None:
            return said
    if kind == "fault" and faults:
        return f"The glove reported a fault: {fault_words(faults)}."
    return DEFAULT_SENTENCES.get(kind, "Something was recorded.")


def event_words(item: SessionEvent) -> EventWords:
    """What the Review tab says about one stored event."""
    e = item.event
    if e.kind == "operator_action":
        heading = _action(e.detail)[0]
    elif e.kind == "safety_stop" and _void(e.detail):
        heading = "Void trial"   # the simulation's failure: no stop for the hand's safety
    else:
        heading = KIND_WORDS.get(e.kind, "Event")
    if item.grasp_type is not None and item.object_name is not None:
        heading += f" (during the {item.grasp_type} grasp of the " \
                   f"{object_words(item.object_name)})"
    ack = ""
    if e.acknowledged:
        who = e.acknowledged_by or "someone"
        at = local_time_words(e.acknowledged_at) if e.acknowledged_at else "a time not stored"
        ack = f"acknowledged by {who}, {at}"
    technical = f"#{e.id} {e.kind}: {e.detail or '(no detail)'}"
    if e.faults:
        technical += f" (fault bits {e.faults:#x})"
    if e.t_s is not None:
        technical += f", glove time {e.t_s:.3f} s"
    return EventWords(local_clock_words(e.created_at), heading,
                      _sentence(e.kind, e.detail, e.faults), ack, technical, e.operator or "")


def events_table(items: list[SessionEvent], *, dated: bool = False) -> tuple[str, str]:
    """A session's events as two markdown blocks: the plain list, and its technical lines
    (for the folder one click away). `dated`: each row gives its day too (events of no
    one session, whose title has no date)."""
    if not items:
        return "Nothing was recorded in this session: no stops, faults or alarms.", ""
    words = [event_words(i) for i in items]
    if dated:
        words = [replace(w, when=f"{local_time_words(i.event.created_at, with_time=False)}, "
                                 f"{w.when}") for w, i in zip(words, items, strict=True)]
    plain = ["| when | what happened | in control | alarm |", "|---|---|---|---|"]
    plain += [f"| {w.when} | **{w.heading}**: {_cell(w.sentence)} | {_cell(w.who) or '—'} | "
              f"{_cell(w.acknowledged) or '—'} |" for w in words]
    tech = [f"- {w.when}: `{_code(w.technical)}`" for w in words]
    return "\n".join(plain), "\n".join(tech)


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ")


def _code(text: str) -> str:
    return text.replace("`", "'").replace("\n", " ")
