"""A viewer that closes its WebSocket gets the server's close frame back (a real uvicorn server):
the stream handler reads the viewer's side, so the close is answered at once, not after the
viewer's close timeout, and the subscription is dropped with it."""

import asyncio
import json
from pathlib import Path

import httpx
import websockets

from tests.server import API, Server, make_user_token, start_virtual_session


def test_a_closing_viewer_gets_the_close_answered(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    token = make_user_token(data)
    headers = {"Authorization": f"Bearer {token}"}
    # (a stop, which stores the session, may take more than httpx's 5 s on a loaded machine)
    with (
        Server(data) as server,
        httpx.Client(base_url=server.base, headers=headers, timeout=60) as c,
    ):
        sid = start_virtual_session(c, "CLOSE-1", rate_hz=100)
        url = f"ws://127.0.0.1:{server.port}{API}/live/{sid}/stream?token={token}"

        async def view() -> tuple[list[str], int | None]:
            kinds = []
            # close_timeout: how long the client waits for the server's answer to its close
            async with websockets.connect(url, open_timeout=20, close_timeout=5) as ws:
                while len(kinds) < 5:
                    kinds.append(json.loads(await asyncio.wait_for(ws.recv(), 20))["type"])
                await ws.close()
                answered = ws.protocol.close_rcvd
            return kinds, answered.code if answered is not None else None

        for _ in range(3):  # several viewers in turn: each close answered, none left behind
            kinds, code = asyncio.run(view())
            assert kinds[0] == "hello" and "update" in kinds
            assert code == 1000, "the server did not answer the viewer's close"
        assert c.post(f"{API}/live/sessions/{sid}/stop").status_code == 200
