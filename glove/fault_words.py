"""The glove's fault bits in a therapist's and a technician's plain words: one wording for
the app's alarms and events and the calibration procedures' failures."""

from __future__ import annotations

from glove.device import Fault

FAULT_WORDS: dict[Fault, str] = {
    Fault.HEARTBEAT_TIMEOUT: "the glove heard no command for 0.3 s and opened itself",
    Fault.OVER_FORCE: "the glove measured a force above its limit",
    Fault.OVER_POSITION: "a digit left its safe range of motion",
    Fault.STALL: "a motor was driven but did not move (something blocked it, or the hand "
                 "resisted)",
    Fault.SENSOR_RANGE: "a sensor gave a reading that cannot be true",
    Fault.LINK_LOST: "the connection to the glove was lost",
    Fault.RESET: "the glove restarted",
}
"""NOT_ARMED is left out: every stopped glove reports it, so it names no fault (a procedure
that must notice a glove disarmed under it says so itself, `disarmed_words`)."""


def fault_words(faults: int) -> str:
    """Fault bits as one sentence part; unnamed bits as "a fault the glove reported"."""
    parts = [words for flag, words in FAULT_WORDS.items() if faults & flag]
    return "; ".join(parts) or "the glove reported a fault"


def disarmed_words(faults: int) -> str:
    """Why a glove stopped under a procedure: its faults (a restart among them), or, with
    none but NOT_ARMED, that it was disarmed."""
    if faults & ~int(Fault.NOT_ARMED):
        return fault_words(faults)
    return "the glove was disarmed (a Stop from elsewhere)"

