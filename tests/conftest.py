"""Shared fixtures: the real ParaDigMa recording and the paper-shaped synthetic recording."""

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tremorlab.config import get_settings
from tremorlab.recordings import Recording, read_recording
from tremorlab.recordings.synthetic import paper_shaped_recording

DATA = Path(__file__).parent / "data"
PARADIGMA = DATA / "paradigma_ppp"
PARADIGMA_PREPARED = PARADIGMA / "1.prepared_data" / "imu" / "imu_meta.json"
PARADIGMA_RAW = PARADIGMA / "0.raw_data" / "imu" / "imu_meta.json"


@pytest.fixture(scope="session")
def paradigma() -> Recording:
    return read_recording(PARADIGMA_PREPARED)


@pytest.fixture(scope="session")
def paradigma_windows() -> list[dict[str, Any]]:
    """ParaDigMa's 4 s windows, decoded: start (s), freq_peak (Hz), tremor flag."""
    with (PARADIGMA / "DERIVED_tremor_windows_decoded.csv").open() as f:
        return [
            {
                "start_s": float(r["window_start_s"]),
                "freq_peak_hz": float(r["freq_peak_hz"]),
                "tremor": r["pred_tremor_checked"] == "1",
            }
            for r in csv.DictReader(f)
        ]


@pytest.fixture(scope="session")
def paper_shaped() -> tuple[Recording, dict[str, Any]]:
    return paper_shaped_recording(seed=7)


@pytest.fixture
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A fresh installation for the CLI: TREMORLAB_DATA_DIR at ``tmp_path / "data"``, SQLite
    there (no TREMORLAB_DATABASE_URL), the settings read anew."""
    monkeypatch.setenv("TREMORLAB_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.delenv("TREMORLAB_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    yield tmp_path / "data"
    get_settings.cache_clear()
