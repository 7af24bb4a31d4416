"""The firmware's C++ unit tests (ctest: framing, control, firmware core, fuzz under sanitizers)
and its generated headers, run from pytest so `make test` covers them."""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np
import pytest

from firmware import codegen
from firmware.build import build_firmware
from glove.params import default_params


@pytest.fixture(scope="session")
def build_dir():
    return build_firmware()


@pytest.mark.parametrize("name", ["test_framing", "test_control", "test_firmware", "test_fuzz"])
def test_cpp_unit_tests_pass(build_dir, name):
    proc = subprocess.run(["ctest", "--output-on-failure", "-R", f"^{name}$"], cwd=build_dir,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "100% tests passed" in proc.stdout


@pytest.mark.numerics
def test_generated_headers_are_fresh():
    for path, text in codegen.generated().items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path} is stale: run `python -m firmware.codegen` and commit it")


def _perturbed(obj, rng: np.random.Generator, rel: float):
    """`obj` with every float in its dataclass tree scaled by 1 + rel * (random sign)."""
    if isinstance(obj, bool) or isinstance(obj, int | str) or obj is None:
        return obj
    if isinstance(obj, float):
        return obj * (1.0 + rel * rng.choice((-1.0, 1.0)))
    if isinstance(obj, tuple):
        return tuple(_perturbed(v, rng, rel) for v in obj)
    if isinstance(obj, dict):
        return {k: _perturbed(v, rng, rel) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj):
        return dataclasses.replace(obj, **{f.name: _perturbed(getattr(obj, f.name), rng, rel)
                                           for f in dataclasses.fields(obj)})
    raise TypeError(f"cannot perturb {type(obj).__name__}")


@pytest.mark.numerics
@pytest.mark.parametrize("seed", range(5))
def test_generated_params_text_survives_last_bit_differences(seed):
    # Another machine's float64 path (BLAS, libm, CPU features) lands within ~1e-15 of ours;
    # the header must read the same there, or the freshness check fails on that machine.
    base = default_params()
    moved = _perturbed(base, np.random.default_rng(seed), 1e-15)
    assert moved.digit("index").l_p != base.digit("index").l_p   # the perturbation is real
    assert codegen.params_header(moved) == codegen.params_header(base)
