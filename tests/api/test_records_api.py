"""Patients, sessions and trials over HTTP: CRUD, filters, pagination, deletes, errors."""

from typing import Any

from tests.api.conftest import Actor, TestClient

API = "/api/v1"


def _post(client: TestClient, actor: Actor, path: str, body: dict[str, Any]) -> dict[str, Any]:
    r = client.post(f"{API}{path}", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    out: dict[str, Any] = r.json()
    return out


def test_patient_crud(client: TestClient, clinician: Actor, viewer: Actor) -> None:
    p = _post(
        client,
        clinician,
        "/patients",
        {
            "code": "PD-0042",
            "year_of_birth": 1951,
            "sex": "female",
            "body_mass_kg": 61.5,
            "height_m": 1.62,
            "dominant_hand": "right",
            "diagnosis": "Parkinson's disease",
        },
    )
    assert p["id"] >= 1 and p["code"] == "PD-0042" and p["sex"] == "female"
    r = client.get(f"{API}/patients/{p['id']}", headers=viewer.headers)
    assert r.status_code == 200 and r.json() == p
    r = client.patch(
        f"{API}/patients/{p['id']}", json={"notes": "left hand worse"}, headers=clinician.headers
    )
    assert r.status_code == 200 and r.json()["notes"] == "left hand worse"
    assert r.json()["diagnosis"] == "Parkinson's disease"
    listed = client.get(f"{API}/patients?q=PD-", headers=viewer.headers).json()
    assert listed["total"] == 1 and listed["items"][0]["id"] == p["id"]
    assert client.get(f"{API}/patients?q=XX", headers=viewer.headers).json()["total"] == 0
    r = client.delete(f"{API}/patients/{p['id']}", headers=clinician.headers)
    assert r.status_code == 200 and r.json()["deleted"] == {"patients": [p["id"]]}
    r = client.get(f"{API}/patients/{p['id']}", headers=viewer.headers)
    assert r.status_code == 404 and r.json() == {"detail": f"there is no patient {p['id']}"}


def test_patient_errors_are_one_sentence(client: TestClient, clinician: Actor) -> None:
    _post(client, clinician, "/patients", {"code": "PD-1"})
    r = client.post(f"{API}/patients", json={"code": "PD-1"}, headers=clinician.headers)
    assert r.status_code == 409 and r.json() == {"detail": "the patient code 'PD-1' is taken"}
    r = client.post(
        f"{API}/patients", json={"code": "PD-2", "height_m": 174}, headers=clinician.headers
    )
    assert r.status_code == 422
    assert r.json()["detail"] == "height_m in the body: input should be less than or equal to 2.8"
    assert r.json()["errors"][0]["loc"] == ["body", "height_m"]
    r = client.post(
        f"{API}/patients", json={"code": "PD-2", "colour": "blue"}, headers=clinician.headers
    )
    assert r.status_code == 422 and "colour in the body: extra inputs" in r.json()["detail"]
    r = client.post(
        f"{API}/patients",
        content=b'{"code": "PD-3", "body_mass_kg": NaN}',
        headers={**clinician.headers, "Content-Type": "application/json"},
    )
    assert r.status_code == 422 and r.json()["detail"].startswith("body_mass_kg in the body")
    r = client.post(
        f"{API}/patients",
        content=b'{"code": ',
        headers={**clinician.headers, "Content-Type": "application/json"},
    )
    # one sentence that says what is wrong and where (before: "9 in the body: jSON decode error")
    assert r.status_code == 422, r.text
    assert r.json()["detail"] == (
        "the request body is not valid JSON at character 9 (Expecting value)"
    ), r.json()["detail"]
    assert client.get(f"{API}/patients", headers=clinician.headers).json()["total"] == 1


def test_sessions_filter_and_paginate(client: TestClient, clinician: Actor, viewer: Actor) -> None:
    a = _post(client, clinician, "/patients", {"code": "A"})
    b = _post(client, clinician, "/patients", {"code": "B"})
    ids = []
    for day in range(1, 8):
        s = _post(
            client,
            clinician,
            "/sessions",
            {
                "patient_id": (a if day % 2 else b)["id"],
                "started_at": f"2025-05-{day:02d}T10:00:00Z",
                "status": "interrupted" if day == 3 else "completed",
                "device": "wrist IMU v2",
            },
        )
        ids.append(s["id"])
    assert s["clinician_id"] == clinician.user.id
    page = client.get(f"{API}/sessions?limit=3&offset=0", headers=viewer.headers).json()
    assert page["total"] == 7 and page["limit"] == 3
    assert [x["id"] for x in page["items"]] == ids[::-1][:3]
    page = client.get(f"{API}/sessions?limit=3&offset=6", headers=viewer.headers).json()
    assert [x["id"] for x in page["items"]] == [ids[0]]
    r = client.get(f"{API}/sessions", params={"patient_id": a["id"]}, headers=viewer.headers)
    assert r.json()["total"] == 4
    r = client.get(f"{API}/sessions?status=interrupted", headers=viewer.headers)
    assert [x["id"] for x in r.json()["items"]] == [ids[2]]
    r = client.get(
        f"{API}/sessions",
        params={"since": "2025-05-02", "until": "2025-05-04"},
        headers=viewer.headers,
    )
    assert [x["id"] for x in r.json()["items"]] == [ids[2], ids[1]]
    _post(client, clinician, "/trials", {"session_id": ids[4], "task": "kinetic"})
    r = client.get(f"{API}/sessions?task=kinetic", headers=viewer.headers)
    assert [x["id"] for x in r.json()["items"]] == [ids[4]]
    r = client.get(f"{API}/sessions?limit=501", headers=viewer.headers)
    assert r.status_code == 422 and r.json()["detail"].startswith("limit in the query")
    r = client.get(f"{API}/sessions?status=asleep", headers=viewer.headers)
    assert r.status_code == 422


def test_session_and_trial_rules(client: TestClient, clinician: Actor) -> None:
    r = client.post(f"{API}/sessions", json={"patient_id": 99}, headers=clinician.headers)
    assert r.status_code == 404 and r.json() == {"detail": "there is no patient 99"}
    p = _post(client, clinician, "/patients", {"code": "A"})
    r = client.post(
        f"{API}/sessions",
        json={
            "patient_id": p["id"],
            "started_at": "2025-01-02T10:00:00Z",
            "ended_at": "2025-01-01T10:00:00Z",
        },
        headers=clinician.headers,
    )
    assert r.status_code == 422 and "cannot end" in r.json()["detail"]
    # "live" is the server's alone: set by hand, the next start took the session for one a
    # crash left behind and marked it interrupted
    live = "status in the body: a session is live only while the server runs it: start one"
    r = client.post(
        f"{API}/sessions", json={"patient_id": p["id"], "status": "live"}, headers=clinician.headers
    )
    assert r.status_code == 422 and r.json()["detail"].startswith(live), r.json()
    s = _post(client, clinician, "/sessions", {"patient_id": p["id"], "status": "imported"})
    r = client.patch(
        f"{API}/sessions/{s['id']}", json={"status": "live"}, headers=clinician.headers
    )
    assert r.status_code == 422 and r.json()["detail"].startswith(live), r.json()
    r = client.patch(
        f"{API}/sessions/{s['id']}",
        json={"status": "completed", "ended_at": "2099-01-01T00:00:00Z"},
        headers=clinician.headers,
    )
    assert r.status_code == 200 and r.json()["status"] == "completed"
    t = _post(
        client,
        clinician,
        "/trials",
        {
            "session_id": s["id"],
            "task": "postural",
            "side": "left",
            "condition": "FES",
            "start_s": 2,
            "end_s": 32,
        },
    )
    assert t["condition"] == "fes" and t["side"] == "left"
    r = client.post(
        f"{API}/trials",
        json={"session_id": s["id"], "task": "rest", "start_s": 10, "end_s": 5},
        headers=clinician.headers,
    )
    assert r.status_code == 422 and "must end after it starts" in r.json()["detail"]
    r = client.get(f"{API}/trials?condition=fes&task=postural", headers=clinician.headers)
    assert [x["id"] for x in r.json()["items"]] == [t["id"]]
    r = client.delete(f"{API}/sessions/{s['id']}", headers=clinician.headers)
    assert r.status_code == 409 and "trials (1)" in r.json()["detail"]
    r = client.delete(f"{API}/trials/{t['id']}", headers=clinician.headers)
    assert r.status_code == 200
    r = client.delete(f"{API}/sessions/{s['id']}", headers=clinician.headers)
    assert r.status_code == 200 and r.json()["deleted"] == {"sessions": [s["id"]]}


def test_stimulation_events_list(client: TestClient, clinician: Actor, store: Any) -> None:
    from tremorlab.store import events

    p = _post(client, clinician, "/patients", {"code": "A"})
    s = _post(client, clinician, "/sessions", {"patient_id": p["id"]})
    with store.session() as db:
        events.add_stimulation_events(
            db,
            session_id=s["id"],
            events=[
                events.StimulationSample(
                    time_s=t,
                    channel="ECR",
                    current_ma=10.0,
                    pulse_width_us=200.0,
                    frequency_hz=40.0,
                    kind="train",
                )
                for t in (2.0, 1.0)
            ],
        )
    r = client.get(f"{API}/sessions/{s['id']}/stimulation-events", headers=clinician.headers)
    assert r.status_code == 200
    assert [e["time_s"] for e in r.json()["items"]] == [1.0, 2.0]
    assert r.json()["items"][0]["charge_uc"] == 2.0  # 10 mA x 200 µs


def test_unknown_routes_and_methods(client: TestClient, clinician: Actor) -> None:
    r = client.get(f"{API}/nothing-here", headers=clinician.headers)
    assert r.status_code == 404 and r.json() == {
        "detail": "there is no endpoint /api/v1/nothing-here"
    }
    r = client.put(f"{API}/patients", headers=clinician.headers)
    assert r.status_code == 405 and r.json() == {"detail": "PUT is not allowed on /api/v1/patients"}
