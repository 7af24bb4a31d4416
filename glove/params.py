"""Glove parameters (paper Tables 1-2) loaded from the TOML data file into frozen dataclasses."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little")
DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
Digit = Literal["thumb", "index", "middle", "ring", "little"]

DEFAULT_PARAMS_FILE = "glove_params.toml"


class ParamsError(ValueError):
    """A glove parameter file is missing a field or holds a value out of range."""


@dataclass(frozen=True)
class LinkageParams:
    """One digit's link lengths (Table 1) and RCHM design variables (Table 2).

    Lengths in mm, angles in radians. The thumb has no middle link and no PIP joint:
    its `l_m`, `l_pip_*`, `h_pip` and `alpha_pip_*` are None, and its interphalangeal
    joint is stored as the DIP.
    """

    digit: str
    l_p: float
    l_m: float | None
    l_d: float
    l_mcp_1: float
    l_mcp_2: float
    l_pip_1: float | None
    l_pip_2: float | None
    l_dip_1: float
    h_mcp: float
    h_pip: float | None
    h_dip: float
    alpha_mcp_1: float
    alpha_mcp_2: float
    alpha_pip_1: float | None
    alpha_pip_2: float | None
    alpha_dip_1: float
    l_c: float | None = None

    @property
    def is_thumb(self) -> bool:
        return self.l_m is None

    def with_design(self, **design: float) -> LinkageParams:
        """A copy with some design variables replaced (used by synthesis)."""
        return replace(self, **design)  # type: ignore[arg-type]  # float fields only


@dataclass(frozen=True)
class ThumbCmcParams:
    """Thumb CMC spatial chain (Eqs. 8-9): frame offsets in mm, fixed rotations in radians."""

    p_c0_c1_mm: tuple[float, float, float]
    beta_c1_rad: tuple[float, float, float]
    p_c1_c2_mm: tuple[float, float, float]
    beta_c2_rad: tuple[float, float, float]
    l_c2_c3_mm: float
    c1_range_rad: tuple[float, float]
    c2_range_rad: tuple[float, float]


@dataclass(frozen=True)
class JointLimits:
    """Eqs. 11-13, radians."""

    mcp_rad: tuple[float, float]
    pip_rad: tuple[float, float]
    dip_rad: tuple[float, float]


@dataclass(frozen=True)
class ActuatorParams:
    linear_force_max_n: float
    rotary_torque_max_nm: float
    linear_damping_n_per_m_s: float
    rotary_damping_nm_per_rad_s: float
    linear_speed_max_mm_s: float
    rotary_speed_max_rad_s: float
    release_speed_mm_s: float
    encoder_cpr: int
    gear_ratio: float
    supply_v: float
    position_force_share: float
    """POSITION's closing current limit, as a share of the force limit (the firmware's)."""
    force_current_margin: float
    """FORCE's winding current may exceed the setpoint's by this share at most (firmware)."""


@dataclass(frozen=True)
class SensorParams:
    fsr_force_max_n: float
    fsr_supply_v: float
    fsr_pulldown_ohm: float
    adc_bits: int
    adc_ref_v: float
    current_filter_order: int
    current_filter_cutoff_hz: float
    current_loop_hz: float
    telemetry_hz: float


@dataclass(frozen=True)
class DigitMount:
    """Where a digit's base joint sits on the hand base (mm) and its passive abduction range."""

    mcp_mm: tuple[float, float, float]
    abduction_rad: tuple[float, float]


@dataclass(frozen=True)
class GloveParams:
    name: str
    version: str
    source: str
    digits: dict[str, LinkageParams]
    thumb_cmc: ThumbCmcParams
    joint_limits: JointLimits
    actuators: ActuatorParams
    sensors: SensorParams
    mounts: dict[str, DigitMount]
    thumb_c0_rpy_rad: tuple[float, float, float]
    glove_mass_g: float

    def digit(self, name: str) -> LinkageParams:
        if name not in self.digits:
            raise ParamsError(f"unknown digit {name!r}; expected one of {', '.join(DIGITS)}")
        return self.digits[name]


def load_params(path: str | Path | None = None) -> GloveParams:
    """Load and validate a glove parameter file (the packaged Table 1-2 file by default)."""
    if path is None:
        ref = resources.files("glove") / "data" / DEFAULT_PARAMS_FILE
        text, source = ref.read_text(encoding="utf-8"), str(ref)
    else:
        p = Path(path)
        if not p.is_file():
            raise ParamsError(f"{p}: glove parameter file not found")
        text, source = p.read_text(encoding="utf-8"), str(p)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"{source}: not valid TOML ({exc})") from exc
    return _parse(raw, source)


_DEFAULT_CACHE: dict[str, GloveParams] = {}


def default_params() -> GloveParams:
    """The packaged parameters, loaded once."""
    if "default" not in _DEFAULT_CACHE:
        _DEFAULT_CACHE["default"] = load_params()
    return _DEFAULT_CACHE["default"]


