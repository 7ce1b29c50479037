"""``tremorlab reports refresh``: the reports of an older analysis made anew, once."""

from pathlib import Path

import pytest

from tests.store.samples import sine_csv
from tremorlab.analysis import ANALYSIS_VERSION
from tremorlab.api.reporting import create_report, prepare_report
from tremorlab.cli import main
from tremorlab.config import get_settings
from tremorlab.store import open_store, patients, recordings
from tremorlab.store import reports as store_reports
from tremorlab.store.longitudinal import longitudinal
from tremorlab.store.models import Report


def _an_old_report(tmp_path: Path) -> tuple[int, int]:
    """A patient's recording and its report as an older TremorLab stored it: (patient, report)."""
    csv = tmp_path / "w.csv"
    csv.write_bytes(sine_csv())
    with open_store(get_settings()) as store, store.session() as db:
        patient = patients.create_patient(db, actor=None, code="PD-REF")
        rec = recordings.ingest_recording(
            db,
            recordings_dir=store.recordings_dir,
            actor=None,
            file=csv,
            original_name="w.csv",
            patient_id=patient.id,
        )
        request = prepare_report(db, recording_id=rec.id, values={"nperseg": 128})
        report, _ = create_report(
            db, recordings_dir=store.recordings_dir, actor=None, request=request, isolation="thread"
        )
        report.result = {k: v for k, v in report.result.items() if k != "analysis_version"}
        report.params_hash = store_reports.params_hash(report.params)
        report.cache_key = f"{rec.id}:-:{report.params_hash}"
        db.commit()
        return patient.id, report.id


def test_refresh_makes_the_outdated_reports_anew_once(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    patient_id, old_id = _an_old_report(tmp_path)
    assert main(["reports", "refresh", "--dry-run"]) == 0
    assert f"[1/1] report {old_id} (recording 1): would be made anew" in capsys.readouterr().err
    assert main(["reports", "refresh", "--patient", str(patient_id)]) == 0
    err = capsys.readouterr().err
    assert f"report {old_id} (recording 1): made anew as report" in err, err
    assert "made 1 report(s) anew, 0 could not be" in err
    with open_store(get_settings()) as store, store.session() as db:
        new = db.query(Report).filter(Report.id != old_id).one()
        assert new.analysis_version == ANALYSIS_VERSION and new.params["nperseg"] == 128
        trend = longitudinal(db, patient_id=patient_id)
        assert [p.report_id for p in trend.points] == [new.id] and trend.superseded_reports == 1
    assert main(["reports", "refresh"]) == 0  # nothing more
    assert "no report to refresh" in capsys.readouterr().err
    assert main(["reports", "refresh", "--patient", "999"]) == 0
