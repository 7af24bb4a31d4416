"""Operator accounts (issue 21): scrypt hashes, never the secret; sign-in checks; the CLI
that adds them; every trial and event names its operator."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from sessions import store_operators
from sessions.errors import SessionStoreError
from sessions.store import SessionStore
from sessions.store_operators import hash_secret, secret_matches

SECRET = "correct horse 42"


@pytest.fixture
def store(tmp_path):
    with SessionStore(tmp_path / "s.db") as s:
        yield s


def test_an_account_keeps_a_scrypt_hash_and_never_the_secret(store, tmp_path) -> None:
    op = store.add_operator("A. Engineer", "engineer", SECRET)
    assert (op.name, op.role, op.engineer, op.disabled_at) == ("A. Engineer", "engineer", True,
                                                               None)
    stored = store.db.execute("SELECT secret_hash FROM operators").fetchone()[0]
    assert stored.startswith("scrypt$16384$8$1$") and SECRET not in stored
    store.close()
    assert SECRET.encode() not in (tmp_path / "s.db").read_bytes()


def test_sign_in_checks_the_secret_and_the_account(store) -> None:
    store.add_operator("T. Therapist", "therapist", SECRET)
    assert store.verify_operator("T. Therapist", SECRET).role == "therapist"
    assert store.verify_operator("t. therapist", SECRET) is not None   # names ignore case
    assert store.verify_operator("T. Therapist", SECRET + "x") is None
    assert store.verify_operator("Nobody", SECRET) is None
    assert store.verify_operator("T. Therapist", "") is None
    store.disable_operator("T. Therapist")
    assert store.verify_operator("T. Therapist", SECRET) is None
    assert store.operators() == [] and len(store.operators(include_disabled=True)) == 1


def test_an_unknown_name_costs_the_same_scrypt_run(store, monkeypatch) -> None:
    """The time of an answer must not tell which names have accounts: each check runs
    scrypt once, with the same cost, whether the name exists or not."""
    store.add_operator("T. Therapist", "therapist", SECRET)
    runs: list[tuple[int, int, int]] = []
    real = store_operators._scrypt

    def counted(secret: str, salt: bytes, n: int, r: int, p: int) -> bytes:
        runs.append((n, r, p))
        return real(secret, salt, n, r, p)

    monkeypatch.setattr(store_operators, "_scrypt", counted)
    for name, secret in (("T. Therapist", "wrong password"), ("Nobody", "wrong password"),
                         ("T. Therapist", SECRET), ("Nobody", SECRET), (None, SECRET)):
        runs.clear()
        store.verify_operator(name, secret)  # type: ignore[arg-type]
        assert runs == [(store_operators.SCRYPT_N, store_operators.SCRYPT_R,
                         store_operators.SCRYPT_P)], name


@pytest.mark.parametrize(("name", "role", "secret", "field"), [
    ("", "engineer", SECRET, "operator name"),
    ("x" * 65, "engineer", SECRET, "operator name"),
    ("A", "surgeon", SECRET, "role"),
    ("A", "engineer", "short", "secret"),
    ("A", "engineer", " padded secret ", "secret"),
])
def test_bad_accounts_are_refused_by_field(store, name, role, secret, field) -> None:
    with pytest.raises(SessionStoreError, match=f"^{field}:"):
        store.add_operator(name, role, secret)


def test_a_name_has_one_account_whatever_its_case(store) -> None:
    store.add_operator("Ana", "therapist", SECRET)
    with pytest.raises(SessionStoreError, match="already has an account"):
        store.add_operator("ANA", "engineer", SECRET)


def test_a_new_secret_replaces_the_old(store) -> None:
    store.add_operator("Ana", "therapist", SECRET)
    store.set_operator_secret("Ana", "another secret 7")
    assert store.verify_operator("Ana", SECRET) is None
    assert store.verify_operator("Ana", "another secret 7") is not None


def test_a_hash_from_elsewhere_or_damaged_never_matches() -> None:
    h = hash_secret(SECRET)
    assert secret_matches(SECRET, h)
    for bad in ("", "plain", h.replace("scrypt", "md5"), h[:-6], "scrypt$1$2$3$x$y"):
        assert not secret_matches(SECRET, bad)


def test_trials_and_events_name_their_operator(store) -> None:
    store.create_patient("P-0001", "right")
    store.register_glove("sim", None)
    session = store.start_session("P-0001", "sim", operator="Ana", device_kind="sim")
    own = store.start_trial(session.id, "cylinder", "glue_jar", policy_name="scripted",
                            policy_version="1")
    other = store.start_trial(session.id, "cylinder", "glue_jar", policy_name="scripted",
                              policy_version="1", operator="Ben")
    assert (own.operator, other.operator) == ("Ana", "Ben")
    ev = store.log_event(session.id, "operator_action", "took control", operator="Ben")
    assert ev.operator == "Ben"
    assert store.log_event(session.id, "note", "machine").operator is None


def test_the_cli_adds_an_account_from_a_file_and_never_prints_the_secret(tmp_path) -> None:
    db, pw = tmp_path / "s.db", tmp_path / "pw.txt"
    pw.write_text(SECRET + "\n", encoding="utf-8")
    run = [sys.executable, "-m", "app.cli", "operator", "--db", str(db)]
    out = subprocess.run([*run, "add", "A. Engineer", "--role", "engineer", "--secret-file",
                          str(pw)], capture_output=True, text=True, check=True,
                         stdin=subprocess.DEVNULL)
    assert "added A. Engineer (engineer)" in out.stdout and SECRET not in out.stdout
    listed = subprocess.run([*run, "list"], capture_output=True, text=True, check=True)
    assert "A. Engineer\tengineer" in listed.stdout
    # No terminal and no file: refused by name, nothing added.
    refused = subprocess.run([*run, "add", "B", "--role", "therapist"], capture_output=True,
                             text=True, stdin=subprocess.DEVNULL)
    assert refused.returncode == 2 and "secret-file" in refused.stderr
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT count(*) FROM operators").fetchone()[0] == 1
