"""The firmware's C++ unit tests (ctest: framing, control, firmware core, fuzz under sanitizers)
and its generated headers, run from pytest so `make test` covers them."""

from __future__ import annotations

import subprocess

import pytest

from firmware import codegen
from firmware.build import build_firmware


@pytest.fixture(scope="session")
def build_dir():
    return build_firmware()


@pytest.mark.parametrize("name", ["test_framing", "test_control", "test_firmware", "test_fuzz"])
def test_cpp_unit_tests_pass(build_dir, name):
    proc = subprocess.run(["ctest", "--output-on-failure", "-R", f"^{name}$"], cwd=build_dir,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "100% tests passed" in proc.stdout


def test_generated_headers_are_fresh():
    for path, text in codegen.generated().items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path} is stale: run `python -m firmware.codegen` and commit it")
