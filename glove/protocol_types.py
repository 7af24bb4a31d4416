"""The member names of the protocol's enums, for the type checker only.

`glove.protocol` builds these enums from firmware/protocol.json at import (their values live
there, once); type checkers read these declarations instead (`tests/test_protocol.py` checks
that they name exactly the spec's members). Import the enums from `glove.protocol`.
"""

from __future__ import annotations

from enum import IntEnum


class MsgType(IntEnum):
    HELLO: int
    ARM: int
    COMMAND: int
    HEARTBEAT: int
    STOP: int
    SET_TELEMETRY: int
    CAL_TABLE: int
    CAL_REQUEST: int
    SIM_SET: int
    PING: int
    HELLO_REPLY: int
    TELEMETRY: int
    ACK: int
    CAL_DATA: int
    PONG: int


class State(IntEnum):
    DISARMED: int
    ARMED: int
    RELEASING: int


class AckStatus(IntEnum):
    OK: int
    NOT_ARMED: int
    BAD_VALUE: int
    UNSUPPORTED: int
    BAD_STATE: int
    CLAMPED: int
    BAD_VERSION: int


class CalKind(IntEnum):
    TABLE_READ: int
    LOAD_CELL_SAMPLE: int
    FSR_SAMPLE: int


class SimKind(IntEnum):
    FSR_WEIGHT_G: int
    LOAD_CELL_ANGLE_RAD: int
    UNPLUG_S: int
    DIGIT_FREE: int
    RESET_FIRMWARE: int
    TELEMETRY_STALL_S: int
    JAM: int
    SENSOR_PIN: int
