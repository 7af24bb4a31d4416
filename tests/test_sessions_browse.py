"""Read-only browsing with Datasette: tables as JSON, every write refused, the file untouched."""

from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import datasette  # noqa: E402,F401  # a dev dependency: missing, this module fails, not skips
import pytest

from sessions import SessionStore
from sessions.browse import metadata, served_file, wal_pending
from sessions.synthetic import demo_history

START_TIMEOUT_S = 30.0
REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _get(url: str) -> tuple[int, dict | list]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def db(tmp_path) -> Path:
    path = tmp_path / "clinic.db"
    with SessionStore(path) as s:
        demo_history(s, "P-0001", n_sessions=1)
        s.register_glove("sim", "n/a")
    return path


def test_datasette_serves_tables_and_refuses_writes(db, tmp_path) -> None:
    before = _sha256(db)
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    log = (tmp_path / "datasette.log").open("wb")  # a file: a full pipe would stall it
    proc = subprocess.Popen([sys.executable, "-m", "sessions.browse", "--db", str(db),
                             "--host", "127.0.0.1", "--port", str(port)],
                            stdout=log, stderr=subprocess.STDOUT, env=env)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            assert proc.poll() is None, (tmp_path / "datasette.log").read_text()
            try:
                status, dbs = _get(f"{base}/-/databases.json")
                break
            except OSError:
                assert time.monotonic() < deadline, "datasette did not start in time"
                time.sleep(0.2)
        assert status == 200
        (info,) = dbs
        assert info["name"] == "clinic" and info["is_mutable"] is False  # opened immutable

        status, gloves = _get(f"{base}/clinic/gloves.json?_shape=array")
        assert status == 200
        assert {g["identity"]: g["firmware_version"] for g in gloves} == {
            "demo-glove": "1.0.0", "sim": None}
        status, faults = _get(f"{base}/clinic/faults.json?_shape=array")
        assert {f["name"] for f in faults} >= {"OVER_FORCE", "STALL"}
        status, rows = _get(f"{base}/clinic.json?_shape=array&sql="
                            "select+t_us,+t_s+from+samples+where+trial_id=1+order+by+t_us")
        assert status == 200 and rows[:2] == [{"t_us": 0, "t_s": 0.0},
                                              {"t_us": 100000, "t_s": 0.1}]

        for sql in ("DELETE+FROM+gloves", "UPDATE+patients+SET+notes='x'",
                    "INSERT+INTO+modes+VALUES(9,'X')"):
            status, err = _get(f"{base}/clinic.json?sql={sql}")
            assert status == 400 and "SELECT" in err["error"], err
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        log.close()
    assert _sha256(db) == before
    assert not wal_pending(db)
    with SessionStore(db, readonly=True) as s:
        assert s.get_glove("sim").firmware_version is None


def test_open_database_is_refused_or_served_as_snapshot(db) -> None:
    with SessionStore(db) as live:  # the app recording: the WAL holds its pages
        live.log_event(1, "note", "while browsing")
        assert wal_pending(db)
        with pytest.raises(SystemExit, match="--snapshot"):
            with served_file(db, snapshot=False):
                pass
        with served_file(db, snapshot=True) as copy:
            assert copy != db
            with SessionStore(copy, readonly=True) as snap:
                assert snap.events(session_id=1)[-1].detail == "while browsing"
        assert not copy.exists()


def test_metadata_names_every_table_with_units(db) -> None:
    meta = metadata(db)["databases"]["clinic"]["tables"]
    assert {"samples", "trials", "modes", "faults", "samples_named", "sample_faults"} <= set(meta)
    assert meta["samples"]["columns"]["t_us"] == "µs"
    assert meta["samples"]["columns"]["index_force_n"] == "N"
    assert all(t["description"] for t in meta.values())
