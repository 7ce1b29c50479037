"""Hostile uploads (a review of the intake, 2026-12-24): each is stored as it should be, or
refused in one sentence with nothing stored; none answers 500 or breaks a listing."""

import io
import zipfile
from typing import Any

import pytest

from tests.api.conftest import Actor, TestClient
from tests.api.test_recordings_api import API, _upload
from tests.store.samples import sine_csv
from tremorlab.recordings.model import MAX_CHANNELS
from tremorlab.recordings.tsdf_io import MAX_ZIP_MEMBERS
from tremorlab.store.recordings import MAX_METADATA_DEPTH


def _listing_works(client: TestClient, actor: Actor) -> list[dict[str, Any]]:
    r = client.get(f"{API}/recordings", headers=actor.headers)
    assert r.status_code == 200, r.text
    items: list[dict[str, Any]] = r.json()["items"]
    for item in items:
        one = client.get(f"{API}/recordings/{item['id']}", headers=actor.headers)
        assert one.status_code == 200, one.text
    return items


@pytest.mark.parametrize("depth", [300, 200_000])
def test_a_comment_line_nesting_deep_is_kept_as_text(
    client: TestClient, clinician: Actor, depth: int
) -> None:
    # before: 300 levels stored the row, then its upload's answer and every listing that
    # showed it answered 500 (the serialiser's depth); 200,000 failed the reader's JSON
    # (RecursionError: a 500, a traceback on the CLI)
    value = "[" * depth + "]" * depth
    data = f"# deep: {value}\n".encode() + sine_csv(time_column=False)
    r = _upload(client, clinician, "deep.csv", data, fs_hz=100)
    assert r.status_code == 201, r.text[:300]
    (item,) = _listing_works(client, clinician)
    stored = client.get(f"{API}/recordings/{item['id']}", headers=clinician.headers).json()
    deep = stored["file_metadata"]["deep"]
    if depth > 1000:  # no JSON Python reads: the line's text
        assert deep == value
    else:  # the structure to MAX_METADATA_DEPTH, its JSON text below
        for _level in range(MAX_METADATA_DEPTH - 1):
            (deep,) = deep
        assert isinstance(deep, str) and deep.startswith("[[[")


def test_a_csv_of_too_many_columns_is_refused_before_it_is_read(
    client: TestClient, clinician: Actor
) -> None:
    # before: 100,000 columns (1.9 MB) kept a server thread busy for 80 s (the check for
    # repeated names was quadratic), and a 200 MiB file could hold millions
    n = MAX_CHANNELS + 1
    header = "time_s," + ",".join(f"emg{i}[mV]" for i in range(n))
    rows = "".join(f"{r / 100:.2f}," + ",".join(["1"] * n) + "\n" for r in range(3))
    r = _upload(client, clinician, "wide.csv", f"{header}\n{rows}".encode())
    assert r.status_code == 422
    assert r.json()["detail"] == (
        f"the CSV header has {n} channel columns: a recording holds at most {MAX_CHANNELS}"
    ), r.json()
    assert _listing_works(client, clinician) == []


def test_a_zip_of_many_files_is_refused_before_it_is_unpacked(
    client: TestClient, clinician: Actor
) -> None:
    # before: 80,000 empty members took 50 s (quadratic), each written out first
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as archive:
        for i in range(MAX_ZIP_MEMBERS + 1):
            archive.writestr(f"f{i}.bin", b"")
    r = _upload(client, clinician, "many.zip", buf.getvalue())
    assert r.status_code == 422
    assert r.json()["detail"].startswith(
        f"many.zip holds {MAX_ZIP_MEMBERS + 1} files: a TSDF recording is a few"
    ), r.json()


def test_a_rate_below_a_millihertz_is_refused(client: TestClient, clinician: Actor) -> None:
    # before: fs_hz=1e-308 was stored with a duration of inf, exported as times of inf
    data = sine_csv(time_column=False)
    r = _upload(client, clinician, "slow.csv", data, fs_hz=1e-308)
    assert r.status_code == 422, r.text
    assert _listing_works(client, clinician) == []


@pytest.mark.parametrize("name", ["запись.csv", "日本.csv", ".csv", "données d'essai.csv"])
def test_a_file_name_in_any_script_keeps_its_suffix(
    client: TestClient, clinician: Actor, name: str
) -> None:
    # before: the stem's letters outside ASCII went, "_.csv" was stripped to "csv", and a good
    # CSV was refused as "cannot tell the format of csv"
    r = _upload(client, clinician, name, sine_csv(time_column=False), fs_hz=100)
    assert r.status_code == 201, r.text
    assert r.json()["original_name"] == name and r.json()["format"] == "csv"


def test_a_nul_byte_in_a_csv_is_refused_naming_its_line(
    client: TestClient, clinician: Actor
) -> None:
    # before: pandas ended the field at the NUL, and "1\x00999" was read as 1 without a word
    lines = sine_csv(time_column=False).split(b"\n")
    lines[5] = lines[5] + b"\x00999"
    r = _upload(client, clinician, "nul.csv", b"\n".join(lines), fs_hz=100)
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "nul.csv holds a NUL byte on line 6: the file is damaged (a text file holds none); "
        "copy it again from its source"
    )
    assert _listing_works(client, clinician) == []


def test_a_long_name_in_another_script_is_cut_to_fit_a_file_name(
    client: TestClient, clinician: Actor
) -> None:
    # 90 CJK characters are 270 bytes, past a file name's 255: the staging failed (a 500)
    name = "震" * 90 + ".csv"
    r = _upload(client, clinician, name, sine_csv(time_column=False), fs_hz=100)
    assert r.status_code == 201, r.text
    assert r.json()["original_name"] == name
