"""The server's own files cannot be written (a full disk, a directory it may not write): one
sentence, with the security headers, the path in the log only. Before: a plain-text 500 and a
traceback, without the headers (a hospital-IT review: an upload on a full disk, a report's HTML
into an unwritable reports/)."""

import errno
import os
import warnings

import pytest

from tests.api.conftest import Actor, make_settings
from tests.hardening.test_headers import SECURITY
from tests.store.samples import sine_csv
from tremorlab.api import reporting
from tremorlab.api.app import create_app
from tremorlab.store import Store

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

API = "/api/v1"


@pytest.mark.parametrize(
    ("code", "status", "said"),
    [
        (errno.ENOSPC, 507, "the server's disk is full: nothing was stored"),
        (errno.EACCES, 503, "the server cannot write its data directory (Permission denied)"),
        (errno.ENOENT, 500, None),  # another OSError: a bug, a 500 as before
    ],
)
def test_a_file_the_server_cannot_write_is_one_sentence(
    store: Store,
    clinician: Actor,
    monkeypatch: pytest.MonkeyPatch,
    code: int,
    status: int,
    said: str | None,
) -> None:
    app = create_app(make_settings(store), store=store)
    h = clinician.headers
    with TestClient(app, raise_server_exceptions=False) as client:
        rec = client.post(f"{API}/recordings", files={"file": ("w.csv", sine_csv())}, headers=h)
        report = client.post(f"{API}/recordings/{rec.json()['id']}/reports", headers=h).json()

        def cannot_write(*_args: object, **_kwargs: object) -> None:
            raise OSError(code, os.strerror(code), "/data/reports/.1.html.part")

        monkeypatch.setattr(reporting, "rendered_report", cannot_write)
        r = client.get(f"{API}/reports/{report['id']}.html", headers=h)
    assert r.status_code == status
    if said is not None:
        assert r.json()["detail"].startswith(said) and "/data" not in r.json()["detail"]
        for name, value in SECURITY.items():
            assert r.headers.get(name) == value, name
