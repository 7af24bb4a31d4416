"""What a calibration produces and how it reaches the glove: the collected pairs, the fit
with its held-out quality and plot data (Figs. 5c, 6b, 7), and the firmware tables.

`apply_table` uploads one table and reads it back; `apply_calibrations` sends every table
of the stored calibrations (a session on freshly booted firmware); `describe_active` says
for the app which calibration each actuator and FSR uses and how old it is.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from glove import protocol as p
from glove.calibration import FitQuality, FsrCalibration, LinearCalibration
from glove.calibration_rig import CalibrationDevice
from glove.device import DeviceError


@dataclass(frozen=True)
class ForcePoint:
    """One load-cell pair of a current sweep."""

    subset: str                # "fit" or "validate"
    angle_rad: float
    level: int
    target_current_a: float
    position: float            # m (linear) or rad (thumb CMC)
    current_a: float
    load_cell_n: float


@dataclass(frozen=True)
class FsrPoint:
    subset: str
    mass_g: float
    placement: int
    raw: int
    conductance_us: float


@dataclass(frozen=True)
class PlotPoint:
    x: float
    measured: float
    fitted: float
    subset: str
    group: str                 # "0°", "20°", or "25 g"
    outlier: bool


@dataclass(frozen=True)
class PlotData:
    """Measured against fitted (Figs. 5c, 6b, 7)."""

    x_label: str
    y_label: str
    points: tuple[PlotPoint, ...]
    curve_x: tuple[float, ...]
    curve_y: tuple[float, ...]


EXTRAPOLATED_ABOVE = 1.05
"""A table reaching past this times the largest measured value says so in its summary."""


@dataclass(frozen=True)
class CalibrationResult:
    procedure: str
    kind: str                  # session-store kind
    target: str                # actuator or FSR name
    table_target: int          # CAL_TABLE target
    calibration: LinearCalibration | FsrCalibration
    quality: FitQuality
    noise_floor_pct: float | None   # repeatability of the readings (MAPE of their scatter)
    model: str
    table_x: tuple[float, ...]
    table_y: tuple[float, ...]
    plot: PlotData
    details: Mapping[str, Any] = field(default_factory=dict)

    @property
    def warnings(self) -> tuple[str, ...]:
        """What a technician should look at before accepting."""
        q, out = self.quality, []
        if self.noise_floor_pct is not None and q.mape_pct > 2.0 * self.noise_floor_pct + 0.5:
            out.append(f"the fit misses the readings by more than their own scatter "
                       f"({q.mape_pct:.1f} % against {self.noise_floor_pct:.1f} %): check "
                       f"that the load cell or weights sat firmly")
        if len(q.outliers) > 0.05 * (q.n_fit + len(q.outliers)):
            out.append(f"{len(q.outliers)} readings were flagged as outliers and left out")
        return tuple(out)

    @property
    def unit(self) -> str:
        """The table's output unit (N, or N·m for the thumb's rotation)."""
        return self.calibration.unit if isinstance(self.calibration, LinearCalibration) \
            else "N"

    @property
    def measured_max(self) -> float:
        """The largest force (torque) the procedure measured and kept (outliers left out),
        in the table's output unit."""
        return max(q.measured for q in self.plot.points if not q.outlier)

    @property
    def table_max(self) -> float:
        """The largest force (torque) the table sent to the glove converts to: above
        `measured_max` it is the fitted curve, not a measurement."""
        return max(self.table_y)

    @property
    def extrapolated(self) -> bool:
        return self.table_max > EXTRAPOLATED_ABOVE * self.measured_max

    def summary(self) -> str:
        q = self.quality
        floor = "" if self.noise_floor_pct is None else \
            f" (reading scatter {self.noise_floor_pct:.2f} %)"
        text = (f"{self.procedure} {self.target}: held-out MAPE {q.mape_pct:.2f} %{floor}, "
                f"max error {q.max_error:.3f} {q.units}, {q.n_fit} fit / {q.n_validate} "
                f"validation pairs, {len(q.outliers)} outliers, model {self.model}")
        if self.extrapolated:
            text += (f". Measured up to {self.measured_max:.2f} {self.unit}; the glove's "
                     f"readings above that, up to {self.table_max:.2f} {self.unit}, follow "
                     f"the fitted curve, unmeasured")
        return text + "".join(f". Warning: {w}" for w in self.warnings)

    def coefficients(self) -> dict[str, Any]:
        """This target's entry in the stored coefficients (JSON numbers, lists, strings)."""
        q = self.quality
        c: dict[str, Any] = {
            "model": self.model, "table_target": self.table_target,
            "table_x": list(self.table_x), "table_y": list(self.table_y),
            "mape_pct": q.mape_pct, "max_error": q.max_error, "n_fit": q.n_fit,
            "n_validate": q.n_validate, "outliers": list(q.outliers),
            "noise_floor_pct": self.noise_floor_pct,
            "measured_max": self.measured_max, "table_max": self.table_max,
            "calibrated_at": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            **dict(self.details)}
        cal = self.calibration
        if isinstance(cal, LinearCalibration):
            c.update(gain_per_a=cal.gain, quadratic_per_a2=cal.quadratic, offset=cal.offset,
                     current_range_a=list(cal.current_range_a), unit=cal.unit)
        else:
            c.update(c_siemens=cal.c_siemens, n=cal.n, curvature_per_n=cal.curvature_per_n,
                     unit="N")
        return c


