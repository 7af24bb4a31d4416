"""Link meshes: one closed solid per glove part, sized from the parameters."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from glove.meshes import digit_parts, glove_parts
from glove.params import DIGITS

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py


def test_every_part_is_a_closed_solid(params):
    parts = glove_parts(params)
    names = {p.name for p in parts}
    for digit in DIGITS:
        assert f"{digit}_housing" in names and f"{digit}_proximal_link" in names
    for p in parts:
        assert p.mesh.is_volume, p.name
        assert np.all(np.isfinite(p.mesh.vertices))


def test_links_sized_from_parameters(params):
    parts = {p.name: p for p in digit_parts(params, "middle")}
    ext = parts["middle_proximal_link"].mesh.bounds
    assert np.isclose(ext[1][0] - max(ext[0][0], 0.0), params.digit("middle").l_p, atol=2.5)
    longer = dataclasses.replace(params, digits={**params.digits, "middle": dataclasses.replace(
        params.digit("middle"), l_p=70.0)})
    ext2 = {p.name: p for p in digit_parts(longer, "middle")}["middle_proximal_link"].mesh.bounds
    assert np.isclose((ext2[1][0] - ext[1][0]), 13.0, atol=1e-6)
