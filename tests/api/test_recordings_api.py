"""Uploads (streamed, validated, all-or-nothing), downloads, and reports over HTTP."""

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI

from tests.api.conftest import Actor, TestClient, make_settings
from tests.store.samples import G, paradigma_zip, pyedflib_edf, sine_csv
from tremorlab.api import compute
from tremorlab.api.app import create_app
from tremorlab.api.errors import CONCURRENT_CHANGE
from tremorlab.recordings import read_recording, write_recording
from tremorlab.store import Store, deletion, sessions
from tremorlab.store import recordings as recordings_store

API = "/api/v1"


def _upload(client: TestClient, actor: Actor, name: str, data: bytes, **fields: Any) -> Any:
    return client.post(
        f"{API}/recordings",
        files={"file": (name, data, "application/octet-stream")},
        data={k: str(v) for k, v in fields.items()},
        headers=actor.headers,
    )


def _nothing_stored(client: TestClient, actor: Actor, store: Store) -> None:
    assert client.get(f"{API}/recordings", headers=actor.headers).json()["total"] == 0
    leftovers = [p for p in store.recordings_dir.rglob("*") if p.is_file()]
    assert leftovers == []


def test_csv_upload_and_its_report(client: TestClient, clinician: Actor) -> None:
    data = sine_csv(time_column=False, freq_hz=5.0, amplitude_g=0.1)
    r = _upload(client, clinician, "wrist.csv", data, fs_hz=100)
    assert r.status_code == 201, r.text
    rec = r.json()
    assert (rec["format"], rec["fs_hz"], rec["n_samples"], rec["original_name"]) == (
        "csv",
        100.0,
        2000,
        "wrist.csv",
    )
    r = client.post(f"{API}/recordings/{rec['id']}/reports", json={}, headers=clinician.headers)
    assert r.status_code == 201 and r.json()["cached"] is False
    result = r.json()["result"]
    assert result["schema_version"] == 1
    acc_x = next(c for c in result["channels"] if c["name"] == "acc_x")
    assert acc_x["peak_frequency_hz"] == pytest.approx(5.0, abs=0.05)
    assert acc_x["band_power"] == pytest.approx((0.1 * G) ** 2 / 2, rel=0.02)  # A²/2
    again = client.post(f"{API}/recordings/{rec['id']}/reports", headers=clinician.headers)
    assert again.status_code == 200 and again.json()["cached"] is True
    assert again.json()["id"] == r.json()["id"]


def test_edf_written_by_pyedflib_gives_a_report(
    client: TestClient, clinician: Actor, tmp_path: Path
) -> None:
    edf = pyedflib_edf(tmp_path / "gyro.edf", freq_hz=6.0)
    r = _upload(client, clinician, "gyro.edf", edf.read_bytes())
    assert r.status_code == 201, r.text
    assert r.json()["format"] == "edf" and r.json()["fs_hz"] == 200.0
    report = client.post(f"{API}/recordings/{r.json()['id']}/reports", headers=clinician.headers)
    assert report.status_code == 201
    assert report.json()["peak_frequency_hz"] == pytest.approx(6.0, abs=0.1)
    assert report.json()["dominant_channel"] in ("gyro_principal", "gyro_x")


def test_bdf_upload(client: TestClient, clinician: Actor, tmp_path: Path) -> None:
    source = read_recording(pyedflib_edf(tmp_path / "g.edf"))
    bdf = write_recording(source, tmp_path / "g.bdf")
    r = _upload(client, clinician, "g.bdf", bdf.read_bytes())
    assert r.status_code == 201, r.text
    assert r.json()["format"] == "bdf" and r.json()["n_samples"] == source.n_samples


def test_paradigma_tsdf_zip_gives_a_report(client: TestClient, clinician: Actor) -> None:
    r = _upload(client, clinician, "paradigma_imu.zip", paradigma_zip())
    assert r.status_code == 201, r.text
    rec = r.json()
    assert rec["format"] == "tsdf" and rec["n_samples"] == 72947
    assert rec["fs_hz"] == pytest.approx(100.0, rel=0.01)
    assert rec["start_time"] == "2021-06-27T16:52:20Z"
    assert len(rec["channels"]) == 6
    report = client.post(f"{API}/recordings/{rec['id']}/reports", headers=clinician.headers)
    assert report.status_code == 201, report.text
    dominant = report.json()["result"]["dominant"]
    assert dominant["channel"] == "gyro_principal"
    assert 3.0 <= dominant["peak_frequency_hz"] <= 12.0


