"""Reports over HTTP: JSON, HTML, PDF, trials, parameters, the longitudinal view, deletes."""

from typing import Any

import pytest

from tests.api.conftest import Actor, TestClient
from tests.store.samples import sine_csv
from tremorlab.api.schemas import ReportCreate
from tremorlab.reports import ReportParams
from tremorlab.store import Store

API = "/api/v1"


def _recording(client: TestClient, actor: Actor, **fields: Any) -> dict[str, Any]:
    data = sine_csv(freq_hz=fields.pop("freq_hz", 5.0), seed=fields.pop("seed", 0))
    r = client.post(
        f"{API}/recordings",
        files={"file": ("w.csv", data)},
        data={k: str(v) for k, v in fields.items()},
        headers=actor.headers,
    )
    assert r.status_code == 201, r.text
    out: dict[str, Any] = r.json()
    return out


def test_the_parameter_schema_is_report_params() -> None:
    names = set(ReportCreate.model_fields) - {"trial_id"}
    assert names == set(ReportParams.__dataclass_fields__)


def test_report_json_html_and_pdf(client: TestClient, clinician: Actor, viewer: Actor) -> None:
    rec = _recording(client, clinician)
    made = client.post(
        f"{API}/recordings/{rec['id']}/reports", json={"nperseg": 128}, headers=clinician.headers
    ).json()
    r = client.get(f"{API}/reports/{made['id']}", headers=viewer.headers)
    assert r.status_code == 200
    body = r.json()
    assert body["params"]["nperseg"] == 128 and body["result"]["analysis"]["nperseg"] == 128
    for key in ("schema_version", "recording", "analysis", "channels", "dominant", "spectra"):
        assert key in body["result"]
    html = client.get(f"{API}/reports/{made['id']}.html", headers=viewer.headers)
    assert html.status_code == 200 and html.headers["content-type"].startswith("text/html")
    assert "<svg" in html.text and "w.csv" in html.text
    pdf = client.get(f"{API}/reports/{made['id']}.pdf", headers=viewer.headers)
    assert pdf.status_code == 200 and pdf.headers["content-type"] == "application/pdf"
    assert pdf.content.startswith(b"%PDF")
    listed = client.get(
        f"{API}/reports", params={"recording_id": rec["id"]}, headers=viewer.headers
    )
    assert listed.json()["total"] == 1 and "result" not in listed.json()["items"][0]
    assert client.get(f"{API}/reports/999.pdf", headers=viewer.headers).status_code == 404


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"nperseg": 8}, "nperseg in the body"),
        ({"tremor_band_hz": [12, 3]}, "tremor_band_hz must be [low, high] with low < high"),
        ({"target_fs_hz": 20}, "above twice the tremor band"),
        ({"start_s": 30, "end_s": 10}, "must end after it starts"),
        ({"channels": ["emg_9"]}, "no channel named 'emg_9'"),
        ({"start_s": 19.5}, "shorter than one analysis window"),
        ({"smoothing": 3}, "smoothing in the body"),
        ({"window": "nonsense"}, "'nonsense' is not a window scipy.signal knows"),
        ({"trial_id": 77}, "there is no trial 77"),
    ],
)
def test_bad_report_parameters(
    client: TestClient, clinician: Actor, body: dict[str, Any], message: str
) -> None:
    rec = _recording(client, clinician)
    r = client.post(f"{API}/recordings/{rec['id']}/reports", json=body, headers=clinician.headers)
    assert r.status_code in (404, 422), r.text
    assert message in r.json()["detail"]
    assert client.get(f"{API}/reports", headers=clinician.headers).json()["total"] == 0


def test_nan_parameters_are_refused(client: TestClient, clinician: Actor) -> None:
    rec = _recording(client, clinician)
    r = client.post(
        f"{API}/recordings/{rec['id']}/reports",
        content=b'{"highpass_hz": NaN}',
        headers={**clinician.headers, "Content-Type": "application/json"},
    )
    assert r.status_code == 422 and r.json()["detail"].startswith("highpass_hz in the body")


