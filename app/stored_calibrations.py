"""A glove's stored calibrations as the app uses them: the top bar's status, the Glove tab's
table, and sending the active tables to the firmware on connect and after a save.

Pure functions of the store (and the device for `apply`), shared by the glove link and the
calibration control so neither needs the other.
"""

from __future__ import annotations

from datetime import datetime

from app.state import CalibrationStatus
from glove.calibration_rig import CalibrationDevice
from glove.params import DIGITS
from sessions.errors import SessionStoreError
from sessions.store import SessionStore


def local_time_words(epoch: float) -> str:
    """A moment as the clinic's clock reads it (this machine's local time and locale)."""
    return datetime.fromtimestamp(epoch).strftime("%x %H:%M")


def epoch_s(iso: str) -> float:
    """Seconds since the epoch of a stored UTC timestamp ('...Z')."""
    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


# The stored kinds as a therapist reads them, and the procedure that makes each.
KIND_WORDS = {"current_force": "actuator force", "current_torque": "thumb torque",
              "fsr": "fingertip sensor"}
NEEDED_WORDS = {"current_force": "actuator force (procedure: Actuator force)",
                "current_torque": "thumb torque (procedure: Thumb CMC torque)"}


def kind_words(kind: str) -> str:
    return KIND_WORDS.get(kind, kind.replace("_", " "))


def status(store: SessionStore, identity: str) -> CalibrationStatus:
    """Valid when the linear actuators have a current->force calibration (digits without
    their own use the middle finger's, as the paper calibrated the middle finger for all
    five identical motors) and the thumb CMC has its current->torque calibration. A glove
    with only some of them is shown as such (what is saved, what is still needed), never as
    "none"."""
    from glove.calibration_procedure import describe_active

    try:
        active = store.active_calibrations(identity)
    except SessionStoreError:
        return CalibrationStatus()
    entries = describe_active(active)
    missing = tuple(words for kind, words in NEEDED_WORDS.items()
                    if not any(e.kind == kind for e in entries))
    if not entries:
        return CalibrationStatus("none", missing=missing)
    parts = [f"{kind_words(k)} v{active[k].version}" for k in sorted(active)]
    used = [e for e in entries if e.kind in NEEDED_WORDS]
    oldest = min(epoch_s(e.calibrated_at) for e in used) if used else None
    return CalibrationStatus(", ".join(parts), oldest, not missing, missing,
                             table(store, identity))


def apply(store: SessionStore, device: CalibrationDevice, identity: str) -> list[str]:
    """Send the active tables to the firmware; linear digits without their own
    current->force table get the middle finger's (else any calibrated digit's)."""
    from glove.calibration_procedure import apply_calibrations, apply_table

    active = store.active_calibrations(identity)
    applied = apply_calibrations(device, active)
    force = active.get("current_force")
    own = dict(force.coefficients.get("actuators", {})) if force is not None else {}
    if force is not None and own:
        donor = own.get("middle") or next(iter(own.values()))
        for i, digit in enumerate(DIGITS):
            if digit not in own:
                apply_table(device, i, tuple(donor["table_x"]), tuple(donor["table_y"]))
                applied.append(f"current_force:{digit} (shared) v{force.version}")
    return applied


def table(store: SessionStore, identity: str) -> str:
    """The active calibrations as a Markdown table (what, for, version, the error on the
    points held out of the fit, when): a date, not an age, as the table is built once."""
    from glove.calibration_procedure import describe_active

    try:
        entries = describe_active(store.active_calibrations(identity))
    except SessionStoreError:
        entries = []
    if not entries:
        return "This glove has no calibration yet: run the procedures below."
    rows = ["| what | for | version | error on check points | calibrated on |",
            "|---|---|---|---|---|"]
    for e in entries:
        mape = "—" if e.mape_pct is None else f"{e.mape_pct:.1f} %"
        target = "thumb base (CMC)" if e.target == "thumb_cmc" else e.target
        rows.append(f"| {kind_words(e.kind)} | {target} | v{e.version} | {mape} | "
                    f"{local_time_words(epoch_s(e.calibrated_at))} |")
    return "\n".join(rows)
