"""Shared fixtures: glove parameters, a live app, and real headless Chromium."""

from __future__ import annotations

import fcntl
import os
import shutil
import sqlite3
import subprocess
import sys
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


def _calibrate(db: Path, *procedure: str) -> None:
    done = subprocess.run([sys.executable, "-m", "app.cli", "calibrate", "--glove", "emulator",
                           "--db", str(db), "--operator", "tech", "--json", *procedure],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr


def copy_db(src: Path, dst: Path) -> None:
    """Copy an SQLite store whole (the backup API: safe whatever its journal mode)."""
    a, b = sqlite3.connect(src), sqlite3.connect(dst)
    try:
        a.backup(b)
    finally:
        a.close()
        b.close()


def _calibrate_stores(folder: Path) -> dict[str, Path]:
    torque, both = folder / "torque.db", folder / "both.db"
    for db in (torque, both):
        db.unlink(missing_ok=True)      # a half-made store of a worker whose calibration failed
    _calibrate(torque, "--procedure", "current-torque")
    copy_db(torque, both)
    _calibrate(both, "--procedure", "current-force", "--digit", "middle")
    return {"torque": torque, "both": both}


@pytest.fixture(scope="session")
def _calibrated_stores(tmp_path_factory: pytest.TempPathFactory, firmware_built: Path,
                       worker_id: str) -> dict[str, Path]:
    """A technician calibrated the emulated glove beforehand, with the real procedures, once
    for the whole run (each takes a minute or two, in real time): the thumb's
    current->torque ("torque"), then the middle finger's current->force too, shared by the
    five identical linear actuators as in the paper ("both"). Tests get copies, never these.

    Under xdist the workers share one calibration: the first to need it makes it in the
    run's own temporary folder (the parent of every worker's, new for each run) while the
    others wait on its lock, rather than each calibrating beside the others' tests."""
    del firmware_built
    if worker_id == "master":
        return _calibrate_stores(tmp_path_factory.mktemp("calibrated"))
    folder = tmp_path_factory.getbasetemp().parent / "calibrated"
    folder.mkdir(exist_ok=True)
    done = folder / "done"
    with open(folder / "lock", "w") as lock:      # closed, it is released
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            _calibrate_stores(folder)
            done.touch()
    return {"torque": folder / "torque.db", "both": folder / "both.db"}


@pytest.fixture()
def calibrated_db(_calibrated_stores: dict[str, Path], tmp_path: Path) -> Path:
    """A clinic's store whose emulated glove is calibrated for grasps (force and torque)."""
    db = tmp_path / "calibrated.db"
    copy_db(_calibrated_stores["both"], db)
    return db


@pytest.fixture()
def torque_calibrated_db(_calibrated_stores: dict[str, Path], tmp_path: Path) -> Path:
    """A clinic's store whose emulated glove has only its thumb torque calibrated."""
    db = tmp_path / "torque_calibrated.db"
    copy_db(_calibrated_stores["torque"], db)
    return db
