"""``tremorlab tmd recommend`` and ``tremorlab tmd study`` on the command line."""

import json
from pathlib import Path

import pytest

from tremorlab.cli import main

TMD_KEYS = {
    "mass_g",
    "stiffness_n_per_m",
    "damping_ns_per_m",
    "frequency_hz",
    "damping_ratio",
    "segment",
    "position_mm",
}
PERSON = ["--body-mass-kg", "75.4", "--height-m", "1.75"]


def _fail(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("tremorlab: ")
    return lines[0]


def test_recommend_json_from_a_peak(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tmd", "recommend", "--peak-hz", "6.6", *PERSON, "--n", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["tmds"]) == 2
    assert all(set(t) == TMD_KEYS for t in out["tmds"])
    assert isinstance(out["predicted_reduction_pct"], float)
    assert out["sensitivity"]["frequency_offset_hz"] == 0.5
    assert out["assumptions"]


def test_recommend_from_a_report_file_with_a_plot(
    tmp_path: Path, paper_report: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    report = tmp_path / "report.json"
    report.write_text(json.dumps(paper_report))
    png = tmp_path / "tmd.png"
    argv = [
        "tmd",
        "recommend",
        str(report),
        *PERSON,
        "--segment",
        "forearm",
        "--position",
        "0.75",
        "--plot",
        str(png),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "Predicted reduction of the peak wrist response" in text
    assert "0.5 Hz lower" in text
    assert png.read_bytes().startswith(b"\x89PNG")


def test_recommend_band_and_joint(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["tmd", "recommend", "--band-hz", "5", "6", *PERSON, "--joint-damping", "0.1", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["band_hz"] == [5.0, 6.0]
    assert out["model"]["joint"]["damping_n_m_s_per_rad"] == pytest.approx(0.1)
    assert out["model"]["joint"]["stiffness_n_m_per_rad"] == pytest.approx(9.0)
    assert "joint damping" in _fail(capsys, [*argv[:-1], "--joint-damping", "-1"])


def test_recommend_bad_input_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert "found none" in _fail(capsys, ["tmd", "recommend", *PERSON])
    assert "found both" in _fail(capsys, ["tmd", "recommend", "x.json", "--peak-hz", "6", *PERSON])
    assert "mass ratio" in _fail(
        capsys, ["tmd", "recommend", "--peak-hz", "6", *PERSON, "--mass-ratio", "2"]
    )
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert "not a JSON report" in _fail(capsys, ["tmd", "recommend", str(bad), *PERSON])


def test_study_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tmd", "study", "--json", "--segment", "palm", "--variants", "eq1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["cases"]) == 5
    for case in out["cases"]:
        assert {
            "segment",
            "position",
            "n",
            "mass_ratio",
            "reduction_pct",
            "paper_reduction_pct",
        } <= set(case)
    paper = {(c["position"], c["n"]): c["paper_reduction_pct"] for c in out["cases"]}
    assert paper[(0.45, 3)] == 47.2 and paper[(0.35, 3)] is None


def test_study_text_and_bad_variant(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tmd", "study", "--segment", "forearm", "--variants", "light"]) == 0
    text = capsys.readouterr().out
    assert "37.6" in text and "light" in text
    assert "damping variants" in _fail(capsys, ["tmd", "study", "--variants", "heavy"])


def test_study_takes_a_given_damping_with_a_report_that_has_none(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a report whose half-power bands the window cannot resolve: its peak is taken, the ratio
    # given is used (before: refused, "give --damping-ratio", with --damping-ratio given)
    report = {"channels": [], "dominant": {"channel": "gyro_x", "peak_frequency_hz": 5.5}}
    path = tmp_path / "r.json"
    path.write_text(json.dumps(report))
    args = ["tmd", "study", "--json", "--segment", "palm", "--variants", "recording"]
    assert "give --damping-ratio" in _fail(capsys, [*args, "--report", str(path)])
    assert main([*args, "--report", str(path), "--damping-ratio", "0.02"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "5.5 Hz" in out["variants"][0]["description"], out["variants"][0]
