"""The Review tab's trial plot data: the cursor's vertical line sits at the replay time, the
other series keep their samples and pass through the cursor without a break, the y axes are
fixed from 0 to a little above the device's limit, and bad inputs are refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from app.trial_plot import (
    HEADROOM,
    cursor_time_s,
    trial_plot_data,
    trial_plot_scales,
    trial_plot_series,
)
from app.words import RAW_IDENTIFIERS
from glove.device import ACTUATORS
from glove.limits import limits_of


@pytest.fixture()
def lim(params):
    return limits_of(params)


def _trial(n: int = 11):
    t = np.linspace(0.0, 1.0, n)
    measured = np.outer(t, np.arange(1, len(ACTUATORS) + 1, dtype=float))
    planned = measured + 0.5
    planned[:3, 2] = np.nan          # a digit holding a position has no planned force
    return t, planned, measured


@pytest.mark.parametrize("at_s", [0.0, 0.35, 0.5, 1.0])
def test_the_cursor_is_a_vertical_line_at_the_replay_time(lim, at_s):
    t, planned, measured = _trial()
    data = trial_plot_data(t, planned, measured, lim, at_s)
    assert len(data) == len(trial_plot_series(lim))
    assert all(len(c) == len(t) + 2 for c in data)
    assert np.all(np.diff(data[0]) >= 0)              # uPlot's x stays sorted
    assert cursor_time_s(data) == at_s
    drawn = data[-1][np.isfinite(data[-1])]
    assert list(drawn) == [0.0, HEADROOM * lim.linear_force_max_n]
    assert np.all(data[-2] == lim.linear_force_max_n)  # the limit line
    # Every recorded sample is still there; at the cursor, the measured line's own value.
    keep = np.ones(len(data[0]), bool)
    keep[np.flatnonzero(np.isfinite(data[-1]))] = False
    for i in range(len(ACTUATORS)):
        np.testing.assert_array_equal(data[2 + 2 * i][keep], measured[:, i])
        at = data[2 + 2 * i][~keep]
        assert at == pytest.approx([at_s * (i + 1)] * 2)


def test_the_cursor_is_clipped_to_the_trial_and_nan_is_refused(lim):
    t, planned, measured = _trial()
    assert cursor_time_s(trial_plot_data(t, planned, measured, lim, 7.0)) == 1.0
    assert cursor_time_s(trial_plot_data(t, planned, measured, lim, -1.0)) == 0.0
    with pytest.raises(ValueError, match="cursor_t_s"):
        trial_plot_data(t, planned, measured, lim, float("nan"))
    with pytest.raises(ValueError, match="planned"):
        trial_plot_data(t, planned[:, :3], measured, lim, 0.5)
    with pytest.raises(ValueError, match="t_s"):
        trial_plot_data(t[:1], planned[:1], measured[:1], lim, 0.5)


def test_the_axes_are_fixed_from_zero_to_above_the_limit_and_labelled_plainly(lim):
    scales = trial_plot_scales(lim)
    assert scales["n"]["range"] == (0.0, HEADROOM * lim.linear_force_max_n)
    assert scales["tq"]["range"] == (0.0, HEADROOM * lim.rotary_torque_max_nm)
    assert scales["n"]["auto"] is False and scales["tq"]["auto"] is False
    labels = " ".join(str(s.get("label", "")) for s in trial_plot_series(lim))
    assert not [r for r in RAW_IDENTIFIERS if r in labels], labels
    assert "Index measured" in labels and "Thumb rotation planned" in labels
