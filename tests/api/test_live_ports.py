"""A serial port is one running session's: a second session naming the IMU's or the
stimulator's port of a running one, by its name or through a symbolic link, is refused (409)."""

import os
from pathlib import Path

from tests.api.conftest import Actor, TestClient, make_settings
from tests.api.test_live_api import API, FAST_FES, _patient, _wait
from tests.live.test_session import FES
from tremorlab.api.app import create_app
from tremorlab.devices.pty_stream import PtyStreamer
from tremorlab.devices.virtual_patient import VirtualPatient
from tremorlab.fes.stimulators.emulator import ScienceMode2Emulator
from tremorlab.store import Store


def test_a_port_of_a_running_session_is_refused_to_another(
    store: Store, clinician: Actor, tmp_path: Path
) -> None:
    # before, only the IMU's port was compared, as a string: a second session on a running
    # one's stimulator port started, and on real hardware (no exclusive open) its reader would
    # take the first session's acknowledgements
    pa, pb = VirtualPatient(rate_hz=100.0, seed=0), VirtualPatient(rate_hz=100.0, seed=1)
    app = create_app(make_settings(store, live_isolation="thread"), store=store)
    h = clinician.headers
    with (
        PtyStreamer(pa, "tlb", link=tmp_path / "imu_a", chunk_s=0.004) as imu_a,
        PtyStreamer(pb, "tlb", link=tmp_path / "imu_b", chunk_s=0.004) as imu_b,
        ScienceMode2Emulator(on_stimulation=FES.mapping.sink(pa.set_stimulation)) as em,
        TestClient(app) as client,
    ):
        patient = _patient(client, clinician)

        def start(imu: str, stimulator: str) -> tuple[int, dict[str, object]]:
            source = {
                "kind": "serial",
                "protocol": "tlb",
                "rate_hz": 100,
                "port": imu,
                "stimulator_port": stimulator,
            }
            body = {"patient_id": patient, "source": source, "fes": FAST_FES}
            r = client.post(f"{API}/live/sessions", json=body, headers=h)
            return r.status_code, r.json()

        code, first = start(imu_a.port, em.port)
        assert code == 201, first
        sid = first["session_id"]
        _wait(client, sid, clinician, lambda s: s["tracking"], 20)
        # the stimulator's port, for another IMU
        code, body = start(imu_b.port, em.port)
        assert (code, body["detail"]) == (409, f"{em.port} is in use by live session {sid}")
        # the IMU's port through a symbolic link (as /dev/serial/by-id/... is)
        link = tmp_path / "by-id-imu"
        os.symlink(imu_a.port, link)
        code, body = start(str(link), "")
        assert code == 409 and body["detail"] == f"{imu_a.port} is in use by live session {sid}"
        assert client.post(f"{API}/live/sessions/{sid}/stop", headers=h).status_code == 200


def test_the_ports_of_a_session_still_starting_are_taken(
    store: Store, clinician: Actor, tmp_path: Path
) -> None:
    # a start opens its ports (seconds in a session process) before it is running: a second
    # start meanwhile passed the check and opened the same stimulator (4 runs of 4 with two
    # starts at once, found by a review). The first start is held here, as it is while opening
    from tremorlab.live.sources import SourceSpec

    pa = VirtualPatient(rate_hz=100.0, seed=0)
    app = create_app(make_settings(store, live_isolation="thread"), store=store)
    h = clinician.headers
    with (
        PtyStreamer(pa, "tlb", link=tmp_path / "imu_a", chunk_s=0.004) as imu_a,
        TestClient(app) as client,
    ):
        patient = _patient(client, clinician)
        starting = app.state.live._starting
        starting[object()] = SourceSpec(
            kind="serial", port="/dev/ttyUSB7", stimulator_port=imu_a.port, serial_number="IMU42"
        )
        for source, said in [
            (
                {"port": str(tmp_path / "imu_a")},
                f"{imu_a.port} is in use by a live session starting",
            ),
            ({"serial_number": "IMU42"}, "the IMU IMU42 is in use by a live session starting"),
        ]:
            body = {
                "patient_id": patient,
                "source": {"kind": "serial", "protocol": "tlb", "rate_hz": 100, **source},
            }
            r = client.post(f"{API}/live/sessions", json=body, headers=h)
            assert (r.status_code, r.json()["detail"]) == (409, said)
        starting.clear()
        body = {
            "patient_id": patient,
            "source": {"kind": "serial", "protocol": "tlb", "rate_hz": 100, "port": imu_a.port},
        }
        r = client.post(f"{API}/live/sessions", json=body, headers=h)
        assert r.status_code == 201, r.text
        assert app.state.live._starting == {}  # released once running
        client.post(f"{API}/live/sessions/{r.json()['session_id']}/stop", headers=h)
