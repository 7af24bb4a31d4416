"""The Review tab's trial plot: each digit's planned (dashed) against measured force, the
device's limit as a line, and a cursor at the replay time.

Pure functions that build the uPlot series, scales and data, so a test reads exactly what
the plot draws. The y axes are fixed from 0 to a little above the device's limit (never
auto-scaled to 12.4-13 N, which turns sensor noise into cliffs), and the force and torque
axes share that proportion, so the one limit line marks both digits' and the thumb
rotation's limit. viser's uPlot cursor follows the mouse only, so the replay cursor is a
series of its own: a vertical line from two points at the replay time.
"""

from __future__ import annotations

import numpy as np
from viser import uplot

from app.panels.base import PLOT_COLORS
from app.words import actuator_label
from glove.device import ACTUATORS, ROTARY
from glove.limits import DeviceLimits

HEADROOM = 1.1
"""The y axes run to 110 % of the device's limit: a force over the limit shows above its
line instead of being cut off at the top."""
LIMIT_COLOR = "#b00020"
CURSOR_COLOR = "#222222"
LIMIT_LABEL = "glove's limit"
CURSOR_LABEL = "replay time"


def trial_plot_series(limits: DeviceLimits) -> tuple[uplot.Series, ...]:
    """Time, then planned and measured per digit (digits named as a therapist says them),
    the limit line and the replay cursor."""
    limit_label = (f"{LIMIT_LABEL} ({limits.linear_force_max_n:g} N; thumb rotation "
                   f"{limits.rotary_torque_max_nm:g} N·m)")
    digits = tuple(
        uplot.Series(label=f"{actuator_label(a)} {k}", stroke=PLOT_COLORS[i],
                     dash=(6, 4) if k == "planned" else (), width=1.5 if k == "planned" else 2,
                     scale="tq" if i == ROTARY else "n")
        for i, a in enumerate(ACTUATORS) for k in ("planned", "measured"))
    return (uplot.Series(label="time (s)"), *digits,
            uplot.Series(label=limit_label, stroke=LIMIT_COLOR, width=1.5, dash=(2, 3),
                         scale="n"),
            uplot.Series(label=CURSOR_LABEL, stroke=CURSOR_COLOR, width=2, scale="n"))


def trial_plot_scales(limits: DeviceLimits) -> dict[str, uplot.Scale]:
    """x from the data; force 0 to HEADROOM x the linear limit, torque in proportion."""
    return {"x": {"time": False, "auto": True},
            "n": {"auto": False, "range": (0.0, HEADROOM * limits.linear_force_max_n)},
            "tq": {"auto": False, "range": (0.0, HEADROOM * limits.rotary_torque_max_nm)}}


def trial_plot_axes(limits: DeviceLimits) -> tuple[uplot.Axis, ...]:
    del limits  # the legend's limit line names them
    return ({"label": "time since the grasp began (s)"},
            {"label": "finger force (N)", "scale": "n"},
            {"label": "thumb rotation (N·m)", "scale": "tq", "side": 1,
             "grid": {"show": False}})


def trial_plot_data(t_s: np.ndarray, planned: np.ndarray, measured: np.ndarray,
                    limits: DeviceLimits, cursor_t_s: float) -> tuple[np.ndarray, ...]:
    """The plot's columns in `trial_plot_series` order. `t_s` (n,) from the trial's start;
    planned, measured (n, 6) in N and N·m (planned NaN where a digit held a position).

    The cursor's two points sit at `cursor_t_s` (clipped to the trial), inserted into the
    time column where they fall (uPlot's x must stay sorted); the other series take their
    value there by linear interpolation, so no line breaks at the cursor. Everywhere else
    the cursor column is NaN, which uPlot does not draw."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f"t_s: expected a 1-D time column of 2 or more samples, got shape "
                         f"{t.shape}")
    for name, a in (("planned", planned), ("measured", measured)):
        if np.shape(a) != (len(t), len(ACTUATORS)):
            raise ValueError(f"{name}: expected shape ({len(t)}, {len(ACTUATORS)}), got "
                             f"{np.shape(a)}")
    if not np.isfinite(cursor_t_s):
        raise ValueError(f"cursor_t_s: expected a finite time, got {cursor_t_s!r}")
    tc = float(np.clip(cursor_t_s, t[0], t[-1]))
    k = int(np.searchsorted(t, tc, side="right"))
    x = np.insert(t, [k, k], tc)

    def at_cursor(column: np.ndarray) -> np.ndarray:
        col = np.asarray(column, dtype=np.float64)
        v = float(np.interp(tc, t, col))
        return np.insert(col, [k, k], v)

    cols: list[np.ndarray] = [x]
    for i in range(len(ACTUATORS)):
        cols += [at_cursor(planned[:, i]), at_cursor(measured[:, i])]
    cols.append(np.full(len(x), limits.linear_force_max_n))
    cursor = np.full(len(x), np.nan)
    cursor[k], cursor[k + 1] = 0.0, HEADROOM * limits.linear_force_max_n
    cols.append(cursor)
    return tuple(cols)


def cursor_time_s(data: tuple[np.ndarray, ...]) -> float:
    """Where a plot built by `trial_plot_data` draws its cursor (what a test reads back)."""
    drawn = np.flatnonzero(np.isfinite(data[-1]))
    if len(drawn) != 2 or data[0][drawn[0]] != data[0][drawn[1]]:
        raise ValueError("data: expected the cursor column to hold two points at one time")
    return float(data[0][drawn[0]])
