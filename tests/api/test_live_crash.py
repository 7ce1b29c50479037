"""The server killed with SIGKILL in the middle of a live session: after a restart the session is
marked interrupted and its recording holds everything up to at most 1 s before the kill."""

import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx

from tests.api.test_live_api import FAST_FES
from tests.server import (
    API,
    Server,
    make_user_token,
    start_stimulating_session,
    start_virtual_session,
)


def _wait_gone(pid: int, timeout_s: float) -> None:
    """Until process ``pid`` has ended (gone, or a zombie its new parent has yet to reap)."""
    assert isinstance(pid, int) and pid > 0 and Path("/proc/self/stat").exists(), pid
    deadline = time.monotonic() + timeout_s
    stat = Path(f"/proc/{pid}/stat")
    while True:
        try:
            state = stat.read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return
        if state == "Z":
            return
        assert time.monotonic() < deadline, f"the session process {pid} did not end"
        time.sleep(0.02)


def test_sigkill_mid_session_keeps_the_recording(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    token = make_user_token(data)
    headers = {"Authorization": f"Bearer {token}"}
    server = Server(data).start()
    try:
        with httpx.Client(base_url=server.base, headers=headers, timeout=10) as c:
            sid = start_virtual_session(c, "CRASH-1", rate_hz=200)
            assert c.post(f"{API}/live/sessions/{sid}/record").status_code == 200
            r = c.post(
                f"{API}/live/sessions/{sid}/trials", json={"task": "rest", "condition": "baseline"}
            )
            assert r.status_code == 200
            seen: list[tuple[float, int]] = []  # (client time, samples the server had recorded)
            t_end = time.monotonic() + 5.0
            while time.monotonic() < t_end:
                st = c.get(f"{API}/live/sessions/{sid}").json()
                seen.append((time.monotonic(), st["recording"]["samples"]))
                time.sleep(0.05)
        session_pid = st["process"]["pid"]
        t_kill = time.monotonic()
        killed_at = datetime.now(UTC)
        server.kill9()
    finally:
        server.stop()
    before = [n for t, n in seen if t <= t_kill - 1.0]
    assert before and before[-1] > 400
    # its session process stops itself when the server's pipe closes, and writes last
    _wait_gone(session_pid, 30)
    gone_at = datetime.now(UTC)

    with Server(data) as again, httpx.Client(base_url=again.base, headers=headers) as c:
        s = c.get(f"{API}/sessions/{sid}").json()
        assert s["status"] == "interrupted" and s["ended_at"]
        # when it died (its files' last write), not when the server came back. (Bounded by
        # the session process's end, not by the kill + 1 s: a loaded disk made its last write
        # later than that)
        ended = datetime.fromisoformat(s["ended_at"].replace("Z", "+00:00"))
        assert killed_at - timedelta(seconds=2) <= ended <= gone_at
        rec_id = s["summary"]["recording_id"]
        rec = c.get(f"{API}/recordings/{rec_id}").json()
        assert rec["source"] == "live" and rec["session_id"] == sid
        # everything the server had recorded 1 s before the kill is in the recovered file
        assert rec["n_samples"] >= before[-1]
        trials = c.get(f"{API}/trials", params={"session_id": sid}).json()["items"]
        assert len(trials) == 1 and trials[0]["recording_id"] == rec_id
        assert c.get(f"{API}/live/sessions").json() == []


def test_sigkill_mid_stimulation_keeps_the_stimulation_log(tmp_path: Path) -> None:
    # before, the log lived only in the session's memory and was stored at the stop: a server
    # killed mid-session left none (the recording and the trials survived)
    data = tmp_path / "data"
    data.mkdir()
    headers = {"Authorization": f"Bearer {make_user_token(data)}"}
    server = Server(data).start()
    try:
        with httpx.Client(base_url=server.base, headers=headers, timeout=60) as c:
            sid = start_stimulating_session(c, "CRASH-2", FAST_FES, record=True)
            time.sleep(1.0)
        server.kill9()
    finally:
        server.stop()
    with Server(data) as again, httpx.Client(base_url=again.base, headers=headers) as c:
        s = c.get(f"{API}/sessions/{sid}").json()
        assert s["status"] == "interrupted" and s["summary"]["stimulation_records"] > 0
        events = c.get(f"{API}/sessions/{sid}/stimulation-events", params={"limit": 500})
        kinds = [e["kind"] for e in events.json()["items"]]
        assert "arm" in kinds and "update" in kinds, kinds
        # it ends with the output off (the session process saw its server go and stopped;
        # one that died too gets the stop its log lacks: tests/live/test_journal.py)
        assert events.json()["items"][-1]["kind"] == "stop", events.json()["items"][-3:]
        # the journal's header gives each recovered change its UTC instant and frequency
        assert all(e["at"] and e["frequency_hz"] == 1000 / 33.5 for e in events.json()["items"])
    assert not list((data / "recordings" / "live").glob("*.stimulation.jsonl"))  # stored
