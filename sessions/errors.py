"""Errors the session store raises; each message names the field or record at fault."""

from __future__ import annotations


class SessionStoreError(ValueError):
    """Bad input to the session store: a field of the wrong type, empty, too long or invalid."""


class NotFoundError(SessionStoreError, LookupError):
    """A patient, glove, calibration, session or trial that is not in the database."""


class SchemaError(RuntimeError):
    """The database file has a schema this software cannot use (newer, or not migrated)."""
