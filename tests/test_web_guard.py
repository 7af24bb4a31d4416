"""The web guard's security log, on a real websockets server and a real session store: a
flood of refused requests is stored at most MAX_REPORTS_PER_MINUTE a window, and what was
only counted is stored too, even when the flood stops."""

from __future__ import annotations

import asyncio
import re
import time

import websockets.asyncio.server as ws_server

from app.web_guard import MAX_REPORTS_PER_MINUTE, GuardPolicy, Refusal, WebGuard, guarded_serve
from sessions import SessionStore
from tests.browser_util import in_own_thread

FLOOD = 100


async def _flood(port: int, n: int) -> list[bytes]:
    """`n` plain GETs that name a foreign Host (a DNS-rebinding page); each status line."""
    lines = []
    for _ in range(n):
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        writer.write(f"GET / HTTP/1.1\r\nHost: evil.example:{port}\r\n\r\n".encode())
        await writer.drain()
        lines.append(await reader.readline())
        writer.close()
    return lines


async def _serve_and_flood(guard: WebGuard, wait_s: float) -> list[bytes]:
    async def handler(connection: ws_server.ServerConnection) -> None:
        await connection.close()

    with guarded_serve(guard) as calls:
        server = await ws_server.serve(handler, "127.0.0.1", 0)
    assert calls == [1]
    async with server:
        port = server.sockets[0].getsockname()[1]
        lines = await _flood(port, FLOOD)
        await asyncio.sleep(wait_s)   # the flood has stopped: no refusal comes after it
    return lines


def _stored_count(store: SessionStore) -> int:
    """Refusals the security log accounts for: each row, plus the "+N more" it carries."""
    total = 0
    for e in store.security_events("host_refused"):
        more = re.search(r"\+(\d+) more refused, not stored", e.detail or "")
        total += 1 + (int(more.group(1)) if more else 0)
    return total


def test_a_flood_that_stops_is_still_counted_in_the_security_log(tmp_path) -> None:
    with SessionStore(tmp_path / "s.db") as store:
        def sink(r: Refusal) -> None:
            store.log_security_event(r.kind, r.source, r.detail)

        guard = WebGuard(GuardPolicy("127.0.0.1"), sink=sink)
        guard.report_window_s = 1.0     # the minute, shortened
        lines = in_own_thread(lambda: asyncio.run(_serve_and_flood(guard, wait_s=0.0)))
        assert all(line.startswith(b"HTTP/1.1 403") for line in lines)
        assert guard.refused == FLOOD
        assert len(store.security_events("host_refused")) == MAX_REPORTS_PER_MINUTE
        deadline = time.monotonic() + 10.0
        while _stored_count(store) < FLOOD and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _stored_count(store) == FLOOD
        assert len(store.security_events("host_refused")) == MAX_REPORTS_PER_MINUTE + 1
        # The summary is one row, like the rest: a foreign Host from 127.0.0.1.
        last = store.security_events("host_refused")[-1]
        assert last.source.startswith("127.0.0.1:")
        assert "evil.example" in (last.detail or "")
