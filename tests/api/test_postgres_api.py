"""The API end to end on the real PostgreSQL server (skipped unless TREMORLAB_TEST_POSTGRES_URL)."""

import math
from collections.abc import Iterator

import pytest

from tests.api.conftest import Actor, TestClient, make_settings
from tests.api.test_recordings_api import upload_into_a_session_deleted_meanwhile
from tests.store.dbfixtures import open_test_store, wipe
from tests.store.samples import sine_csv
from tremorlab.api.app import create_app
from tremorlab.store import Role, Store, credentials, users

API = "/api/v1"


@pytest.fixture(scope="module")
def pg_store(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Store:
    return open_test_store("postgres", tmp_path_factory.mktemp("pg-api"), request)


@pytest.fixture
def pg(pg_store: Store) -> Iterator[tuple[TestClient, Actor]]:
    wipe(pg_store)
    with pg_store.session() as db:
        user = users.create_user(
            db, actor=None, username="dr.pg", password="long enough", role=Role.clinician
        )
        _, token = credentials.create_api_token(db, actor=None, user=user)
    with TestClient(create_app(make_settings(pg_store), store=pg_store)) as client:
        yield client, Actor(user, token)


def test_a_clinical_day_on_postgresql(pg: tuple[TestClient, Actor]) -> None:
    client, actor = pg
    h = actor.headers
    assert client.get("/health").json()["database"] == "postgresql"
    p = client.post(f"{API}/patients", json={"code": "PG-1", "notes": "x" * 4000}, headers=h).json()
    s = client.post(
        f"{API}/sessions",
        json={"patient_id": p["id"], "started_at": "2025-02-03T08:00:00+01:00"},
        headers=h,
    ).json()
    assert s["started_at"] == "2025-02-03T07:00:00Z"
    rec = client.post(
        f"{API}/recordings",
        files={"file": ("w.csv", sine_csv())},
        data={"session_id": str(s["id"])},
        headers=h,
    )
    assert rec.status_code == 201, rec.text
    t = client.post(
        f"{API}/trials",
        json={
            "session_id": s["id"],
            "task": "rest",
            "recording_id": rec.json()["id"],
            "start_s": 0,
            "end_s": 15,
        },
        headers=h,
    ).json()
    report = client.post(
        f"{API}/recordings/{rec.json()['id']}/reports", json={"trial_id": t["id"]}, headers=h
    )
    assert report.status_code == 201
    again = client.post(
        f"{API}/recordings/{rec.json()['id']}/reports", json={"trial_id": t["id"]}, headers=h
    )
    assert again.json()["cached"] is True
    assert client.get(f"{API}/sessions?task=rest&since=2025-02-01", headers=h).json()["total"] == 1
    points = client.get(f"{API}/patients/{p['id']}/longitudinal", headers=h).json()["points"]
    assert points[0]["peak_frequency_hz"] == pytest.approx(5.0, abs=0.05)
    r = client.post(f"{API}/patients", json={"code": "PG-1"}, headers=h)
    assert r.status_code == 409
    r = client.post(f"{API}/patients", json={"code": "PG-2", "notes": "nul\u0000byte"}, headers=h)
    assert r.status_code == 422 and "NUL" in r.json()["detail"]
    r = client.delete(f"{API}/patients/{p['id']}?cascade=true", headers=h)
    assert r.status_code == 200 and r.json()["deleted"]["reports"] == [report.json()["id"]]


def test_an_upload_into_a_session_deleted_meanwhile_is_a_conflict_on_postgresql(
    pg: tuple[TestClient, Actor], pg_store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    client, actor = pg
    upload_into_a_session_deleted_meanwhile(client, actor.headers, pg_store, monkeypatch)


def test_channel_names_postgresql_cannot_store_are_refused_or_fit(
    pg: tuple[TestClient, Actor],
) -> None:
    """A NUL in a channel name (from inside the file) answered 500 on PostgreSQL (201 on
    SQLite); a channel name over 64 characters was taken, and its report could never be made
    there (500: reports.dominant_channel is 64 characters)."""
    client, actor = pg
    h = actor.headers
    t = [i / 100 for i in range(2000)]
    rows = "".join(f"{x:.2f},{0.1 * math.sin(2 * math.pi * 5 * x):.5f}\n" for x in t)
    r = client.post(
        f"{API}/recordings", files={"file": ("n.csv", f"time_s,acc\u0000x[g]\n{rows}")}, headers=h
    )
    assert r.status_code == 422 and "holds a NUL byte on line 1" in r.json()["detail"], r.text
    long = "a" * 65
    r = client.post(
        f"{API}/recordings", files={"file": ("l.csv", f"time_s,{long}[g]\n{rows}")}, headers=h
    )
    assert r.status_code == 201, r.text
    report = client.post(f"{API}/recordings/{r.json()['id']}/reports", json={}, headers=h)
    assert report.status_code == 201, report.text
    assert report.json()["dominant_channel"] == "a" * 63 + "…"
    assert report.json()["result"]["dominant"]["channel"] == long  # the report itself: whole
