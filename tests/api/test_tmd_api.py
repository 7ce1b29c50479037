"""TMD recommendations from a stored report, over HTTP."""

from tests.api.conftest import Actor, TestClient
from tests.store.samples import sine_csv

API = "/api/v1"


def _report(client: TestClient, actor: Actor, patient_id: int | None = None) -> int:
    data = {"patient_id": str(patient_id)} if patient_id else {}
    rec = client.post(
        f"{API}/recordings",
        files={"file": ("w.csv", sine_csv(freq_hz=6.0, seed=1))},
        data=data,
        headers=actor.headers,
    ).json()
    made = client.post(f"{API}/recordings/{rec['id']}/reports", json={}, headers=actor.headers)
    assert made.status_code == 201, made.text
    report_id: int = made.json()["id"]
    return report_id


def test_recommendation_from_a_report_uses_the_patients_build(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    patient = client.post(
        f"{API}/patients",
        json={"code": "TMD-01", "body_mass_kg": 75.4, "height_m": 1.75},
        headers=clinician.headers,
    ).json()
    report_id = _report(client, clinician, patient["id"])
    r = client.post(
        f"{API}/reports/{report_id}/tmd-recommendations",
        json={"n": 3, "mass_ratio": 0.02, "segment": "palm", "position": 0.45},
        headers=clinician.headers,
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["parameters"]["body_mass_kg"] == 75.4
    tmds = body["result"]["tmds"]
    assert len(tmds) == 3
    total_g = sum(t["mass_g"] for t in tmds)
    assert abs(total_g - 0.02 * 0.05 * 75.4 * 1000) < 1.0  # 2% of the arm (5% of body mass)
    for t in tmds:
        assert {
            "mass_g",
            "stiffness_n_per_m",
            "damping_ns_per_m",
            "frequency_hz",
            "damping_ratio",
            "segment",
            "position_mm",
        } <= set(t)
    listed = client.get(f"{API}/reports/{report_id}/tmd-recommendations", headers=viewer.headers)
    assert listed.json()["total"] == 1


def test_recommendation_needs_a_build_and_a_writer(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    report_id = _report(client, clinician)
    r = client.post(
        f"{API}/reports/{report_id}/tmd-recommendations", json={}, headers=clinician.headers
    )
    assert r.status_code == 422
    assert "needs the patient's body mass and height" in r.json()["detail"]
    r = client.post(
        f"{API}/reports/{report_id}/tmd-recommendations",
        json={"body_mass_kg": 70, "height_m": 1.7},
        headers=viewer.headers,
    )
    assert r.status_code == 403
    r = client.post(
        f"{API}/reports/999/tmd-recommendations",
        json={"body_mass_kg": 70, "height_m": 1.7},
        headers=clinician.headers,
    )
    assert r.status_code == 404


def test_the_api_accepts_the_models_own_ranges(client: TestClient, clinician: Actor) -> None:
    # before, the API refused what the model and the CLI accept (over 250 kg or 2.3 m, more
    # than 8 TMDs, a mass ratio over 0.1): one place, tremorlab.biomech, says the ranges now
    report_id = _report(client, clinician)
    url = f"{API}/reports/{report_id}/tmd-recommendations"
    edge = {"body_mass_kg": 300, "height_m": 2.5, "n": 10, "mass_ratio": 0.2, "position": 1.0}
    r = client.post(url, json=edge, headers=clinician.headers)
    assert r.status_code == 201, r.text
    assert len(r.json()["result"]["tmds"]) == 10
    for field, value, said in (
        ("body_mass_kg", 300.5, "less than or equal to 300"),
        ("height_m", 0.99, "greater than or equal to 1"),
        ("n", 11, "less than or equal to 10"),
        ("mass_ratio", 0.21, "less than or equal to 0.2"),
        ("position", 0.0, "greater than 0"),
    ):
        r = client.post(url, json={**edge, field: value}, headers=clinician.headers)
        assert r.status_code == 422 and field in r.text and said in r.text, r.text


def test_a_misspelt_parameter_is_refused_not_ignored(client: TestClient, clinician: Actor) -> None:
    """Before, ``mass_ration`` (for ``mass_ratio``) was dropped without a word and the
    recommendation was made, stored and audited with the default 2 % mass ratio."""
    report_id = _report(client, clinician)
    r = client.post(
        f"{API}/reports/{report_id}/tmd-recommendations",
        json={"body_mass_kg": 70, "height_m": 1.7, "mass_ration": 0.1},
        headers=clinician.headers,
    )
    assert r.status_code == 422, r.text
    assert r.json()["detail"] == "mass_ration in the body: extra inputs are not permitted"
    listed = client.get(f"{API}/reports/{report_id}/tmd-recommendations", headers=clinician.headers)
    assert listed.json()["total"] == 0
