"""Files that hold patient data are for the service account alone: 0600 files in 0700
folders (the database, its WAL and lock files, and every export).

SQLite creates the -wal and -shm files with the database file's own mode, so making the
database file private before SQLite opens it covers them. A file or folder this code did
not create keeps its mode, except a data file that others can read: that one is narrowed
(an older install wrote 0644 databases)."""

from __future__ import annotations

import logging
import os
import stat
from pathlib import Path

log = logging.getLogger(__name__)

PRIVATE_FILE_MODE = 0o600
PRIVATE_DIR_MODE = 0o700


def private_dir(path: Path) -> Path:
    """Create `path` and any missing parents as 0700 folders (existing ones are left)."""
    missing = []
    p = path
    while not p.exists():
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        try:
            d.mkdir(mode=PRIVATE_DIR_MODE)
        except FileExistsError:
            pass
        os.chmod(d, PRIVATE_DIR_MODE)   # exactly 0700, whatever the umask
    return path


def private_file(path: Path) -> Path:
    """Make sure `path` exists as a 0600 file before it is written (created empty if new;
    an existing file that group or others could read is narrowed to 0600)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE_FILE_MODE)
    except FileExistsError:
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:
            log.warning("%s was readable by others (mode %o): narrowed to 0600", path, mode)
            os.chmod(path, mode & 0o700 | PRIVATE_FILE_MODE)
    else:
        os.close(fd)
    return path
