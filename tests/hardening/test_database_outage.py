"""PostgreSQL unavailable for a few seconds under a running server and a recording live session
that is stimulating.

The cluster is private to this test (tests/hardening/servers.py), stopped and started inside it.
While it is down, every request that needs the database answers 503 with one sentence and a
Retry-After (none a 500, none a hang), a new WebSocket viewer is told to come back later (close
code 1013), the live session goes on recording its file, and an e-stop with the token the
server has seen still stops the stimulator (one it has never seen is refused with 503). When
the database is back the server recovers by itself: no restart, the same token works, and the
stored recording holds every sample, the outage included.
"""

import asyncio
import time
from pathlib import Path

import httpx
import pytest
import websockets

from tests.api.test_live_api import FAST_FES
from tests.hardening.servers import EnvServer, PrivatePostgres, find_postgres_bin, user_token
from tremorlab.api.errors import DATABASE_UNAVAILABLE
from tremorlab.recordings.native import read_native_frames

API = "/api/v1"
PG_BIN = find_postgres_bin()
pytestmark = pytest.mark.skipif(PG_BIN is None, reason="no PostgreSQL server binaries (initdb)")


def _wait(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _ws_close_code(url: str) -> int | None:
    async def run() -> int | None:
        try:
            async with websockets.connect(url, open_timeout=10) as ws:
                await asyncio.wait_for(ws.recv(), timeout=10)
        except websockets.ConnectionClosed as err:
            return err.rcvd.code if err.rcvd else None
        except websockets.InvalidStatus as err:
            return err.response.status_code
        return None

    return asyncio.run(run())


def test_requests_fail_with_503_and_recover_while_the_recording_goes_on(tmp_path: Path) -> None:
    assert PG_BIN is not None
    data = tmp_path / "data"
    with PrivatePostgres(PG_BIN) as pg:
        env = {"TREMORLAB_DATABASE_URL": pg.url}
        token = user_token(data, env=env)
        headers = {"Authorization": f"Bearer {token}"}
        with (
            EnvServer(data, env) as server,
            httpx.Client(base_url=server.base, headers=headers, timeout=15) as c,
        ):
            assert c.get("/health").json()["database"] == "postgresql"
            pid = c.post(f"{API}/patients", json={"code": "PG-OUT-1"}).json()["id"]
            r = c.post(
                f"{API}/live/sessions",
                json={
                    "patient_id": pid,
                    "source": {"kind": "virtual", "rate_hz": 200},
                    "fes": FAST_FES,
                },
            )
            assert r.status_code == 201, r.text
            sid = r.json()["session_id"]
            rec = c.post(f"{API}/live/sessions/{sid}/record").json()["recording"]
            path = Path(rec["path"])
            _wait(lambda: path.exists() and path.stat().st_size > 20_000, 20, "recorded data")
            _wait(lambda: c.get(f"{API}/live/sessions/{sid}").json()["tracking"], 20, "tracking")
            assert c.post(f"{API}/live/sessions/{sid}/fes/enable").status_code == 200
            _wait(
                lambda: c.get(f"{API}/live/sessions/{sid}").json()["emulator"]["active"],
                20,
                "stimulation",
            )
            # a viewer's token, never used on this server
            unseen = user_token(data, env=env, username="nurse", role="viewer")

            pg.stop()  # ---- the database goes away -----------------------------------------
            t_down = time.monotonic()
            frames_down = read_native_frames(path).counter.size
            answers = []
            for method, url in [
                ("GET", "/health"),
                ("GET", f"{API}/patients"),
                ("POST", f"{API}/patients"),
                ("GET", f"{API}/live/sessions/{sid}"),
                ("POST", f"{API}/live/sessions/{sid}/trials"),
                ("POST", f"{API}/auth/login"),
            ]:
                body = {"username": "clin", "password": "x" * 12} if "login" in url else {}
                r = c.request(method, url, json=body)
                answers.append((method, url, r.status_code, r.json(), r.headers.get("retry-after")))
            for method, url, code, body, retry in answers:
                assert code == 503, (method, url, code, body)
                assert body == {"detail": DATABASE_UNAVAILABLE} and retry == "5", (method, url)
            ws_url = f"ws://127.0.0.1:{server.port}{API}/live/{sid}/stream?token={token}"
            assert _ws_close_code(ws_url) == 1013  # try again later
            # the e-stop: a token never seen cannot be checked; the one in use still stops
            r = c.post(
                f"{API}/live/sessions/{sid}/estop", headers={"Authorization": f"Bearer {unseen}"}
            )
            assert r.status_code == 503 and r.json() == {"detail": DATABASE_UNAVAILABLE}
            t_estop = time.monotonic()
            r = c.post(f"{API}/live/sessions/{sid}/estop")
            t_answer = time.monotonic()
            assert r.status_code == 200, r.text
            assert r.json()["fes"]["state"] == "estopped"
            time.sleep(max(0.0, 3.0 - (time.monotonic() - t_down)))  # a few seconds down
            frames_up = read_native_frames(path).counter.size
            assert frames_up - frames_down >= 400  # >= 2 s at 200 Hz written meanwhile

            pg.start()  # ---- and comes back -------------------------------------------------
            _wait(lambda: c.get(f"{API}/patients").status_code == 200, 30, "the server to recover")
            assert c.get("/health").status_code == 200
            st = c.get(f"{API}/live/sessions/{sid}").json()
            assert st["state"] == "recording" and st["counters"]["missing_samples"] == 0
            # the emulated stimulator stopped while the database was down (one clock: the
            # machine's monotonic one), on the e-stop; nothing has started it again
            assert not st["emulator"]["active"] and st["fes"]["state"] == "estopped"
            # (unless a loaded machine starved the session's process for 150 ms before the
            # e-stop came, as a run of three test workers once did: the safety layer had
            # stopped first, as it must, and the e-stop latched on top, above)
            reason = st["fes"]["stop_reason"]
            if not reason.startswith("stale sensor data"):
                assert reason.startswith("e-stop"), reason
                assert [t for t in st["emulator"]["stops_s"] if t_estop <= t <= t_answer]
            assert _ws_close_code(ws_url) is None  # a viewer is served again (got a message)
            out = c.post(f"{API}/live/sessions/{sid}/stop")
            assert out.status_code == 200, out.text
            stored = c.get(f"{API}/recordings/{out.json()['recording_id']}").json()
            assert stored["n_samples"] >= frames_up
            assert stored["file_metadata"]["missing_samples"] == 0
            assert c.get(f"{API}/sessions/{sid}").json()["status"] == "completed"
        log = server.log.read_text()
        assert "Traceback" not in log and " 500 " not in log, log[-3000:]
