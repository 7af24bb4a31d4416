"""A patient's force limits as the therapist types them: checked where typed, never changed
without a word.

A typed limit is refused, with the field and the allowed range named, when it is not a
number, is 0 or below, or is above the glove's maximum; nothing is saved until every limit
is in range (a silent clamp of -3 to 0 or 20 to 13 is what the browser's own number box
did, so the form's boxes have no min or max of their own).

New patients: NEW_PATIENT_FRACTION of the glove's maximum, today 1.0 (13 N per finger,
0.35 N·m at the thumb base). A lower, cautious start (half) was the aim, and is what a new
patient whose tolerance is unknown should get; it waits on the grasp controllers. NOTE: at
a limit below the maximum the grasp is stopped for safety in every run measured: the
simulation preview of the cylinder grasp of the glue jar, realtime off, this code, one run
each:

| patient limit | learned policy | scripted baseline |
|---|---|---|
| 13 N (the maximum) | completed, success, peak 15.0 N | completed, success, peak 14.9 N |
| 10 N | refused at once: command 10.02 N above 10 | refused at once: 13 N above 10 |
| 6.5 N (half) | refused at once: command 10.02 N above 6.5 | refused at once: 13 N above 6.5 |

Both controllers command forces scaled to the glove's maximum, not to the patient's, and
the runner refuses a command above the patient's limit (the glove does not move). Capping
the commands at the limit instead (tried, not kept) let the glove move and overshoot: 10.4
N measured at a 6.5 N cap and 13.0 N at a 10 N cap, stopped for over-force, i.e. the patient
felt 60 % above the limit; the measured force overshoots the command by 3-4 N at contact.
Lower the fraction once the controllers keep a grasp under a patient's limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from glove.device import ACTUATORS, ROTARY
from glove.limits import limits_of
from glove.params import GloveParams

NEW_PATIENT_FRACTION = 1.0    # see NOTE in the module doc: 0.5 is the aim


def limit_label(i: int) -> str:
    """The form's label of actuator i's limit: "Index limit (N)", "Thumb base limit (N·m)"."""
    name = "Thumb base (CMC)" if ACTUATORS[i] == "thumb_cmc" else ACTUATORS[i].capitalize()
    return f"{name} limit ({'N·m' if i == ROTARY else 'N'})"


def device_max(params: GloveParams) -> tuple[float, ...]:
    return tuple(limits_of(params).force_max)


def new_patient_limits(params: GloveParams) -> tuple[float, ...]:
    """The limits a new patient starts with (see module doc)."""
    return tuple(round(m * NEW_PATIENT_FRACTION, 3) for m in device_max(params))


def limit_problems(values: Sequence[object], params: GloveParams) -> list[str]:
    """Every typed limit that cannot be taken, in words naming its field; [] if all can."""
    top = device_max(params)
    if len(values) != len(top):
        return [f"{len(top)} limits are needed ({', '.join(ACTUATORS)}), got {len(values)}"]
    problems = []
    for i, (value, hi) in enumerate(zip(values, top, strict=True)):
        unit = "N·m" if i == ROTARY else "N"
        field = limit_label(i)
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{field}: type a number between 0 and {hi:g} {unit}")
        elif not math.isfinite(value):
            problems.append(f"{field}: type a number between 0 and {hi:g} {unit}")
        elif value <= 0:
            problems.append(f"{field}: {value:g} is not above 0; type a limit above 0 and "
                            f"at most {hi:g} {unit}")
        elif value > hi:
            problems.append(f"{field}: {value:g} is above the glove's maximum of {hi:g} "
                            f"{unit}; type at most {hi:g}")
    return problems