def test_trial_reports_feed_the_longitudinal_view(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    patient = client.post(
        f"{API}/patients", json={"code": "PD-7"}, headers=clinician.headers
    ).json()
    expected = []
    for i, (date, f_hz) in enumerate([("2025-06-01", 6.0), ("2025-01-15", 5.0)]):
        s = client.post(
            f"{API}/sessions",
            json={"patient_id": patient["id"], "started_at": f"{date}T09:00:00Z"},
            headers=clinician.headers,
        ).json()
        rec = _recording(client, clinician, session_id=s["id"], freq_hz=f_hz, seed=i)
        t = client.post(
            f"{API}/trials",
            json={
                "session_id": s["id"],
                "task": "postural",
                "recording_id": rec["id"],
                "start_s": 0,
                "end_s": 19,
            },
            headers=clinician.headers,
        ).json()
        r = client.post(
            f"{API}/recordings/{rec['id']}/reports",
            json={"trial_id": t["id"]},
            headers=clinician.headers,
        )
        assert r.status_code == 201 and r.json()["trial_id"] == t["id"]
        assert r.json()["result"]["recording"]["duration_s"] == pytest.approx(19.0)
        expected.append((date, f_hz))
    r = client.get(f"{API}/patients/{patient['id']}/longitudinal", headers=viewer.headers)
    assert r.status_code == 200
    points = r.json()["points"]
    assert [p["at"][:10] for p in points] == ["2025-01-15", "2025-06-01"]
    assert [p["peak_frequency_hz"] for p in points] == pytest.approx([5.0, 6.0], abs=0.05)
    assert all(p["task"] == "postural" and p["amplitude_unit"] == "cm" for p in points)
    r = client.get(f"{API}/patients/{patient['id']}/longitudinal?task=rest", headers=viewer.headers)
    assert r.json()["points"] == []
    assert client.get(f"{API}/patients/999/longitudinal", headers=viewer.headers).status_code == 404


def test_a_trials_report_made_before_its_span_changed_is_superseded(
    client: TestClient, clinician: Actor, viewer: Actor
) -> None:
    # a trial of 0-19 s gets its report; its span is then changed to 5-15 s. Before, the old
    # report stayed in the trend under the trial's task, and the session page showed it as the
    # trial's figure
    h = clinician.headers
    patient = client.post(f"{API}/patients", json={"code": "PD-9"}, headers=h).json()
    s = client.post(f"{API}/sessions", json={"patient_id": patient["id"]}, headers=h).json()
    rec = _recording(client, clinician, session_id=s["id"])
    span = {"recording_id": rec["id"], "start_s": 0, "end_s": 19}
    trial = client.post(
        f"{API}/trials", json={"session_id": s["id"], "task": "rest", **span}, headers=h
    ).json()
    reports_url = f"{API}/recordings/{rec['id']}/reports"
    old = client.post(reports_url, json={"trial_id": trial["id"]}, headers=h).json()
    assert old["superseded"] is False

    def state() -> tuple[dict[int, bool], list[int], int]:
        listed = client.get(f"{API}/reports?trial_id={trial['id']}", headers=viewer.headers)
        trend = client.get(f"{API}/patients/{patient['id']}/longitudinal", headers=viewer.headers)
        body = trend.json()
        return (
            {r["id"]: r["superseded"] for r in listed.json()["items"]},
            [p["report_id"] for p in body["points"]],
            body["superseded_reports"],
        )

    assert state() == ({old["id"]: False}, [old["id"]], 0)
    patch = client.patch(f"{API}/trials/{trial['id']}", json={"start_s": 5, "end_s": 15}, headers=h)
    assert patch.status_code == 200, patch.text
    assert state() == ({old["id"]: True}, [], 1)
    got = client.get(f"{API}/reports/{old['id']}", headers=viewer.headers).json()
    assert got["superseded"] is True
    assert (got["params"]["start_s"], got["params"]["end_s"]) == (0, 19)  # the span it describes
    new = client.post(reports_url, json={"trial_id": trial["id"]}, headers=h).json()
    assert new["id"] != old["id"] and new["superseded"] is False
    assert state() == ({old["id"]: True, new["id"]: False}, [new["id"]], 1)
    # the span back as it was: the first report describes the trial again
    client.patch(f"{API}/trials/{trial['id']}", json={"start_s": 0, "end_s": 19}, headers=h)
    assert state() == ({old["id"]: False, new["id"]: True}, [old["id"]], 1)


def test_delete_a_report(client: TestClient, clinician: Actor) -> None:
    rec = _recording(client, clinician)
    made = client.post(f"{API}/recordings/{rec['id']}/reports", headers=clinician.headers).json()
    client.get(f"{API}/reports/{made['id']}.pdf", headers=clinician.headers)
    r = client.delete(f"{API}/reports/{made['id']}", headers=clinician.headers)
    assert r.status_code == 200 and r.json()["deleted"] == {"reports": [made["id"]]}
    assert client.get(f"{API}/reports/{made['id']}", headers=clinician.headers).status_code == 404
    r = client.get(f"{API}/reports/{made['id']}/tmd-recommendations", headers=clinician.headers)
    assert r.status_code == 404


def test_the_same_bytes_read_at_another_rate_are_reported_at_that_rate(
    client: TestClient, clinician: Actor
) -> None:
    # A CSV without a time column is read at the fs_hz given at upload: the same bytes at 50 Hz
    # hold a 4 Hz sine where at 100 Hz they hold an 8 Hz one (f × 50/100), for twice as long.
    data = sine_csv(freq_hz=8.0, fs_hz=100.0, time_column=False)
    peaks = {}
    for fs_hz in (100.0, 50.0):
        up = client.post(
            f"{API}/recordings",
            files={"file": ("w.csv", data)},
            data={"fs_hz": str(fs_hz)},
            headers=clinician.headers,
        )
        assert up.status_code == 201, up.text
        r = client.post(f"{API}/recordings/{up.json()['id']}/reports", headers=clinician.headers)
        assert r.status_code == 201, r.text
        result = r.json()["result"]
        assert result["recording"]["fs_hz"] == pytest.approx(fs_hz)
        assert result["recording"]["duration_s"] == pytest.approx(20.0 * 100.0 / fs_hz)
        peaks[fs_hz] = r.json()["peak_frequency_hz"]
    assert peaks[100.0] == pytest.approx(8.0, abs=0.05)
    assert peaks[50.0] == pytest.approx(4.0, abs=0.05)


def test_a_kept_rendering_follows_its_sessions_date_and_its_recordings_move(
    client: TestClient, clinician: Actor, store: Store
) -> None:
    # The page and the PDF are rendered once and kept; their title names the session and its
    # date. Corrected afterwards (the session's start, the recording moved to another session),
    # the kept page had gone on saying the old session and date.
    patient = client.post(f"{API}/patients", json={"code": "PD-9"}, headers=clinician.headers)
    sessions = [
        client.post(
            f"{API}/sessions",
            json={"patient_id": patient.json()["id"], "started_at": f"{day}T09:00:00Z"},
            headers=clinician.headers,
        ).json()
        for day in ("2025-05-01", "2025-07-01")
    ]
    rec = _recording(client, clinician, session_id=sessions[0]["id"])
    made = client.post(f"{API}/recordings/{rec['id']}/reports", headers=clinician.headers).json()
    page = f"{API}/reports/{made['id']}.html"
    assert (
        f"session {sessions[0]['id']}, 2025-05-01"
        in client.get(page, headers=clinician.headers).text
    )
    assert (
        client.get(f"{API}/reports/{made['id']}.pdf", headers=clinician.headers).status_code == 200
    )
    r = client.patch(
        f"{API}/sessions/{sessions[0]['id']}",
        json={"started_at": "2025-06-01T09:00:00Z"},
        headers=clinician.headers,
    )
    assert r.status_code == 200, r.text
    text = client.get(page, headers=clinician.headers).text
    assert f"session {sessions[0]['id']}, 2025-06-01" in text and "2025-05-01" not in text
    r = client.patch(
        f"{API}/recordings/{rec['id']}",
        json={"session_id": sessions[1]["id"]},
        headers=clinician.headers,
    )
    assert r.status_code == 200, r.text
    assert (
        f"session {sessions[1]['id']}, 2025-07-01"
        in client.get(page, headers=clinician.headers).text
    )
    # one kept file per rendering, the stale ones gone
    kept = sorted(p.suffix for p in store.reports_dir.iterdir())
    assert kept == [".html", ".pdf"]


def test_equivalent_parameters_are_one_report(client: TestClient, clinician: Actor) -> None:
    # before, each way of asking for the whole recording had its own params_hash: the same
    # report was computed and stored six times, and the patient's trend showed six points
    rec = _recording(client, clinician)
    names = [c["name"] for c in rec["channels"]]
    duration = rec["duration_s"]
    ids = set()
    for body in (
        {},
        {"channels": []},
        {"channels": names},
        {"start_s": 0},
        {"end_s": duration},
        {"start_s": 0, "end_s": duration + 5},
    ):
        r = client.post(
            f"{API}/recordings/{rec['id']}/reports", json=body, headers=clinician.headers
        )
        assert r.status_code in (200, 201), r.text
        ids.add(r.json()["id"])
        assert r.json()["params"]["start_s"] is None and r.json()["params"]["channels"] is None
    assert len(ids) == 1
    # a real span or another channel order is another report
    part = client.post(
        f"{API}/recordings/{rec['id']}/reports",
        json={"end_s": duration / 2},
        headers=clinician.headers,
    ).json()
    assert part["id"] not in ids and part["params"]["end_s"] == duration / 2


def test_a_report_of_an_older_analysis_is_made_again_and_not_plotted_twice(
    client: TestClient, clinician: Actor, store: Store
) -> None:
    # a report stored by an older TremorLab (its figures, say, the band's amplitude): before,
    # the same request was answered with it as if current, and had a newer one been made, the
    # patient's trend would have shown both
    from tremorlab.analysis import ANALYSIS_VERSION
    from tremorlab.store import reports as store_reports
    from tremorlab.store.models import Report

    h = clinician.headers
    patient = client.post(f"{API}/patients", json={"code": "PD-OLD"}, headers=h).json()
    rec = _recording(client, clinician, patient_id=patient["id"])
    first = client.post(f"{API}/recordings/{rec['id']}/reports", json={}, headers=h).json()
    assert first["analysis_version"] == ANALYSIS_VERSION and first["outdated"] is False
    assert first["result"]["analysis_version"] == ANALYSIS_VERSION
    with store.session() as db:  # as an older version stored it: no version, the old key
        old = db.get(Report, first["id"])
        assert old is not None
        old.result = {k: v for k, v in old.result.items() if k != "analysis_version"}
        # and its parameters as they were kept before they were made canonical (a span from 0)
        old.params = {**old.params, "start_s": 0.0}
        old.params_hash = store_reports.params_hash(old.params)
        old.cache_key = f"{rec['id']}:-:{old.params_hash}"
        db.commit()
    listed = client.get(f"{API}/reports/{first['id']}", headers=h).json()
    assert listed["analysis_version"] == 1 and listed["outdated"] is True
    again = client.post(f"{API}/recordings/{rec['id']}/reports", json={}, headers=h)
    assert again.status_code == 201, again.text  # made anew, not the old one
    assert again.json()["id"] != first["id"] and again.json()["outdated"] is False
    trend = client.get(f"{API}/patients/{patient['id']}/longitudinal", headers=h).json()
    assert [p["report_id"] for p in trend["points"]] == [again.json()["id"]]
    assert trend["superseded_reports"] == 1