@pytest.mark.parametrize(
    ("name", "data", "fields", "message"),
    [
        ("notes.txt", b"hello, this is not a recording\n", {}, "not of the form name[unit]"),
        ("scan.png", b"\x89PNG\r\n\x1a\n" + b"\0" * 64, {}, "cannot tell the format of scan.png"),
        ("wrist.csv", sine_csv(time_column=False), {}, "sampling rate"),
        (
            "nan.csv",
            b"time_s,acc_x[g]\n" + b"".join(b"%.2f,nan\n" % (i / 100) for i in range(600)),
            {},
            "NaN",
        ),
        ("meta.json", b"{}", {}, "as a .zip of its files"),
        ("empty.edf", b"", {}, "empty"),
        ("w.csv", sine_csv(), {"fs_hz": "fast"}, "fs_hz in the form"),
        ("w.csv", sine_csv(), {"patient_id": "7"}, "there is no patient 7"),
    ],
)
def test_bad_uploads_leave_nothing_behind(
    client: TestClient,
    clinician: Actor,
    store: Store,
    name: str,
    data: bytes,
    fields: dict[str, str],
    message: str,
) -> None:
    r = _upload(client, clinician, name, data, **fields)
    assert r.status_code in (404, 422), r.text
    assert message in r.json()["detail"]
    _nothing_stored(client, clinician, store)


