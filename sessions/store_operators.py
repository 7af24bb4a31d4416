"""The session store's operator accounts: therapists and engineers, each with a name, a role
and a secret kept only as a scrypt hash (RFC 7914, hashlib's OpenSSL binding).

The hash is `scrypt$N$r$p$<salt>$<key>` (base64 salt and key), so its cost can grow later
without breaking older accounts. Checking a name that has no account still runs scrypt
once, so the answer's time does not say which names exist. Secrets are never stored,
logged or returned."""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets

from sessions import validate as v
from sessions.db import insert_row, one_row, utc_now, write_txn
from sessions.records import Operator
from sessions.schema import OPERATOR_ROLES
from sessions.store_base import StoreBase, locked

MIN_SECRET_LEN = 10
MAX_SECRET_LEN = 256
SCRYPT_N, SCRYPT_R, SCRYPT_P = 2 ** 14, 8, 1    # 16 MiB, about 50 ms here: OWASP's minimum
SALT_BYTES, KEY_BYTES = 16, 32


def hash_secret(secret: str) -> str:
    """A new scrypt hash of `secret` with a fresh salt."""
    salt = secrets.token_bytes(SALT_BYTES)
    key = _scrypt(secret, salt, SCRYPT_N, SCRYPT_R, SCRYPT_P)
    return "$".join(("scrypt", str(SCRYPT_N), str(SCRYPT_R), str(SCRYPT_P),
                     base64.b64encode(salt).decode(), base64.b64encode(key).decode()))


def secret_matches(secret: str, stored: str) -> bool:
    """Whether `secret` is the one `stored` (a `hash_secret` result) was made from."""
    try:
        scheme, n, r, p, salt, key = stored.split("$")
        if scheme != "scrypt":
            return False
        want = base64.b64decode(key)
        got = _scrypt(secret, base64.b64decode(salt), int(n), int(r), int(p))
    except ValueError:
        return False
    return hmac.compare_digest(got, want)


def _scrypt(secret: str, salt: bytes, n: int, r: int, p: int) -> bytes:
    return hashlib.scrypt(secret.encode("utf-8"), salt=salt, n=n, r=r, p=p,
                          maxmem=2 * 128 * r * n + 1024 * 1024, dklen=KEY_BYTES)


# Compared against when a name has no account, so that case costs the same scrypt run.
_NO_ACCOUNT = hash_secret(secrets.token_urlsafe(16))


def check_secret(secret: object) -> str:
    """A secret good enough for an account, or an error that says what it lacks."""
    if not isinstance(secret, str):
        raise v.fail("secret", f"must be a string, got {type(secret).__name__}")
    if not MIN_SECRET_LEN <= len(secret) <= MAX_SECRET_LEN:
        raise v.fail("secret", f"must have {MIN_SECRET_LEN}-{MAX_SECRET_LEN} characters, "
                               f"got {len(secret)}")
    if secret != secret.strip():
        raise v.fail("secret", "must not begin or end with a space")
    return secret


class OperatorQueries(StoreBase):
    """Operator accounts: add, check a sign-in, list, change a secret, disable."""

    @locked
    def add_operator(self, name: str, role: str, secret: str) -> Operator:
        """A new account; names are unique regardless of case."""
        name = v.text("operator name", name)
        role = v.choice("role", role, OPERATOR_ROLES)
        secret_hash = hash_secret(check_secret(secret))
        if self.db.execute("SELECT 1 FROM operators WHERE name = ?", (name,)).fetchone():
            raise v.fail("operator name", f"{name!r} already has an account")
        with write_txn(self.db):
            row_id = insert_row(self.db, "operators", {
                "name": name, "role": role, "secret_hash": secret_hash,
                "created_at": utc_now()})
        return self._get_operator_by_id(row_id)

    @locked
    def verify_operator(self, name: str, secret: str) -> Operator | None:
        """The account if `secret` is its secret and it is not disabled, else None (the
        same time either way)."""
        if not isinstance(name, str) or not isinstance(secret, str) \
                or len(secret) > MAX_SECRET_LEN:
            secret_matches("", _NO_ACCOUNT)
            return None
        row = self.db.execute("SELECT id, secret_hash, disabled_at FROM operators "
                              "WHERE name = ?", (name.strip(),)).fetchone()
        if row is None:
            secret_matches(secret, _NO_ACCOUNT)
            return None
        if not secret_matches(secret, row[1]) or row[2] is not None:
            return None
        return self._get_operator_by_id(row[0])

    @locked
    def operators(self, *, include_disabled: bool = False) -> list[Operator]:
        """The accounts, by name."""
        where = "" if include_disabled else " WHERE disabled_at IS NULL"
        return [Operator.from_row(r) for r in self.db.query(
            f"SELECT * FROM operators{where} ORDER BY name COLLATE NOCASE")]

    @locked
    def get_operator(self, name: str) -> Operator:
        name = v.text("operator name", name)
        return Operator.from_row(one_row(self.db, "SELECT * FROM operators WHERE name = ?",
                                         (name,), f"operator {name!r}"))

    @locked
    def set_operator_secret(self, name: str, secret: str) -> Operator:
        op = self.get_operator(name)
        secret_hash = hash_secret(check_secret(secret))
        with write_txn(self.db):
            self.db.execute("UPDATE operators SET secret_hash = ? WHERE id = ?",
                            (secret_hash, op.id))
        return self._get_operator_by_id(op.id)

    @locked
    def disable_operator(self, name: str) -> Operator:
        """The account can no longer sign in; what it did keeps its name."""
        op = self.get_operator(name)
        with write_txn(self.db):
            self.db.execute("UPDATE operators SET disabled_at = ? WHERE id = ? "
                            "AND disabled_at IS NULL", (utc_now(), op.id))
        return self._get_operator_by_id(op.id)

    def _get_operator_by_id(self, operator_id: int) -> Operator:
        return Operator.from_row(one_row(self.db, "SELECT * FROM operators WHERE id = ?",
                                         (operator_id,), f"operator {operator_id}"))
