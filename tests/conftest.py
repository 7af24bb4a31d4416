"""Shared fixtures: glove parameters, a live app, and real headless Chromium."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from glove.params import GloveParams, load_params

CHROMIUM = os.environ.get("EXOGLOVE_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"


@pytest.fixture(scope="session")
def params() -> GloveParams:
    return load_params()


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def _chromium_browser() -> Iterator[object]:
    """One real Chromium (Debian's package) driven by Playwright, for the whole run."""
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        pytest.fail(f"Chromium not found at {CHROMIUM}: apt-get install chromium "
                    "(browser tests are part of the suite and must not be skipped)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture()
def chromium(_chromium_browser: Any) -> Iterator[object]:
    """The shared Chromium, with every page a test opened closed after it. A page left open
    keeps rendering its 3D view in software (WebGL without a GPU) and reconnecting to its
    stopped server, so pages piling up over a run would load the box and slow every later
    browser test: a Stop press that takes seconds to arrive is one such test's failure."""
    browser = _chromium_browser
    before = set(browser.contexts)
    yield browser
    for context in browser.contexts:
        if context not in before:
            context.close()


@pytest.fixture(scope="session")
def firmware_built() -> Path:
    """Build the firmware host targets (the emulator) once, before an app connects to it:
    on a fresh clone the first build takes a minute or more."""
    from firmware.build import build_firmware

    return build_firmware()
