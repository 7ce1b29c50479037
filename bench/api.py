"""Benchmark of the REST API (issue 5), through a real uvicorn server and an httpx client.

Cases, on SQLite and (when a PostgreSQL URL is given) on PostgreSQL:
- ``upload_report``: upload of the paper-shaped recording (60 s x 5 kHz x 5 channels, written as
  EDF+, a fresh seed each run so no report is served from the cache) then
  ``POST /recordings/{id}/reports``, end to end. Target: under 2 s.
- ``lists``: list pages with 10 000 sessions in the database (first page, a deep page, filtered
  by patient, status, date and task), and the patients and recordings lists. Target: p99 under
  50 ms.

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md. The PostgreSQL URL comes from
``--postgres`` or ``TREMORLAB_TEST_POSTGRES_URL``; a fresh schema is made and dropped.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import secrets
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from urllib.parse import quote

import httpx
from sqlalchemy import create_engine, insert, text

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.server import Server

from _common import machine, machine_text, save, write_docs_section
from tremorlab.config import Settings
from tremorlab.recordings import write_recording
from tremorlab.recordings.synthetic import paper_shaped_recording
from tremorlab.store import Role, credentials, open_store, users
from tremorlab.store.models import ClinicalSession, Patient, Trial

N_SESSIONS = 10_000
N_PATIENTS = 200
UPLOAD_RUNS = 8
LIST_RUNS = 200


def percentiles(times_s: list[float]) -> dict[str, float]:
    ordered = sorted(times_s)

    def pick(q: float) -> float:
        return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]

    return {
        "p50_ms": 1e3 * statistics.median(ordered),
        "p99_ms": 1e3 * pick(0.99),
        "max_ms": 1e3 * ordered[-1],
        "runs": len(ordered),
    }


@contextmanager
def postgres_schema(url: str) -> Iterator[str]:
    schema = f"tl_bench_{secrets.token_hex(4)}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    sep = "&" if "?" in url else "?"
    try:
        yield f"{url}{sep}options={quote(f'-csearch_path={schema}')}"
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def seed(settings: Settings, url: str | None) -> str:
    """An admin with a token, 200 patients and 10 000 sessions (a trial in every 4th)."""
    with open_store(settings, url=url) as store, store.session() as db:
        admin = users.create_user(
            db, actor=None, username="bench", password="bench-password", role=Role.admin
        )
        _, token = credentials.create_api_token(db, actor=None, user=admin, label="bench")
        t0 = datetime(2024, 1, 1, tzinfo=UTC)
        db.execute(
            insert(Patient),
            [{"code": f"B-{i:04d}", "created_at": t0, "updated_at": t0} for i in range(N_PATIENTS)],
        )
        statuses = ("completed", "completed", "completed", "interrupted", "imported")
        db.execute(
            insert(ClinicalSession),
            [
                {
                    "patient_id": 1 + i % N_PATIENTS,
                    "clinician_id": admin.id,
                    "started_at": t0 + timedelta(hours=6 * i),
                    "status": statuses[i % len(statuses)],
                    "device": "wrist IMU",
                    "created_at": t0,
                    "updated_at": t0,
                }
                for i in range(N_SESSIONS)
            ],
        )
        tasks = ("rest", "postural", "kinetic")
        db.execute(
            insert(Trial),
            [
                {
                    "session_id": 1 + i,
                    "task": tasks[(i // 4) % 3],
                    "condition": "baseline",
                    "created_at": t0,
                    "updated_at": t0,
                }
                for i in range(0, N_SESSIONS, 4)
            ],
        )
        db.commit()
        return token


def _checked(call: Callable[[], httpx.Response]) -> None:
    call().raise_for_status()


def _timed(fn: Callable[[], Any], runs: int, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_backend(name: str, url: str | None, edf_files: list[Path]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix=f"tremorlab-bench-{name}-") as tmp:
        data_dir = Path(tmp) / "data"
        token = seed(Settings(data_dir=data_dir), url)
        headers = {"Authorization": f"Bearer {token}"}
        env = {"TREMORLAB_DATABASE_URL": url} if url is not None else {}
        with (
            Server(data_dir, env=env) as srv,
            httpx.Client(base_url=srv.base, headers=headers, timeout=120) as client,
        ):
            totals, uploads, reports = [], [], []
            first_s = None
            for i, path in enumerate([edf_files[0], *edf_files]):
                t0 = time.perf_counter()
                with path.open("rb") as f:
                    r = client.post("/api/v1/recordings", files={"file": (path.name, f)})
                r.raise_for_status()
                t1 = time.perf_counter()
                rep = client.post(f"/api/v1/recordings/{r.json()['id']}/reports", json={})
                rep.raise_for_status()
                if rep.json()["cached"]:
                    raise RuntimeError("a benchmark report came from the cache")
                t2 = time.perf_counter()
                if i == 0:  # the first after the server started: its report worker may still
                    first_s = t2 - t0  # be starting; reported apart, not in the percentiles
                    client.delete(f"/api/v1/recordings/{r.json()['id']}", params={"cascade": True})
                    continue
                uploads.append(t1 - t0)
                reports.append(t2 - t1)
                totals.append(t2 - t0)
            since = "2025-06-01T00:00:00Z"
            cases: dict[str, Callable[[], Any]] = {
                "sessions, first page": lambda: client.get("/api/v1/sessions?limit=50"),
                "sessions, page at offset 9950": lambda: client.get(
                    "/api/v1/sessions?limit=50&offset=9950"
                ),
                "sessions of one patient": lambda: client.get("/api/v1/sessions?patient_id=17"),
                "sessions by status": lambda: client.get("/api/v1/sessions?status=interrupted"),
                "sessions since a date": lambda: client.get(f"/api/v1/sessions?since={since}"),
                "sessions with a postural trial": lambda: client.get(
                    "/api/v1/sessions?task=postural"
                ),
                "patients, first page": lambda: client.get("/api/v1/patients?limit=50"),
                "recordings, first page": lambda: client.get("/api/v1/recordings?limit=50"),
            }
            lists = {}
            for label, call in cases.items():
                check = call()
                check.raise_for_status()
                times = _timed(functools.partial(_checked, call), LIST_RUNS)
                lists[label] = {**percentiles(times), "total": check.json()["total"]}
    worst_p99 = max(v["p99_ms"] for v in lists.values())
    up = percentiles(totals)
    return {
        "upload_report": {
            **up,
            "upload": percentiles(uploads),
            "report": percentiles(reports),
            "edf_bytes": edf_files[0].stat().st_size,
            "first_after_start_ms": None if first_s is None else 1000 * first_s,
            "target_ms": 2000,
            "meets_target": up["p99_ms"] < 2000,
        },
        "lists": lists,
        "lists_worst_p99_ms": worst_p99,
        "lists_target_p99_ms": 50,
        "lists_meet_target": worst_p99 < 50,
    }


def _docs(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [
        "## REST API (`bench/api.py`)",
        "",
        machine_text(m) + " "
        "A real uvicorn server on a local port, an httpx client; "
        f"{N_SESSIONS:,} sessions of {N_PATIENTS} patients in the database.",
        "",
        "| backend | case | p50 | p99 | target | met |",
        "|---|---|---|---|---|---|",
    ]
    for backend, res in result["backends"].items():
        ur = res["upload_report"]
        lines.append(
            f"| {backend} | upload + report, paper-shaped EDF+ ({ur['edf_bytes'] / 2**20:.1f} MiB; "
            f"upload p50 {ur['upload']['p50_ms']:.0f} ms, report p50 {ur['report']['p50_ms']:.0f} "
            f"ms; the first after the server started, not counted: "
            f"{ur['first_after_start_ms']:.0f} ms), {ur['runs']} runs | {ur['p50_ms']:.0f} ms "
            f"| {ur['p99_ms']:.0f} ms | < 2 s "
            f"| {'yes' if ur['meets_target'] else 'NO'} |"
        )
        for label, v in res["lists"].items():
            lines.append(
                f"| {backend} | {label} ({v['total']:,} matches), {v['runs']} runs "
                f"| {v['p50_ms']:.1f} ms | {v['p99_ms']:.1f} ms | p99 < 50 ms "
                f"| {'yes' if v['p99_ms'] < 50 else 'NO'} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    parser.add_argument("--postgres", default=os.environ.get("TREMORLAB_TEST_POSTGRES_URL"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="tremorlab-bench-edf-") as tmp:
        edf_files = []
        for seed_ in range(UPLOAD_RUNS):
            recording, _ = paper_shaped_recording(seed=seed_)
            edf_files.append(write_recording(recording, Path(tmp) / f"paper_{seed_}.edf"))
        backends = {"sqlite": bench_backend("sqlite", None, edf_files)}
        if args.postgres:
            with postgres_schema(args.postgres) as url:
                backends["postgresql"] = bench_backend("postgresql", url, edf_files)
    result = {"benchmark": "api", "machine": machine(), "backends": backends}
    print(json.dumps(result, indent=2))
    save("api", result)
    if args.write_docs:
        write_docs_section("api", _docs(result))


if __name__ == "__main__":
    main()
