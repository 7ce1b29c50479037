"""A live session whose sensor is unplugged and plugged back in: the recording keeps the gap
(NaN samples on the sample grid) and is stored; each trial's report covers the trial's longest
stretch without a gap and says so."""

import math

import numpy as np
import pytest

from tests.api.conftest import Actor, TestClient
from tests.api.test_live_api import API, _patient, _wait
from tremorlab.errors import RecordingError
from tremorlab.recordings import Channel, Recording
from tremorlab.reports import build_report


def test_an_unplugged_sensors_gap_is_stored_and_reported_around(
    client: TestClient, clinician: Actor
) -> None:
    h = clinician.headers
    r = client.post(
        f"{API}/live/sessions",
        json={"patient_id": _patient(client, clinician), "source": {"kind": "virtual"}},
        headers=h,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    _wait(client, sid, clinician, lambda s: s["tracking"], 30)
    assert client.post(f"{API}/live/sessions/{sid}/record", headers=h).status_code == 200
    trial = {"task": "rest", "condition": "baseline"}
    assert (
        client.post(f"{API}/live/sessions/{sid}/trials", json=trial, headers=h).status_code == 200
    )
    _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= 4.0, 30)
    assert client.post(f"{API}/live/sessions/{sid}/virtual/unplug", headers=h).status_code == 200
    _wait(client, sid, clinician, lambda s: s["source"]["state"] in ("lost", "stale"), 10)
    assert client.post(f"{API}/live/sessions/{sid}/virtual/replug", headers=h).status_code == 200
    _wait(client, sid, clinician, lambda s: s["counters"]["missing_samples"] > 0, 30)
    st = _wait(client, sid, clinician, lambda s: s["source"]["state"] == "streaming", 30)
    # 8 s after the gap: the trial's longest stretch without one (4 s before it), and longer
    # than one analysis window (5.12 s)
    done_s = st["recording"]["duration_s"] + 8.0
    _wait(client, sid, clinician, lambda s: s["recording"]["duration_s"] >= done_s, 40)
    out = client.post(f"{API}/live/sessions/{sid}/stop", headers=h).json()
    # before, the recording was refused for its NaN samples and left on disk unregistered
    assert out["recording_id"] is not None, out["notes"]
    assert [rep["trial_index"] for rep in out["reports"]] == [1], out["notes"]
    rec = client.get(f"{API}/recordings/{out['recording_id']}", headers=h).json()
    assert rec["duration_s"] >= done_s - 1.0
    report = client.get(f"{API}/reports/{out['reports'][0]['report_id']}", headers=h).json()
    notes = " ".join(report["result"]["notes"])
    assert "longest stretch without one" in notes, notes
    # its CSV export, uploaded again, is read with its gap (before: refused for its NaN cells)
    csv = client.get(f"{API}/recordings/{out['recording_id']}.csv", headers=h)
    assert csv.status_code == 200 and "# gaps: nan" in csv.text
    again = client.post(f"{API}/recordings", files={"file": ("again.csv", csv.content)}, headers=h)
    assert again.status_code == 201, again.text
    made = client.post(f"{API}/recordings/{again.json()['id']}/reports", json={}, headers=h)
    assert made.status_code == 201, made.text
    assert "longest stretch without one" in " ".join(made.json()["result"]["notes"])


def _gapped(fs_hz: float = 100.0) -> Recording:
    t = np.arange(3000) / fs_hz
    x = 0.2 * np.sin(2 * math.pi * 5.0 * t)
    x[1000:1300] = np.nan  # 3 s unplugged, 10-13 s
    return Recording(x[:, None], fs_hz, (Channel("gyro_x", "rad/s", "gyro"),))


def test_a_gap_of_several_channels_is_counted_in_samples_not_values() -> None:
    # a 6-channel sensor unplugged for 300 samples: 300 samples missing, as the recording's
    # own missing_samples says (before: 1800, every channel's value counted)
    one = _gapped()
    six = Recording(
        np.repeat(one.samples, 6, axis=1),
        one.fs_hz,
        tuple(Channel(f"gyro_{i}", "rad/s", "gyro") for i in range(6)),
    )
    notes = " ".join(build_report(six, gaps=True)["notes"])
    assert "misses 300 samples" in notes, notes


def test_a_report_covers_the_longest_stretch_without_a_gap() -> None:
    report = build_report(_gapped(), gaps=True)
    notes = " ".join(report["notes"])
    assert "misses 300 samples" in notes and "13.00-30.00 s (17.0 of 30.0 s)" in notes, notes
    assert report["recording"]["duration_s"] == pytest.approx(17.0)
    [gyro] = report["channels"]
    assert gyro["peak_frequency_hz"] == pytest.approx(5.0, abs=0.1)
    # outside TremorLab's own format, a NaN sample is an error, as before
    with pytest.raises(RecordingError, match="300 NaN or infinite samples"):
        build_report(_gapped())