# --- parsing and validation -------------------------------------------------------------

_FINGER_LENGTHS = ("l_p", "l_m", "l_d", "l_mcp_1", "l_mcp_2", "l_pip_1", "l_pip_2", "l_dip_1",
                   "h_mcp", "h_pip", "h_dip")
_FINGER_ANGLES = ("alpha_mcp_1", "alpha_mcp_2", "alpha_pip_1", "alpha_pip_2", "alpha_dip_1")
_THUMB_LENGTHS = ("l_c", "l_p", "l_d", "l_mcp_1", "l_mcp_2", "l_dip_1", "h_mcp", "h_dip")
_THUMB_ANGLES = ("alpha_mcp_1", "alpha_mcp_2", "alpha_dip_1")


class _Reader:
    """Reads typed fields from a TOML table and names the file and field on any error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, msg: str) -> ParamsError:
        return ParamsError(f"{self.source}: field '{where}' {msg}")

    def table(self, raw: dict[str, Any], key: str, where: str = "") -> dict[str, Any]:
        name = f"{where}.{key}" if where else key
        if key not in raw:
            raise self.fail(name, "is missing (expected a table)")
        if not isinstance(raw[key], dict):
            raise self.fail(name, f"must be a table, got {type(raw[key]).__name__}")
        return raw[key]

    def number(self, raw: dict[str, Any], key: str, where: str, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False) -> float:
        name = f"{where}.{key}"
        if key not in raw:
            raise self.fail(name, "is missing (expected a number)")
        v = raw[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(name, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(name, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.fail(name, f"must be a positive length, got {v}")
        if lo is not None and v < lo:
            raise self.fail(name, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.fail(name, f"must be <= {hi}, got {v}")
        return v

    def vector(self, raw: dict[str, Any], key: str, where: str, n: int) -> tuple[float, ...]:
        name = f"{where}.{key}"
        if key not in raw:
            raise self.fail(name, f"is missing (expected a list of {n} numbers)")
        v = raw[key]
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(name, f"must be a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                raise self.fail(f"{name}[{i}]", f"must be a finite number, got {x!r}")
            out.append(float(x))
        return tuple(out)

    def range_deg(self, raw: dict[str, Any], key: str, where: str, lo: float = -180.0,
                  hi: float = 180.0) -> tuple[float, float]:
        a, b = self.vector(raw, key, where, 2)
        if not (lo <= a < b <= hi):
            raise self.fail(f"{where}.{key}", f"must be [low, high] with {lo} <= low < high <= {hi}"
                            f" degrees, got [{a}, {b}]")
        return (math.radians(a), math.radians(b))


def _parse(raw: dict[str, Any], source: str) -> GloveParams:
    r = _Reader(source)
    meta = r.table(raw, "meta")
    for key in ("name", "version"):
        if not isinstance(meta.get(key), str) or not meta[key]:
            raise r.fail(f"meta.{key}", "is missing (expected a non-empty string)")

    jl = r.table(raw, "joint_limits_deg")
    limits = JointLimits(
        mcp_rad=r.range_deg(jl, "mcp", "joint_limits_deg", 0.0, 180.0),
        pip_rad=r.range_deg(jl, "pip", "joint_limits_deg", 0.0, 180.0),
        dip_rad=r.range_deg(jl, "dip", "joint_limits_deg", 0.0, 180.0),
    )

    digits_raw = r.table(raw, "digits")
    digits: dict[str, LinkageParams] = {}
    for name in DIGITS:
        d = r.table(digits_raw, name, "digits")
        where = f"digits.{name}"
        thumb = name == "thumb"
        lengths = _THUMB_LENGTHS if thumb else _FINGER_LENGTHS
        angles = _THUMB_ANGLES if thumb else _FINGER_ANGLES
        vals: dict[str, float | None] = {k: r.number(d, k, where, positive=True, hi=500.0)
                                         for k in lengths}
        vals.update({k: math.radians(r.number(d, k, where, lo=0.0, hi=90.0)) for k in angles})
        for k in _FINGER_LENGTHS + _FINGER_ANGLES + ("l_c",):
            vals.setdefault(k, None)
        digits[name] = LinkageParams(digit=name, **vals)  # type: ignore[arg-type]

    cmc = r.table(raw, "thumb_cmc")
    act = r.table(raw, "actuators")
    thumb_cmc = ThumbCmcParams(
        p_c0_c1_mm=r.vector(cmc, "p_c0_c1", "thumb_cmc", 3),  # type: ignore[arg-type]
        beta_c1_rad=tuple(math.radians(x) for x in r.vector(cmc, "beta_c1", "thumb_cmc", 3)),  # type: ignore[arg-type]
        p_c1_c2_mm=r.vector(cmc, "p_c1_c2", "thumb_cmc", 3),  # type: ignore[arg-type]
        beta_c2_rad=tuple(math.radians(x) for x in r.vector(cmc, "beta_c2", "thumb_cmc", 3)),  # type: ignore[arg-type]
        l_c2_c3_mm=r.number(cmc, "l_c2_c3", "thumb_cmc", positive=True),
        c1_range_rad=r.range_deg(act, "cmc_range_deg", "actuators"),
        c2_range_rad=r.range_deg(cmc, "c2_range_deg", "thumb_cmc"),
    )
    for k in ("beta_c1", "beta_c2"):
        for i, x in enumerate(cmc[k]):
            if not -360.0 <= x <= 360.0:
                raise r.fail(f"thumb_cmc.{k}[{i}]", f"must be an angle in [-360, 360] degrees, got {x}")

    actuators = ActuatorParams(
        linear_force_max_n=r.number(act, "linear_force_max_n", "actuators", positive=True),
        rotary_torque_max_nm=r.number(act, "rotary_torque_max_nm", "actuators", positive=True),
        linear_damping_n_per_m_s=r.number(act, "linear_damping_n_per_m_s", "actuators", lo=0.0),
        rotary_damping_nm_per_rad_s=math.degrees(
            r.number(act, "rotary_damping_nm_per_deg_s", "actuators", lo=0.0)),
        linear_speed_max_mm_s=r.number(act, "linear_speed_max_mm_s", "actuators", positive=True),
        rotary_speed_max_rad_s=math.radians(
            r.number(act, "rotary_speed_max_deg_s", "actuators", positive=True)),
        release_speed_mm_s=r.number(act, "release_speed_mm_s", "actuators", positive=True),
        encoder_cpr=int(r.number(act, "encoder_cpr", "actuators", positive=True)),
        gear_ratio=r.number(act, "gear_ratio", "actuators", positive=True),
        supply_v=r.number(act, "supply_v", "actuators", positive=True),
        position_force_share=r.number(act, "position_force_share", "actuators", lo=0.0,
                                      hi=1.0),
        force_current_margin=r.number(act, "force_current_margin", "actuators", lo=0.0,
                                      hi=1.0),
    )
    if actuators.position_force_share == 0.0:
        raise r.fail("actuators.position_force_share", "must be a share in (0, 1] of the force "
                     "limit (0 would leave POSITION no current to move a digit), got 0.0")
    if actuators.release_speed_mm_s > actuators.linear_speed_max_mm_s:
        raise r.fail("actuators.release_speed_mm_s", "must not exceed linear_speed_max_mm_s")

    sen = r.table(raw, "sensors")
    sensors = SensorParams(
        fsr_force_max_n=r.number(sen, "fsr_force_max_n", "sensors", positive=True),
        fsr_supply_v=r.number(sen, "fsr_supply_v", "sensors", positive=True),
        fsr_pulldown_ohm=r.number(sen, "fsr_pulldown_ohm", "sensors", positive=True),
        adc_bits=int(r.number(sen, "adc_bits", "sensors", lo=8, hi=16)),
        adc_ref_v=r.number(sen, "adc_ref_v", "sensors", positive=True),
        current_filter_order=int(r.number(sen, "current_filter_order", "sensors", lo=1, hi=8)),
        current_filter_cutoff_hz=r.number(sen, "current_filter_cutoff_hz", "sensors", positive=True),
        current_loop_hz=r.number(sen, "current_loop_hz", "sensors", positive=True),
        telemetry_hz=r.number(sen, "telemetry_hz", "sensors", positive=True),
    )

    lay = r.table(raw, "hand_layout")
    mounts = {}
    for name in DIGITS:
        m = r.table(lay, name, "hand_layout")
        mounts[name] = DigitMount(
            mcp_mm=r.vector(m, "mcp_mm", f"hand_layout.{name}", 3),  # type: ignore[arg-type]
            abduction_rad=r.range_deg(m, "abduction_deg", f"hand_layout.{name}", -45.0, 45.0),
        )
    thumb_c0 = tuple(math.radians(x) for x in r.vector(lay, "thumb_c0_rpy_deg", "hand_layout", 3))
    mass = r.table(raw, "mass")
    return GloveParams(
        name=meta["name"], version=meta["version"], source=source, digits=digits,
        thumb_cmc=thumb_cmc, joint_limits=limits, actuators=actuators, sensors=sensors,
        mounts=mounts, thumb_c0_rpy_rad=thumb_c0,  # type: ignore[arg-type]
        glove_mass_g=r.number(mass, "glove_without_electronics_g", "mass", positive=True),
    )


def design_fields(link: LinkageParams) -> tuple[str, ...]:
    """Names of the Table 2 design variables a digit has (those synthesis may change)."""
    skip = {"digit", "l_p", "l_m", "l_d", "l_c"}
    return tuple(f.name for f in fields(link) if f.name not in skip and getattr(link, f.name)
                 is not None)
