"""Access code for a server that listens beyond this machine, and the rate limit it shares
with the operators' sign-in.

On 127.0.0.1 no code is needed. Anywhere else the operator must set one; until a browser
enters it, that browser sees only the code prompt and can change nothing. The code is
compared in constant time and never logged or shown.

Guessing is limited per source address (the peer's IP, as the web guard saw it on the
websocket handshake), not per browser: a new connection is a new browser, so counting per
browser gave five fresh tries to every reconnect. After FREE_FAILURES wrong codes from one
address, it must wait BACKOFF_BASE_S before the next try, doubling with each further wrong
code up to BACKOFF_MAX_S; a right code forgets that address's failures. Globally, at most
GLOBAL_FAILURES_PER_MINUTE wrong codes are taken a minute from all addresses together (many
addresses guessing at once); past that, every address waits for the minute to pass.
While an address must wait, its tries are refused without being compared, right or wrong.
"""

from __future__ import annotations

import hmac
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from app.server import LOOPBACK_HOSTS

MIN_CODE_LENGTH = 8
FREE_FAILURES = 5               # wrong codes from one address before it must wait
BACKOFF_BASE_S = 30.0           # the first wait; doubles with each further wrong code
BACKOFF_MAX_S = 3600.0
FORGET_AFTER_S = 6 * 3600.0     # an address's failures are forgotten after this quiet time
GLOBAL_FAILURES_PER_MINUTE = 20
MAX_TRACKED_SOURCES = 10_000    # bounded memory: the quietest addresses are dropped first


class AccessConfigError(ValueError):
    pass


@dataclass(frozen=True)
class Verdict:
    """The answer to one try: `ok`, or refused; `wait_s` > 0 when tries are paused (then
    the code was not compared), `failures` the address's wrong codes so far, `next_wait_s`
    the pause a wrong answer has just started (0: the next try is read at once)."""

    ok: bool
    wait_s: float = 0.0
    failures: int = 0
    next_wait_s: float = 0.0

    @property
    def locked_out(self) -> bool:
        return self.wait_s > 0.0


@dataclass
class _Source:
    failures: int = 0
    last_s: float = 0.0
    blocked_until_s: float = 0.0


def backoff_s(failures: int) -> float:
    """How long an address waits after its `failures`-th wrong code (0 while free)."""
    if failures < FREE_FAILURES:
        return 0.0
    return min(BACKOFF_MAX_S, BACKOFF_BASE_S * 2.0 ** (failures - FREE_FAILURES))


@dataclass
class AccessGate:
    code: str | None = field(default=None, repr=False)
    clock: Callable[[], float] = field(default=time.monotonic, repr=False)
    _sources: dict[str, _Source] = field(default_factory=dict, repr=False)
    _global: list[float] = field(default_factory=list, repr=False)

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

    def check(self, source: str, attempt: str) -> Verdict:
        """Whether `attempt` is the code, tried from address `source` (see module doc)."""
        if self.code is None:
            return Verdict(True)
        code = self.code
        return self.limited(source, lambda: hmac.compare_digest(attempt.encode(),
                                                                code.encode()))

    def limited(self, source: str, right: Callable[[], bool]) -> Verdict:
        """Run the check `right` under this gate's limits for address `source`: refused
        unread while the address (or everyone) must wait; a wrong answer counts against it.
        The sign-in (app/handlers/clients.py) uses its own gate this way."""
        now = self.clock()
        self._global = [t for t in self._global if now - t < 60.0]
        s = self._source(source, now)
        wait = max(s.blocked_until_s - now,
                   (self._global[0] + 60.0 - now)
                   if len(self._global) >= GLOBAL_FAILURES_PER_MINUTE else 0.0)
        if wait > 0.0:
            return Verdict(False, wait_s=wait, failures=s.failures)
        if right():
            self._sources.pop(source, None)
            return Verdict(True)
        s.failures += 1
        s.blocked_until_s = now + backoff_s(s.failures)
        self._global.append(now)
        return Verdict(False, failures=s.failures, next_wait_s=backoff_s(s.failures))

    def _source(self, source: str, now: float) -> _Source:
        s = self._sources.get(source)
        if s is not None and now - s.last_s > FORGET_AFTER_S and now >= s.blocked_until_s:
            s = None
        if s is None:
            if len(self._sources) >= MAX_TRACKED_SOURCES:
                quietest = min(self._sources, key=lambda k: self._sources[k].last_s)
                del self._sources[quietest]
            s = self._sources[source] = _Source()
        s.last_s = now
        return s


def wait_words(wait_s: float) -> str:
    """'30 s', '2 min' — how long a refused browser must wait, for the prompt."""
    if wait_s < 90.0:
        return f"{math.ceil(wait_s)} s"
    return f"{math.ceil(wait_s / 60.0)} min"
