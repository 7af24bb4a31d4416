"""The database (with its WAL, shared-memory and lock files) and every export are readable
by the service account alone: 0600 files in 0700 folders, whatever the umask."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from sessions import SessionStore, export
from sessions.export import have_parquet
from sessions.synthetic import demo_history


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture()
def open_umask() -> Iterator[None]:
    """The worst umask (0): nothing is narrowed by the process, only by the code."""
    old = os.umask(0)
    yield
    os.umask(old)


def test_new_database_and_its_folders_are_private(tmp_path, open_umask):
    db = tmp_path / "a" / "b" / "sessions.db"
    with SessionStore(db) as store:
        demo_history(store, "P-0001", n_sessions=1)
        files = [db, Path(f"{db}-wal"), Path(f"{db}-shm"), Path(f"{db}.lock")]
        assert all(f.exists() for f in files)
        assert {f.name: mode(f) for f in files} == {f.name: 0o600 for f in files}
    assert mode(tmp_path / "a") == mode(tmp_path / "a" / "b") == 0o700


def test_a_database_others_could_read_is_narrowed(tmp_path, open_umask):
    db = tmp_path / "old.db"
    SessionStore(db).close()
    os.chmod(db, 0o644)
    SessionStore(db).close()
    assert mode(db) == 0o600


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_exports_are_private(tmp_path, open_umask, fmt):
    if fmt == "parquet" and not have_parquet():
        pytest.skip("pyarrow is not installed")
    with SessionStore(tmp_path / "s.db") as store:
        demo_history(store, "P-0001", n_sessions=1)
        out = tmp_path / "exports" / "P-0001"
        (out / "sessions.csv").parent.mkdir(parents=True)
        os.chmod(out, 0o700)
        (out / f"sessions.{fmt}").write_text("an older export\n")
        os.chmod(out / f"sessions.{fmt}", 0o644)   # rewritten: narrowed too
        files = export(store, out, patient_code="P-0001", fmt=fmt, exported_by="t1")  # type: ignore[arg-type]
    assert len(files) > 3
    assert {p.name: mode(p) for p in files.values()} == {p.name: 0o600 for p in files.values()}
    fresh = tmp_path / "new" / "dir"
    with SessionStore(tmp_path / "s.db") as store:
        export(store, fresh, patient_code="P-0001", exported_by="t1")
    assert mode(tmp_path / "new") == mode(fresh) == 0o700
