"""Access code for a server that listens beyond this machine.

On 127.0.0.1 no code is needed. Anywhere else the operator must set one; until a browser
enters it, that browser sees only the code prompt and can change nothing. The code is
compared in constant time and never logged or shown.
"""

from __future__ import annotations

import hmac
import time
from dataclasses import dataclass, field

from app.server import LOOPBACK_HOSTS

MIN_CODE_LENGTH = 8
MAX_ATTEMPTS_PER_MINUTE = 5


class AccessConfigError(ValueError):
    pass


@dataclass
class AccessGate:
    code: str | None = field(default=None, repr=False)
    _attempts: dict[int, list[float]] = field(default_factory=dict, repr=False)

    @staticmethod
    def for_host(host: str, code: str | None) -> AccessGate:
        if code is not None and len(code) < MIN_CODE_LENGTH:
            raise AccessConfigError(f"access code must have at least {MIN_CODE_LENGTH} characters")
        if host not in LOOPBACK_HOSTS and not code:
            raise AccessConfigError(
                f"listening on {host} reaches other machines: set an access code "
                "(--access-code-file FILE or EXOGLOVE_ACCESS_CODE)")
        return AccessGate(code or None)

    @property
    def required(self) -> bool:
        return self.code is not None

    def check(self, client_id: int, attempt: str) -> bool:
        """True if `attempt` is the code; at most 5 tries per browser per minute."""
        if self.code is None:
            return True
        now = time.monotonic()
        recent = [t for t in self._attempts.get(client_id, []) if now - t < 60.0]
        if len(recent) >= MAX_ATTEMPTS_PER_MINUTE:
            self._attempts[client_id] = recent
            return False
        recent.append(now)
        self._attempts[client_id] = recent
        return hmac.compare_digest(attempt.encode(), self.code.encode())
