"""Many requests at once on a real server: none waits for the database pool's timeout.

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


def test_a_hundred_requests_at_once_all_answer(tmp_path: Path) -> None:
    data = tmp_path / "data"
    token = make_user_token(data)
    fresh = make_user_token(data, "other", "viewer")  # never used before the burst
    with Server(data) as server:
        t0 = time.monotonic()
        codes = asyncio.run(_burst(server.base, token, 100, f"{API}/patients"))
        first_s = time.monotonic() - t0
        # a credential the server has not seen (checked against the database in the burst)
        again = asyncio.run(_burst(server.base, fresh, 100, f"{API}/recordings"))
    assert codes == [200] * 100, (sorted(set(codes)), first_s)
    assert again == [200] * 100, sorted(set(again))
