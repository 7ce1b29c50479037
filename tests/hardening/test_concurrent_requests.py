"""Many requests at once on a real server: none waits for the database pool's timeout
(the figures for bursts of 10-200: bench/concurrency.py).

Before: from about 55 concurrent requests every one stalled 30 s and most answered 503. Each
request took a pooled connection in its (sync) authentication and its session kept it, then
needed another of anyio's 40 worker threads for its handler and its response, while all 40
waited in the authentication of newer requests for a connection: nothing moved until the
pool's 30 s timeout (a review measured 60 requests: 30.4 s, 40 x 503).
"""

import asyncio
import time
from pathlib import Path

import httpx

from tests.server import Server, make_user_token

API = "/api/v1"


async def _burst(base: str, token: str, n: int, path: str) -> list[int]:
    limits = httpx.Limits(max_connections=n, max_keepalive_connections=n)
    headers = {"Authorization": f"Bearer {token}"}
    async with httpx.AsyncClient(base_url=base, headers=headers, limits=limits) as c:
        answers = await asyncio.gather(*(c.get(path, timeout=120) for _ in range(n)))
    return [r.status_code for r in answers]


def test_eighty_requests_at_once_all_answer(tmp_path: Path) -> None:
    # 80: past the 55 or so where the stall began, and past anyio's 40 threads; with a
    # credential the server has not seen yet (each checked against the database in the burst)
    data = tmp_path / "data"
    fresh = make_user_token(data, "other", "viewer")
    with Server(data) as server:
        t0 = time.monotonic()
        codes = asyncio.run(_burst(server.base, fresh, 80, f"{API}/patients"))
        burst_s = time.monotonic() - t0
    assert codes == [200] * 80, (sorted(set(codes)), burst_s)


def test_requests_whose_bodies_never_come_hold_no_turn(tmp_path: Path) -> None:
    # a turn is held while a request works, not while its body comes: before, 32 connections
    # that sent a POST's headers and one byte of its body held every turn, and /health and
    # every page waited for as long as they stayed open (a review: a timeout after 8 s)
    import socket

    data = tmp_path / "data"
    token = make_user_token(data)
    with Server(data) as server:
        idle = []
        try:
            for _ in range(40):
                sock = socket.create_connection(("127.0.0.1", server.port), timeout=10)
                sock.sendall(
                    b"POST /api/v1/auth/login HTTP/1.1\r\nHost: x\r\n"
                    b"Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{"
                )
                idle.append(sock)
            time.sleep(0.5)
            headers = {"Authorization": f"Bearer {token}"}
            with httpx.Client(base_url=server.base, headers=headers, timeout=10) as c:
                assert c.get("/health").status_code == 200
                assert c.get(f"{API}/patients").status_code == 200
        finally:
            for sock in idle:
                sock.close()