def test_a_truncated_edf_is_refused(
    client: TestClient, clinician: Actor, store: Store, tmp_path: Path
) -> None:
    data = pyedflib_edf(tmp_path / "g.edf").read_bytes()
    r = _upload(client, clinician, "cut.edf", data[: len(data) // 2 + 7])
    assert r.status_code == 422 and "cut.edf" in r.json()["detail"]
    _nothing_stored(client, clinician, store)


def test_a_truncated_form_is_refused(client: TestClient, clinician: Actor, store: Store) -> None:
    body = (
        b'--XyZ\r\nContent-Disposition: form-data; name="file"; filename="w.csv"\r\n\r\n'
        + sine_csv()[:5000]
    )
    r = client.post(
        f"{API}/recordings",
        content=body,
        headers={**clinician.headers, "Content-Type": "multipart/form-data; boundary=XyZ"},
    )
    assert r.status_code == 422 and "truncated" in r.json()["detail"]
    _nothing_stored(client, clinician, store)


def test_not_multipart_or_no_file(client: TestClient, clinician: Actor, store: Store) -> None:
    r = client.post(f"{API}/recordings", json={"file": "x"}, headers=clinician.headers)
    assert r.status_code == 422 and "multipart/form-data" in r.json()["detail"]
    r = client.post(
        f"{API}/recordings",
        files={"other": ("a.csv", b"1")},
        data={"fs_hz": "1"},
        headers=clinician.headers,
    )
    assert r.status_code == 422, r.text
    _nothing_stored(client, clinician, store)


def test_oversize_uploads_get_413(store: Store, clinician: Actor) -> None:
    small = dataclasses.replace(store, max_recording_bytes=20_000)
    app: FastAPI = create_app(make_settings(store), store=small)
    with TestClient(app) as client:
        data = sine_csv()  # ~100 kB
        assert len(data) > 20_000
        r = _upload(client, clinician, "big.csv", data)
        assert r.status_code == 413
        assert r.json()["detail"].endswith("the 19.5 KiB limit (TREMORLAB_MAX_RECORDING_BYTES)"), (
            r.json()["detail"]
        )
        # a Content-Length over the limit is refused before reading anything
        r = client.post(
            f"{API}/recordings",
            content=b"x" * 2_000_000,
            headers={**clinician.headers, "Content-Type": "multipart/form-data; boundary=b"},
        )
        assert r.status_code == 413
        _nothing_stored(client, clinician, small)


def test_downloads_original_csv_and_edf(
    client: TestClient, clinician: Actor, tmp_path: Path
) -> None:
    original = pyedflib_edf(tmp_path / "g.edf").read_bytes()
    rec = _upload(client, clinician, "g.edf", original).json()
    r = client.get(f"{API}/recordings/{rec['id']}/file", headers=clinician.headers)
    assert r.status_code == 200 and r.content == original
    assert 'filename="g.edf"' in r.headers["content-disposition"]
    source = read_recording(tmp_path / "g.edf")
    for fmt in ("csv", "edf", "bdf"):
        r = client.get(f"{API}/recordings/{rec['id']}.{fmt}", headers=clinician.headers)
        assert r.status_code == 200, r.text
        path = tmp_path / f"back.{fmt}"
        path.write_bytes(r.content)
        back = read_recording(path)
        assert back.channel_names == source.channel_names
        np.testing.assert_allclose(back.samples, source.samples, atol=np.deg2rad(0.02))
    assert r.headers["content-type"] == "application/octet-stream"
    # another suffix: what is offered (before: "recording_id ... should be a valid integer")
    r = client.get(f"{API}/recordings/{rec['id']}.tsdf", headers=clinician.headers)
    assert r.status_code == 404
    assert r.json()["detail"] == (
        "recordings are downloaded as .csv, .edf or .bdf, or as the original file "
        "(/recordings/{id}/file), not as .tsdf"
    )


def test_assign_and_delete_a_recording(client: TestClient, clinician: Actor, store: Store) -> None:
    rec = _upload(client, clinician, "w.csv", sine_csv()).json()
    p = client.post(f"{API}/patients", json={"code": "A"}, headers=clinician.headers).json()
    s = client.post(
        f"{API}/sessions", json={"patient_id": p["id"]}, headers=clinician.headers
    ).json()
    r = client.patch(
        f"{API}/recordings/{rec['id']}", json={"session_id": s["id"]}, headers=clinician.headers
    )
    assert r.status_code == 200 and (r.json()["patient_id"], r.json()["session_id"]) == (
        p["id"],
        s["id"],
    )
    listed = client.get(
        f"{API}/recordings", params={"patient_id": p["id"]}, headers=clinician.headers
    )
    assert listed.json()["total"] == 1
    report = client.post(f"{API}/recordings/{rec['id']}/reports", headers=clinician.headers).json()
    client.get(f"{API}/reports/{report['id']}.html", headers=clinician.headers)
    r = client.delete(f"{API}/recordings/{rec['id']}", headers=clinician.headers)
    assert r.status_code == 409 and "reports (1)" in r.json()["detail"]
    r = client.delete(f"{API}/recordings/{rec['id']}?cascade=true", headers=clinician.headers)
    assert r.status_code == 200 and r.json()["deleted"]["reports"] == [report["id"]]
    assert [p for p in store.recordings_dir.rglob("*") if p.is_file()] == []
    assert list(store.reports_dir.iterdir()) == []


def test_a_recording_holding_trials_does_not_move_to_another_session(
    client: TestClient, clinician: Actor
) -> None:
    # before, the move was accepted and the trials of session 1 went on pointing at a recording
    # of session 2 (or of another patient)
    h = clinician.headers
    p = client.post(f"{API}/patients", json={"code": "A"}, headers=h).json()
    s1, s2 = (
        client.post(f"{API}/sessions", json={"patient_id": p["id"]}, headers=h).json()
        for _ in range(2)
    )
    rec = _upload(client, clinician, "w.csv", sine_csv(), session_id=s1["id"]).json()
    trial = client.post(
        f"{API}/trials",
        json={"session_id": s1["id"], "task": "rest", "recording_id": rec["id"], "start_s": 1.0},
        headers=h,
    )
    assert trial.status_code == 201, trial.text
    r = client.patch(f"{API}/recordings/{rec['id']}", json={"session_id": s2["id"]}, headers=h)
    assert r.status_code == 409
    assert r.json()["detail"] == (
        f"recording {rec['id']} holds 1 trial(s) of session {s1['id']} (trial "
        f"{trial.json()['id']}): delete them, or give them another recording, before it moves"
    )
    got = client.get(f"{API}/recordings/{rec['id']}", headers=h).json()
    assert got["session_id"] == s1["id"]  # nothing changed
    # its notes still change, and once the trial is gone it moves
    r = client.patch(f"{API}/recordings/{rec['id']}", json={"notes": "ok"}, headers=h)
    assert r.status_code == 200
    assert client.delete(f"{API}/trials/{trial.json()['id']}", headers=h).status_code == 200
    r = client.patch(f"{API}/recordings/{rec['id']}", json={"session_id": s2["id"]}, headers=h)
    assert r.status_code == 200 and r.json()["session_id"] == s2["id"]


def upload_into_a_session_deleted_meanwhile(
    client: TestClient, headers: dict[str, str], store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An upload into a session that another request deletes while the file is being read
    (after the upload checked the session): 409, and nothing is left (shared with the
    PostgreSQL tests)."""
    p = client.post(f"{API}/patients", json={"code": "RACE-1"}, headers=headers).json()
    s = client.post(f"{API}/sessions", json={"patient_id": p["id"]}, headers=headers).json()
    reading = recordings_store.read_recording

    def read_while_the_session_is_deleted(*args: Any, **kwargs: Any) -> Any:
        with store.session() as other:
            deletion.delete_session(
                other,
                actor=None,
                session=sessions.get_session(other, s["id"]),
                cascade=True,
                recordings_dir=store.recordings_dir,
                reports_dir=store.reports_dir,
            )
        return reading(*args, **kwargs)

    monkeypatch.setattr(recordings_store, "read_recording", read_while_the_session_is_deleted)
    r = client.post(
        f"{API}/recordings",
        files={"file": ("w.csv", sine_csv(), "text/csv")},
        data={"session_id": str(s["id"])},
        headers=headers,
    )
    # before: the insert failed the session's foreign key, an IntegrityError: a 500
    assert r.status_code == 409, r.text
    assert r.json()["detail"] == CONCURRENT_CHANGE
    assert client.get(f"{API}/recordings", headers=headers).json()["total"] == 0
    assert [p for p in store.recordings_dir.rglob("*") if p.is_file()] == []


def test_an_upload_into_a_session_deleted_meanwhile_is_a_conflict(
    client: TestClient, clinician: Actor, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    upload_into_a_session_deleted_meanwhile(client, clinician.headers, store, monkeypatch)


def test_a_tmd_recommendation_for_a_report_deleted_meanwhile_is_a_conflict(
    client: TestClient, clinician: Actor, store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    h = clinician.headers
    rec = _upload(client, clinician, "w.csv", sine_csv()).json()
    report = client.post(f"{API}/recordings/{rec['id']}/reports", headers=h).json()

    def recommend_while_the_report_is_deleted(*_args: Any, **_kwargs: Any) -> dict[str, Any]:
        assert client.delete(f"{API}/reports/{report['id']}", headers=h).status_code == 200
        return {"tmds": []}

    monkeypatch.setattr(compute, "run", recommend_while_the_report_is_deleted)
    r = client.post(
        f"{API}/reports/{report['id']}/tmd-recommendations",
        json={"body_mass_kg": 70, "height_m": 1.7},
        headers=h,
    )
    # before: the recommendation's insert failed the report's foreign key: a 500
    assert r.status_code == 409, r.text
    assert r.json()["detail"] == CONCURRENT_CHANGE


def test_the_format_filter_ignores_case_and_refuses_an_unknown_format(
    client: TestClient, clinician: Actor
) -> None:
    # before, ?format=CSV listed nothing and ?format=xyz answered 200 [] (the source filter
    # refused an unknown value)
    _upload(client, clinician, "w.csv", sine_csv())
    h = clinician.headers
    lower = client.get(f"{API}/recordings", params={"format": "csv"}, headers=h).json()
    upper = client.get(f"{API}/recordings", params={"format": "CSV"}, headers=h).json()
    assert lower["total"] == upper["total"] == 1
    r = client.get(f"{API}/recordings", params={"format": "xyz"}, headers=h)
    assert r.status_code == 422
    assert "format" in r.json()["detail"] and "csv" in r.json()["detail"], r.json()
