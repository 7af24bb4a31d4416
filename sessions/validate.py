"""Input checks for the session store: every error names the field and what was wrong."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from sessions.errors import SessionStoreError

# Pseudonymous patient codes: letters, digits and dashes, with at least one digit. A code
# without a digit ("JohnSmith") is refused because it looks like a name; the store keeps no
# names, birth dates or other identifying data, and `notes` must not hold any either.
PATIENT_CODE_RE = re.compile(r"^[A-Za-z0-9-]{2,32}$")
PATIENT_CODE_HINT = "2-32 letters, digits or dashes with at least one digit, e.g. 'P-0042'"

MAX_NAME_LEN = 64      # operator, object, policy name and version, glove identity
MAX_NOTES_LEN = 2000   # free-text notes and event details


def fail(field: str, msg: str) -> SessionStoreError:
    return SessionStoreError(f"{field}: {msg}")


def text(field: str, value: Any, *, max_len: int = MAX_NAME_LEN, required: bool = True) -> str:
    """A string, stripped; empty is refused when required; longer than max_len is refused."""
    if not isinstance(value, str):
        raise fail(field, f"must be a string, got {type(value).__name__} {value!r}")
    value = value.strip()
    if required and not value:
        raise fail(field, "must not be empty")
    if len(value) > max_len:
        raise fail(field, f"must be at most {max_len} characters, got {len(value)}")
    if any(ord(c) < 32 and c not in "\n\t" for c in value):
        raise fail(field, "must not contain control characters")
    return value


def patient_code(value: Any) -> str:
    if not isinstance(value, str):
        raise fail("patient code", f"must be a string, got {type(value).__name__} {value!r}")
    code = value.strip()
    if not PATIENT_CODE_RE.fullmatch(code) or not any(c.isdigit() for c in code):
        raise fail("patient code", f"{value!r} is not a pseudonymous code ({PATIENT_CODE_HINT})")
    return code


def choice(field: str, value: Any, options: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in options:
        raise fail(field, f"must be one of {', '.join(options)}, got {value!r}")
    return value


def number(field: str, value: Any, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> float:
    """A finite real number in [lo, hi] (or (lo, hi] with lo_open)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fail(field, f"must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise fail(field, f"must be finite, got {v}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise fail(field, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise fail(field, f"must be <= {hi}, got {v}")
    return v


def optional_number(field: str, value: Any, **bounds: Any) -> float | None:
    return None if value is None else number(field, value, **bounds)


def integer(field: str, value: Any, *, lo: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(field, f"must be an integer, got {type(value).__name__} {value!r}")
    if lo is not None and value < lo:
        raise fail(field, f"must be >= {lo}, got {value}")
    return int(value)


def record_id(field: str, value: Any) -> int:
    return integer(field, value, lo=1)


def optional_bool(field: str, value: Any) -> bool | None:
    if value is not None and not isinstance(value, bool):
        raise fail(field, f"must be True, False or None, got {type(value).__name__} {value!r}")
    return value


def per_actuator(field: str, value: Any, actuators: Sequence[str], defaults: Sequence[float],
                 his: Sequence[float], *, lo: float = 0.0, lo_open: bool = True
                 ) -> tuple[float, ...]:
    """Per-actuator numbers from a mapping (missing ones take defaults) or a full sequence."""
    if value is None:
        return tuple(float(d) for d in defaults)
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(actuators))
        if unknown:
            raise fail(field, f"unknown actuator(s) {', '.join(map(str, unknown))}; expected "
                              f"{', '.join(actuators)}")
        raw = [value.get(a, d) for a, d in zip(actuators, defaults, strict=True)]
    elif isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != len(actuators):
            raise fail(field, f"must have {len(actuators)} entries ({', '.join(actuators)}),"
                              f" got {len(value)}")
        raw = list(value)
    else:
        raise fail(field, f"must be a mapping of actuator to value or a sequence, got "
                          f"{type(value).__name__}")
    return tuple(number(f"{field}[{a}]", v, lo=lo, hi=hi, lo_open=lo_open)
                 for a, v, hi in zip(actuators, raw, his, strict=True))
