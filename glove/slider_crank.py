"""The offset slider-crank of one RCHM joint, in the reading of DESIGN.md (damaged Eqs. 2-7).

At each joint the slider (lead-screw nut or rack) runs on the rack mid-plane at height h
above the joint axis; a connector of length l joins it to a crank pin at radius h on the
next link, at angle phi = alpha + theta from that link's axis. With the joint at the origin
and the link along x, the slider sits at (s, h) and the pin at h·(cos phi, sin phi), so

    (s - h cos phi)^2 + h^2 (1 - sin phi)^2 = l^2
    s(theta) = h cos(phi) - sqrt(l^2 - h^2 (1 - sin phi)^2)      (slider behind the pin)

and the slider displacement is d(theta) = s(0) - s(theta). The same loop equation solved for
phi given s is a cos + b sin = c with a = s h, b = h^2, c = (s^2 + 2 h^2 - l^2) / 2, which
gives the closed-form inverse. The mechanism assembles only where l >= h (1 - sin phi);
elsewhere these functions report it instead of returning NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class AssemblyError(ValueError):
    """The connector is too short for the requested pose: the linkage does not assemble."""


@dataclass(frozen=True)
class SliderCrank:
    """One driving (i = 1) or measuring (i = 2) chain: crank radius h, connector l, angle alpha."""

    h_mm: float
    l_mm: float
    alpha_rad: float

    def assembly_margin_mm2(self, theta_rad: ArrayLike) -> FloatArray:
        """l^2 - h^2 (1 - sin phi)^2: positive where the linkage assembles at theta."""
        phi = self.alpha_rad + np.asarray(theta_rad, dtype=float)
        return self.l_mm**2 - (self.h_mm * (1.0 - np.sin(phi))) ** 2

    def assembles(self, theta_rad: ArrayLike) -> NDArray[np.bool_]:
        return self.assembly_margin_mm2(theta_rad) > 0.0

    def slider_mm(self, theta_rad: ArrayLike) -> FloatArray:
        """Slider position s along the link (mm); raises AssemblyError where it cannot assemble."""
        theta = np.asarray(theta_rad, dtype=float)
        margin = self.assembly_margin_mm2(theta)
        if np.any(margin <= 0.0):
            bad = np.degrees(np.atleast_1d(theta)[np.atleast_1d(margin <= 0.0)][0])
            raise AssemblyError(
                f"connector l={self.l_mm:.3f} mm is too short at theta={bad:.3f} deg "
                f"(h={self.h_mm:.3f} mm, alpha={np.degrees(self.alpha_rad):.3f} deg)")
        phi = self.alpha_rad + theta
        return self.h_mm * np.cos(phi) - np.sqrt(margin)

    def displacement_mm(self, theta_rad: ArrayLike) -> FloatArray:
        """d(theta) = s(0) - s(theta): slider travel that produces joint angle theta."""
        return self.slider_mm(0.0) - self.slider_mm(theta_rad)

    def ddisp_dtheta_mm(self, theta_rad: ArrayLike) -> FloatArray:
        """d'(theta) in mm/rad; positive on the monotonic branch."""
        theta = np.asarray(theta_rad, dtype=float)
        margin = self.assembly_margin_mm2(theta)
        if np.any(margin <= 0.0):
            raise AssemblyError("derivative requested where the linkage does not assemble")
        phi = self.alpha_rad + theta
        h = self.h_mm
        return h * np.sin(phi) + h**2 * (1.0 - np.sin(phi)) * np.cos(phi) / np.sqrt(margin)

    def angle_rad(self, displacement_mm: ArrayLike) -> FloatArray:
        """Closed-form inverse of displacement_mm on the branch through theta = 0.

        Returns the joint angle theta; raises AssemblyError for a travel no pose reaches.
        """
        d = np.asarray(displacement_mm, dtype=float)
        h, l_ = self.h_mm, self.l_mm
        s = float(self.slider_mm(0.0)) - d
        c = 0.5 * (s**2 + 2.0 * h**2 - l_**2)
        r = h * np.sqrt(s**2 + h**2)
        ratio = c / r
        if np.any(np.abs(ratio) > 1.0):
            raise AssemblyError(f"slider travel outside what the linkage reaches "
                                f"(h={h:.3f} mm, l={l_:.3f} mm)")
        psi = np.arctan2(h, s)
        # The slider-behind-pin branch satisfies s <= h cos(phi); of the two roots of
        # a cos + b sin = c it is the one with phi - psi = -acos(c / r).
        phi = psi - np.arccos(np.clip(ratio, -1.0, 1.0))
        theta = phi - self.alpha_rad
        return np.where(np.abs(theta) < 1e-15, 0.0, theta)
