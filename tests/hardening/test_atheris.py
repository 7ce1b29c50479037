"""A short coverage-guided run of atheris (libFuzzer) over every reader and parser.

The program is ``tests/hardening/atheris_fuzz.py`` (a longer run: its docstring). Seeded from
the same real files as the hypothesis tests; libFuzzer's own seed is fixed, so the run is the
same each time for the same code (a change to any tremorlab module it instruments changes the
coverage it is guided by, and so the inputs it tries: on 2026-12-23 a change to the stimulator
interface led it to a zip name that is not UTF-8, a real bug; tests/hardening/test_fixes.py).
A crash (any exception but a one-line TremorLabError) fails the test with the program's report.
"""

import io
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.hardening import test_fuzz_readers as readers
from tests.hardening.test_fuzz_parsers import _clean_stream
from tests.store.samples import sine_csv

atheris = pytest.importorskip("atheris", reason="atheris is not installed on this platform")

RUNS = int(os.environ.get("TREMORLAB_ATHERIS_RUNS", "8000"))  # a longer run: set it
ROOT = Path(__file__).resolve().parents[2]


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return buf.getvalue()


def test_atheris_finds_no_crash(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import pyedflib

    from tests.hardening.atheris_fuzz import write_seeds

    tsdf = readers._tsdf_seeds()
    seeds = {
        "csv reader": [sine_csv(duration_s=0.5), *readers._csv_seeds()[1:]],
        "edf reader": [readers._edf_seed(tmp_path, pyedflib.FILETYPE_EDFPLUS, "s.edf")],
        "bdf reader": [readers._edf_seed(tmp_path, pyedflib.FILETYPE_BDFPLUS, "s.bdf")],
        "tsdf zip reader": [_zip(files) for files in tsdf],
        "native reader": [readers._native_seed(tmp_path)],
        "tlb parser": [_clean_stream("tlb", 8, 0)],
        "csv parser": [_clean_stream("csv", 8, 0)],
        "witmotion parser": [_clean_stream("witmotion", 8, 0)],
        "sciencemode2 parser": [bytes.fromhex("f0 81 ab 81 8a 01 01 0f")],
    }
    corpus = tmp_path / "corpus"
    write_seeds(corpus, seeds)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tests.hardening.atheris_fuzz",
            str(corpus),
            f"-runs={RUNS}",
            "-seed=1",
            "-timeout=20",  # s per input: a hang
            "-rss_limit_mb=4096",
            f"-artifact_prefix={tmp_path}/",
        ],
        check=False,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )
    done = re.search(r"Done (\d+) runs", proc.stderr)
    report = proc.stderr[-4000:]
    assert proc.returncode == 0 and done, report
    cov = re.findall(r"cov: (\d+)", proc.stderr)
    with capsys.disabled():
        print(f"\nfuzz atheris: {done.group(1)} runs, coverage {cov[-1] if cov else '?'} edges")
    assert int(done.group(1)) == RUNS
