"""The Review tab's comparison plots of a glove trial with its replay in the simulation:
each finger's measured stroke or force on the glove (solid) against the simulation's
(dashed), the same commands sent to both, on the patient's identified hand.

Pure functions that build the uPlot series, scales and data, like `app.trial_plot`. The y
axes are fixed: stroke from 0 to the longest finger stroke, force from 0 to a little above
the device's limit; the thumb's rotation, in other units, is in the table beside them.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from viser import uplot

from app.panels.base import PLOT_COLORS
from app.trial_plot import HEADROOM
from app.words import actuator_label
from glove.device import LINEAR
from glove.limits import DeviceLimits
from glove.params import DIGITS

Quantity = Literal["stroke", "force"]
QUANTITIES: tuple[Quantity, ...] = ("stroke", "force")
_AXIS = {"stroke": "finger stroke (mm)", "force": "finger force (N)"}
_SCALE = {"stroke": 1e3, "force": 1.0}     # stored SI -> plotted units (m -> mm; N)


def replay_plot_series(quantity: Quantity) -> tuple[uplot.Series, ...]:
    """Time, then per finger the glove's and the simulation's."""
    _check(quantity)
    return (uplot.Series(label="time (s)"), *(
        uplot.Series(label=f"{actuator_label(d)} {k}", stroke=PLOT_COLORS[i],
                     dash=(6, 4) if k == "simulation" else (),
                     width=1.5 if k == "simulation" else 2)
        for i, d in enumerate(DIGITS) for k in ("glove", "simulation")))


def replay_plot_scales(limits: DeviceLimits, quantity: Quantity) -> dict[str, uplot.Scale]:
    _check(quantity)
    top = (max(limits.stroke_max_m) * 1e3 if quantity == "stroke"
           else HEADROOM * limits.linear_force_max_n)
    return {"x": {"time": False, "auto": True}, "y": {"auto": False, "range": (0.0, top)}}


def replay_plot_axes(quantity: Quantity) -> tuple[uplot.Axis, ...]:
    _check(quantity)
    return ({"label": "time since the grasp began (s)"}, {"label": _AXIS[quantity]})


def replay_plot_data(t_s: np.ndarray, glove: np.ndarray, simulation: np.ndarray,
                     quantity: Quantity) -> tuple[np.ndarray, ...]:
    """The plot's columns in `replay_plot_series` order from `t_s` (n,) and the glove's and
    the simulation's (n, 6) stroke (m) or force (N; the thumb's rotation is not drawn)."""
    _check(quantity)
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f"t_s: expected a 1-D time column of 2 or more samples, got shape "
                         f"{t.shape}")
    for name, a in (("glove", glove), ("simulation", simulation)):
        if np.ndim(a) != 2 or np.shape(a)[0] != len(t) or np.shape(a)[1] <= max(LINEAR):
            raise ValueError(f"{name}: expected shape ({len(t)}, 6), got {np.shape(a)}")
    k = _SCALE[quantity]
    cols: list[np.ndarray] = [t]
    for i in LINEAR:
        cols += [np.asarray(glove, float)[:, i] * k, np.asarray(simulation, float)[:, i] * k]
    return tuple(cols)


def _check(quantity: str) -> None:
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity: expected one of {', '.join(QUANTITIES)}, got "
                         f"{quantity!r}")
