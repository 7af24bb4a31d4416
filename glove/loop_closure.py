"""Reference solver: the RCHM digit solved numerically from its loop-closure equations.

An independent check of the closed form in `glove.slider_crank` / `glove.kinematics`: each
chain is posed as two points (slider on the rack plane, crank pin on the next link) whose
distance must equal the connector length, and solved with a bracketing root finder. It is
slow (scalar, per stroke) and used by tests and the benchmark, not at run time.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from glove.params import LinkageParams
from glove.slider_crank import SliderCrank

_XTOL = 1e-14


def _closure(chain: SliderCrank, slider_x_mm: float, theta_rad: float) -> float:
    """|slider - pin| - l for the slider at x on the rack plane and the next link at theta."""
    pin = chain.h_mm * np.array([math.cos(chain.alpha_rad + theta_rad),
                                 math.sin(chain.alpha_rad + theta_rad)])
    slider = np.array([slider_x_mm, chain.h_mm])
    return float(np.hypot(*(slider - pin)) - chain.l_mm)


def rest_slider_mm(chain: SliderCrank) -> float:
    """Slider position at theta = 0, behind the pin (x < pin x), found numerically."""
    pin_x = chain.h_mm * math.cos(chain.alpha_rad)
    return brentq(lambda x: _closure(chain, x, 0.0), pin_x - 2.0 * chain.l_mm - chain.h_mm,
                  pin_x, xtol=_XTOL)


def angle_for_travel(chain: SliderCrank, travel_mm: float, theta_max_rad: float = math.pi
                     ) -> float:
    """Joint angle at which the slider, moved back by `travel_mm`, closes the loop."""
    if travel_mm == 0.0:
        return 0.0
    x = rest_slider_mm(chain) - travel_mm
    grid = np.linspace(0.0, theta_max_rad, 721)
    vals = [_closure(chain, x, t) for t in grid]
    # Moving the slider back stretches the connector until the link turns; the first sign
    # change from the stretched side is the branch continuous with theta = 0.
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:], strict=True):
        if fa > 0.0 >= fb:
            return brentq(lambda t: _closure(chain, x, t), a, b, xtol=_XTOL)
    raise ValueError(f"no loop closure for travel {travel_mm} mm")


def travel_for_angle(chain: SliderCrank, theta_rad: float) -> float:
    """Slider travel needed for joint angle theta (numerically, behind-pin branch)."""
    pin_x = chain.h_mm * math.cos(chain.alpha_rad + theta_rad)
    x = brentq(lambda x: _closure(chain, x, theta_rad), pin_x - 2.0 * chain.l_mm - chain.h_mm,
               pin_x, xtol=_XTOL)
    return rest_slider_mm(chain) - x


def solve_digit(link: LinkageParams, stroke_mm: float) -> tuple[float, float, float]:
    """MCP, PIP, DIP angles (rad) for one stroke, from loop closures alone."""
    from glove.kinematics import DigitChains

    ch = DigitChains.of(link)
    mcp = angle_for_travel(ch.mcp_drive, stroke_mm)
    rack1 = travel_for_angle(ch.mcp_measure, mcp)
    if ch.pip_drive is None:
        return mcp, 0.0, angle_for_travel(ch.dip_drive, rack1)
    assert ch.pip_measure is not None
    pip = angle_for_travel(ch.pip_drive, rack1)
    rack2 = travel_for_angle(ch.pip_measure, pip)
    return mcp, pip, angle_for_travel(ch.dip_drive, rack2)


def fingertip_mm(link: LinkageParams, angles: tuple[float, float, float]) -> np.ndarray:
    """Eq. 1 by summing link vectors one at a time (independent of the vectorized form)."""
    lengths = (link.l_p, link.l_m or 0.0, link.l_d)
    pos = np.zeros(2)
    heading = 0.0
    for length, angle in zip(lengths, angles, strict=True):
        heading += angle
        pos = pos + length * np.array([math.cos(heading), math.sin(heading)])
    return pos