class CalibrationStore(Protocol):
    """What save() needs of `sessions.store.SessionStore`."""

    def register_glove(self, identity: str, firmware_version: str) -> Any: ...

    def active_calibrations(self, glove_identity: str) -> Mapping[str, Any]: ...

    def add_calibration(self, glove_identity: str, kind: str, coefficients: Mapping[str, Any],
                        *, operator: str, mape_pct: float | None = None,
                        max_error: float | None = None, n_fit: int | None = None,
                        n_validate: int | None = None, activate: bool = True) -> Any: ...



def repeatability_pct(values: list[float], groups: list[Any]) -> float | None:
    """MAPE of readings around their group's mean (the noise a perfect fit still shows)."""
    errs: list[float] = []
    for g in set(groups):
        v = np.array([x for x, k in zip(values, groups, strict=True) if k == g])
        if len(v) < 2 or abs(v.mean()) < 1e-12:
            continue
        errs.extend(np.abs(v - v.mean()) / abs(v.mean()) * math.sqrt(len(v) / (len(v) - 1)))
    return float(np.mean(errs) * 100.0) if errs else None



def max_error_in_store_units(res: CalibrationResult) -> float:
    """The store keeps max_error as the glove reads it: N of actuator force (current_force),
    N·m of thumb torque (current_torque), N on the sensor (fsr). The force and torque fits
    report theirs at the load cell, so theirs is taken on the forces of Eq. 18 and the
    torques of Eq. 19 (the load cell reads about a tenth of an index's actuator force)."""
    if res.kind == "current_torque":
        return float(res.details["max_error_nm"])
    if res.kind == "current_force":
        return float(res.details["max_error_n"])
    return res.quality.max_error


def max_error_unit(kind: str) -> str:
    """The unit of `max_error_in_store_units` for a calibration kind."""
    return "N·m" if kind == "current_torque" else "N"


def apply_table(device: CalibrationDevice, target: int, x: tuple[float, ...],
                y: tuple[float, ...]) -> None:
    """Upload a table and check the firmware holds exactly it (float32)."""
    device.upload_table(target, x, y)
    back = device.calibration_data(p.CalKind.TABLE_READ, target)
    want = np.array([*x, *y], np.float32)
    if len(back) != len(want) or not np.allclose(np.array(back, np.float32), want,
                                                 rtol=1e-6, atol=1e-9):
        raise DeviceError(f"table {target} read back differs from what was sent")


def apply_calibrations(device: CalibrationDevice, calibrations: Mapping[str, Any]) -> list[str]:
    """Send every table of the given stored calibrations (e.g. `store.active_calibrations`)
    to the glove, for a session that starts on a freshly booted firmware. Returns what was
    applied ("current_force:index v3", ...)."""
    applied = []
    for kind, rec in sorted(calibrations.items()):
        section = "sensors" if kind == "fsr" else "actuators"
        for name, entry in sorted(rec.coefficients.get(section, {}).items()):
            apply_table(device, int(entry["table_target"]), tuple(entry["table_x"]),
                        tuple(entry["table_y"]))
            applied.append(f"{kind}:{name} v{rec.version}")
    return applied


@dataclass(frozen=True)
class ActiveCalibration:
    """For the app: which calibration an actuator or FSR uses and how old it is."""

    kind: str
    target: str
    version: int
    mape_pct: float | None
    calibrated_at: str
    age_s: float


def describe_active(calibrations: Mapping[str, Any], now: dt.datetime | None = None
                    ) -> list[ActiveCalibration]:
    now = now or dt.datetime.now(dt.UTC)
    out = []
    for kind, rec in sorted(calibrations.items()):
        section = "sensors" if kind == "fsr" else "actuators"
        for name, entry in sorted(rec.coefficients.get(section, {}).items()):
            at = str(entry.get("calibrated_at", rec.created_at))
            when = dt.datetime.fromisoformat(at.replace("Z", "+00:00"))
            out.append(ActiveCalibration(kind, name, rec.version, entry.get("mape_pct"), at,
                                         max(0.0, (now - when).total_seconds())))
    return out

